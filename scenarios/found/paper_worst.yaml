# Written by scripts/attack_search.py scenarios/paper.yaml --budget 2000 --seed 1 --json --out THIS_FILE
# (commit 0ee8a63, 2026-12-14, the project's 2-core VM: 2000 runs in 42 s).
# Kept out of scenarios/ itself, whose files the search runs as the shipped attacks.
version: 1
name: paper_worst
description: 'The worst attack found by attack_search.py on scenarios/paper.yaml (--budget
  2000 --seed 1, objective ratio): T/(V(0)/alpha) = 0.600112, invariance excursion
  0.'
n: 15
graph:
  type: circulant
  k: 11
protocol: ftrc
f: 2
alpha: 10.0
g: paper
rate_hz: 50.0
duration_s: 8.0
seed: 2020
initial_states:
  uniform:
  - 0.0
  - 50.0
adversaries:
- agent: 2
  kind: malicious
  signal:
    model: constant
    value: 70.8701
- agent: 13
  kind: malicious
  signal:
    model: constant
    value: 37.8529
analysis:
  epsilon: 1.0
bag:
  record: true
  storage: mcap
