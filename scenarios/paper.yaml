# The paper's simulation (Usevitch & Panagou, ACC 2020, Sec. IV).
version: 1
name: paper
description: >-
  15 agents on the directed 11-circulant digraph (6-robust), F = 2,
  alpha = 10, g(x) = x^3/10 + x^5/1000 + x^7/10000, initial states uniform
  in [0, 50], malicious agents 2 and 13.
n: 15
graph: {type: circulant, k: 11}
protocol: ftrc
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
    kind: malicious
    signal: {model: square, low: -20.0, high: 70.0, period_s: 1.0}
analysis:
  epsilon: 1.0
bag:
  record: true
  storage: mcap
