"""The paced loop: a node that runs its own clock and takes its inputs from the middleware.

A paced node sleeps until its next tick (:mod:`ftrc_core.timing`), takes the
newest sample of each input straight from DDS (:func:`take_latest`), and
serves its executor (parameter services) at 10 Hz in between
(:func:`spin_paced`).  Its subscriptions live on an inbox node
(:func:`create_inbox`) that no executor spins, so that the executor, which
serves the parameter services, never dispatches them.

The inbox appears in the ROS graph once, under its own hidden name
``_<node>_inbox`` (``ros2 node list`` hides names starting with ``_``): it
ignores the process-wide arguments, so a ``-r __node:=agent_3`` that renames
its owner does not rename it too, and it resolves its topics through its
owner, so the owner's topic remappings still apply to its subscriptions.

At each service the loop asks every node whether it must end
(:class:`ftrc_ros.node.Lifetime`: the scenario's end plus a grace, or the
parent process gone) and returns if one must.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol, cast, runtime_checkable

from rclpy.context import Context
from rclpy.node import Node
from rclpy.subscription import Subscription

from ftrc_core.timing import TickSchedule, stamp_ns

if TYPE_CHECKING:
    from .node import Lifetime

#: The paced loop serves the executor (parameter services, callbacks) this often [ns].
SERVICE_PERIOD_NS = 100_000_000


@runtime_checkable
class EndingNode(Protocol):
    """A node that knows when it must end (:class:`ftrc_ros.node.Lifetime`)."""

    def end_reason(self, now: int) -> str | None:
        """Why the node must end at ``now`` [ns, system clock], or None to go on."""
        ...


@runtime_checkable
class PacedNode(EndingNode, Protocol):
    """A node that runs its own clock: the paced loop calls ``wake`` at ``next_wakeup_ns``."""

    loop: str

    def next_wakeup_ns(self) -> int:
        """When ``wake`` is due next [ns, system clock]."""
        ...

    def wake(self, now: int) -> None:
        """Do the work of every tick due at ``now`` [ns, system clock]."""
        ...


class Executor(Protocol):
    """What :func:`spin_paced` needs of an rclpy executor."""

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Serve at most one ready entity, waiting at most ``timeout_sec`` [s]."""
        ...


class InboxNode(Node):
    """The hidden node holding an owner's taken-from subscriptions (see the module docstring).

    No parameter services, no rosout, no process-wide arguments: it adds only
    its subscriptions to the graph.
    """

    def __init__(self, owner: Node) -> None:
        self._ftrc_owner = owner  # set first: Node.__init__ may already create entities
        super().__init__(f'_{owner.get_name()}_inbox', namespace=owner.get_namespace(), context=owner.context,
                         use_global_arguments=False, start_parameter_services=False, enable_rosout=False)

    def create_subscription(self, msg_type: Any, topic: str, callback: Any, qos_profile: Any,
                            **kwargs: Any) -> Subscription:
        """``Node.create_subscription`` on the owner's resolved (expanded and remapped) topic name."""
        return super().create_subscription(msg_type, self._ftrc_owner.resolve_topic_name(topic), callback,
                                           qos_profile, **kwargs)


def create_inbox(node: Node) -> InboxNode:
    """A second node in ``node``'s context, ``_<name>_inbox``, for subscriptions taken from, never spun."""
    return InboxNode(node)


def take(subscription: Subscription) -> tuple[Any, dict[str, int]] | None:
    """The oldest unread sample of ``subscription`` and its DDS message info, or None.

    With ``KEEP_LAST 1`` that is the newest sample; no executor or callback is
    involved.  rclpy (7.1, Jazzy) has no public ``take``: this is what its
    executor does in ``Executor._take_subscription``, through the public
    ``Subscription.handle`` (the ``_rclpy.Subscription`` binding, held with
    ``with`` so it cannot be destroyed meanwhile) and its ``take_message``
    (``rcl_take``, returning the message and the ``rmw_message_info_t`` as a
    dict).  ``subscription.raw`` is honoured: raw subscriptions give CDR bytes.
    """
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    return cast('tuple[Any, dict[str, int]] | None', taken)


def take_latest(subscription: Subscription) -> tuple[float, int, int] | None:
    """``(value, source_ns, received_ns)`` of a Float64 subscription's newest unread sample, or None.

    ``source_ns`` is the publisher's DDS source timestamp and ``received_ns``
    the reception time (``source_timestamp`` and ``received_timestamp`` of the
    message info :func:`take` returns), both on the system clock [ns]: their
    difference is the one-hop latency.  A middleware that fills neither gets
    the time of the take for both.
    """
    # take()'s body, inlined: this runs for every in-edge at every tick, the hottest Python of a node.
    handle = subscription.handle
    with handle:
        taken = handle.take_message(subscription.msg_type, subscription.raw)
    if taken is None:
        return None
    msg, info = taken
    received = info.get('received_timestamp') or time.time_ns()
    return float(msg.data), info.get('source_timestamp') or received, received


def spin_paced(nodes: Sequence[PacedNode], executor: Executor, context: Context) -> str | None:
    """Sleep to each node's next tick and wake it; serve the executor every :data:`SERVICE_PERIOD_NS`.

    No timer and no executor wake-up per tick: the loop serves the executor
    every :data:`SERVICE_PERIOD_NS` only, since even an idle ``spin_once``
    costs CPU (docs/benchmarks.md).  At each service every node is asked
    whether it must end (:meth:`EndingNode.end_reason`).

    Returns
    -------
    str or None
        Why a node must end, or None when ``context`` was shut down.
    """
    next_service = 0
    single = len(nodes) == 1  # a node per process: no generator per tick
    while context.ok():
        now = time.time_ns()
        if now >= next_service:
            executor.spin_once(timeout_sec=0)
            next_service = now + SERVICE_PERIOD_NS
            for node in nodes:
                reason = node.end_reason(now)
                if reason is not None:
                    return reason
            now = time.time_ns()
        due = nodes[0].next_wakeup_ns() if single else min(node.next_wakeup_ns() for node in nodes)
        delay = min(due, next_service) - now
        if delay > 0:
            time.sleep(delay / 1e9)
            now = time.time_ns()
        for node in nodes:
            if node.next_wakeup_ns() <= now and context.ok():
                node.wake(now)
    return None


class PacedNodeParts:
    """What the agent, agent host and adversary nodes share (mixed in before ``Node``).

    The class using it sets ``schedule`` (a :class:`ftrc_core.timing.TickSchedule`),
    ``inbox`` (itself, or a node from :func:`create_inbox`), ``start_sub``
    (its ``/ftrc/start`` subscription), ``lifetime`` (a
    :class:`ftrc_ros.node.Lifetime`) and ``run_id``.
    """

    schedule: TickSchedule
    inbox: Node
    start_sub: Subscription
    lifetime: Lifetime
    run_id: str

    def next_wakeup_ns(self) -> int:
        """When the paced loop must call ``wake`` next [ns, system clock]."""
        return self.schedule.next_tick_ns

    def end_reason(self, now: int) -> str | None:
        """Why the node must end now (its lifetime), or None."""
        return self.lifetime.end_reason(now)

    def close(self) -> None:
        """Destroy the inbox node, if there is one (``spin_nodes`` calls it before ``destroy_node``)."""
        if isinstance(self.inbox, InboxNode):
            self.inbox.destroy_node()

    def adopt_start(self, start_ns: int, run_id: str) -> bool:
        """Adopt the common start time [ns since the epoch] and move onto its grid; False if already known."""
        if not self.schedule.start(start_ns, now_ns=time.time_ns()):
            return False
        self.run_id = run_id
        self.lifetime.started(start_ns)
        cast(Node, self).get_logger().info(
            f'start time {start_ns} ns ({(start_ns - time.time_ns()) / 1e9:+.3f} s from now)')
        return True

    def _on_start(self, msg: Any) -> None:
        """``/ftrc/start`` (a ``std_msgs/Header``: stamp and run id)."""
        self.adopt_start(stamp_ns(msg.stamp), str(msg.frame_id))

    def _take_start(self) -> None:
        """Paced loop: take the start time from the middleware until the last step."""
        if not self.schedule.finished:
            taken = take(self.start_sub)
            if taken is not None:
                self._on_start(taken[0])
