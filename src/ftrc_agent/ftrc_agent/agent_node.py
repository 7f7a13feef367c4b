"""The FTRC-P normal agent: one rclpy node, thin around ``ftrc_core``.

Parameters in, core call, message out.  Callbacks only store the latest value
of an in-edge and when it came; every tick of the control timer drops stale
values, calls :func:`ftrc_core.protocol.control_input` (Algorithm 1 and
eq. (3)), integrates ``x_i`` by forward Euler and publishes ``g(x_i)`` on
``/ftrc/agent_<i>/g`` and ``x_i`` on ``/ftrc/agent_<i>/state``.

Before the common start time (``/ftrc/start``) the agent holds its initial
state and publishes it, so that its out-neighbours can report discovery.

Run by hand::

    python -m ftrc_agent.agent_node --ros-args --params-file agent_3.yaml
    python -m ftrc_agent.agent_node --ros-args -r __node:=agent_3 -p agent_id:=3 \\
        -p in_topics:="['/ftrc/agent_2/g']" -p initial_state:=10.0
"""

from __future__ import annotations

import math
import sys
import time
from functools import partial

import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64, Header, String

from ftrc_core import topics
from ftrc_core.gfunctions import PAPER_COEFFICIENTS, make_g
from ftrc_core.protocol import Protocol, control_input

from .ros_common import START_QOS, STATUS_QOS, VALUE_PUB_QOS, VALUE_SUB_QOS, declare, spin_nodes, status_json

PARAMETERS = (
    ('agent_id', 1, 'this agent\'s id i (1-based, as in the paper)'),
    ('in_topics', [''], 'topic of each in-edge (Float64 g values); the agent does not know who is adversarial'),
    ('f', 2, 'F of the F-local model: how many extreme values Algorithm 1 may trim on each side'),
    ('alpha', 10.0, 'gain alpha of eq. (3) [state units / s]'),
    ('g_coefficients', list(PAPER_COEFFICIENTS), 'g as polynomial coefficients c0, c1, ... (odd, non-negative)'),
    ('protocol', 'ftrc', 'update law: ftrc (eq. 3), arcp (trimmed linear) or linear (no trimming)'),
    ('rate_hz', 100.0, 'control rate [Hz]'),
    ('duration_s', 10.0, 'integrate for this long after the start time, then hold [s]'),
    ('initial_state', 0.0, 'x_i(0)'),
    ('stale_after_s', 0.5, 'an in-edge not heard for this long counts as silent [s]'),
    ('read_mode', 'tick', 'tick: take the latest value of each in-edge at the control tick (no Python per '
     'message, a flood cannot starve the loop); callback: a callback per message'),
    ('max_catch_up_steps', 1, 'most Euler steps taken in one tick after missed periods (1: a stalled agent '
     'slows down instead of applying its stale input for the whole stall)'),
)


class AgentNode(Node):
    """A normal agent applying FTRC-P (Algorithm 1) to the values of its in-edges."""

    def __init__(self, node_name: str = 'agent', *, namespace: str = topics.NAMESPACE) -> None:
        super().__init__(node_name, namespace=namespace)
        p = declare(self, PARAMETERS)
        self.agent_id = int(p['agent_id'])
        self.in_topics = [t for t in p['in_topics'] if t]
        self.f = int(p['f'])
        self.alpha = float(p['alpha'])
        self.protocol = Protocol(p['protocol'])
        self.g = make_g({'polynomial': list(p['g_coefficients'])})
        self.dt_s = 1.0 / float(p['rate_hz'])
        self.dt_ns = int(round(1e9 * self.dt_s))
        self.total_steps = int(round(float(p['duration_s']) / self.dt_s))
        self.stale_ns = int(1e9 * float(p['stale_after_s']))
        self.max_catch_up = max(1, int(p['max_catch_up_steps']))
        self.x = float(p['initial_state'])
        self.u = 0.0

        self.latest = [math.nan] * len(self.in_topics)
        self.heard_ns = [0] * len(self.in_topics)
        self.start_ns: int | None = None
        self.anchor_ns: int | None = None
        self.last_step = 0
        self.updates = 0
        self.missed_periods = 0
        self.dropped_non_finite = 0
        self.stale_values = 0
        self.finished = False
        self.run_id = ''

        self.g_pub = self.create_publisher(Float64, topics.g_topic(self.agent_id), VALUE_PUB_QOS)
        self.state_pub = self.create_publisher(Float64, topics.state_topic(self.agent_id), VALUE_PUB_QOS)
        self.status_pub = self.create_publisher(String, topics.status_topic(self.agent_id), STATUS_QOS)
        self.read_mode = str(p['read_mode'])
        if self.read_mode not in ('tick', 'callback'):
            raise ValueError(f"agent {self.agent_id}: read_mode must be 'tick' or 'callback', got {self.read_mode!r}")
        # In tick mode the in-edge subscriptions live on an inbox node that no executor spins:
        # DDS keeps the latest sample of each (KEEP_LAST 1) and the tick takes it, so the
        # messages in between cost no Python at all.
        self.inbox = (rclpy.create_node(f'{node_name}_inbox', namespace=namespace, context=self.context)
                      if self.read_mode == 'tick' else self)
        self.subscriptions_by_slot = [
            self.inbox.create_subscription(Float64, topic, partial(self._on_value, slot), VALUE_SUB_QOS)
            for slot, topic in enumerate(self.in_topics)
        ]
        self.start_sub = self.create_subscription(Header, topics.START_TOPIC, self._on_start, START_QOS)
        self.g_msg = Float64()
        self.state_msg = Float64()
        self.timer = self.create_timer(self.dt_s, self._on_tick)
        self.status_timer = self.create_timer(0.5, self._publish_status)

    # Callbacks: store, nothing else.
    def _on_value(self, slot: int, msg: Float64) -> None:
        self.latest[slot] = msg.data
        self.heard_ns[slot] = time.time_ns()

    def _on_start(self, msg: Header) -> None:
        start = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
        if self.start_ns != start:
            self.start_ns = start
            self.run_id = msg.frame_id
            self.get_logger().info(f'start time {start} ns ({(start - time.time_ns()) / 1e9:+.3f} s from now)')

    def _take_latest(self) -> None:
        """Tick mode: the newest sample of each in-edge, straight from the middleware."""
        for slot, subscription in enumerate(self.subscriptions_by_slot):
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if taken is not None:
                self.latest[slot] = taken[0].data
                self.heard_ns[slot] = taken[1].get('received_timestamp') or time.time_ns()

    def close(self) -> None:
        """Destroy the inbox node (tick mode)."""
        if self.inbox is not self:
            self.inbox.destroy_node()

    def _on_tick(self) -> None:
        if self.inbox is not self:
            self._take_latest()
        now = time.time_ns()
        if self.start_ns is not None and now >= self.start_ns and not self.finished:
            if self.anchor_ns is None:
                # Step k is due at anchor + k dt: the timer's own phase, so timer jitter below
                # dt/2 never looks like a missed period.
                self.anchor_ns = now
            step = min((now - self.anchor_ns + self.dt_ns // 2) // self.dt_ns, self.total_steps)
            steps = step - self.last_step
            if steps > 0:
                # Forward Euler with the input computed at the last update.  Periods missed
                # because the process was starved are counted, and integrated only up to
                # max_catch_up_steps: applying a stale input for a whole stall would throw the
                # agent alpha * stall in a direction chosen on old data.
                self.x += self.u * self.dt_s * min(steps, self.max_catch_up)
                self.missed_periods += steps - 1
                self.last_step = step
            if step >= self.total_steps:
                self.finished = True
                self._publish_status()
            else:
                self.u = self._control_input(now)
                self.updates += 1
        self._publish(self.x)

    def _control_input(self, now: int) -> float:
        received = [value if now - heard <= self.stale_ns else math.nan
                    for value, heard in zip(self.latest, self.heard_ns, strict=True)]
        self.stale_values += sum(1 for heard in self.heard_ns if now - heard > self.stale_ns)
        if self.protocol is Protocol.FTRC:
            own_value = float(self.g(self.x))
        else:
            own_value = self.x
        u, result = control_input(self.protocol, own_value=own_value, received=received, f=self.f,
                                  alpha=self.alpha)
        self.dropped_non_finite += result.dropped_non_finite
        return u

    def _publish(self, x: float) -> None:
        self.g_msg.data = float(self.g(x)) if self.protocol is Protocol.FTRC else x
        self.state_msg.data = x
        self.g_pub.publish(self.g_msg)
        self.state_pub.publish(self.state_msg)

    def _publish_status(self) -> None:
        now = time.time_ns()
        missing = [t for t, heard in zip(self.in_topics, self.heard_ns, strict=True) if heard == 0]
        elapsed_s = 0.0
        if self.start_ns is not None and now > self.start_ns:
            elapsed_s = min(now - self.start_ns, self.total_steps * self.dt_ns) / 1e9
        periods = max(self.last_step, 1)
        self.status_pub.publish(String(data=status_json(
            role='agent', agent=self.agent_id, run=self.run_id, ready=not missing, missing=missing,
            started=self.start_ns is not None and now >= self.start_ns, finished=self.finished,
            x=self.x, updates=self.updates, elapsed_s=elapsed_s,
            achieved_rate_hz=self.updates / elapsed_s if elapsed_s > 0 else 0.0,
            late_tick_fraction=self.missed_periods / periods if self.last_step else 0.0,
            dropped_non_finite=self.dropped_non_finite, stale_values=self.stale_values,
        )))


def main(args: list[str] | None = None) -> int:
    """Entry point: ``python -m ftrc_agent.agent_node --ros-args ...``."""
    return spin_nodes(lambda: [AgentNode()], sys.argv if args is None else args)


if __name__ == '__main__':
    raise SystemExit(main())
