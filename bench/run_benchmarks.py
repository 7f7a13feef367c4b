#!/usr/bin/env python3
"""Run the benchmark suite and rewrite the tables in docs/benchmarks.md.

Each benchmark is a script in bench/ that prints JSON lines; this runner
executes them with the same interpreter, then replaces the text between
``<!-- bench:NAME:begin -->`` and ``<!-- bench:NAME:end -->`` markers in
docs/benchmarks.md with a fresh table, stamped with the machine and date.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / 'docs' / 'benchmarks.md'


def machine() -> str:
    cpu = 'unknown CPU'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    memory = ''
    try:
        kib = int(Path('/proc/meminfo').read_text().split()[1])
        memory = f', {kib / 2**20:.0f} GiB'
    except (OSError, ValueError, IndexError):
        pass
    return (f'{os.cpu_count()} cores ({cpu}){memory}; {platform.system()} {platform.release()}; '
            f'CPython {platform.python_version()}, numpy {np.__version__}')


#: One JSON line of a benchmark script; its keys are the ones that script prints.
Row = dict[str, Any]


def run_json_lines(script: str, *args: str) -> list[Row]:
    out = subprocess.run([sys.executable, str(REPO / 'bench' / script), *args], capture_output=True,
                         text=True, check=True, cwd=REPO, timeout=900)
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith('{')]


def robustness_table(rows: list[Row]) -> str:
    """One row per graph; the target (under 60 s) is judged at n = 40, the DP rows are its baseline."""
    lines = ['| graph | set | n | method | r | max F | wall [s] | CPU [s] | peak RSS [MiB] | target |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        target = 'under 60 s: met' if float(row['seconds']) < 60 else 'under 60 s: NOT met'
        lines.append(f"| {row['graph']} | {row['family']} | {row['n']} | {row['method']} | {row['r']} | "
                     f"{row['max_f']} | {row['seconds']:.2f} | {row['cpu_seconds']:.2f} | "
                     f"{row['peak_rss_mib']:.0f} | {target if row['n'] == 40 else '-'} |")
    return '\n'.join(lines)


def simulator_table(rows: list[Row]) -> str:
    lines = ['| n | k | steps | best time [s] | agent-steps per s | target (10 M/s) |',
             '|---|---|---|---|---|---|']
    for row in rows:
        rate = float(row['agent_steps_per_s'])
        lines.append(f"| {row['n']} | {row['k']} | {row['steps']} | {row['seconds']:.2f} | "
                     f"{rate / 1e6:.2f} M | {'met' if rate >= 1e7 else 'NOT met'} |")
    return '\n'.join(lines)


def _f(value: object, fmt: str, missing: str = '-') -> str:
    return missing if value is None else format(value, fmt)


def network_table(rows: list[Row]) -> str:
    lines = ['| case | agents | mode | processes | target [Hz] | rate min / median [Hz] | '
             'on time (worst agent) | one-hop p50 / p99 [ms] | wake-up p99 [ms] | CPU [cores] | '
             'RSS total [MiB] | RSS per agent process [MiB] | '
             'discovery [s] | consensus live / simulated [s] | V final live / simulated |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        if 'error' in row:
            lines.append(f"| {row['case']} | {row['n']} | {row['mode']} | - | {row['rate_hz']:g} | "
                         f"failed: {row['error']} | | | | | | | | | |")
            continue
        t_c = row['t_consensus_s']
        lines.append(
            f"| {row['case']} | {row['n']} | {row['mode']} | {row['processes']} | {row['rate_hz']:g} | "
            f"{row['rate_min_hz']:.1f} / {row['rate_median_hz']:.1f} | {_f(row['on_time_min'], '.1%')} | "
            f"{_f(row['hop_p50_ms'], '.2f')} / {_f(row['hop_p99_ms'], '.2f')} | "
            f"{_f(row['wake_p99_ms'], '.2f')} | {row['cpu_cores']:.2f} | {row['rss_total_mib']:.0f} | "
            f"{_f(row['rss_per_agent_process_mib'], '.0f')} | "
            f"{row['discovery_s']:.1f} | {'not reached' if t_c is None else f'{t_c:.2f}'} / "
            f"{_f(row['simulated_t_consensus_s'], '.2f', 'not reached')} | {_f(row.get('v_final'), '.2f')} / "
            f"{_f(row.get('simulated_v_final'), '.2f')} |")
    return '\n'.join(lines)


def floor_table(rows: list[Row]) -> str:
    lines = ['| processes | in-degree | rate [Hz] | CPU total [cores] | CPU per process [cores] | '
             'of which Python thread / Fast DDS threads | per tick: takes / publish [us] | '
             'one-hop p50 / p99 [ms] |',
             '|---|---|---|---|---|---|---|---|']
    for row in rows:
        lines.append(f"| {row['processes']} | {row['in_degree']} | {row['rate_hz']:g} | "
                     f"{row['cpu_cores_total']:.2f} | "
                     f"{row['cpu_cores_per_process']:.3f} | {row['python_thread_cores_per_process']:.3f} / "
                     f"{row['dds_threads_cores_per_process']:.3f} | {row['take_us_per_tick']:.0f} / "
                     f"{row['publish_us_per_tick']:.0f} | {_f(row['hop_p50_ms'], '.2f')} / "
                     f"{_f(row['hop_p99_ms'], '.2f')} |")
    return '\n'.join(lines)


class Targets:
    """The targets table being built from one run's results: a line per target, met or not."""

    def __init__(self, results: dict[str, list[Row]]) -> None:
        self.results = results
        self.net = {str(row['case']): row for row in results.get('network', [])}
        self.lines = ['| target | measured | met |', '|---|---|---|']

    def add(self, target: str, measured: str, met: bool | None) -> None:
        verdict = '-' if met is None else 'met' if met else '**NOT met**'
        self.lines.append(f'| {target} | {measured} | {verdict} |')

    def case(self, name: str) -> Row | None:
        """A network case's row, None if it did not run or failed."""
        row = self.net.get(name)
        return None if row is None or 'error' in row else row


def _paper_targets(t: Targets) -> None:
    paper = t.case('paper-200')
    if paper:
        t.add('paper network, a process per node, 200 Hz: >= 99% of ticks on time',
              f"worst agent {paper['on_time_min']:.1%} "
              f"({paper['rate_min_hz']:.1f}-{paper['rate_median_hz']:.1f} Hz)",
              float(paper['on_time_min']) >= 0.99)
        t.add('... one-hop latency p99 < 2 ms', f"p99 {_f(paper['hop_p99_ms'], '.2f')} ms (p50 "
              f"{_f(paper['hop_p50_ms'], '.2f')} ms, {paper['hop_samples']} samples)",
              paper['hop_p99_ms'] is not None and float(paper['hop_p99_ms']) < 2.0)
        t.add('... whole network <= 1 core', f"{paper['cpu_cores']:.2f} cores",
              float(paper['cpu_cores']) <= 1.0)
        base = t.case('paper-200-callback')
        if base:
            t.add('... against the baseline (timer + callback per message), same run',
                  f"CPU {base['cpu_cores']:.2f} -> {paper['cpu_cores']:.2f} cores "
                  f"({float(paper['cpu_cores']) / float(base['cpu_cores']):.2f}x); worst on-time "
                  f"{base['on_time_min']:.1%} -> {paper['on_time_min']:.1%}; one-hop p99 "
                  f"{_f(base['hop_p99_ms'], '.2f', 'n/a (rclpy callbacks carry no DDS timestamps)')} -> "
                  f"{_f(paper['hop_p99_ms'], '.2f')} ms", None)
    hosts = t.case('paper-200-hosts')
    if hosts:
        t.add('paper network at 200 Hz in 2 agent hosts (same targets)',
              f"on time {hosts['on_time_min']:.1%}, one-hop p99 {_f(hosts['hop_p99_ms'], '.2f')} ms, "
              f"{hosts['cpu_cores']:.2f} cores",
              float(hosts['on_time_min']) >= 0.99 and float(hosts['cpu_cores']) <= 1.0
              and hosts['hop_p99_ms'] is not None and float(hosts['hop_p99_ms']) < 2.0)
    n60 = t.case('n60-200-hosts')
    if n60:
        t.add('60 agents, nodes-per-process mode, 200 Hz: >= 99% on time',
              f"worst agent {n60['on_time_min']:.1%}", float(n60['on_time_min']) >= 0.99)
        t.add('... <= 1 core', f"{n60['cpu_cores']:.2f} cores (no bag)", float(n60['cpu_cores']) <= 1.0)


def _tracks(row: Row) -> bool:
    """Converged, and no later than 25% after the simulator."""
    live, simulated = row['t_consensus_s'], row['simulated_t_consensus_s']
    return bool(row['consensus_reached'] and simulated is not None
                and float(live) <= 1.25 * float(simulated))


def _large_network_targets(t: Targets) -> None:
    n200 = t.case('n200-50-hosts')
    reached = ('NOT reached' if n200 is None or not n200['consensus_reached']
               else f"at {format(n200['t_consensus_s'], '.2f')} s")
    t.add('>= 200 agents converge at 50 Hz',
          'failed' if n200 is None else f"consensus {reached}"
          f" (simulated {_f(n200['simulated_t_consensus_s'], '.2f')} s), {n200['cpu_cores']:.2f} cores",
          bool(n200 and n200['consensus_reached']))
    large = sorted((row for name, row in t.net.items() if name.endswith('-50-hosts') and 'error' not in row),
                   key=lambda r: int(r['n']))
    if not large:
        return
    tracking = [row for row in large if _tracks(row)]
    converging = [row for row in large if row['consensus_reached']]
    simulated = [_f(row['simulated_t_consensus_s'], '.2f', 'not reached') for row in large]
    per_size = '; '.join(
        f"{row['n']}: " + (f"live {row['t_consensus_s']:.2f} s / simulated {sim} s"
                           if row['consensus_reached'] else f"live not reached / simulated {sim}")
        + f", on time {row['on_time_min']:.1%}, wake-up p99 {_f(row['wake_p99_ms'], '.0f')} ms, "
          f"{row['cpu_cores']:.2f} cores" for row, sim in zip(large, simulated, strict=True))
    failed_cases = sorted(int(row['n']) for name, row in t.net.items()
                          if name.endswith('-50-hosts') and 'error' in row)
    t.add('largest network that converges at 50 Hz (of those tried, epsilon 2)',
          f"tracks the simulator up to {tracking[-1]['n'] if tracking else 'none'} agents; "
          f"converges at all up to {converging[-1]['n'] if converging else 'none'} ({per_size})"
          + (f"; runs failed: {failed_cases}" if failed_cases else ''), None)


def _other_targets(t: Targets) -> None:
    discovery_rows = [row for row in (t.case(name) for name in ('paper-200', 'paper-100', 'paper-50')) if row]
    if discovery_rows:
        worst = max(float(row['discovery_s']) for row in discovery_rows)
        t.add('discovery of the paper network (16 processes) < 5 s',
              f"worst of {len(discovery_rows)} runs {worst:.1f} s "
              f"({', '.join(format(row['discovery_s'], '.1f') for row in discovery_rows)})", worst < 5.0)
    n60 = t.case('n60-200-hosts')
    if n60:
        t.add('discovery of 60 agents, nodes-per-process mode < 5 s', f"{n60['discovery_s']:.1f} s",
              float(n60['discovery_s']) < 5.0)
    robust = [row for row in t.results.get('robustness', []) if row['n'] == 40]
    baseline = [row for row in t.results.get('robustness', []) if row['family'] == 'DP baseline']
    if robust:
        slowest = max(robust, key=lambda row: float(row['seconds']))
        dp = (f"; baseline: the subset DP at n = 25 {max(float(r['seconds']) for r in baseline):.2f} s, "
              'capped at n = 28' if baseline else '')
        t.add('exact r-robustness, n = 40, every benchmark family, < 60 s',
              f"{float(slowest['seconds']):.2f} s (slowest: {slowest['graph']}){dp}",
              float(slowest['seconds']) < 60.0)
    for row in t.results.get('simulator', []):
        rate = float(row['agent_steps_per_s'])
        t.add(f"simulator n = {row['n']}, k = {row['k']}: >= 10 M agent-steps/s", f'{rate / 1e6:.2f} M/s',
              rate >= 1e7)
    memory = t.case('paper-50')
    if memory:
        t.add('memory: resident per agent process; total of the paper network (16 processes)',
              f"{memory['rss_per_agent_process_mib']:.0f} MiB per agent process; "
              f"{memory['rss_total_mib']:.0f} MiB total", None)


def targets_table(results: dict[str, list[Row]]) -> str:
    """Every performance target with the measured figure beside it, met or not."""
    table = Targets(results)
    _paper_targets(table)
    _large_network_targets(table)
    _other_targets(table)
    return '\n'.join(table.lines)


#: name -> (measure, render the rows as a table, the command that measures it alone)
BENCHMARKS: dict[str, tuple[Callable[[], list[Row]], Callable[[list[Row]], str], str]] = {
    'robustness': (lambda: run_json_lines('bench_robustness.py'), robustness_table,
                   '.venv/bin/python bench/bench_robustness.py'),
    'simulator': (lambda: run_json_lines('bench_simulator.py'), simulator_table,
                  '.venv/bin/python bench/bench_simulator.py'),
    'floor': (lambda: run_json_lines('bench_dds_floor.py'), floor_table,
              '.venv/bin/python bench/bench_dds_floor.py'),
    'network': (lambda: run_json_lines('bench_network.py'), network_table,
                '.venv/bin/python bench/bench_network.py'),
}


def replace_section(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf'(<!-- bench:{name}:begin -->\n).*?(<!-- bench:{name}:end -->)', re.S)
    if not pattern.search(text):
        return text.rstrip('\n') + f'\n\n<!-- bench:{name}:begin -->\n{body}\n<!-- bench:{name}:end -->\n'
    return pattern.sub(lambda m: m.group(1) + body + '\n' + m.group(2), text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--only', nargs='*', choices=sorted(BENCHMARKS), help='run only these benchmarks')
    parser.add_argument('--doc', type=Path, default=DOC,
                        help='Markdown file to rewrite (default docs/benchmarks.md)')
    args = parser.parse_args(argv)
    text = args.doc.read_text(encoding='utf-8') if args.doc.exists() else '# Benchmarks\n'
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')
    began = time.monotonic()
    results: dict[str, list[Row]] = {}
    for name in args.only or list(BENCHMARKS):
        measure, table, command = BENCHMARKS[name]
        print(f'bench: {name} ...', flush=True)
        rows = measure()
        results[name] = rows
        via = f"`bench/run_benchmarks.py --only {' '.join(args.only)}`" if args.only else '`make bench`'
        body = f'Measured {stamp} with `{command}` (via {via}) on {machine()}.\n\n{table(rows)}'
        print(body, flush=True)
        text = replace_section(text, name, body)
    if not args.only:
        # The targets table needs every benchmark of this run; a partial run leaves it alone.
        body = (f'Measured {stamp} by `make bench` (`bench/run_benchmarks.py`, all benchmarks in one run, '
                f'{time.monotonic() - began:.0f} s) on {machine()}.\n\n{targets_table(results)}')
        print(body, flush=True)
        text = replace_section(text, 'targets', body)
    args.doc.parent.mkdir(parents=True, exist_ok=True)
    args.doc.write_text(text, encoding='utf-8')
    if not args.only:
        # The raw rows behind the tables, for anyone who wants more than the tables show.
        raw = args.doc.with_suffix('.json')
        raw.write_text(json.dumps({'measured': stamp, 'machine': machine(), 'results': results}, indent=1),
                       encoding='utf-8')
    print(f'wrote {args.doc.relative_to(REPO) if args.doc.is_relative_to(REPO) else args.doc}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
