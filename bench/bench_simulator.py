#!/usr/bin/env python3
"""Benchmark: the vectorized simulator at n = 100000, k = 11 (agent-steps per second).

Prints one JSON object.  The scenario is the paper's set-up scaled up: the
directed 11-circulant, F = 2, alpha = 10, the paper's g, states uniform in
[0, 50], two malicious adversaries (a sine and a square wave).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

from ftrc_core.scenario import parse_scenario
from ftrc_core.simulator import simulate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--n', type=int, default=100_000, help='agents (default 100000)')
    parser.add_argument('--k', type=int, default=11, help='circulant width (default 11)')
    parser.add_argument('--steps', type=int, default=300, help='control steps timed (default 300)')
    parser.add_argument('--repeats', type=int, default=3, help='best of this many runs (default 3)')
    args = parser.parse_args(argv)
    raw = {
        'version': 1, 'name': 'bench_simulator', 'n': args.n, 'graph': {'type': 'circulant', 'k': args.k},
        'f': 2, 'alpha': 10.0, 'g': 'paper', 'rate_hz': 100.0, 'duration_s': args.steps / 100.0, 'seed': 1,
        'initial_states': {'uniform': [0.0, 50.0]},
        'adversaries': [
            {'agent': 2, 'signal': {'model': 'sine', 'offset': 25.0, 'amplitude': 40.0, 'frequency_hz': 0.3}},
            {'agent': args.n // 2, 'signal': {'model': 'square', 'low': -20.0, 'high': 70.0, 'period_s': 1.0}},
        ],
    }
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # n > 28: robustness is not tabulated
        started = time.perf_counter()
        scenario = parse_scenario(raw, source='bench_simulator')
        setup_s = time.perf_counter() - started
    best = float('inf')
    for _ in range(args.repeats):
        started = time.perf_counter()
        simulate(scenario, record_states=False)
        best = min(best, time.perf_counter() - started)
    agent_steps = (args.n - 2) * args.steps
    json.dump({'benchmark': 'simulator', 'n': args.n, 'k': args.k, 'steps': args.steps, 'seconds': best,
               'setup_seconds': setup_s, 'agent_steps_per_s': agent_steps / best}, sys.stdout)
    sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
