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

from ftrc_cli.bench_targets import second_round_table, targets_table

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


def run_json_lines(script: str, *args: str, timeout_s: float = 900.0) -> list[Row]:
    out = subprocess.run([sys.executable, str(REPO / 'bench' / script), *args], capture_output=True,
                         text=True, check=True, cwd=REPO, timeout=timeout_s)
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


def scan_table(rows: list[Row]) -> str:
    """The largest n per family solved within the CPU limit by every seed, against the DP's cap."""
    lines = ['| family | largest n solved (every seed) | scan ended | slowest graph at that n [s CPU] |',
             '|---|---|---|---|']
    graphs = [row for row in rows if row['benchmark'] == 'robustness']
    for row in (r for r in rows if r['benchmark'] == 'robustness_scan'):
        at_largest = [float(g['cpu_seconds']) for g in graphs
                      if g['family'] == row['family'] and g['n'] == row['largest_n']]
        lines.append(f"| {row['family']} | {row['largest_n'] if row['largest_n'] is not None else '< 40'} | "
                     f"{row['ended']} | {max(at_largest):.1f} |" if at_largest else
                     f"| {row['family']} | < 40 | {row['ended']} | - |")
    seeds: list[int] = next((r['seeds'] for r in rows if r['benchmark'] == 'robustness_scan'), [])
    limit = next((r['limit_cpu_s'] for r in rows if r['benchmark'] == 'robustness_scan'), 60)
    lines.append(f"\nSeeds {seeds} per n (one graph per n for the circulant), at most {limit:g} s of CPU "
                 'per graph (the SAT search is single-threaded: on an idle machine its CPU time is its '
                 'wall time).')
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
    for row in (r.get('agents_floor', r) for r in rows if 'agents_floor' in r or 'traffic' not in r):
        lines.append(f"| {row['processes']} | {row['in_degree']} | {row['rate_hz']:g} | "
                     f"{row['cpu_cores_total']:.2f} | "
                     f"{row['cpu_cores_per_process']:.3f} | {row['python_thread_cores_per_process']:.3f} / "
                     f"{row['dds_threads_cores_per_process']:.3f} | {row['take_us_per_tick']:.0f} / "
                     f"{row['publish_us_per_tick']:.0f} | {_f(row['hop_p50_ms'], '.2f')} / "
                     f"{_f(row['hop_p99_ms'], '.2f')} |")
    for row in (r for r in rows if r.get('traffic') == 'network'):
        lines += network_floor_lines(row)
    return '\n'.join(lines)


def _by_class(side: Row) -> str:
    classes = side.get('by_class', {})
    return ' / '.join(_f(classes.get(c, {}).get('total'), '.2f') for c in ('agent', 'adversary', 'monitor'))


def network_floor_lines(row: Row) -> list[str]:
    """The floor of the network's exact traffic against the real network, run by run."""
    lines = ['', "The floor of the network's exact traffic (`--traffic network`) and the real paper "
             'network, interleaved:', '',
             '| pair | floor [cores] (agents / adversaries / monitor) | network [cores] (same) | '
             "agents' median rate floor / network [Hz] | ratio |", '|---|---|---|---|---|']
    for k, pair in enumerate(row['runs'], 1):
        floor, net = pair.get('floor', {}), pair.get('network', {})
        if 'error' in floor or 'error' in net:
            lines.append(f"| {k} | {floor.get('error', '')} | {net.get('error', '')} | | |")
            continue
        rates = (f"{_f(floor.get('agent_rate_median_hz'), '.0f')} / "
                 f"{_f(net.get('agent_rate_median_hz'), '.0f')}")
        lines.append(f"| {k} | {floor['cores']:.2f} ({_by_class(floor)}) | {net['cores']:.2f} "
                     f"({_by_class(net)}) | {rates} | {net['cores'] / floor['cores']:.2f} |")
    saturated = 'saturated (an agent below 95% of the rate)' if row.get('saturated') else 'not saturated'
    lines.append(f"\nMedians: floor {row['floor_cores']:.2f} cores, network {row['network_cores']:.2f} "
                 f"cores, {row['ratio']:.2f}x; per agent tick {row['ratio_per_tick']:.2f}x; {saturated}; "
                 f"load average {_f(row.get('load_1min'), '.1f')}.")
    return lines


def startup_table(rows: list[Row]) -> str:
    """Start-up of the paper network per mode: discovery, first status, memory (medians and runs)."""
    lines = ['| start | runs | discovery [s] median (runs) | first status [s] median | '
             'launch to connected [s] | PSS / RSS total [MiB] median | zygote PSS [MiB] | verdicts |',
             '|---|---|---|---|---|---|---|---|']
    for row in rows:
        for mode, m in row['modes'].items():
            runs = ', '.join(f'{s:.2f}' for s in m['discovery_s'])
            failed = f", {len(m['failed'])} failed" if m.get('failed') else ''
            lines.append(f"| {mode} | {m['runs']}{failed} | {_f(m['discovery_median_s'], '.2f')} ({runs}) | "
                         f"{_f(m.get('first_status_min_s_median'), '.2f')} | "
                         f"{_f(m.get('launch_to_connected_s_median'), '.2f')} | "
                         f"{_f(m.get('pss_mib_median'), '.0f')} / {_f(m.get('rss_mib_median'), '.0f')} | "
                         f"{_f(m.get('zygote_pss_mib_median'), '.0f')} | "
                         f"{'; '.join(m.get('verdicts', []))} |")
    return '\n'.join(lines)


#: name -> (measure, render the rows as a table, the command that measures it alone)
BENCHMARKS: dict[str, tuple[Callable[[], list[Row]], Callable[[list[Row]], str], str]] = {
    'robustness': (lambda: run_json_lines('bench_robustness.py'), robustness_table,
                   '.venv/bin/python bench/bench_robustness.py'),
    'simulator': (lambda: run_json_lines('bench_simulator.py'), simulator_table,
                  '.venv/bin/python bench/bench_simulator.py'),
    'floor': (lambda: run_json_lines('bench_dds_floor.py', '--traffic', 'all'), floor_table,
              '.venv/bin/python bench/bench_dds_floor.py --traffic all'),
    'startup': (lambda: run_json_lines('bench_startup.py'), startup_table,
                '.venv/bin/python bench/bench_startup.py'),
    'network': (lambda: run_json_lines('bench_network.py'), network_table,
                '.venv/bin/python bench/bench_network.py'),
    'robustness-scan': (lambda: run_json_lines('bench_robustness.py', '--scan', timeout_s=3 * 3600),
                        scan_table,
                        '.venv/bin/python bench/bench_robustness.py --scan'),
}
#: What `make bench` runs; the scan takes tens of minutes and is its own target (`make bench-scan`).
DEFAULT = ('robustness', 'simulator', 'startup', 'floor', 'network')


def replace_section(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf'(<!-- bench:{name}:begin -->\n).*?(<!-- bench:{name}:end -->)', re.S)
    if not pattern.search(text):
        return text.rstrip('\n') + f'\n\n<!-- bench:{name}:begin -->\n{body}\n<!-- bench:{name}:end -->\n'
    return pattern.sub(lambda m: m.group(1) + body + '\n' + m.group(2), text)


def second_round_body(stamp: str, on: str, results: dict[str, list[Row]]) -> str:
    return f'Measured {stamp} by `make bench` (the same run as the table below) on {on}.\n\n' + \
        second_round_table(results)


def judge_again(doc: Path) -> int:
    """Rewrite the issue-15 targets table from the raw rows the last full run saved beside ``doc``."""
    raw = json.loads(doc.with_suffix('.json').read_text(encoding='utf-8'))
    body = second_round_body(raw['measured'], raw['machine'], raw['results'])
    print(body)
    doc.write_text(replace_section(doc.read_text(encoding='utf-8'), 'targets2', body), encoding='utf-8')
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--only', nargs='*', choices=sorted(BENCHMARKS), help='run only these benchmarks')
    parser.add_argument('--doc', type=Path, default=DOC,
                        help='Markdown file to rewrite (default docs/benchmarks.md)')
    parser.add_argument('--judge-again', action='store_true',
                        help="measure nothing: judge the issue-15 targets again from the raw rows of the "
                             "last full run (the doc's .json beside it), after a change to how one is judged")
    args = parser.parse_args(argv)
    if args.judge_again:
        return judge_again(args.doc)
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')
    began = time.monotonic()
    results: dict[str, list[Row]] = {}
    sections: dict[str, str] = {}
    for name in args.only or DEFAULT:
        measure, table, command = BENCHMARKS[name]
        print(f'bench: {name} ...', flush=True)
        rows = measure()
        results[name] = rows
        via = f"`bench/run_benchmarks.py --only {' '.join(args.only)}`" if args.only else '`make bench`'
        body = f'Measured {stamp} with `{command}` (via {via}) on {machine()}.\n\n{table(rows)}'
        print(body, flush=True)
        sections[name] = body
    if not args.only:
        # The targets table needs every benchmark of this run; a partial run leaves it alone.
        body = (f'Measured {stamp} by `make bench` (`bench/run_benchmarks.py`, all benchmarks in one run, '
                f'{time.monotonic() - began:.0f} s) on {machine()}.\n\n{targets_table(results)}')
        print(body, flush=True)
        sections['targets'] = body
        sections['targets2'] = second_round_body(stamp, machine(), results)
        print(sections['targets2'], flush=True)
    # Read at the end, not the start: a run takes minutes and the file may be edited meanwhile.
    text = args.doc.read_text(encoding='utf-8') if args.doc.exists() else '# Benchmarks\n'
    for name, body in sections.items():
        text = replace_section(text, name, body)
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
