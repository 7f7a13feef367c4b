#!/usr/bin/env python3
"""Benchmark: the live network, from the paper's 15 agents to the largest that converges.

Each case runs scripts/run_network.py on the paper's set-up (scaled to n
agents: the directed 11-circulant, F = 2, malicious adversaries 2 and 13,
alpha = 10) and prints one JSON object with what its summary.json reports:
the control rate and late ticks each agent achieved, the one-hop latency of
the samples the agents took (DDS source timestamp to reception, merged
histograms), CPU in cores and resident memory (from /proc over the
experiment), discovery and consensus times.

Cases (``--cases``, default all, in this order):

* ``paper-200``: the paper's network, a process per node, 200 Hz;
* ``paper-200-callback``: the same with ``--node-io callback`` (a timer and a
  callback per message on the executor, the classic rclpy design): the
  baseline, measured in the same run;
* ``paper-200-hosts``: the same in 2 agent hosts (``--nodes-per-process 7``);
* ``paper-100``, ``paper-50``: a process per node at 100 and 50 Hz (what
  ``make run`` can afford);
* ``n60-200-hosts``: 60 agents in 2 hosts at 200 Hz, no bag;
* ``n200-50-hosts`` ... ``n800-50-hosts``: 200 to 800 agents in hosts of 50
  at 50 Hz for 10 s, no bag, epsilon = 2;
* ``n1000-50-hosts``: 1,000 agents the same way, epsilon = 3 (below).

In these host cases the monitor takes one ``/ftrc/<host>/states`` array per
host and tick instead of a ``/state`` per agent (``observed_from``:
``host_states``; docs/topics.md), and reports how many samples it took.

Runs without a bag (``bag.record=false``) keep the monitor (V over every
normal agent) but do not record: a Python recorder cannot take tens of
thousands of messages per second on 2 cores, and the rows say so.

The large cases judge consensus with epsilon = 2 (10 alpha dt) instead of the
paper scenario's 1: on the 11-circulant with 200 or more agents the sampled
system's own V settles at 0.6-1.7 (``scripts/simulate.py --set n=600
--duration 15``: V_final 1.68), so epsilon = 1 would call the simulator itself
unconverged.  At 1,000 agents even epsilon = 2 is on that plateau: the
simulator's V falls to 3.0 by t = 2.5 s, then stays between 2.0 and 2.7 to
the end (V_final 2.01; ``scripts/simulate.py --set n=1000 --rate 50
--duration 10 --set analysis.epsilon=2`` reports consensus not reached), so
the case judges consensus with epsilon = 3 (15 alpha dt), where the
simulator's consensus time (2.58 s) is the end of the descent, not a
crossing of the plateau.  Each row shows the simulator's verdict beside the
live one.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Case:
    """One configuration of the network benchmark."""

    name: str
    n: int
    rate_hz: float
    nodes_per_process: int = 1
    duration_s: float = 5.0
    bag: bool = True
    extra: tuple[str, ...] = field(default=())

    @property
    def mode(self) -> str:
        io = 'callback' if '--node-io' in self.extra else 'paced'
        per_host = self.nodes_per_process
        layout = 'process per node' if per_host == 1 else f'{per_host} agents per host'
        given = [arg.split('=', 1)[1] for arg in self.extra if arg.startswith('analysis.epsilon=')]
        epsilon = given[0] if given else None
        return f"{layout}, {io}{'' if self.bag else ', no bag'}{f', epsilon {epsilon}' if epsilon else ''}"


CASES = (
    Case('paper-200', 15, 200.0),
    Case('paper-200-callback', 15, 200.0, extra=('--node-io', 'callback')),
    Case('paper-200-hosts', 15, 200.0, nodes_per_process=7),
    Case('paper-100', 15, 100.0),
    Case('paper-50', 15, 50.0),
    Case('n60-200-hosts', 60, 200.0, nodes_per_process=30, bag=False),
    *(Case(f'n{n}-50-hosts', n, 50.0, nodes_per_process=50, duration_s=10.0, bag=False,
           extra=('--set', 'analysis.epsilon=2.0')) for n in (200, 400, 600, 800)),
    Case('n1000-50-hosts', 1000, 50.0, nodes_per_process=50, duration_s=10.0, bag=False,
         extra=('--set', 'analysis.epsilon=3.0')),
)


def run(case: Case, domain: int) -> dict[str, object]:
    with tempfile.TemporaryDirectory(prefix='ftrc-bench-') as tmp:
        out = Path(tmp) / 'run'
        command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), '--quiet', '--out', str(out),
                   '--domain-id', str(domain), '--duration', str(case.duration_s),
                   '--rate', str(case.rate_hz), '--nodes-per-process', str(case.nodes_per_process),
                   '--discovery-timeout', '120',
                   *(['--set', f'n={case.n}'] if case.n != 15 else []),
                   *([] if case.bag else ['--set', 'bag.record=false']), *case.extra]
        row: dict[str, object] = {'benchmark': 'network', 'case': case.name, 'n': case.n, 'mode': case.mode,
                                  'nodes_per_process': case.nodes_per_process, 'rate_hz': case.rate_hz,
                                  'duration_s': case.duration_s, 'bag': case.bag}
        try:
            completed = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=REPO)
        except subprocess.TimeoutExpired:
            row['error'] = 'run_network.py did not finish within 300 s'
            return row
        row['returncode'] = completed.returncode
        summary_path = out / 'summary.json'
        if not summary_path.exists():
            errors = [line for line in completed.stderr.splitlines() if line.startswith('error:')]
            row['error'] = (errors or completed.stderr.strip().splitlines() or ['no summary'])[0][:160]
            return row
        summary = json.loads(summary_path.read_text())
        monitor_path = out / 'monitor_summary.json'
        monitor = json.loads(monitor_path.read_text()) if monitor_path.exists() else {}
    row.update(_figures(summary, monitor))
    return row


def _figures(summary: dict[str, Any], monitor: dict[str, Any]) -> dict[str, object]:
    """A row's figures from the run's summary.json and the monitor's monitor_summary.json."""
    rates = [float(v) for v in summary['achieved_rate_hz'].values() if v is not None]
    lates = [float(v) for v in summary['late_tick_fraction'].values() if v is not None]
    resources = summary['resources']
    agent_rss = [v for k, v in resources['rss_mib_by_process'].items() if k.startswith('agent')]
    return {
        'processes': summary['processes'],
        'agents_reporting': summary['agents_reporting'],
        'rate_min_hz': min(rates) if rates else None,
        'rate_median_hz': statistics.median(rates) if rates else None,
        'late_max': max(lates) if lates else None,
        'late_median': statistics.median(lates) if lates else None,
        'on_time_min': 1.0 - max(lates) if lates else None,
        'hop_p50_ms': summary['hop_latency_ms']['p50_ms'],
        'hop_p99_ms': summary['hop_latency_ms']['p99_ms'],
        'hop_samples': summary['hop_latency_ms']['samples'],
        'wake_p99_ms': summary['tick_lateness_ms']['p99_ms'],
        'cpu_cores': resources['cpu_cores_total'],
        'cpu_cores_by_process': resources['cpu_cores_by_process'],
        'cpu_cores_monitor': resources['cpu_cores_by_process'].get('monitor'),
        # The agents' processes (hosts, or one per agent), without the monitor and the adversaries.
        'cpu_cores_agents': sum(v for k, v in resources['cpu_cores_by_process'].items()
                                if k.startswith('agent')),
        'monitor_samples': summary.get('monitor_samples'),
        'monitor_observed_from': monitor.get('observed_from'),
        'monitor_audit_sweep_s': monitor.get('audit_sweep_s'),
        'rss_total_mib': resources['rss_mib_total'],
        'rss_per_agent_process_mib': statistics.median(agent_rss) if agent_rss else None,
        'discovery_s': summary['discovery_s'],
        # The slowest nodes to be ready and what they were waiting for (summary.json's profile).
        'discovery_last_ready': sorted(summary.get('discovery_profile', {}).get('ready_s', {}).items(),
                                       key=lambda item: item[1])[-2:],
        'discovery_last_missing': summary.get('discovery_profile', {}).get('last_missing', {}),
        't_consensus_s': summary['t_consensus_s'],
        'simulated_t_consensus_s': summary['simulated']['t_consensus_s'],
        'consensus_reached': summary['consensus_reached'],
        'simulated_consensus_reached': summary['simulated']['t_consensus_s'] is not None,
        'v_final': summary['v_final'],
        'simulated_v_final': summary['simulated']['v_final'],
        'invariant_held': summary['invariant_held'],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cases', help='comma-separated case names (default: all, see above)')
    args = parser.parse_args(argv)
    by_name = {case.name: case for case in CASES}
    names = args.cases.split(',') if args.cases else list(by_name)
    unknown = [name for name in names if name not in by_name]
    if unknown:
        parser.error(f'unknown case(s) {", ".join(unknown)}; known: {", ".join(by_name)}')
    for domain, name in enumerate(names, start=91):
        print(json.dumps(run(by_name[name], domain)), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
