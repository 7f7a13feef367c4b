"""The monitor: wires the live observer, the graph audit and the recorder to the ROS graph.

Its view (:func:`ftrc_core.views.monitor_view`) says what to watch.  At each
of its ticks (the control rate, at most 100 Hz) it takes every sample that
arrived from its hidden inbox and gives

* each normal agent's newest ``/state`` to :class:`ftrc_core.observer.Observer`,
  whose sample it publishes on ``/ftrc/monitor/{v,max,min}``; in a run of
  agent hosts without a bag, each host's newest ``/states`` array instead
  (one take per host, not per agent), unpacked into the same per-agent
  samples (:func:`ftrc_core.observer.unpack_states`);
* every message, as received, to :class:`ftrc_monitor.recorder.Recorder`
  (the rosbag2 bag; ``/ftrc/start`` goes to disk at once);
* every 0.5 s, the publishers of the ROS graph (node by node, and topic by
  topic for at most :data:`AUDIT_BUDGET_NS` a tick) to
  :class:`ftrc_core.audit.GraphAudit` (intruders), and a status on
  ``/ftrc/monitor/status``.

At start + ``duration_s`` it writes the observer's three-state verdict
(:meth:`ftrc_core.analysis.Verdict.as_dict`) to ``summary_path`` and to its
status, and closes the bag.

Run by hand::

    python -m ftrc_monitor.monitor_node --ros-args -r __node:=monitor --params-file monitor.yaml
"""

from __future__ import annotations

import json
import os
import struct
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.serialization import deserialize_message, serialize_message

from ftrc_core import topics
from ftrc_core.audit import Endpoint, GraphAudit
from ftrc_core.observer import Observer, Sample, unpack_states
from ftrc_core.run_options import Role, RunOptionError, RunOptions
from ftrc_core.scenario import Scenario
from ftrc_core.timing import next_tick_ns, stamp_ns
from ftrc_core.views import MonitorView, monitor_view, network_nodes, node_name
from ftrc_ros.errors import RecorderError
from ftrc_ros.node import Lifetime, StatusPublisher, spin_nodes
from ftrc_ros.paced import create_inbox, take
from ftrc_ros.qos import RECORD, START, STATUS, VALUE_SUBSCRIBER
from ftrc_ros.scenario_node import DEFAULT_NAMES, configure
from ftrc_ros.topic_types import message_class, message_type, topic_class

from .recorder import Recorder

#: Status messages (and the graph audit) this often [ns].
STATUS_PERIOD_NS = 500_000_000
#: Topics a status lists as not heard yet, at most.
MISSING_SHOWN = 20
#: The graph audit's time per tick at most [ns]: asking the graph for one topic's publishers costs time
#: in proportion to all the publishers of the domain, so with thousands of topics a whole audit takes
#: seconds; done in slices it leaves the ticks on time and sweeps the graph in several of them.
AUDIT_BUDGET_NS = 2_000_000


def decode_float64(data: bytes) -> float:
    """The value of a CDR-serialized std_msgs/Float64 (4-byte encapsulation header, then a double)."""
    return float(struct.unpack_from('<d' if data[1] == 1 else '>d', data, 4)[0])


def _recorder(view: MonitorView) -> Recorder | None:
    if view.bag_path is None:
        return None
    recorded = [(topic, message_type(topic)) for topic in (*view.record_topics, *view.publishes)]
    try:
        return Recorder(path=view.bag_path, storage=view.bag_storage, topics=recorded,
                        scenario_yaml=view.scenario_yaml)
    except RecorderError as err:
        raise RunOptionError(f'parameter bag_path: {err}') from None


def host_groups(scenario: Scenario, options: RunOptions) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The run's agent hosts: (node name, hosted agents) of each, in id order; none without hosts."""
    return tuple((node_name(node), node.agents) for node in network_nodes(scenario, options)
                 if node.role is Role.HOST)


class HostStates:
    """One host's ``/states`` subscription and where its agents go in the observer's columns."""

    def __init__(self, topic: str, agents: tuple[int, ...], column: dict[str, int],
                 subscription: Any) -> None:
        self.topic, self.subscription = topic, subscription
        self.ids = np.array(agents, dtype=np.int64)
        self.columns = np.array([column[topics.state_topic(a)] for a in agents], dtype=np.int64)
        self.rejected = 0

    def hear(self, observer: Observer, data: Any, heard_ns: int) -> bool:
        """Give ``observer`` the array's states; False (nothing heard) if its ids are not this host's."""
        try:
            ids, states = unpack_states(np.frombuffer(data, dtype=np.float64))
        except ValueError:
            ids, states = np.empty(0, dtype=np.int64), np.empty(0)
        if not np.array_equal(ids, self.ids):
            self.rejected += 1
            return False
        observer.hear_many(self.columns, states, heard_ns)
        return True


class MonitorNode(Node):
    """V over the normal agents, Definition 6 watched live, the bag and the intruder check.

    Parameters
    ----------
    getppid
        The parent's pid (``os.getppid``; injected in tests).
    **node_options
        Passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    """

    loop = 'paced'

    def __init__(self, *, getppid: Callable[[], int] = os.getppid, **node_options: Any) -> None:
        super().__init__(DEFAULT_NAMES[Role.MONITOR], namespace=topics.NAMESPACE, **node_options)
        setup = configure(self, Role.MONITOR)
        self.view = view = monitor_view(setup.scenario, setup.options)
        self.executor_kind = setup.options.executor.value
        self.summary_path = setup.options.summary_path
        self.observer = Observer.from_view(view, stale_after_s=setup.options.stale_after_s)
        self.recorder = _recorder(view)
        self.lifetime = Lifetime.of(view.duration_s, setup.options.end_grace_s, getppid)
        self.inbox = create_inbox(self)
        hosts = host_groups(setup.scenario, setup.options)
        self.audit = GraphAudit({**view.expected_publishers,
                                 **{topics.host_states_topic(name): (name,) for name, _ in hosts}})
        self.audit_queue: list[str] = []
        self.next_audit_ns = self.sweep_began_ns = 0
        self.audit_sweep_s: float | None = None
        self._subscribe(view, hosts if self.recorder is None else ())
        self.heard_topics: set[str] = set()
        self.float64, self.string = message_class(topics.FLOAT64), message_class(topics.STRING)
        self.sample_pubs = [(topic, self.create_publisher(self.float64, topic, STATUS.rclpy())) for topic in
                            (topics.MONITOR_V_TOPIC, topics.MONITOR_MAX_TOPIC, topics.MONITOR_MIN_TOPIC)]
        self.status = StatusPublisher(self, topics.MONITOR_STATUS_TOPIC)
        self.run_id = ''
        self.finished = False
        self.verdict: dict[str, object] | None = None
        self.period_ns = round(1e9 / view.sample_rate_hz)
        self.next_tick_ns = next_tick_ns(time.time_ns(), 0, self.period_ns)
        self.next_status_ns = 0

    def _subscribe(self, view: MonitorView, hosts: tuple[tuple[str, tuple[int, ...]], ...]) -> None:
        """With a bag: every topic of the run, every sample.  Without: the newest state of each normal
        agent, from its host's ``/states`` when it has one (``hosts``), else from its ``/state``."""
        column = {topic: k for k, topic in enumerate(view.state_topics)}
        hosted = {topics.state_topic(a) for _, agents in hosts for a in agents}
        watched = (view.record_topics if self.recorder is not None
                   else (*(t for t in view.state_topics if t not in hosted), topics.START_TOPIC))
        qos = RECORD if self.recorder is not None else VALUE_SUBSCRIBER
        self.subs = [(topic, column.get(topic), self.inbox.create_subscription(
            topic_class(topic), topic, _ignore, (START if topic == topics.START_TOPIC else qos).rclpy(),
            raw=True))
            for topic in watched]
        self.host_states = [HostStates(topic, agents, column, self.inbox.create_subscription(
            topic_class(topic), topic, _ignore, VALUE_SUBSCRIBER.rclpy()))
            for topic, agents in ((topics.host_states_topic(name), agents) for name, agents in hosts)]

    def next_wakeup_ns(self) -> int:
        """When the paced loop must call :meth:`wake` next [ns, system clock]."""
        return self.next_tick_ns

    def end_reason(self, now: int) -> str | None:
        """Why the monitor must end now (its lifetime), or None."""
        return self.lifetime.end_reason(now)

    def wake(self, now: int) -> None:
        """One tick at ``now`` [ns]: take, sample, record; the verdict at the end; the status when due."""
        self.next_tick_ns = next_tick_ns(now, self.next_tick_ns, self.period_ns)
        self._take(now)
        sample = self.observer.sample(now)
        if sample is not None:
            self._publish_sample(now, sample)
        if not self.finished and self.observer.ended(now):
            self.finish(now)
        if self.recorder is not None:
            self.recorder.service(now)
        if not self.finished and (self.audit_queue or now >= self.next_audit_ns):
            self._audit(now)
        if now >= self.next_status_ns:
            self.next_status_ns = now + STATUS_PERIOD_NS
            self.publish_status(now)

    def _take(self, now: int) -> None:
        recorder = self.recorder if self.recorder is not None and self.recorder.recording else None
        for topic, column, subscription in self.subs:
            while (taken := take(subscription)) is not None:
                data, info = taken
                stamp = info.get('received_timestamp') or now
                self.heard_topics.add(topic)
                if recorder is not None:
                    recorder.write(topic, stamp, data)
                if topic == topics.START_TOPIC:
                    self._on_start(data)
                elif column is not None:
                    self.observer.hear(column, decode_float64(data), stamp)
                if recorder is None:
                    break  # KEEP_LAST 1: the newest sample only
        for host in self.host_states:
            if (taken := take(host.subscription)) is not None:
                msg, info = taken
                if host.hear(self.observer, msg.data, info.get('received_timestamp') or now):
                    self.heard_topics.add(host.topic)

    def _on_start(self, data: bytes) -> None:
        header = deserialize_message(data, message_class(topics.HEADER))
        start = stamp_ns(header.stamp)
        if self.observer.start(start):
            self.run_id = str(header.frame_id)
            self.lifetime.started(start)
            ahead_s = (start - time.time_ns()) / 1e9
            self.get_logger().info(f'start time {start} ns ({ahead_s:+.3f} s from now)')

    def _publish_sample(self, now: int, sample: Sample) -> None:
        for (topic, publisher), value in zip(self.sample_pubs, (sample.v, sample.high, sample.low),
                                             strict=True):
            msg = self.float64(data=value)
            publisher.publish(msg)
            self._record(topic, now, msg)

    def _record(self, topic: str, now: int, msg: Any) -> None:
        if self.recorder is not None and self.recorder.recording:
            self.recorder.write(topic, now, serialize_message(msg))

    def _audit(self, now: int) -> None:
        """Every :data:`STATUS_PERIOD_NS` the publishers of every node (a query per node: cheap); then
        each topic's publishers (a query per topic), for :data:`AUDIT_BUDGET_NS` a tick at most.

        The listing by node finds a foreign node (``ros2 topic pub``, a replay) or two nodes of one
        name (another run) within a period however large the graph; the sweep by topic, which sees
        each DDS endpoint, also finds a writer without a ROS node and is done in as many ticks as its
        queries need (``audit_sweep_s``); a new sweep begins a period after the previous one began.
        """
        if now >= self.next_audit_ns:
            self.next_audit_ns = now + STATUS_PERIOD_NS
            self._report_intruders(self._node_snapshot(), now)
            if not self.audit_queue:
                names = [name for name, _types in self.get_topic_names_and_types()]
                self.audit_queue = self.audit.topics_to_check(names)[::-1]
                self.sweep_began_ns = now
        if not self.audit_queue:
            return
        deadline = time.perf_counter_ns() + AUDIT_BUDGET_NS
        snapshot: list[Endpoint] = []
        checked = 0
        while self.audit_queue and (not checked or time.perf_counter_ns() < deadline):
            topic = self.audit_queue.pop()
            checked += 1
            snapshot.extend(Endpoint(topic, info.node_name, info.node_namespace, bytes(info.endpoint_gid))
                            for info in self.get_publishers_info_by_topic(topic))
        if not self.audit_queue:
            self.audit_sweep_s = (now - self.sweep_began_ns) / 1e9
        self._report_intruders(snapshot, now)

    def _node_snapshot(self) -> list[Endpoint]:
        """The run-namespace topics each node of the graph publishes on, one pseudo-endpoint per node.

        The graph has no endpoint ids by node: each node listing stands for one endpoint (``gid`` its
        name and its rank among the nodes of that name), so two nodes of one name are two publishers.
        """
        endpoints: list[Endpoint] = []
        ranks: dict[tuple[str, str], int] = {}
        for name, namespace in self.get_node_names_and_namespaces():
            rank = ranks[(name, namespace)] = ranks.get((name, namespace), -1) + 1
            try:
                published = self.get_publisher_names_and_types_by_node(name, namespace)
            except NodeNameNonExistentError:
                continue  # it left the graph since the listing
            gid = f'node {namespace}/{name} #{rank}'.encode()
            endpoints.extend(Endpoint(topic, name, namespace, gid) for topic, _types in published
                             if topic.startswith(topics.NAMESPACE + '/'))
        return endpoints

    def _report_intruders(self, snapshot: list[Endpoint], now: int) -> None:
        for intruder in self.audit.check(snapshot, now_ns=now, start_ns=self.observer.start_ns):
            allowed = self.audit.expected.get(intruder.topic, ())
            self.get_logger().warning(f'intruder: {intruder.node} publishes on {intruder.topic}, which the '
                                      f'scenario gives to {list(allowed) or "nobody"}')

    def finish(self, now: int) -> None:
        """The verdict (summary file and status), then the bag closed."""
        self.finished = True
        observer = self.observer
        verdict: dict[str, object] = {
            **observer.verdict().as_dict(), 'samples': observer.samples, 'm0_scenario': observer.m0,
            'M0_scenario': observer.M0, 'silent_at_end': list(observer.silent(now)),
            'intruders': [i.as_dict() for i in self.audit.intruders],
            'bag': None if self.recorder is None else str(self.recorder.path), **self._sources()}
        if not observer.samples:
            verdict['error'] = 'no state of any normal agent was received after the start'
        self.verdict = verdict
        if self.context.ok():
            self.publish_status(now)
        if self.recorder is not None:
            self.recorder.close()
            if self.recorder.error is not None:
                verdict['bag_error'] = self.recorder.error
        if self.summary_path is not None:
            partial = self.summary_path.with_name(self.summary_path.name + '.partial')
            partial.write_text(json.dumps(verdict, indent=2), encoding='utf-8')
            partial.replace(self.summary_path)  # whole or absent: the runner reads it once it exists
        self.get_logger().info(f'finished: {json.dumps(verdict)}')

    def publish_status(self, now: int) -> None:
        """V, t, the live checks, readiness, silence, intruders, the bag; the verdict once finished."""
        watched = {topic for topic, _, _ in self.subs} | {host.topic for host in self.host_states}
        missing = sorted(watched - self.heard_topics - {topics.START_TOPIC})
        latest = self.observer.latest
        recorder = self.recorder
        line = self.status.publish(
            role='monitor', run=self.run_id, ready=not missing, missing=missing[:MISSING_SHOWN],
            missing_count=len(missing), silent=list(self.observer.silent(now)), finished=self.finished,
            v=None if latest is None else latest.v, t=None if latest is None else latest.t_s,
            consensus_since=self.observer.consensus_since_s,
            largest_violation=self.observer.largest_excursion,
            intruders=[i.as_dict() for i in self.audit.intruders],
            recorded=0 if recorder is None else recorder.messages, verdict=self.verdict, **self._sources(),
            error=None if recorder is None else recorder.error)
        self._record(topics.MONITOR_STATUS_TOPIC, now, self.string(data=line))

    def _sources(self) -> dict[str, object]:
        """Where the states came from: ``observed_from`` (the topics taken: ``host_states``, one
        ``/states`` array per host, or ``agent_states``, a ``/state`` per agent), how many
        ``/states`` arrays were refused for ids that are not their host's, and how long the last
        whole sweep of the graph audit took (``audit_sweep_s``, None before the first) [s]."""
        return {'observed_from': 'host_states' if self.host_states else 'agent_states',
                'states_rejected': sum(host.rejected for host in self.host_states),
                'audit_sweep_s': self.audit_sweep_s}

    def close(self) -> None:
        """An interrupted monitor still judges what it saw; then the bag is closed and the inbox destroyed."""
        if not self.finished and self.observer.start_ns is not None:
            self.finish(time.time_ns())
        if self.recorder is not None:
            self.recorder.close()
        self.inbox.destroy_node()


def _ignore(_msg: object) -> None:
    """Subscriptions taken from never call back."""


def main(args: list[str] | None = None) -> int:
    """Entry point: ``python -m ftrc_monitor.monitor_node --ros-args ...``."""
    return spin_nodes(lambda: [MonitorNode()], sys.argv if args is None else args)


if __name__ == '__main__':
    raise SystemExit(main())
