"""What the agent node and the agent host share: a node around one :class:`ftrc_core.bank.AgentBank`.

Parameters in (:func:`ftrc_ros.scenario_node.configure`), one core call
per tick (:meth:`AgentBank.tick`: the Euler steps due, staleness, Algorithm
1 and eq. (3)), messages out: ``g(x_i)`` (or ``x_i`` for ARC-P and linear)
on ``/ftrc/agent_<i>/g``, ``x_i`` on ``/state`` and a JSON status on
``/status`` for every agent of the bank; an agent host also publishes all
its agents' ids and states in one ``std_msgs/Float64MultiArray`` per tick on
``/ftrc/<host>/states`` (:func:`ftrc_core.topics.host_states_topic`), which
the monitor of a run without a bag takes instead of every ``/state``.

Paced (default): the node sleeps to its tick on the network's grid and
takes the newest sample of each remote input from its hidden inbox.
``node_io: callback`` (the benchmarks' baseline, agent node only): an rclpy
timer and a callback per message.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import numpy as np
from rclpy.node import Node

from ftrc_core import topics
from ftrc_core.bank import AgentBank, ControlLaw, input_table
from ftrc_core.run_options import NodeIO, Role
from ftrc_core.timing import TickSchedule, phase_ns
from ftrc_core.views import AgentView
from ftrc_ros.node import Lifetime, StatusPublisher
from ftrc_ros.paced import PacedNodeParts, create_inbox, take_latest
from ftrc_ros.qos import START, VALUE_PUBLISHER, VALUE_SUBSCRIBER
from ftrc_ros.scenario_node import DEFAULT_NAMES, NodeSetup, configure
from ftrc_ros.topic_types import message_class

from .wire import Float64Wire, StatesWire

#: Status messages are published this often [ns].
STATUS_PERIOD_NS = 500_000_000
#: Before the start, a host asks which of its ``/g`` and ``/state`` have subscribers this often [ns]
#: (after it, every status period), so a newly matched in-edge waits at most this for its first sample.
AUDIENCE_PERIOD_NS = 100_000_000


class BankNode(PacedNodeParts, Node):
    """A bank of normal agents as one ROS node; subclasses say which agents (:meth:`members`).

    Parameters
    ----------
    getppid
        The parent's pid (``os.getppid``; injected in tests).
    **node_options
        Passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ``cli_args``).
    """

    role: Role

    def __init__(self, *, getppid: Callable[[], int] = os.getppid, **node_options: Any) -> None:
        super().__init__(DEFAULT_NAMES[self.role], namespace=topics.NAMESPACE, **node_options)
        setup = configure(self, self.role)
        self.scenario = scenario = setup.scenario
        options = setup.options
        members = self.members(setup)
        self.ids = tuple(member.agent for member in members)
        self.callback = options.node_io is NodeIO.CALLBACK
        self.loop, self.read_mode = ('executor', 'callback') if self.callback else ('paced', 'tick')
        self.executor_kind = options.executor.value
        table, self.inputs = input_table([member.in_topics for member in members],
                                         {topics.g_topic(agent): k for k, agent in enumerate(self.ids)})
        self.bank = AgentBank(self.ids, [member.initial_state for member in members],
                              ControlLaw.from_scenario(scenario), dt_s=scenario.dt_s, table=table,
                              remote_inputs=len(self.inputs),
                              stale_after_ns=round(options.stale_after_s * 1e9))
        dt_ns = round(scenario.dt_s * 1e9)
        self.schedule = TickSchedule(dt_ns=dt_ns, total_steps=scenario.steps, now_ns=time.time_ns(),
                                     phase_ns=phase_ns(members[0].tick_phase, dt_ns),
                                     max_catch_up=options.max_catch_up_steps)
        self.lifetime = Lifetime.of(scenario.duration_s, options.end_grace_s, getppid)
        self.run_id = ''
        self._wire_pubs(message_class(topics.FLOAT64), message_class(topics.HEADER))
        self.ready_reported = self.final_sent = False
        self.next_status_ns = 0
        if self.callback:
            self.timer = self.create_timer(scenario.dt_s, lambda: self.wake(time.time_ns()))

    def members(self, setup: NodeSetup) -> Sequence[AgentView]:
        """The views of the agents this node runs, in bank order."""
        raise NotImplementedError

    def _wire_pubs(self, float64: Any, header: Any) -> None:
        # Paced: the subscriptions live on a hidden inbox that no executor spins; DDS keeps the newest
        # sample of each (KEEP_LAST 1) and the tick takes it, so the samples in between cost no Python.
        self.inbox = self if self.callback else create_inbox(self)
        self.input_subs = [self.inbox.create_subscription(float64, topic, partial(self._on_value, slot),
                                                          VALUE_SUBSCRIBER.rclpy())
                           for slot, topic in enumerate(self.inputs)]
        self.start_sub = self.inbox.create_subscription(header, topics.START_TOPIC, self._on_start,
                                                        START.rclpy())
        self.g_pubs = [self.create_publisher(float64, topics.g_topic(a), VALUE_PUBLISHER.rclpy())
                       for a in self.ids]
        self.state_pubs = [self.create_publisher(float64, topics.state_topic(a), VALUE_PUBLISHER.rclpy())
                           for a in self.ids]
        self.statuses = [StatusPublisher(self, topics.status_topic(a)) for a in self.ids]
        self.wire = Float64Wire()
        # A host publishes an agent's /g and /state only while they have a subscriber (another host's
        # in-edge, the bag, ros2 topic echo): in a host most have none (in-bank edges are read from
        # memory, the monitor reads /states), and each publish costs as much without a reader as a
        # whole tick's bank step.  An agent node always publishes.
        self.audience = (list(range(len(self.ids))), list(range(len(self.ids))))
        self.next_audience_ns = 0
        self.states_pub: Any = None
        if self.role is Role.HOST:
            self.states_wire = StatesWire(self.ids)
            self.states_pub = self.create_publisher(message_class(topics.FLOAT64_MULTI_ARRAY),
                                                    topics.host_states_topic(self.get_name()),
                                                    VALUE_PUBLISHER.rclpy())

    def _on_value(self, slot: int, msg: Any) -> None:
        """Callback mode: store the newest sample, nothing else."""
        self.bank.hear(slot, float(msg.data), time.time_ns())

    def wake(self, now: int) -> None:
        """One tick at ``now`` [ns, system clock]: take the inputs, step the bank, publish."""
        if self.callback:
            self.schedule.follow_timer(now)
        else:
            self.schedule.begin_tick(now)
            self._take_start()
            for slot, subscription in enumerate(self.input_subs):
                taken = take_latest(subscription)
                if taken is not None:
                    self.bank.hear(slot, taken[0], taken[2])
                    self.schedule.record_hop(taken[1], taken[2], now)
        clock = self.schedule.clock
        if clock is not None and clock is not self.bank.clock and self.schedule.start_ns is not None:
            self.bank.start(clock, start_ns=self.schedule.start_ns)
        if self.role is Role.HOST and now >= self.next_audience_ns:
            self._find_audience(now)
        self._publish(self.bank.tick(now))
        self._report(now)

    def _find_audience(self, now: int) -> None:
        """Which agents' ``/g`` and ``/state`` have a subscriber now (:attr:`audience`)."""
        g, state = ([k for k, publisher in enumerate(publishers) if publisher.get_subscription_count()]
                    for publishers in (self.g_pubs, self.state_pubs))
        self.audience = (g, state)
        started = self.schedule.start_ns is not None
        self.next_audience_ns = now + (STATUS_PERIOD_NS if started else AUDIENCE_PERIOD_NS)

    def _publish(self, wire: np.ndarray) -> None:
        # Serialized here (ftrc_agent.wire): the same bytes as rclpy's, without its per-message conversion.
        for publishers, values, audience in ((self.g_pubs, wire, self.audience[0]),
                                             (self.state_pubs, self.bank.x, self.audience[1])):
            if audience:
                data = self.wire.encode(values)
                for k in audience:
                    publishers[k].publish(data[k])
        if self.states_pub is not None:
            self.states_pub.publish(self.states_wire.encode(self.bank.x))

    def _report(self, now: int) -> None:
        if not self.ready_reported and self.bank.ready:
            # Heard every remote input: say so now, not at the next period (the runner's discovery time).
            self.ready_reported = True
            self.next_status_ns = now
        if now >= self.next_status_ns or (self.bank.finished and not self.final_sent):
            self.final_sent = self.bank.finished
            self.next_status_ns = now + STATUS_PERIOD_NS
            self.publish_status(now)

    def publish_status(self, now: int) -> None:
        """Every agent's status: :meth:`AgentStatus.fields`, role, run, loop, latencies (histograms once)."""
        common: dict[str, object] = {'role': 'agent', 'run': self.run_id,
                                     'hop_latency_ms': self.schedule.hop_latency.summary(),
                                     'loop': self.loop, 'read_mode': self.read_mode}
        if self.role is Role.HOST:
            common['host'] = self.get_name()
        final: dict[str, object] = {}
        if self.bank.finished:
            # The histograms once, at the end, with the first agent: the runner merges them.
            final = {'hop_latency': self.schedule.hop_latency.to_sparse(),
                     'tick_lateness': self.schedule.tick_lateness.to_sparse()}
        for index, (status, publisher) in enumerate(zip(self.bank.status(now), self.statuses, strict=True)):
            publisher.publish(**common, **status.fields(self.inputs), **(final if index == 0 else {}))

    def close(self) -> None:
        """Destroy the inbox and stop the bank's threads."""
        super().close()
        self.bank.close()
