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
from collections.abc import Callable
from pathlib import Path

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


def run_json_lines(script: str, *args: str) -> list[dict[str, object]]:
    out = subprocess.run([sys.executable, str(REPO / 'bench' / script), *args], capture_output=True, text=True,
                         check=True, cwd=REPO, timeout=900)
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith('{')]


def robustness_table(rows: list[dict[str, object]]) -> str:
    lines = ['| graph | n | r | max F | time [s] | peak RSS [MiB] | target |', '|---|---|---|---|---|---|---|']
    for row in rows:
        target = 'under 60 s: met' if float(row['seconds']) < 60 else 'under 60 s: NOT met'  # type: ignore[arg-type]
        lines.append(f"| {row['graph']} | {row['n']} | {row['r']} | {row['max_f']} | {row['seconds']:.2f} | "
                     f"{row['peak_rss_mib']:.0f} | {target if row['n'] == 25 else '-'} |")
    return '\n'.join(lines)


def simulator_table(rows: list[dict[str, object]]) -> str:
    lines = ['| n | k | steps | best time [s] | agent-steps per s | target (10 M/s) |', '|---|---|---|---|---|---|']
    for row in rows:
        rate = float(row['agent_steps_per_s'])  # type: ignore[arg-type]
        lines.append(f"| {row['n']} | {row['k']} | {row['steps']} | {row['seconds']:.2f} | {rate / 1e6:.2f} M | "
                     f"{'met' if rate >= 1e7 else 'NOT met'} |")
    return '\n'.join(lines)


def network_table(rows: list[dict[str, object]]) -> str:
    lines = ['| agents | mode | processes | target [Hz] | rate min / median [Hz] | late ticks max / median | CPU [cores] | '
             'RSS total [MiB] | RSS per agent process [MiB] | discovery [s] | consensus live / simulated [s] |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for row in rows:
        mode = 'process per node' if row['nodes_per_process'] == 1 else f"{row['nodes_per_process']} nodes per process"
        if 'error' in row:
            lines.append(f"| {row['n']} | {mode} | - | {row['rate_hz'] or '-'} | failed: {row['error']} | | | | | | |")
            continue
        t_c = row['t_consensus_s']
        lines.append(
            f"| {row['n']} | {mode} | {row['processes']} | {row['rate_hz']:g} | {row['rate_min_hz']:.1f} / {row['rate_median_hz']:.1f} | "
            f"{row['late_max']:.1%} / {row['late_median']:.1%} | {row['cpu_cores']:.2f} | {row['rss_total_mib']:.0f} | "
            f"{row['rss_per_agent_process_mib']:.0f} | {row['discovery_s']:.1f} | "
            f"{'not reached' if t_c is None else f'{t_c:.2f}'} / {row['simulated_t_consensus_s']:.2f} |")
    return '\n'.join(lines)


BENCHMARKS: dict[str, tuple[Callable[[], list[dict[str, object]]], Callable[[list[dict[str, object]]], str], str]] = {
    'robustness': (lambda: run_json_lines('bench_robustness.py'), robustness_table,
                   '.venv/bin/python bench/bench_robustness.py'),
    'simulator': (lambda: run_json_lines('bench_simulator.py'), simulator_table,
                  '.venv/bin/python bench/bench_simulator.py'),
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
    parser.add_argument('--doc', type=Path, default=DOC, help='Markdown file to rewrite (default docs/benchmarks.md)')
    args = parser.parse_args(argv)
    text = args.doc.read_text(encoding='utf-8') if args.doc.exists() else '# Benchmarks\n'
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')
    for name in args.only or list(BENCHMARKS):
        measure, table, command = BENCHMARKS[name]
        print(f'bench: {name} ...', flush=True)
        rows = measure()
        body = f'Measured {stamp} with `{command}` (via `make bench`) on {machine()}.\n\n{table(rows)}'
        print(body, flush=True)
        text = replace_section(text, name, body)
    args.doc.parent.mkdir(parents=True, exist_ok=True)
    args.doc.write_text(text, encoding='utf-8')
    print(f'wrote {args.doc.relative_to(REPO) if args.doc.is_relative_to(REPO) else args.doc}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
