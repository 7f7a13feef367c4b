"""From a scenario to the nodes of the live network: names, topics, parameters.

A pure function of the scenario, so the runner, the tests and a user who
starts nodes by hand all get the same wiring.  Each :class:`NodePlan` holds
the ROS parameters of one node; the runner writes them as a ROS 2 parameter
file and starts the node with ``--ros-args --params-file``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from . import topics
from .scenario import Scenario

#: Node name of the runner, the only expected publisher of ``/ftrc/start``.
RUNNER_NODE = 'run_network'


@dataclass(frozen=True, slots=True)
class NodePlan:
    """One node of the network.

    Attributes
    ----------
    role
        ``agent``, ``adversary`` or ``monitor``.
    agent
        1-based agent id (0 for the monitor).
    name
        ROS node name (namespace ``/ftrc``).
    parameters
        ROS parameters (only bool, int, float, str and homogeneous lists).
    publishes
        Topics the node publishes.
    subscribes
        Topics the node subscribes to.
    """

    role: str
    agent: int
    name: str
    parameters: dict[str, object]
    publishes: tuple[str, ...] = field(default=())
    subscribes: tuple[str, ...] = field(default=())

    @property
    def label(self) -> str:
        """Short human name, e.g. ``agent 3``, ``adversary 13``, ``monitor``."""
        return self.role if self.role == 'monitor' else f'{self.role} {self.agent}'


def in_edge_topics(scenario: Scenario, agent: int) -> tuple[str, ...]:
    """The topic each in-edge of ``agent`` is read from, in in-neighbour order.

    Normal and malicious senders' edges map to their ``/g``; a Byzantine
    sender's edge maps to its private ``/g/to_<agent>``.  The receiver does
    not know which is which.
    """
    out = []
    for sender in scenario.graph.in_of(agent):
        adversary = scenario.adversary(sender)
        if adversary is not None and adversary.kind == 'byzantine':
            out.append(topics.edge_topic(sender, agent))
        else:
            out.append(topics.g_topic(sender))
    return tuple(out)


def plan_network(scenario: Scenario, *, stale_after_s: float = 0.5, monitor_rate_hz: float | None = None,
                 bag_path: str = '', scenario_yaml: str | None = None) -> list[NodePlan]:
    """Every node of the live network with its parameters.

    Parameters
    ----------
    scenario
        A validated scenario.
    stale_after_s
        An in-edge not heard for this long is treated as silent [s].
    monitor_rate_hz
        Rate at which the monitor computes V, M, m [Hz]; default the control rate.
    bag_path
        Folder the monitor records the bag into ('' for no bag).
    scenario_yaml
        The scenario text stored in the bag's metadata (default: the scenario as loaded).
    """
    coefficients = [float(c) for c in scenario.g.coefficients]
    plans: list[NodePlan] = []
    adversary_ids = set(scenario.adversary_ids)
    for agent in range(1, scenario.n + 1):
        name = topics.node_name(agent)
        in_topics = in_edge_topics(scenario, agent)
        common: dict[str, object] = {
            'agent_id': agent,
            'rate_hz': float(scenario.rate_hz),
            'duration_s': float(scenario.duration_s),
            'g_coefficients': coefficients,
            'initial_state': float(scenario.initial_states[agent - 1]),
        }
        if agent not in adversary_ids:
            params = {
                **common,
                'in_topics': list(in_topics) or [''],  # ROS parameters cannot be empty untyped lists
                'f': int(scenario.f),
                'alpha': float(scenario.alpha),
                'protocol': scenario.protocol.value,
                'stale_after_s': float(stale_after_s),
            }
            plans.append(NodePlan(
                role='agent', agent=agent, name=name, parameters=params,
                publishes=(topics.g_topic(agent), topics.state_topic(agent), topics.status_topic(agent)),
                subscribes=(*in_topics, topics.START_TOPIC),
            ))
            continue
        adversary = scenario.adversary(agent)
        assert adversary is not None
        recipients = scenario.graph.out_of(agent)
        if adversary.kind == 'byzantine':
            outputs = [topics.edge_topic(agent, j) for j in recipients]
            signals = [dict(adversary.signal_for(j)) for j in recipients]
        else:
            outputs = [topics.g_topic(agent)]
            signals = [dict(adversary.signal)]
        hears = [topics.state_topic(j) for j in scenario.graph.in_of(agent)]
        params = {
            **common,
            'kind': adversary.kind,
            'output_topics': outputs,
            'recipients': [int(j) for j in recipients] if adversary.kind == 'byzantine' else [0],
            'signals_json': json.dumps(signals),
            'state_signal_json': json.dumps(dict(adversary.state)),
            'heard_state_topics': hears or [''],
            'seed': int(scenario.seed),
        }
        plans.append(NodePlan(
            role='adversary', agent=agent, name=name, parameters=params,
            publishes=(*outputs, topics.state_topic(agent), topics.status_topic(agent)),
            subscribes=(*hears, topics.START_TOPIC),
        ))
    record = sorted({t for p in plans for t in p.publishes} | {topics.START_TOPIC})
    monitor_params: dict[str, object] = {
        'normal_ids': [int(i) for i in scenario.normal_ids],
        'adversary_ids': [int(i) for i in scenario.adversary_ids] or [0],
        'initial_states': [float(v) for v in scenario.initial_states],
        'alpha': float(scenario.alpha),
        'epsilon': float(scenario.epsilon),
        'rate_hz': float(monitor_rate_hz or scenario.rate_hz),
        'control_rate_hz': float(scenario.rate_hz),
        'duration_s': float(scenario.duration_s),
        'record_topics': record,
        'bag_path': bag_path if scenario.bag.get('record', True) else '',
        'bag_storage': str(scenario.bag.get('storage', 'mcap')),
        'scenario_yaml': scenario_yaml if scenario_yaml is not None else scenario.to_yaml(),
        'stale_after_s': float(stale_after_s),
    }
    monitor_topics = (topics.MONITOR_V_TOPIC, topics.MONITOR_MAX_TOPIC, topics.MONITOR_MIN_TOPIC,
                      topics.MONITOR_STATUS_TOPIC)
    expected: dict[str, list[str]] = {topics.START_TOPIC: [RUNNER_NODE]}
    for plan in plans:
        for topic in plan.publishes:
            expected.setdefault(topic, []).append(plan.name)
    for topic in monitor_topics:
        expected[topic] = ['monitor']
    monitor_params['expected_publishers_json'] = json.dumps(expected, sort_keys=True)
    plans.append(NodePlan(role='monitor', agent=0, name='monitor', parameters=monitor_params,
                          publishes=monitor_topics, subscribes=tuple(record)))
    return plans
