"""``bench_dds_floor.py --traffic network``: the network's own traffic against the real network, interleaved.

Each run is a pair, in this order: the floor (:mod:`dds_floor_traffic`: 16
bare processes doing exactly the network's publications and takes, plus a
stand-in for the unmeasured runner), then the real network
(``scripts/run_network.py`` with the options ``bench_network.py`` gives its
``paper-200`` case).  Both are measured the same way, by this process,
from ``/proc/<pid>/stat`` and ``/proc/<pid>/task/*/stat`` of the 16 node
processes (the runner and its stand-in excluded): over ``--window`` seconds
that begin ``--settle`` seconds after the floor's processes all said
``ready``, or after the network's common start (``events.jsonl``).  The
network's own ``summary.json`` figure (over the whole experiment) is kept
beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.dds_floor_traffic import by_class, cores_between, runner_plan, thread_ticks, traffic_plan

REPO = Path(__file__).resolve().parents[1]
#: The real network's experiment [s], as bench_network.py's paper-200 case.
NETWORK_DURATION_S = 5.0


def add_network_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the network mode."""
    parser.add_argument('--runs', type=int, default=2, help='network mode: floor/network pairs (default 2)')
    parser.add_argument('--window', type=float, default=3.0,
                        help='network mode: measured window [s] (default 3)')
    parser.add_argument('--settle', type=float, default=1.0,
                        help='network mode: wait after ready / the start before measuring [s] (default 1)')
    parser.add_argument('--scenario', default=str(REPO / 'scenarios' / 'paper.yaml'),
                        help='network mode: scenario (default scenarios/paper.yaml)')


def _environment(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT',
                FASTRTPS_DEFAULT_PROFILES_FILE=str(REPO / 'config' / 'fastdds_localhost.xml'),
                PYTHONUNBUFFERED='1')


def _plans(args: argparse.Namespace) -> list[dict[str, Any]]:
    from ftrc_core.run_options import RunOptions
    from ftrc_core.scenario import load_scenario

    scenario = load_scenario(args.scenario, overrides={'rate_hz': f'{args.rate:g}',
                                                       'duration_s': f'{NETWORK_DURATION_S:g}'})
    # A bag path, as the runner gives the monitor one: the plan then takes what the recording monitor takes.
    return traffic_plan(scenario, RunOptions(bag_path=Path('bag')))


def _measure(pids: dict[str, int], settle_until_s: float, window_s: float,
             at_edges: Any = None) -> tuple[dict[str, dict[str, float]], tuple[int, int]]:
    """Sleep to ``settle_until_s`` (monotonic), sample, sleep ``window_s``, sample.

    Returns the cores by label and the window [ns, system clock]; ``at_edges`` is called at both edges.
    """
    time.sleep(max(0.0, settle_until_s - time.monotonic()))
    if at_edges is not None:
        at_edges()
    began, began_ns = time.monotonic(), time.time_ns()
    first = {label: thread_ticks(pid) for label, pid in pids.items()}
    time.sleep(window_s)
    last = {label: thread_ticks(pid) for label, pid in pids.items()}
    wall, ended_ns = time.monotonic() - began, time.time_ns()
    if at_edges is not None:
        at_edges()
    return cores_between(first, last, wall), (began_ns, ended_ns)


def floor_run(args: argparse.Namespace, plans: list[dict[str, Any]], domain: int) -> dict[str, Any]:
    """One floor: spawn, wait until every process is ready, measure the window, stop; its figures."""
    anchor, period = time.time_ns(), round(1e9 / args.rate)
    script = str(Path(__file__).with_name('dds_floor_traffic.py'))
    children = {plan['label']: subprocess.Popen(
        [sys.executable, script, json.dumps({'plan': plan, 'anchor_ns': anchor, 'period_ns': period})],
        env=_environment(domain), stdout=subprocess.PIPE, text=True, start_new_session=True)
        for plan in (*plans, runner_plan(plans))}
    spawned = time.monotonic()
    try:
        waiting = _wait_ready(children, timeout_s=60.0)
        if waiting:
            return {'error': f'not ready within 60 s: {", ".join(sorted(waiting))}'}
        ready_s = time.monotonic() - spawned
        counted = {label: child.pid for label, child in children.items() if label != 'runner'}
        cores, (began, ended) = _measure(counted, time.monotonic() + args.settle, args.window,
                                         lambda: _signal_all(counted.values(), signal.SIGUSR1))
        time.sleep(0.2)  # the processes print their counts at their next tick
        for child in children.values():
            child.send_signal(signal.SIGINT)
        counts = {label: [json.loads(line) for line in child.communicate(timeout=20)[0].splitlines()
                          if line.startswith('{')][-2:]
                  for label, child in children.items() if label in counted}
    finally:
        for child in children.values():
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait()
        from ftrc_cli.shm import clean_stale_fastdds_segments

        clean_stale_fastdds_segments()  # the processes end with os._exit
    wall = (ended - began) / 1e9
    ticks = {label: (b['ticks'] - a['ticks'], b['late'] - a['late']) for label, (a, b) in counts.items()}
    rates = [done / wall for label, (done, _late) in ticks.items() if label.startswith('agent')]
    return {'cores': sum(c['total'] for c in cores.values()), 'by_class': by_class(cores),
            'ready_s': ready_s, 'window_s': wall, 'agent_rate_min_hz': min(rates),
            'agent_rate_median_hz': statistics.median(rates),
            'late_max': max(late / max(done, 1) for done, late in ticks.values())}


def _signal_all(pids: Any, signum: int) -> None:
    for pid in pids:
        os.kill(pid, signum)


def _wait_ready(children: dict[str, subprocess.Popen[str]], timeout_s: float) -> set[str]:
    """Read each child's stdout until it printed ``ready``; the labels still waiting at the timeout."""
    selector = selectors.DefaultSelector()
    for label, child in children.items():
        assert child.stdout is not None
        selector.register(child.stdout, selectors.EVENT_READ, label)
    waiting, deadline = set(children), time.monotonic() + timeout_s
    while waiting and time.monotonic() < deadline:
        for key, _ in selector.select(timeout=0.2):
            stream = children[key.data].stdout
            assert stream is not None
            line = stream.readline()
            if line.strip() == 'ready' or not line:
                waiting.discard(key.data)
                selector.unregister(key.fileobj)
    selector.close()
    return waiting


def _events(path: Path) -> dict[str, dict[str, Any]]:
    """The first event of each kind in a run's events.jsonl so far."""
    out: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.endswith('}'):
                event = json.loads(line)
                out.setdefault(event['event'], event)
    return out


def network_run(args: argparse.Namespace, domain: int) -> dict[str, Any]:
    """One real network (bench_network.py's paper-200 options), measured from /proc like the floor."""
    with tempfile.TemporaryDirectory(prefix='ftrc-floor-') as tmp:
        out = Path(tmp) / 'run'
        command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), args.scenario, '--quiet',
                   '--out', str(out), '--domain-id', str(domain), '--duration', f'{NETWORK_DURATION_S:g}',
                   '--rate', f'{args.rate:g}', '--nodes-per-process', '1', '--discovery-timeout', '120']
        runner = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True)
        try:
            events: dict[str, dict[str, Any]] = {}
            while 'start' not in events and runner.poll() is None:
                time.sleep(0.05)
                events = _events(out / 'events.jsonl')
            if 'start' not in events:
                return {'error': f'run_network.py ended before the start: {runner.communicate()[1][-300:]}'}
            pids = {p['label']: int(p['pid']) for p in events['spawned']['processes']}
            start_in_s = (events['start']['start_ns'] - time.time_ns()) / 1e9
            cores, window = _measure(pids, time.monotonic() + start_in_s + args.settle, args.window)
            runner.communicate(timeout=120)
        finally:
            if runner.poll() is None:
                runner.send_signal(signal.SIGINT)
                runner.wait(timeout=30)
        summary = json.loads((out / 'summary.json').read_text())
        rates = _bag_rates(out / 'bag', [label for label in pids if label.startswith('agent')], window)
    lates = [float(v) for v in summary['late_tick_fraction'].values() if v is not None]
    return {'cores': sum(c['total'] for c in cores.values()), 'by_class': by_class(cores),
            'summary_cores': summary['resources']['cpu_cores_total'], 'discovery_s': summary['discovery_s'],
            'window_s': (window[1] - window[0]) / 1e9, 'agent_rate_min_hz': min(rates),
            'agent_rate_median_hz': statistics.median(rates), 'late_max': max(lates),
            'summary_rate_median_hz': statistics.median(
                float(v) for v in summary['achieved_rate_hz'].values() if v is not None),
            'consensus_reached': summary['consensus_reached']}


def _bag_rates(bag: Path, labels: list[str], window: tuple[int, int]) -> list[float]:
    """Ticks per second of each agent in the window: its ``/g`` messages the monitor recorded (every one)."""
    from ftrc_core import topics
    from ftrc_ros.bag import read_bag

    wanted = {topics.g_topic(int(label.split()[1])): 0 for label in labels}
    for message in read_bag(bag).messages:
        if message.topic in wanted and window[0] <= message.timestamp_ns < window[1]:
            wanted[message.topic] += 1
    return [count / ((window[1] - window[0]) / 1e9) for count in wanted.values()]


def _line(kind: str, run: dict[str, Any]) -> str:
    if 'error' in run:
        return f'{kind}: {run["error"]}'
    classes = ', '.join(f'{name} {c["total"]:.2f} (python {c["python"]:.2f})'
                        for name, c in sorted(run['by_class'].items()))
    return (f'{kind}: {run["cores"]:.2f} cores [{classes}], agents at {run["agent_rate_min_hz"]:.0f}-'
            f'{run["agent_rate_median_hz"]:.0f} Hz (min-median)')


def network_floor(args: argparse.Namespace) -> dict[str, Any]:
    """Floor, network, floor, network ...: the JSON row (keys in docs of bench_dds_floor.py)."""
    plans = _plans(args)
    runs = []
    for k in range(args.runs):
        pair = {}
        for offset, (kind, measure) in enumerate((('floor', lambda d: floor_run(args, plans, d)),
                                                  ('network', lambda d: network_run(args, d)))):
            pair[kind] = measure(args.domain_id + 2 * k + offset)
            print(_line(f'run {k + 1} {kind}', pair[kind]), flush=True)
        runs.append(pair)
    row: dict[str, Any] = {'benchmark': 'floor', 'traffic': 'network', 'rate_hz': args.rate,
                           'processes': len(plans), 'window_s': args.window,
                           'publications_per_tick': sum(len(p['publish']) for p in plans if 'phase' in p),
                           'runs': runs}
    errors = [run[kind]['error'] for run in runs for kind in run if 'error' in run[kind]]
    if errors:
        row['error'] = errors[0]
        return row
    floor = statistics.median(run['floor']['cores'] for run in runs)
    network = statistics.median(run['network']['cores'] for run in runs)
    per_tick = statistics.median(_per_tick(run['network']) / _per_tick(run['floor']) for run in runs)
    # Below 95 % of the rate the machine was saturated: equal cores then say nothing, the cost per tick does.
    slowest = min(run[kind]['agent_rate_median_hz'] for run in runs for kind in run)
    row.update({'floor_cores': floor, 'network_cores': network, 'ratio': network / floor,
                'ratios': [run['network']['cores'] / run['floor']['cores'] for run in runs],
                'ratio_per_tick': per_tick, 'saturated': slowest < 0.95 * args.rate,
                'load_1min': os.getloadavg()[0]})
    print(f'floor {floor:.2f} cores, network {network:.2f} cores: {network / floor:.2f}x; per agent tick '
          f'{per_tick:.2f}x (medians of {args.runs}){"; SATURATED" if row["saturated"] else ""}', flush=True)
    return row


def _per_tick(run: dict[str, Any]) -> float:
    """Core-seconds per agent tick: the run's cores over its agents' ticks per second (13 x median rate)."""
    agents = run['by_class']['agent']['processes']
    return float(run['cores']) / (agents * float(run['agent_rate_median_hz']))
