"""From a scenario to the nodes of the live network: names, topics, parameters.

A pure function of the scenario, so the runner, the tests and a user who
starts nodes by hand all get the same wiring.  Each :class:`NodePlan` holds
the ROS parameters of one node; the runner writes them as a ROS 2 parameter
file and starts the node with ``--ros-args --params-file``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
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
        """Short human name, e.g. ``agent 3``, ``adversary 13``, ``monitor``, ``agents 1,3,4``."""
        if self.role == 'monitor':
            return self.role
        if self.role == 'agent_host':
            return 'agents ' + ','.join(str(a) for a in self.parameters['agent_ids'])  # type: ignore[attr-defined]
        return f'{self.role} {self.agent}'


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


def agent_groups(scenario: Scenario, per_host: int) -> list[tuple[int, ...]]:
    """The normal agents in hosts of ``per_host`` (``--nodes-per-process``), in id order.

    >>> from ftrc_core.scenario import parse_scenario
    >>> s = parse_scenario({'version': 1, 'n': 5, 'graph': {'type': 'complete'}, 'f': 0, 'alpha': 1.0,
    ...                     'g': 'identity', 'rate_hz': 10, 'duration_s': 1.0, 'initial_states': [0, 1, 2, 3, 4]})
    >>> agent_groups(s, 2)
    [(1, 2), (3, 4), (5,)]
    """
    normal = list(scenario.normal_ids)
    return [tuple(normal[first:first + per_host]) for first in range(0, len(normal), per_host)]


def host_name(group: Sequence[int]) -> str:
    """ROS node name of the host of ``group``: ``agents_<first>_<last>``."""
    return f'agents_{group[0]}_{group[-1]}'


def host_plan(name: str, agent_plans: Sequence[NodePlan]) -> NodePlan:
    """One ``agent_host`` node for the given agents' plans (all of one scenario)."""
    first = agent_plans[0].parameters
    in_topics = [t for plan in agent_plans for t in plan.parameters['in_topics'] if t]  # type: ignore[attr-defined]
    params: dict[str, object] = {
        'agent_ids': [plan.agent for plan in agent_plans],
        'in_topics': in_topics or [''],
        'in_counts': [len([t for t in plan.parameters['in_topics'] if t])  # type: ignore[attr-defined]
                      for plan in agent_plans],
        'initial_states': [float(plan.parameters['initial_state']) for plan in agent_plans],  # type: ignore[arg-type]
        **{key: first[key] for key in ('f', 'alpha', 'g_coefficients', 'protocol', 'rate_hz', 'duration_s',
                                       'stale_after_s', 'tick_phase')},
    }
    publishes = tuple(t for plan in agent_plans for t in plan.publishes)
    subscribes = tuple(sorted({t for plan in agent_plans for t in plan.subscribes}))
    return NodePlan(role='agent_host', agent=agent_plans[0].agent, name=name, parameters=params,
                    publishes=publishes, subscribes=subscribes)


def plan_network(scenario: Scenario, *, stale_after_s: float = 0.5, monitor_rate_hz: float | None = None,
                 bag_path: str = '', scenario_yaml: str | None = None, nodes_per_process: int = 1,
                 node_io: str = 'paced') -> list[NodePlan]:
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
    nodes_per_process
        With more than 1, the agents run in :func:`host_plan` nodes of this many
        (:func:`agent_groups`); the plans are still one per agent, and the
        monitor expects the hosts' names on the agents' topics.
    node_io
        ``paced`` (nodes sleep to the tick grid and take samples) or ``callback``
        (an rclpy timer and a callback per message: the benchmarks' baseline; a
        node per agent only).
    """
    if node_io not in ('paced', 'callback'):
        raise ValueError(f"node_io must be 'paced' or 'callback', got {node_io!r}")
    loop = 'paced' if node_io == 'paced' else 'executor'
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
            # Nodes spread evenly over a control period (ftrc_core.timing.phase_ns).
            'tick_phase': (agent - 1) / scenario.n,
            'loop': loop,
        }
        if agent not in adversary_ids:
            params = {
                **common,
                'in_topics': list(in_topics) or [''],  # ROS parameters cannot be empty untyped lists
                'f': int(scenario.f),
                'alpha': float(scenario.alpha),
                'protocol': scenario.protocol.value,
                'stale_after_s': float(stale_after_s),
                'read_mode': 'tick' if node_io == 'paced' else 'callback',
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
        'loop': loop,
        'normal_ids': [int(i) for i in scenario.normal_ids],
        'adversary_ids': [int(i) for i in scenario.adversary_ids] or [0],
        'initial_states': [float(v) for v in scenario.initial_states],
        'alpha': float(scenario.alpha),
        'epsilon': float(scenario.epsilon),
        # V, M, m at the control rate up to 100 Hz (10 ms resolution of the consensus time).
        'rate_hz': float(monitor_rate_hz or min(scenario.rate_hz, 100.0)),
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
    host_of = {agent: host_name(group) for group in agent_groups(scenario, nodes_per_process)
               for agent in group} if nodes_per_process > 1 else {}
    for plan in plans:
        for topic in plan.publishes:
            expected.setdefault(topic, []).append(host_of.get(plan.agent, plan.name)
                                                  if plan.role == 'agent' else plan.name)
    for topic in monitor_topics:
        expected[topic] = ['monitor']
    monitor_params['expected_publishers_json'] = json.dumps(expected, sort_keys=True)
    plans.append(NodePlan(role='monitor', agent=0, name='monitor', parameters=monitor_params,
                          publishes=monitor_topics, subscribes=tuple(record)))
    return plans
