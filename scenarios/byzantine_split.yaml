# The paper's network with a Byzantine agent 13 that tells half of its
# out-neighbours a high value and the other half a low one, and agent 2 as
# the paper's malicious sine.  Theorem 5 still applies: consensus expected.
version: 1
name: byzantine_split
n: 15
graph: {type: circulant, k: 11}
f: 2
alpha: 10.0
g: paper
rate_hz: 50.0
duration_s: 8.0
seed: 2020
initial_states: {uniform: [0.0, 50.0]}
adversaries:
  - agent: 2
    kind: malicious
    signal: {model: sine, offset: 25.0, amplitude: 40.0, frequency_hz: 0.3}
  - agent: 13
    kind: byzantine
    signal: {model: split, high: {model: constant, value: 80.0}, low: {model: constant, value: -30.0}}
analysis: {epsilon: 1.0}
