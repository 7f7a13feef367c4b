#!/usr/bin/env python3
"""The network's own traffic without the network: the plan of each process, and the process that runs it.

:func:`traffic_plan` derives, from the same views the nodes wire themselves
from (:mod:`ftrc_core.views`) and the same QoS table (:mod:`ftrc_ros.qos`),
what each process of a process-per-node run publishes and takes:

* a normal agent: ``/g`` and ``/state`` every tick (``value publisher``),
  the newest sample of each in-edge every tick (``value subscriber``) and
  ``/ftrc/start`` (``start``);
* an adversary: each output (``/g``, or ``/g/to_<j>`` per recipient when
  Byzantine) and ``/state`` every tick; the states it hears, if any;
* the monitor: every topic of the run (``record``, raw, every sample) at the
  control rate up to 100 Hz, or only the normal ``/state`` topics (newest
  sample) without a bag; ``/ftrc/monitor/{v,max,min}`` every tick;
* every ``/status`` publisher exists, as in the network, but never publishes.

:func:`run_process` (``python bench/dds_floor_traffic.py '<json plan>'``)
does exactly that in a bare rclpy node: no protocol, no status message, no
recording, no executor.  A ``runner`` plan stands in for the runner, which
is not measured either: it latches ``/ftrc/start`` and subscribes to what
the runner subscribes to (every status and ``/ftrc/monitor/v``).

Each process prints ``ready`` once every value topic it takes has delivered
a sample and, at each SIGUSR1, one JSON line with its ticks and late ticks
so far (a tick more than half a period late); it ends at SIGINT.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def _agent_plan(view: Any) -> dict[str, Any]:
    from ftrc_core import topics

    return {'label': f'agent {view.agent}', 'node': view.node,
            'publish': [[topics.g_topic(view.agent), 'value publisher'],
                        [topics.state_topic(view.agent), 'value publisher']],
            'idle': [[topics.status_topic(view.agent), 'status']],
            'take': [[t, 'value subscriber', False, False] for t in view.in_topics]
            + [[topics.START_TOPIC, 'start', False, False]],
            'phase': view.tick_phase}


def _adversary_plan(view: Any) -> dict[str, Any]:
    from ftrc_core import topics

    return {'label': f'adversary {view.agent}', 'node': view.node,
            'publish': [[o.topic, 'value publisher'] for o in view.outputs]
            + [[view.state_topic, 'value publisher']],
            'idle': [[topics.status_topic(view.agent), 'status']],
            'take': [[t, 'value subscriber', False, False] for t in view.heard_state_topics]
            + [[topics.START_TOPIC, 'start', False, False]],
            'phase': view.tick_phase}


def _monitor_plan(view: Any) -> dict[str, Any]:
    from ftrc_core import topics

    recording = view.bag_path is not None
    watched = view.record_topics if recording else (*view.state_topics, topics.START_TOPIC)
    qos = 'record' if recording else 'value subscriber'
    return {'label': 'monitor', 'node': 'monitor',
            'publish': [[t, 'status'] for t in (topics.MONITOR_V_TOPIC, topics.MONITOR_MAX_TOPIC,
                                                 topics.MONITOR_MIN_TOPIC)],
            'idle': [[topics.MONITOR_STATUS_TOPIC, 'status']],
            'take': [[t, 'start' if t == topics.START_TOPIC else qos, recording, True] for t in watched],
            'rate_hz': view.sample_rate_hz}


def traffic_plan(scenario: Any, options: Any) -> list[dict[str, Any]]:
    """One plan per process of a process-per-node run of ``scenario``: monitor, adversaries, agents.

    Each plan: ``label`` (as the runner names the process), ``node``,
    ``publish`` (``[topic, qos role]`` published once per tick), ``idle``
    (publishers created and never used: the statuses), ``take`` (``[topic,
    qos role, every sample, raw]`` taken at each tick: every sample as the
    recording monitor does, else the newest; CDR bytes or a message), ``phase`` (offset on the
    network's tick grid, a fraction of the period) or ``rate_hz`` (the
    monitor's own grid).  Roles are the names of :data:`ftrc_ros.qos.ROLES`.
    """
    from ftrc_core.run_options import Role
    from ftrc_core.views import adversary_view, agent_view, monitor_view, network_nodes

    plans = []
    for identity in network_nodes(scenario, options):
        if identity.role is Role.MONITOR:
            plans.append(_monitor_plan(monitor_view(scenario, options)))
        elif identity.role is Role.ADVERSARY:
            plans.append(_adversary_plan(adversary_view(scenario, identity.agents[0], options)))
        else:
            plans.append(_agent_plan(agent_view(scenario, identity.agents[0], options)))
    return plans


def runner_plan(plans: list[dict[str, Any]]) -> dict[str, Any]:
    """The runner's stand-in: latches ``/ftrc/start``, subscribes to every status and ``/ftrc/monitor/v``."""
    from ftrc_core import topics

    statuses = sorted(str(t) for p in plans for t, _role in p['idle'])
    return {'label': 'runner', 'node': 'run_network', 'publish': [], 'latch': [[topics.START_TOPIC, 'start']],
            'idle': [], 'take': [[t, 'status', True, False] for t in (*statuses, topics.MONITOR_V_TOPIC)],
            'rate_hz': 10.0, 'ready_on': [topics.MONITOR_V_TOPIC]}


def _entities(node: Any, plan: dict[str, Any]) -> tuple[list[Any], list[Any], list[Any]]:
    """The plan's publishers, its ``(topic, every, subscription)`` takes, and the publishers kept idle."""
    from ftrc_ros import qos
    from ftrc_ros.topic_types import topic_class

    roles = {role.name: role for role in qos.ROLES}
    publishers = [node.create_publisher(topic_class(t), t, roles[r].rclpy()) for t, r in plan['publish']]
    kept = [node.create_publisher(topic_class(t), t, roles[r].rclpy()) for t, r in plan['idle']]
    takes = [(t, every, node.create_subscription(topic_class(t), t, lambda _m: None, roles[r].rclpy(),
                                                 raw=raw)) for t, r, every, raw in plan['take']]
    for topic, role in plan.get('latch', []):
        header = topic_class(topic)()
        header.stamp.sec, header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        header.frame_id = 'floor'
        kept.append(node.create_publisher(topic_class(topic), topic, roles[role].rclpy()))
        kept[-1].publish(header)
    return publishers, takes, kept


def run_process(plan: dict[str, Any], anchor_ns: int, period_ns: int) -> None:
    """Tick on the grid ``anchor + phase + k period`` (or the monitor's own); take, publish; never return."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from ftrc_core import topics
    from ftrc_core.timing import next_tick_ns

    rclpy.init()
    node = Node(plan['node'], namespace='/' if plan['node'] == 'run_network' else topics.NAMESPACE)
    publishers, takes, _kept = _entities(node, plan)
    msg = Float64()
    counts = [0, 0]  # ticks, late ticks: printed at each SIGUSR1 (the parent's window begins, ends)
    signal.signal(signal.SIGUSR1, lambda _signum, _frame: print(
        json.dumps({'ticks': counts[0], 'late': counts[1]}), flush=True))
    if 'rate_hz' in plan:
        period_ns = round(1e9 / plan['rate_hz'])
    anchor = anchor_ns + round(plan.get('phase', 0.0) * period_ns)
    unheard = set(plan.get('ready_on', [t for t, r, _e, _r in plan['take']
                                        if r != 'start' and not t.endswith('/status')]))
    if not unheard:
        print('ready', flush=True)
    tick = next_tick_ns(time.time_ns(), anchor, period_ns)
    # SIGINT ends the loop at the next tick, never inside a take (pybind11 would turn it into an error).
    stop: list[int] = []
    signal.signal(signal.SIGINT, lambda _signum, _frame: stop.append(1))
    while not stop:
        delay = tick - time.time_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        elif delay < -period_ns // 2:
            counts[1] += 1
        for topic, every, subscription in takes:
            while True:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                if taken is None:
                    break
                if unheard and topic in unheard:
                    unheard.discard(topic)
                    if not unheard:
                        print('ready', flush=True)
                if not every:
                    break
        for index, publisher in enumerate(publishers):
            msg.data = float(index)
            publisher.publish(msg)
        counts[0] += 1
        tick = next_tick_ns(time.time_ns(), tick, period_ns)
    os._exit(0)  # the middleware's teardown is not part of what is measured


def thread_ticks(pid: int) -> dict[str, int] | None:
    """Clock ticks (utime + stime) of a process: ``total``, its main (Python) thread, its other threads.

    ``total`` is the process's own counter (threads that ended included);
    ``python`` is the thread whose id is the pid, ``other`` the sum of the
    live others (Fast DDS's, rclpy's).  None if the process is gone.
    """
    def ticks(path: str) -> int:
        fields = Path(path).read_text().rsplit(')', 1)[1].split()
        return int(fields[11]) + int(fields[12])

    try:
        out = {'total': ticks(f'/proc/{pid}/stat'), 'python': 0, 'other': 0}
        for task in os.listdir(f'/proc/{pid}/task'):
            try:
                out['python' if task == str(pid) else 'other'] += ticks(f'/proc/{pid}/task/{task}/stat')
            except OSError:
                continue  # a thread that ended meanwhile
    except OSError:
        return None
    return out


def cores_between(before: dict[str, dict[str, int] | None], after: dict[str, dict[str, int] | None],
                  wall_s: float) -> dict[str, dict[str, float]]:
    """Cores (1.0 = one core busy) by process label and kind, from two :func:`thread_ticks` samples."""
    hz = os.sysconf('SC_CLK_TCK')
    out = {}
    for label, end in after.items():
        begin = before.get(label)
        if begin is not None and end is not None:
            out[label] = {kind: (end[kind] - begin[kind]) / hz / wall_s for kind in end}
    return out


def by_class(cores: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """:func:`cores_between` summed over each class of process (``agent``, ``adversary``, ``monitor``)."""
    out: dict[str, dict[str, float]] = {}
    for label, kinds in cores.items():
        summed = out.setdefault(label.split()[0], {'processes': 0.0})
        summed['processes'] += 1
        for kind, value in kinds.items():
            summed[kind] = summed.get(kind, 0.0) + value
    return out

if __name__ == '__main__':
    sys.path.insert(0, str(REPO))
    given = json.loads(sys.argv[1])
    run_process(given['plan'], int(given['anchor_ns']), int(given['period_ns']))
