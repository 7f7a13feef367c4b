#!/usr/bin/env python3
"""Run a scenario as a live ROS 2 network: one OS process per agent, adversary and the monitor.

With no arguments it runs scenarios/paper.yaml (the paper's Sec. IV).  It
validates the scenario, starts every node, waits until each agent has heard
from all its in-edges, announces a common start time on /ftrc/start, shows V
while the experiment runs, and ends with a summary that it also writes as
summary.json next to the bag.  The output folder, run.json, events.jsonl
and the summary keys: docs/runner.md.

Watch a run from a ROS 2 Jazzy install on the same machine (same domain):
  ROS_DOMAIN_ID=<printed id> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ros2 topic echo /ftrc/monitor/v
or in Foxglove: --foxglove, then open connection ws://127.0.0.1:8765 (docs/foxglove.md).

Multi-host: start the same scenario on each machine with --only (for example
--only agents:1-7 on one, --only agents:8-15,monitor on the other) and the
same --domain-id and --discovery subnet; the runner that starts the monitor
announces the start and writes the summary.

exit codes: 0 the run completed (whatever the verdict), 1 it could not
(discovery timed out, the monitor failed), 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ftrc_cli.bag_analysis import write_run_report
from ftrc_cli.common import CliError, add_scenario_arguments, run, scenario_from_args
from ftrc_core.run_options import Executor, NodeIO, RunOptions
from ftrc_runner.environment import DdsSettings, Discovery, Transport, choose_domain
from ftrc_runner.run import RunRequest, execute
from ftrc_runner.supervisor import StartMethod
from ftrc_viewer.plan import DEFAULT_PORT


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    add = parser.add_argument
    add('--out', type=Path, metavar='DIR',
        help='output folder (must not exist; default out/<scenario name>/<UTC time>)')
    add('--domain-id', type=int, metavar='ID',
        help='ROS_DOMAIN_ID for the run (default: $ROS_DOMAIN_ID, else a random free one in 1..100)')
    add('--discovery', choices=[d.value for d in Discovery], default='localhost',
        help='localhost (default): the Fast DDS profile config/fastdds_localhost.xml, loopback only, up to '
        '120 processes; rmw-localhost: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (at most 32 processes); '
        'subnet: multicast on the LAN, for several machines')
    add('--transport', choices=[t.value for t in Transport], default='default',
        help='udp: UDP only, no shared memory (config/fastdds_udp.xml), for processes that must talk over a '
        '(virtual) network; needs --discovery subnet or rmw-localhost')
    add('--nodes-per-process', type=int, default=1, metavar='N',
        help='run the agents N to a node and process (agent_host: shared subscriptions, one vectorized tick; '
        'default 1: a node and a process per agent)')
    add('--only', metavar='PARTS',
        help="start only part of the scenario, e.g. 'agents:1-7', 'agents:8-15,monitor' (multi-host)")
    add('--discovery-timeout', type=float, default=60.0, metavar='SECONDS',
        help='give up if the network is not connected after this long (default 60 s)')
    add('--start', choices=[m.value for m in StartMethod], default=StartMethod.FORK.value,
        help='fork (default): every node process is forked from a zygote that imported rclpy, numpy and the '
        'node modules once (no thread and no ROS context in it before a fork; docs/runner.md); spawn: a '
        'fresh interpreter per node (python -m <module>), the baseline, and the choice for LTTng tracing')
    add('--executor', choices=[e.value for e in Executor], default='events',
        help="the nodes' executor (default events: rclpy's EventsExecutor)")
    add('--node-io', choices=[n.value for n in NodeIO], default='paced',
        help='paced (default): nodes sleep to a shared tick grid and take the newest samples from the '
        'middleware; callback: the classic rclpy design, a timer and a callback per message on the executor '
        "(the benchmarks' baseline; a process per node only)")
    add('--storage', choices=['mcap', 'sqlite3'], help="override the scenario's bag storage")
    add('--stale-after', type=float, default=0.5, metavar='SECONDS',
        help='an in-edge silent this long is dropped by the agent (default 0.5 s)')
    add('--end-grace', type=float, default=5.0, metavar='SECONDS',
        help="every node ends this long after the scenario's end, with or without a runner (default 5 s)")
    add('--min-free-mib', type=float, default=64.0, metavar='MIB',
        help='refuse to start with less free space than this in the output folder (default 64)')
    add('--quiet', action='store_true', help='no progress lines, only the summary')
    add('--foxglove', action='store_true',
        help='serve the run live over the Foxglove WebSocket protocol on 127.0.0.1 (docs/foxglove.md)')
    add('--foxglove-port', type=int, metavar='PORT',
        help=f'the Foxglove server\'s port (default {DEFAULT_PORT}; 0: any free one); implies --foxglove')


def request_from_args(args: argparse.Namespace) -> RunRequest:
    """The run the arguments ask for; the overrides applied to the scenario before anything is derived."""
    if args.nodes_per_process < 1:
        raise CliError(f'--nodes-per-process {args.nodes_per_process}: must be >= 1')
    if args.discovery_timeout <= 0:
        raise CliError(f'--discovery-timeout {args.discovery_timeout}: must be > 0')
    if args.node_io == 'callback' and args.nodes_per_process > 1:
        raise CliError('--node-io callback needs --nodes-per-process 1 (the agent host is paced only)')
    scenario = scenario_from_args(args)
    if args.storage:
        scenario = scenario.with_overrides({'bag.storage': args.storage})
    options = RunOptions(stale_after_s=args.stale_after, nodes_per_process=args.nodes_per_process,
                         node_io=NodeIO(args.node_io), executor=Executor(args.executor),
                         end_grace_s=args.end_grace)
    dds = DdsSettings(choose_domain(args.domain_id, os.environ), Discovery(args.discovery),
                      Transport(args.transport))
    return RunRequest(scenario=scenario, options=options, dds=dds, only=args.only, out=args.out,
                      discovery_timeout_s=args.discovery_timeout, min_free_bytes=args.min_free_mib * 2**20,
                      quiet=args.quiet, python=sys.executable, start=StartMethod(args.start),
                      foxglove_port=DEFAULT_PORT if args.foxglove and args.foxglove_port is None
                      else args.foxglove_port)


def _main(args: argparse.Namespace) -> int:
    return execute(request_from_args(args), report=write_run_report)


def main(argv: list[str] | None = None) -> int:
    """``run_network.py [scenario] [options]``; returns the exit code."""
    return run(add_arguments, _main, argv, description=__doc__)


def exit_without_ros_teardown(code: int) -> None:
    """Leave at once (rclpy's shutdown can hang after many processes); the cleaner removes our segments."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == '__main__':
    exit_without_ros_teardown(main())
