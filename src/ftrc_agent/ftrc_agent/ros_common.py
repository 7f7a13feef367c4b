"""What every FTRC node shares: QoS profiles, parameter declaration, the main loop.

QoS choices (the public contract, see the README):

* control values (``/g``, ``/g/to_<j>``, ``/state``) are published RELIABLE,
  KEEP_LAST 10, VOLATILE, so that a recorder that asks for reliability gets
  every sample; agents subscribe BEST_EFFORT, KEEP_LAST 1: a control loop
  wants the latest value, never a queue of stale ones, and never waits for a
  retransmission;
* ``/ftrc/start`` is RELIABLE + TRANSIENT_LOCAL, depth 1, so a node that
  joins late still learns the common start time;
* status and monitor topics are RELIABLE, KEEP_LAST 10, VOLATILE.

Any ROS 2 subscriber with default QoS (RELIABLE, VOLATILE), such as
``ros2 topic echo``, matches every publisher here.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ftrc_core.timing import TickSchedule, stamp_ns

#: Publishers of control values: reliable so recorders can get every sample.
VALUE_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
#: Control-loop subscriptions: the latest value only.
VALUE_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)
#: The common start time, latched for late joiners.
START_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Status and monitor outputs.
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: The recorder: reliable, deep enough not to lose a burst.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def publisher_qos(topic: str) -> QoSProfile:
    """The QoS the project's own publisher of ``topic`` uses (for replays and tools)."""
    if topic == '/ftrc/start':
        return START_QOS
    if topic.endswith('/status') or topic.startswith('/ftrc/monitor/'):
        return STATUS_QOS
    return VALUE_PUB_QOS


def declare(node: Node, spec: Sequence[tuple[str, Any, str]]) -> dict[str, Any]:
    """Declare ROS parameters ``(name, default, description)`` and return their values."""
    values: dict[str, Any] = {}
    for name, default, description in spec:
        node.declare_parameter(name, default, ParameterDescriptor(description=description))
        values[name] = node.get_parameter(name).value
    return values


def status_json(**fields: object) -> str:
    """Status payload (JSON, one line) with the process id added."""
    return json.dumps({**fields, 'pid': os.getpid()}, separators=(',', ':'))


def make_executor(kind: str = 'events') -> Any:
    """The executor for the control loop.

    ``events`` (default) is rclpy's EventsExecutor: about half the CPU of the
    SingleThreadedExecutor and sub-millisecond dispatch (docs/benchmarks.md);
    ``single`` is the classic one.  The MultiThreadedExecutor is not offered:
    it adds tens of ms per hop.
    """
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


class PacedNode(Protocol):
    """A node that runs its own clock: the paced loop calls ``wake`` at ``next_wakeup_ns``."""

    loop: str

    def next_wakeup_ns(self) -> int: ...

    def wake(self, now: int) -> None: ...


def create_inbox(node: Node) -> Node:
    """A second node in ``node``'s context for subscriptions that are taken from, never spun.

    No parameter services, no rosout: it adds only its subscriptions to the graph.
    """
    import rclpy

    return rclpy.create_node(f'{node.get_name()}_inbox', namespace=node.get_namespace(), context=node.context,
                             start_parameter_services=False, enable_rosout=False)


class PacedNodeParts:
    """What the paced agent, agent host and adversary nodes share (mixed in before ``Node``).

    The class using it sets ``schedule`` (a :class:`ftrc_core.timing.TickSchedule`),
    ``inbox`` (itself, or a node from :func:`create_inbox`), ``start_sub`` and ``run_id``.
    """

    schedule: TickSchedule
    inbox: Any
    start_sub: Any
    run_id: str

    def next_wakeup_ns(self) -> int:
        """When the paced loop must call ``wake`` next [ns, system clock]."""
        return self.schedule.next_tick_ns

    def close(self) -> None:
        """Destroy the inbox node, if there is one."""
        if self.inbox is not self:
            self.inbox.destroy_node()

    def _on_start(self, msg: Any) -> None:
        """The common start time (``/ftrc/start``): adopt it once, and move onto its grid."""
        start = stamp_ns(msg.stamp)
        if self.schedule.start(start, now_ns=time.time_ns()):
            self.run_id = msg.frame_id
            self.get_logger().info(  # type: ignore[attr-defined]
                f'start time {start} ns ({(start - time.time_ns()) / 1e9:+.3f} s from now)')

    def _take_start(self) -> None:
        """Paced loop: take the start time from the middleware until the last step."""
        if not self.schedule.finished:
            taken = take(self.start_sub)
            if taken is not None:
                self._on_start(taken[0])


#: The paced loop serves the executor (parameter services, callbacks) this often [ns].
SERVICE_PERIOD_NS = 100_000_000


def take(subscription: Any) -> tuple[Any, dict[str, int]] | None:
    """The oldest unread sample of ``subscription`` and its DDS message info, or None.

    With ``KEEP_LAST 1`` that is the newest sample; no executor or callback is involved.
    """
    with subscription.handle:
        return subscription.handle.take_message(subscription.msg_type, subscription.raw)


def take_latest(subscription: Any) -> tuple[float, int, int] | None:
    """``(value, source_ns, received_ns)`` of a Float64 subscription's newest unread sample.

    ``source_ns`` is the publisher's DDS source timestamp and ``received_ns`` the
    reception time, both on the system clock: their difference is the one-hop latency.
    """
    taken = take(subscription)
    if taken is None:
        return None
    msg, info = taken
    received = info.get('received_timestamp') or time.time_ns()
    return msg.data, info.get('source_timestamp') or received, received


def spin_paced(nodes: Sequence[PacedNode], executor: Any, context: Any) -> None:
    """Sleep to each node's next tick and wake it; serve the executor at 10 Hz in between.

    No timer, no wake-up of the executor per tick: an EventsExecutor ``spin_once``
    costs about 85 us even when nothing is pending (docs/benchmarks.md), which is
    1.7 % of a core at 200 Hz for nothing.
    """
    next_service = 0
    while context.ok():
        now = time.time_ns()
        if now >= next_service:
            executor.spin_once(timeout_sec=0)
            next_service = now + SERVICE_PERIOD_NS
            now = time.time_ns()
        due = min(node.next_wakeup_ns() for node in nodes)
        delay = min(due, next_service) - now
        if delay > 0:
            time.sleep(delay / 1e9)
            now = time.time_ns()
        for node in nodes:
            if node.next_wakeup_ns() <= now and context.ok():
                node.wake(now)


def spin_nodes(make_nodes: Callable[[], Sequence[Node]], args: Sequence[str] | None) -> int:
    """``main()`` body in the demo_nodes_py shape, for one or several nodes in one process.

    When every node has ``loop == 'paced'``, :func:`spin_paced` drives them;
    otherwise the executor (``$FTRC_EXECUTOR``, see :func:`make_executor`) does.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    nodes: Sequence[Node] = []
    try:
        nodes = make_nodes()
        executor = make_executor(os.environ.get('FTRC_EXECUTOR', 'events'))
        for node in nodes:
            executor.add_node(node)
        # EventsExecutor.spin() of the Jazzy wheels (rclpy 7.1.x) busy-loops at 100% CPU and
        # dispatches nothing; spin_once() works (tests/test_ros_nodes.py checks the rate).
        context = rclpy.get_default_context()
        if nodes and all(getattr(node, 'loop', None) == 'paced' for node in nodes):
            spin_paced(nodes, executor, context)  # type: ignore[arg-type]
        while context.ok():
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # Publishing races a shutdown by signal: that is an ordinary end, anything else is not.
        if rclpy.get_default_context().ok():
            raise
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
