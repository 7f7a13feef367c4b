#!/usr/bin/env python3
"""Benchmark: the live network at 15, 30 and 60 agents, a process per node vs nodes per process.

Runs scripts/run_network.py on the paper's set-up scaled to n agents (the
directed 11-circulant, F = 2, adversaries 2 and 13, alpha = 10) and prints one
JSON object per configuration with what its summary.json reports: achieved
control rate and late-tick share per agent, CPU in cores and resident memory
(measured from /proc over the experiment), discovery and consensus times.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(n: int, nodes_per_process: int, rate_hz: float | None, duration_s: float, domain: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix='ftrc-bench-') as tmp:
        out = Path(tmp) / 'run'
        command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), '--quiet', '--out', str(out),
                   '--domain-id', str(domain), '--set', f'n={n}', '--duration', str(duration_s),
                   '--nodes-per-process', str(nodes_per_process), '--discovery-timeout', '120']
        if rate_hz is not None:
            command += ['--rate', str(rate_hz)]
        completed = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=REPO)
        row: dict[str, object] = {'benchmark': 'network', 'n': n, 'nodes_per_process': nodes_per_process,
                                  'rate_hz': rate_hz, 'duration_s': duration_s, 'returncode': completed.returncode}
        summary_path = out / 'summary.json'
        if not summary_path.exists():
            errors = [line for line in completed.stderr.splitlines() if line.startswith('error:')]
            row['error'] = (errors or completed.stderr.strip().splitlines() or ['no summary'])[0][:160]
            return row
        summary = json.loads(summary_path.read_text())
    row['rate_hz'] = summary['rate_hz']
    rates = [float(v) for v in summary['achieved_rate_hz'].values() if v is not None]
    lates = [float(v) for v in summary['late_tick_fraction'].values() if v is not None]
    resources = summary['resources']
    agent_rss = [v for k, v in resources['rss_mib_by_process'].items() if k.startswith('agent')]
    row.update({
        'processes': summary['processes'],
        'agents_reporting': summary['agents_reporting'],
        'rate_min_hz': min(rates) if rates else None,
        'rate_median_hz': statistics.median(rates) if rates else None,
        'late_max': max(lates) if lates else None,
        'late_median': statistics.median(lates) if lates else None,
        'cpu_cores': resources['cpu_cores_total'],
        'rss_total_mib': resources['rss_mib_total'],
        'rss_per_agent_process_mib': statistics.median(agent_rss) if agent_rss else None,
        'discovery_s': summary['discovery_s'],
        't_consensus_s': summary['t_consensus_s'],
        'simulated_t_consensus_s': summary['simulated']['t_consensus_s'],
        'consensus_reached': summary['consensus_reached'],
    })
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--sizes', default='15,30,60', help='agent counts (default 15,30,60)')
    parser.add_argument('--rate', type=float, help="control rate [Hz] (default: the paper scenario's)")
    parser.add_argument('--duration', type=float, default=5.0, help='experiment length [s] (default 5)')
    args = parser.parse_args(argv)
    domain = 90
    for n in (int(s) for s in args.sizes.split(',')):
        for nodes_per_process in (1, (n + 1) // 2):
            domain += 1
            print(json.dumps(run(n, nodes_per_process, args.rate, args.duration, domain)), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
