#!/usr/bin/env python3
"""Benchmark: start-up of the paper network, nodes forked from the zygote against freshly spawned ones.

Runs ``scripts/run_network.py scenarios/paper.yaml`` (16 processes: 13
agents, 2 adversaries, the monitor) ``--runs`` times in each mode, the modes
interleaved (fork, spawn, then spawn, fork, ...) so that both see the same
machine, each run short (``--duration``, no bag), and reports per mode:

* ``discovery_s``: the runner's own figure (``summary.json``), from the first
  spawn (with ``--start fork`` the first fork, once the zygote is ready) until
  every node is ready (has heard all its in-edges); its median;
* ``first_status_s``: when the first node's status was heard, and the last
  node's first status (``discovery_profile.first_status_s``, min and max);
* ``launch_to_connected_s``: from launching ``run_network.py`` to the
  ``connected`` event (wall clock: everything the runner does before the
  first spawn included, the zygote's start too);
* ``zygote_ready_s``, ``zygote_waited_s``: how long the zygote took to import
  everything, and how long the runner then still waited for it before the
  first fork (the part of its start the runner's own start-up did not hide);
* ``pss_mib``, ``rss_mib``: proportional and resident set size of the whole
  network, summed over every node process and the zygote (it stays resident
  and its pages are what the children share), from ``/proc/<pid>/smaps_rollup``
  one second into the experiment; ``zygote_pss_mib`` separately, and the
  runner's own (``runner_pss_mib``, not part of the network);
* the verdict fields, to show that both modes run the same network.

Human lines first, then ONE JSON line: ``{"benchmark": "startup", "runs",
"duration_s", "modes": {"fork": {...}, "spawn": {...}}}``.  Run it under the
measurement lock: ``flock /tmp/ftrc/measure.lock .venv/bin/python bench/bench_startup.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
MODES = ('fork', 'spawn')
#: What the human line of a run shows.
SHOWN = ('discovery_s', 'first_status_min_s', 'launch_to_connected_s', 'pss_mib', 'rss_mib',
         'launch_to_run_s', 'ended_to_exit_s', 'run_elapsed_s', 'error')
#: Per-run figures kept as lists in the JSON; the medians of these are added as ``<key>_median``.
SERIES = ('discovery_s', 'first_status_min_s', 'first_status_max_s', 'launch_to_connected_s', 'pss_mib',
          'rss_mib', 'zygote_pss_mib', 'runner_pss_mib', 'zygote_ready_s', 'zygote_waited_s')


def memory_kib(pid: int) -> tuple[int, int]:
    """(PSS, RSS) of ``pid`` [KiB] from ``/proc/<pid>/smaps_rollup``; (0, 0) if it is gone."""
    try:
        text = Path(f'/proc/{pid}/smaps_rollup').read_text()
    except OSError:
        return 0, 0
    fields = {line.split(':')[0]: int(line.split()[1]) for line in text.splitlines()[1:] if ':' in line}
    return fields.get('Pss', 0), fields.get('Rss', 0)


def events(out: Path) -> list[dict[str, Any]]:
    try:
        text = (out / 'events.jsonl').read_text(encoding='utf-8')
    except OSError:
        return []
    return [json.loads(line) for line in text.splitlines(keepends=True) if line.endswith('\n')]


def _event(out: Path, kind: str,
           test: Callable[[dict[str, Any]], bool] | None = None) -> dict[str, Any] | None:
    """The first event of ``kind`` (that passes ``test``) in ``out/events.jsonl``, or None yet."""
    return next((e for e in events(out) if e['event'] == kind and (test is None or test(e))), None)


def sample_memory(out: Path, process: subprocess.Popen[str]) -> dict[str, float] | None:
    """PSS and RSS [MiB] of the network one second into the experiment (None if the run ended first)."""
    while process.poll() is None:
        progress = _event(out, 'progress', lambda e: float(e['t']) >= 1.0)
        if progress is not None:
            break
        time.sleep(0.05)
    else:
        return None
    spawned = _event(out, 'spawned') or {}
    nodes = [int(p['pid']) for p in spawned.get('processes', [])]
    zygote = (spawned.get('forkserver') or {}).get('pid')
    runner = (_event(out, 'run') or {}).get('pid')
    node_mem = [memory_kib(pid) for pid in nodes]
    zygote_mem = memory_kib(int(zygote)) if zygote else (0, 0)
    runner_mem = memory_kib(int(runner)) if runner else (0, 0)
    return {'pss_mib': (sum(p for p, _ in node_mem) + zygote_mem[0]) / 1024,
            'rss_mib': (sum(r for _, r in node_mem) + zygote_mem[1]) / 1024,
            'zygote_pss_mib': zygote_mem[0] / 1024, 'runner_pss_mib': runner_mem[0] / 1024,
            'node_processes_sampled': float(sum(1 for p, _ in node_mem if p > 0))}


def run_once(mode: str, domain: int, duration_s: float, keep: Path | None = None) -> dict[str, object]:
    """One run of the paper network with ``--start mode``; its start-up figures, memory and verdict.

    A run judged unlike the simulator is copied into ``keep`` (its path in ``kept``).
    """
    with tempfile.TemporaryDirectory(prefix='ftrc-bench-startup-') as tmp:
        out = Path(tmp) / 'run'
        command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), 'scenarios/paper.yaml',
                   '--quiet', '--out', str(out), '--domain-id', str(domain), '--duration', str(duration_s),
                   '--set', 'bag.record=false', '--start', mode]
        launched_ns = time.time_ns()
        process = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, start_new_session=True)
        row: dict[str, object] = {'mode': mode, 'domain': domain}
        try:
            memory = sample_memory(out, process)
            output, _ = process.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, 9)
            process.communicate()
            return {**row, 'error': 'run_network.py did not finish within 180 s'}
        row['returncode'] = process.returncode
        row['run_elapsed_s'] = (time.time_ns() - launched_ns) / 1e9
        ended, run_event = _event(out, 'ended'), _event(out, 'run')
        if ended is not None and run_event is not None:
            row['launch_to_run_s'] = (int(run_event['wall_ns']) - launched_ns) / 1e9
            row['ended_to_exit_s'] = (launched_ns / 1e9 + float(str(row['run_elapsed_s']))
                                      - int(ended['wall_ns']) / 1e9)
        connected, spawned = _event(out, 'connected'), _event(out, 'spawned') or {}
        if not (out / 'summary.json').exists() or connected is None:
            return {**row, 'error': (output.strip().splitlines() or ['no summary'])[-1][:200]}
        summary = json.loads((out / 'summary.json').read_text())
        simulated_reached = summary['simulated']['t_consensus_s'] is not None
        if keep is not None and summary['consensus_reached'] != simulated_reached:
            row['kept'] = str(shutil.copytree(out, keep / f'{mode}-{domain}-{launched_ns}'))
    first = summary['discovery_profile']['first_status_s'].values()
    zygote = spawned.get('forkserver') or {}
    row.update(memory or {})
    row.update({
        'discovery_s': summary['discovery_s'],
        'first_status_min_s': min(first), 'first_status_max_s': max(first),
        'launch_to_connected_s': (int(str(connected['wall_ns'])) - launched_ns) / 1e9,
        'zygote_ready_s': zygote.get('ready_s'), 'zygote_waited_s': zygote.get('waited_s'),
        'processes': summary['processes'], 'consensus_reached': summary['consensus_reached'],
        'invariant_held': summary['invariant_held'], 'within_bound': summary['within_bound'],
        't_consensus_s': summary['t_consensus_s'],
        'simulated_t_consensus_s': summary['simulated']['t_consensus_s'], 'v_final': summary['v_final'],
        'rate_min_hz': min(summary['achieved_rate_hz'].values(), default=None),
        'late_max': max(summary['late_tick_fraction'].values(), default=None),
        'died': [d['label'] for d in summary.get('died', [])],
    })
    return row


def load_average() -> float:
    return os.getloadavg()[0]


def aggregate(rows: list[dict[str, object]]) -> dict[str, object]:
    """Per-run lists of :data:`SERIES` and their medians; the verdicts; failed runs' errors."""
    ok = [r for r in rows if 'error' not in r]
    out: dict[str, object] = {'runs': len(rows), 'failed': [r['error'] for r in rows if 'error' in r]}
    for key in SERIES:
        values = [float(str(r[key])) for r in ok if r.get(key) is not None]
        out[key] = values
        out[f'{key}_median'] = statistics.median(values) if values else None
    out['discovery_median_s'] = out['discovery_s_median']
    verdict_keys = ('consensus_reached', 'invariant_held', 'within_bound')
    out['verdicts'] = sorted({json.dumps({k: r[k] for k in verdict_keys}) for r in ok})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--runs', type=int, default=5, help='runs per mode (default 5)')
    parser.add_argument('--duration', type=float, default=2.0,
                        help='experiment length per run [s] (default 2)')
    parser.add_argument('--domain', type=int, default=60, help='first ROS_DOMAIN_ID; run k uses +k mod 10')
    parser.add_argument('--modes', default=','.join(MODES), help='fork, spawn or fork,spawn (the default)')
    parser.add_argument('--keep', type=Path, help='copy the output of a run judged unlike the simulator here')
    args = parser.parse_args(argv)
    if args.runs < 1 or args.duration <= 0:
        parser.error('--runs must be >= 1 and --duration > 0')
    modes_asked = tuple(m for m in MODES if m in args.modes.split(','))
    if not modes_asked:
        parser.error(f'--modes {args.modes}: expected fork, spawn or both')
    rows: dict[str, list[dict[str, object]]] = {mode: [] for mode in modes_asked}
    began, loads = time.monotonic(), [load_average()]
    for k in range(args.runs):
        for mode in (modes_asked if k % 2 == 0 else modes_asked[::-1]):
            row = run_once(mode, args.domain + (2 * k + (mode == 'spawn')) % 10, args.duration, args.keep)
            rows[mode].append(row)
            loads.append(load_average())
            shown = {key: row[key] for key in SHOWN if row.get(key) is not None}
            print(f'startup: run {k + 1} {mode:5}: ' + ', '.join(
                f'{key} {value:.2f}' if isinstance(value, float) else f'{key} {value}'
                for key, value in shown.items()), flush=True)
    modes = {mode: aggregate(mode_rows) for mode, mode_rows in rows.items()}
    for mode, figures in modes.items():
        print(f'startup: {mode:5} discovery median {figures["discovery_median_s"]} s '
              f'over {figures["discovery_s"]}; '
              f'PSS median {figures["pss_mib_median"]} MiB, RSS median {figures["rss_mib_median"]} MiB')
    print(json.dumps({'benchmark': 'startup', 'runs': args.runs, 'duration_s': args.duration, 'modes': modes,
                      'load_average': {'min': min(loads), 'max': max(loads)},
                      'elapsed_s': time.monotonic() - began, 'rows': rows}), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
