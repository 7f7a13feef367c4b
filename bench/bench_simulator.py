#!/usr/bin/env python3
"""Benchmark: the simulator at n = 100000, k = 11 beside a plain numpy gather-sort of the same sizes.

The scenario is the paper's set-up scaled up: the directed 11-circulant,
F = 2, alpha = 10, the paper's g, states uniform in [0, 50], two malicious
adversaries (a sine and a square wave); ``simulate`` is timed whole (the
bank and its neighbour table are built inside it).  The plain gather-sort
does, per step, only what a full sort costs over the same sizes:
``np.take`` of every agent's k in-neighbour values, ``np.sort(axis=0)`` and
``sum(axis=0)``; on 1 thread (the figure the issue compares against) and on
2 threads over two column chunks, like the simulator's bank.

Each measurement runs ``--repeats`` times, in turn with the others, so load
from other processes on the machine hits all of them alike; each run prints
its wall time, its CPU time per step (less sensitive to load: CPU time the
process used, divided by the steps) and the 1-minute load average after it.
Human-readable lines first, then one JSON object (the line starting with
``{``) with the best (shortest) runs; its ``kernel`` is the input kernel's
path the simulator took (``compiled`` or ``numpy``, :mod:`ftrc_core.compiled`;
``FTRC_KERNEL=numpy`` measures the numpy path).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from ftrc_core.compiled import choose, kernel_name
from ftrc_core.gfunctions import make_g
from ftrc_core.scenario import Scenario, parse_scenario
from ftrc_core.simulator import default_workers, simulate


@dataclass(frozen=True, slots=True)
class Run:
    """One timed run: wall and CPU time [s] of ``steps`` steps, the 1-minute load average after it."""

    label: str
    steps: int
    seconds: float
    cpu_seconds: float
    load_1min: float

    @property
    def cpu_ms_per_step(self) -> float:
        return self.cpu_seconds / max(self.steps, 1) * 1e3


def bench_scenario(n: int, k: int, steps: int) -> Scenario:
    """The paper's set-up on n agents, k-circulant, ``steps`` control steps at 100 Hz."""
    raw = {
        'version': 1, 'name': 'bench_simulator', 'n': n, 'graph': {'type': 'circulant', 'k': k},
        'f': 2, 'alpha': 10.0, 'g': 'paper', 'rate_hz': 100.0, 'duration_s': steps / 100.0, 'seed': 1,
        'initial_states': {'uniform': [0.0, 50.0]},
        'adversaries': [
            {'agent': 2, 'signal': {'model': 'sine', 'offset': 25.0, 'amplitude': 40.0, 'frequency_hz': 0.3}},
            {'agent': n // 2, 'signal': {'model': 'square', 'low': -20.0, 'high': 70.0, 'period_s': 1.0}},
        ],
    }
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # n > 28: robustness is not tabulated
        return parse_scenario(raw, source='bench_simulator')


def plain_gather_sort(n: int, k: int, steps: int, workers: int) -> Callable[[], None]:
    """``steps`` plain gather-sort steps over n agents with k in-neighbours each, on ``workers`` threads."""
    values = make_values(n)
    table = (np.arange(n)[None, :] - np.arange(1, k + 1)[:, None]) % n
    bounds = np.linspace(0, n, workers + 1).astype(int)
    chunks = [(np.ascontiguousarray(table[:, lo:hi]), np.empty((k, hi - lo)), np.empty(hi - lo))
              for lo, hi in itertools.pairwise(bounds)]

    def step(chunk: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        index, received, total = chunk
        np.take(values, index, out=received)
        received.sort(axis=0)
        received.sum(axis=0, out=total)

    def run() -> None:
        with ThreadPoolExecutor(workers) as pool:
            for _ in range(steps):
                list(pool.map(step, chunks))
    return run


def make_values(n: int) -> np.ndarray:
    """g values of states uniform in [0, 50] (the scenario's), seeded."""
    return np.asarray(make_g('paper')(np.random.default_rng(1).uniform(0.0, 50.0, n)), dtype=np.float64)


def timed(label: str, run: Callable[[], object], steps: int) -> Run:
    wall, cpu = time.perf_counter(), time.process_time()
    run()
    return Run(label, steps, time.perf_counter() - wall, time.process_time() - cpu, os.getloadavg()[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--n', type=int, default=100_000, help='agents (default 100000)')
    parser.add_argument('--k', type=int, default=11, help='circulant width (default 11)')
    parser.add_argument('--steps', type=int, default=300, help='control steps timed (default 300)')
    parser.add_argument('--repeats', type=int, default=3, help='runs of each measurement (default 3)')
    args = parser.parse_args(argv)
    started = time.perf_counter()
    scenario = bench_scenario(args.n, args.k, args.steps)
    setup_s = time.perf_counter() - started
    workers = default_workers(len(scenario.normal_ids))
    kernel = kernel_name(choose(len(scenario.normal_ids), args.k))  # what the simulator's bank takes
    cases: list[tuple[str, Callable[[], object], int]] = [
        ('plain gather-sort, 1 thread', plain_gather_sort(args.n, args.k, args.steps, 1), args.steps),
        ('plain gather-sort, 2 threads', plain_gather_sort(args.n, args.k, args.steps, 2), args.steps),
        (f'simulator, {workers} threads', lambda: simulate(scenario, record_states=False), args.steps),
        ('simulator set-up (0 steps)', lambda: simulate(scenario, record_states=False, steps=0), 0),
    ]
    runs = [timed(label, run, steps) for _ in range(args.repeats) for label, run, steps in cases]
    best = [min((r for r in runs if r.label == label), key=lambda r: r.seconds) for label, _, _ in cases]
    report(runs, best, normal=len(scenario.normal_ids), n=args.n, k=args.k, steps=args.steps, workers=workers,
           setup_s=setup_s, kernel=kernel)
    return 0


def report(runs: list[Run], best: list[Run], *, normal: int, n: int, k: int, steps: int, workers: int,
           setup_s: float, kernel: str) -> None:
    """The runs in the order made, the best of each with the ratios, then the JSON object."""
    one, two, sim, fixed = best
    rate, plain1, plain2 = normal * steps / sim.seconds, n * steps / one.seconds, n * steps / two.seconds
    # The simulator without its fixed cost (the bank built in simulate): steps only.
    stepping = normal * steps / max(sim.seconds - fixed.seconds, 1e-9)
    stepping_cpu_ms = (sim.cpu_seconds - fixed.cpu_seconds) / steps * 1e3
    print(f'{os.cpu_count()} cores; n = {n}, k = {k}, {steps} steps, {kernel} kernel; runs in the order '
          'made:')
    for r in runs:
        cpu = f'CPU {r.cpu_ms_per_step:7.2f} ms/step' if r.steps else f'CPU {r.cpu_seconds:7.3f} s      '
        print(f'  {r.label:30s} {r.seconds:7.3f} s  {cpu}  load {r.load_1min:5.2f}')
    print(f'best: simulator {rate / 1e6:.2f} M agent-steps/s ({stepping / 1e6:.2f} M/s, '
          f'{stepping_cpu_ms:.2f} ms CPU per step without its set-up); plain gather-sort '
          f'{plain1 / 1e6:.2f} M/s on 1 thread (x{rate / plain1:.2f}), {plain2 / 1e6:.2f} M/s on 2 '
          f'(x{rate / plain2:.2f})')
    json.dump({'benchmark': 'simulator', 'n': n, 'k': k, 'steps': steps, 'workers': workers, 'kernel': kernel,
               'seconds': sim.seconds, 'setup_seconds': setup_s, 'fixed_seconds': fixed.seconds,
               'agent_steps_per_s': rate, 'stepping_agent_steps_per_s': stepping,
               'cpu_ms_per_step': sim.cpu_ms_per_step, 'stepping_cpu_ms_per_step': stepping_cpu_ms,
               'plain_sort_agent_steps_per_s': plain1, 'plain_sort_2_threads_agent_steps_per_s': plain2,
               'plain_sort_cpu_ms_per_step': one.cpu_ms_per_step, 'ratio_to_plain_sort': rate / plain1,
               'ratio_to_plain_sort_2_threads': rate / plain2, 'runs': [asdict(r) for r in runs]},
              sys.stdout)
    sys.stdout.write('\n')


if __name__ == '__main__':
    raise SystemExit(main())
