#!/usr/bin/env python3
"""Benchmark: exact r-robustness of 25-agent digraphs (wall time per graph).

Graphs: the directed 15-circulant on 25 agents and a directed Erdos-Renyi
digraph (n = 25, p = 0.6, seed 1), plus the paper's 11-circulant on 15.
Prints one JSON object per graph, one per line.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numpy as np

from ftrc_core import graphs
from ftrc_core.robustness import robustness


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--n', type=int, default=25, help='agents of the large graphs (default 25)')
    args = parser.parse_args(argv)
    cases = [
        ('circulant n=15 k=11 (paper)', graphs.circulant(15, 11)),
        (f'circulant n={args.n} k=15', graphs.circulant(args.n, 15)),
        (f'erdos_renyi n={args.n} p=0.6 seed=1', graphs.erdos_renyi(args.n, 0.6, np.random.default_rng(1))),
    ]
    for name, graph in cases:
        started = time.perf_counter()
        result = robustness(graph)
        seconds = time.perf_counter() - started
        peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        json.dump({'benchmark': 'robustness', 'graph': name, 'n': graph.n, 'r': result.r,
                   'max_f': result.max_f, 'seconds': seconds, 'peak_rss_mib': peak_mib}, sys.stdout)
        sys.stdout.write('\n')
        sys.stdout.flush()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
