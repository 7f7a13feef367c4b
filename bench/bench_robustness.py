#!/usr/bin/env python3
"""Benchmark: exact r-robustness, the subset DP against the SAT search (wall time per graph).

Default run (for `make bench`, about a minute): the paper's 11-circulant on 15
agents; the DP and the SAT search side by side at n = 25 (directed
15-circulant, Erdos-Renyi p = 0.6 seed 1); then n = 40 on each of the
authors' benchmark families (Usevitch & Panagou: Erdos-Renyi p in
{0.3, 0.5, 0.8}; every agent with k in {3, 4, 5} random in-neighbours) and on
the directed 15-circulant, seed 1.

--scan: the largest n per family solved within the limit (default 60 s of CPU)
for every one of the seeds, stepping n up from 40 until a graph takes longer.

Prints one JSON object per graph (keys benchmark, graph, family, n, r, max_f,
method, seconds (wall), cpu_seconds, peak_rss_mib), with --scan then one per family
(benchmark 'robustness_scan', family, largest_n, ended, seeds, limit_cpu_s), then a Markdown
table stamped with the machine and date.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import sys
import time
from collections.abc import Callable

import numpy as np

from ftrc_core import graphs
from ftrc_core.robustness import dp_robustness, robustness
from ftrc_core.robustness_sat import RobustnessTimeoutError, sat_robustness

Maker = Callable[[int, int], graphs.Digraph]


FAMILIES: dict[str, Maker] = {
    'erdos_renyi p=0.3': lambda n, seed: graphs.erdos_renyi(n, 0.3, np.random.default_rng(seed)),
    'erdos_renyi p=0.5': lambda n, seed: graphs.erdos_renyi(n, 0.5, np.random.default_rng(seed)),
    'erdos_renyi p=0.8': lambda n, seed: graphs.erdos_renyi(n, 0.8, np.random.default_rng(seed)),
    'in_degree k=3': lambda n, seed: graphs.random_in_degree(n, 3, np.random.default_rng(seed)),
    'in_degree k=4': lambda n, seed: graphs.random_in_degree(n, 4, np.random.default_rng(seed)),
    'in_degree k=5': lambda n, seed: graphs.random_in_degree(n, 5, np.random.default_rng(seed)),
    'circulant k=15': lambda n, seed: graphs.circulant(n, 15),
}
#: Scan steps: the random families grow fast in difficulty, the sparse ones slowly.
SCAN_STEP = {'erdos_renyi': 4, 'in_degree': 20, 'circulant': 20}


def measure(name: str, family: str, graph: graphs.Digraph, solve: Callable[[graphs.Digraph], object],
            ) -> dict[str, object]:
    started, cpu_started = time.perf_counter(), time.process_time()
    result = solve(graph)
    seconds, cpu_seconds = time.perf_counter() - started, time.process_time() - cpu_started
    row: dict[str, object] = {'benchmark': 'robustness', 'graph': name, 'family': family, 'n': graph.n,
                              'seconds': seconds, 'cpu_seconds': cpu_seconds,
                              'peak_rss_mib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}
    row.update({'r': result.r, 'max_f': result.max_f, 'method': result.method}  # type: ignore[attr-defined]  # result is RobustnessResult or SatResult; both have .method
               if result is not None else {'r': None, 'max_f': None, 'method': 'sat (timed out)'})
    print(json.dumps(row), flush=True)
    return row


def default_rows() -> list[dict[str, object]]:
    rows = [measure('circulant n=15 k=11 (paper)', 'paper', graphs.circulant(15, 11), robustness)]
    er25 = graphs.erdos_renyi(25, 0.6, np.random.default_rng(1))
    for name, graph in (('circulant n=25 k=15', graphs.circulant(25, 15)),
                        ('erdos_renyi n=25 p=0.6 seed=1', er25)):
        rows.append(measure(name, 'DP baseline', graph, dp_robustness))
        rows.append(measure(name, 'SAT at n = 25', graph, sat_robustness))
    for family, maker in FAMILIES.items():
        rows.append(measure(f'{family} n=40 seed=1', family, maker(40, 1), robustness))
    return rows


def scan(family: str, maker: Maker, seeds: list[int], limit_s: float, n_max: int) -> tuple[int | None, str]:
    """Largest n (from 40 up) at which every seed finishes within limit_s of CPU, and what stopped the scan.

    The solver is single-threaded, so its CPU time is its wall time on an idle machine; the
    wall-time cap (5x the limit) only ends runs slowed by other load.
    """
    def solve(graph: graphs.Digraph) -> object:
        try:
            return sat_robustness(graph, time_limit_s=5 * limit_s)
        except RobustnessTimeoutError:
            return None

    step = SCAN_STEP[family.split()[0]]
    seeds = seeds[:1] if family.startswith('circulant') else seeds  # one graph per n
    largest = None
    for n in range(40, n_max + 1, step):
        rows = [measure(f'{family} n={n} seed={seed}', family, maker(n, seed), solve) for seed in seeds]
        if any(row['r'] is None or float(str(row['cpu_seconds'])) > limit_s for row in rows):
            return largest, f'n={n}: over {limit_s:g} s'
        largest = n
    return largest, f'stopped at n_max={n_max}'


def machine() -> str:
    with open('/proc/cpuinfo', encoding='utf-8') as info:
        models = [line.split(':', 1)[1].strip() for line in info if line.startswith('model name')]
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')
    cpu = models[0] if models else 'unknown CPU'
    return (f'{stamp}; {os.cpu_count()} cores ({cpu}); load average {os.getloadavg()[0]:.1f} at the end; '
            f'CPython {platform.python_version()}')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--scan', action='store_true', help='find the largest n per family within --limit')
    parser.add_argument('--limit', type=float, default=60.0, help='time limit per graph [s] (default 60)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2], help='seeds per n (default 1 2)')
    parser.add_argument('--n-max', type=int, default=200, help='largest n tried in --scan (default 200)')
    parser.add_argument('--families', nargs='+', choices=sorted(FAMILIES), default=list(FAMILIES))
    args = parser.parse_args(argv)
    if not args.scan:
        rows = default_rows()
        print(f'\nMeasured {machine()}\n\n| graph | set | n | method | r | max F | wall [s] | CPU [s] |')
        print('|---|---|---|---|---|---|---|---|')
        for row in rows:
            print(f"| {row['graph']} | {row['family']} | {row['n']} | {row['method']} | {row['r']} | "
                  f"{row['max_f']} | {row['seconds']:.2f} | {row['cpu_seconds']:.2f} |")
        return 0
    found = [(family, *scan(family, FAMILIES[family], args.seeds, args.limit, args.n_max))
             for family in args.families]
    for family, largest, why in found:
        print(json.dumps({'benchmark': 'robustness_scan', 'family': family, 'largest_n': largest,
                          'ended': why, 'seeds': args.seeds, 'limit_cpu_s': args.limit}), flush=True)
    print(f'\nMeasured {machine()}; seeds {args.seeds}, limit {args.limit:g} s of CPU per graph\n')
    print('| family | largest n solved within the limit (every seed) | scan ended |\n|---|---|---|')
    for family, largest, why in found:
        print(f'| {family} | {largest if largest is not None else "< 40"} | {why} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
