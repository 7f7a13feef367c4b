#!/usr/bin/env python3
"""Benchmark: what the middleware alone costs for the network's traffic (no protocol, no status, no bag).

``--traffic agents`` (default, the first floor, kept for continuity): starts
``--processes`` (13, the paper's normal agents) bare rclpy processes on
the project's localhost Fast DDS profile.  Each publishes one Float64 per
tick at ``--rate`` Hz on its own topic and, at each tick, takes the newest
sample of ``--in-degree`` (11) other processes' topics: the pattern of the
agents, with nothing else (no control law, no status, no /state, no
recorder).  Prints one JSON object (``benchmark: dds_floor``): CPU in cores
(utime + stime over the measured window, summed over the processes; split
into the Python thread and Fast DDS's threads from /proc/self/task), the
wall time per tick of the takes and of the publish, and the one-hop latency
of the samples taken.

``--traffic network`` (:mod:`floor_network`): a floor that does exactly the
network's traffic, planned from the nodes' own views (:mod:`dds_floor_traffic`:
the same 16 processes, topics, types, QoS, publications per tick including
``/state`` and the adversaries' streams, takes, and the recording monitor's
every-sample takes and ``v/max/min``), run interleaved with the real paper
network (floor, network, floor, network ...: ``--runs`` pairs) and measured
the same way from /proc.  Prints a line per run, then one JSON object with
``benchmark: floor``, ``traffic: network``, ``floor_cores``,
``network_cores``, ``ratio`` (their medians' ratio), ``ratio_per_tick``
(median over runs of the ratio of core-seconds per agent tick),
``saturated`` (an agent median rate below 95 % of ``--rate`` in a run: equal
cores then mean nothing), ``ratios``, ``runs`` (per run and kind: ``cores``,
``by_class`` {agent, adversary, monitor: processes, total, python, other},
agent rates, late fraction, the network's ``summary_cores``) and
``load_1min``.  ``--traffic all`` runs the first floor too and adds its
object as ``agents_floor``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # bench/ as a namespace package, as mypy and the tests see it

from bench.floor_network import add_network_arguments, network_floor  # noqa: E402

CHILD = r'''
import json, os, resource, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
index, count, in_degree, rate, seconds = (int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]),
                                          float(sys.argv[4]), float(sys.argv[5]))
rclpy.init()
node = Node(f'floor_{index}')
publisher = node.create_publisher(Float64, f'/floor/p{index}',
                                  QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
subscriptions = [node.create_subscription(Float64, f'/floor/p{(index + k) % count}', lambda m: None,
                                          QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
                 for k in range(1, in_degree + 1)]
period = int(1e9 / rate)
start = int(sys.argv[6])
tick = start + index * period // count
msg = Float64()
latencies = []
take_ns = publish_ns = ticks = 0
def thread_ticks():
    ticks = {}
    for task in os.listdir('/proc/self/task'):
        try:
            with open(f'/proc/self/task/{task}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            with open(f'/proc/self/task/{task}/comm') as f:
                name = f.read().strip()
        except OSError:
            continue
        kind = 'python' if task == str(os.getpid()) else 'dds'
        ticks[kind] = ticks.get(kind, 0) + int(fields[11]) + int(fields[12])
    return ticks
measured_from = start + int(2e9)
usage0 = None
while tick < start + int((seconds + 2) * 1e9):
    delay = tick - time.time_ns()
    if delay > 0:
        time.sleep(delay / 1e9)
    if usage0 is None and tick >= measured_from:
        usage0, wall0, threads0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic(), thread_ticks()
    began = time.perf_counter_ns()
    for subscription in subscriptions:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if taken is not None and usage0 is not None:
            latencies.append(taken[1]['received_timestamp'] - taken[1]['source_timestamp'])
    took = time.perf_counter_ns()
    msg.data = float(tick)
    publisher.publish(msg)
    if usage0 is not None:
        take_ns += took - began
        publish_ns += time.perf_counter_ns() - took
        ticks += 1
    tick += period
usage1, wall1, threads1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic(), thread_ticks()
cpu = (usage1.ru_utime - usage0.ru_utime + usage1.ru_stime - usage0.ru_stime) / (wall1 - wall0)
hz = os.sysconf('SC_CLK_TCK')
by_thread = {k: (threads1.get(k, 0) - threads0.get(k, 0)) / hz / (wall1 - wall0) for k in threads1}
print(json.dumps({'cpu': cpu, 'threads': by_thread, 'latencies': latencies, 'take_us': take_ns / ticks / 1e3,
                  'publish_us': publish_ns / ticks / 1e3}), flush=True)
os._exit(0)
'''


def agents_floor(args: argparse.Namespace) -> dict[str, object]:
    """The first floor (``--traffic agents``): 13 bare processes, one topic each, 11 takes per tick."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT',
               FASTRTPS_DEFAULT_PROFILES_FILE=os.environ.get("FLOOR_PROFILE",
                                                             str(REPO / "config" / "fastdds_localhost.xml")))
    # Discovery and imports happen in the first 4 s; the 2 s after the start settle; then measure.
    start = time.time_ns() + int(4e9)
    children = [subprocess.Popen([sys.executable, '-c', CHILD, str(i), str(args.processes),
                                  str(args.in_degree), str(args.rate), str(args.seconds), str(start)],
                                 env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
                for i in range(args.processes)]
    results = []
    try:
        for child in children:
            out, _ = child.communicate(timeout=args.seconds + 60)
            results.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for child in children:
            if child.poll() is None:
                os.killpg(child.pid, 9)
                child.wait()
    from ftrc_cli.shm import clean_stale_fastdds_segments

    clean_stale_fastdds_segments()  # the children end with os._exit, as the runner's nodes may
    latencies = sorted(v for r in results for v in r['latencies'])
    cpus = [r['cpu'] for r in results]
    return {
        'benchmark': 'dds_floor', 'processes': args.processes, 'in_degree': args.in_degree,
        'rate_hz': args.rate,
        'cpu_cores_total': sum(cpus), 'cpu_cores_per_process': sum(cpus) / len(cpus),
        'python_thread_cores_per_process':
            sum(r['threads'].get('python', 0.0) for r in results) / len(results),
        'dds_threads_cores_per_process': sum(r['threads'].get('dds', 0.0) for r in results) / len(results),
        'take_us_per_tick': sum(r['take_us'] for r in results) / len(results),
        'publish_us_per_tick': sum(r['publish_us'] for r in results) / len(results),
        'hop_p50_ms': latencies[len(latencies) // 2] / 1e6 if latencies else None,
        'hop_p99_ms': latencies[int(0.99 * (len(latencies) - 1))] / 1e6 if latencies else None,
        'samples': len(latencies),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--traffic', choices=('agents', 'network', 'all'), default='agents',
                        help='agents (default): the first floor; network: the network\'s own traffic '
                             'against the real network, interleaved; all: both')
    parser.add_argument('--processes', type=int, default=13, help='agents floor: processes (default 13)')
    parser.add_argument('--in-degree', type=int, default=11,
                        help='agents floor: topics each takes from (default 11)')
    parser.add_argument('--rate', type=float, default=200.0, help='ticks per second [Hz] (default 200)')
    parser.add_argument('--seconds', type=float, default=5.0,
                        help='agents floor: measured window [s] (default 5)')
    parser.add_argument('--domain-id', type=int, default=90,
                        help='ROS_DOMAIN_ID (default 90; the network mode uses it and the next 2 x runs)')
    add_network_arguments(parser)
    args = parser.parse_args(argv)
    if args.runs < 1 or args.window <= 0 or args.settle < 0:
        parser.error('--runs must be >= 1, --window > 0 and --settle >= 0')
    if args.traffic == 'agents':
        print(json.dumps(agents_floor(args)))
        return 0
    old = agents_floor(args) if args.traffic == 'all' else None
    if old is not None:
        print(f"agents floor: {old['cpu_cores_total']:.2f} cores in {old['processes']} processes", flush=True)
    from ftrc_core.errors import FtrcError

    try:
        row = network_floor(args)
    except FtrcError as err:  # the scenario (named in the message) cannot be read
        print(f'error: {err}', file=sys.stderr)
        return 2
    if old is not None:
        row['agents_floor'] = old
    print(json.dumps(row))
    return 0 if 'error' not in row else 1


if __name__ == '__main__':
    raise SystemExit(main())
