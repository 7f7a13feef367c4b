# An UNSOUND scenario, refused unless forced: two complete clusters
# {1..5} and {6..10}, each agent hearing its own cluster, one agent of the
# other cluster and the adversary 11.  The graph is only 2-robust, but F = 1
# needs 3-robust.  When agent 11 behaves (a constant 25, between the
# clusters), the clusters still meet; when it tells cluster {1..5} a low value
# and cluster {6..10} a high one (byzantine split), each cluster filters the
# other's single value and consensus never comes.
version: 1
name: two_clusters
n: 11
graph:
  type: explicit
  in_neighbours:
    1: [2, 3, 4, 5, 6, 11]
    2: [1, 3, 4, 5, 7, 11]
    3: [1, 2, 4, 5, 8, 11]
    4: [1, 2, 3, 5, 9, 11]
    5: [1, 2, 3, 4, 10, 11]
    6: [7, 8, 9, 10, 1, 11]
    7: [6, 8, 9, 10, 2, 11]
    8: [6, 7, 9, 10, 3, 11]
    9: [6, 7, 8, 10, 4, 11]
    10: [6, 7, 8, 9, 5, 11]
    11: [1, 6]
f: 1
alpha: 10.0
g: paper
rate_hz: 50.0
duration_s: 8.0
seed: 1
initial_states: [2.0, 5.0, 8.0, 4.0, 6.0, 42.0, 45.0, 48.0, 44.0, 46.0, 25.0]
adversaries:
  - agent: 11
    kind: byzantine
    signal: {model: constant, value: 100.0}        # to cluster {6..10}
    recipients: {1: -100.0, 2: -100.0, 3: -100.0, 4: -100.0, 5: -100.0}
analysis: {epsilon: 1.0}
