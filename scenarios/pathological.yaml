# Sec. II-B of the paper: a signal that switches at every sample, with no
# dwell time (the sampled stand-in for "a on the irrationals, b on the
# rationals"), from both adversaries, one of them Byzantine.
version: 1
name: pathological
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
    signal: {model: pathological, a: -40.0, b: 90.0}
  - agent: 13
    kind: byzantine
    signal: {model: split, high: {model: pathological, a: 90.0, b: 10.0}, low: {model: pathological, a: -40.0, b: 40.0}}
analysis: {epsilon: 1.0}
