"""The network-traffic floor (bench/dds_floor_traffic.py) does the network's traffic: same topics, same roles.

The plan is derived from the nodes' views; these tests hold it against what
the rest of the project says the network does (each view's ``publishes``
and ``subscribes``, the monitor's expected publishers, the QoS table), so
that a topic added to the network without the floor fails here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from bench.dds_floor_traffic import by_class, cores_between, runner_plan, thread_ticks, traffic_plan
from ftrc_core import topics
from ftrc_core.scenario import Scenario, load_scenario
from ftrc_core.views import RunOptions, adversary_view, agent_view, monitor_view, network_nodes
from ftrc_ros import qos

REPO = Path(__file__).resolve().parents[1]

OPTIONS = RunOptions(bag_path=Path('bag'))


def _scenario(name: str) -> Scenario:
    return load_scenario(REPO / 'scenarios' / name, overrides={'rate_hz': '200'})


@pytest.fixture(params=['paper.yaml', 'byzantine_split.yaml'])
def scenario(request: pytest.FixtureRequest) -> Scenario:
    return _scenario(request.param)


def _views(scenario: Scenario) -> list[Any]:
    out: list[Any] = []
    for identity in network_nodes(scenario, OPTIONS):
        agent = identity.agents[0] if identity.agents else None
        out.append(monitor_view(scenario, OPTIONS) if agent is None
                   else adversary_view(scenario, agent, OPTIONS) if agent in scenario.adversary_ids
                   else agent_view(scenario, agent, OPTIONS))
    return out


def test_one_plan_per_process_of_the_network_in_its_order(scenario):
    plans = traffic_plan(scenario, OPTIONS)
    assert len(plans) == len(network_nodes(scenario, OPTIONS)) == scenario.n + 1
    assert plans[0]['label'] == 'monitor'
    assert [p['label'] for p in plans[1:]] == [
        f"{'adversary' if i in scenario.adversary_ids else 'agent'} {i}"
        for i in (*scenario.adversary_ids, *scenario.normal_ids)]


def test_each_process_publishes_and_takes_what_its_node_does(scenario):
    for plan, view in zip(traffic_plan(scenario, OPTIONS), _views(scenario), strict=True):
        published = [t for t, _ in plan['publish']] + [t for t, _ in plan['idle']]
        taken = {t for t, *_ in plan['take']}
        if plan['label'] == 'monitor':
            assert sorted(published) == sorted(view.publishes)
            assert taken == set(view.record_topics)
        else:
            assert sorted(published) == sorted(view.publishes)
            assert taken == set(view.subscribes)
        # Every value topic every tick; the status publisher exists and stays idle.
        assert all(not t.endswith('/status') for t, _ in plan['publish'])
        assert all(t.endswith('/status') for t, _ in plan['idle'])


def test_the_floors_topic_set_is_the_networks(scenario):
    plans = [*traffic_plan(scenario, OPTIONS)]
    plans.append(runner_plan(plans))
    floor = {t for p in plans for key in ('publish', 'idle', 'latch') for t, *_ in p.get(key, [])}
    floor |= {t for p in plans for t, *_ in p['take']}
    expected = set(monitor_view(scenario, OPTIONS).expected_publishers)
    assert floor == expected
    byzantine = [a.agent for a in scenario.adversaries if a.kind == 'byzantine']
    for sender in byzantine:
        assert {topics.edge_topic(sender, j) for j in scenario.graph.out_of(sender)} <= floor


def test_roles_are_the_qos_table_rows_the_nodes_use():
    plans = traffic_plan(_scenario('paper.yaml'), OPTIONS)
    names = {role.name for role in qos.ROLES}
    for plan in plans:
        for topic, role in [*plan['publish'], *plan['idle']]:
            assert role == qos.publisher_qos(topic).name
        for topic, role, every, raw in plan['take']:
            assert role in names
            if plan['label'] == 'monitor':  # the recording monitor: every sample, CDR bytes
                assert raw and every and role == ('start' if topic == topics.START_TOPIC else 'record')
            else:
                assert not raw and not every
                assert role == ('start' if topic == topics.START_TOPIC else 'value subscriber')


def test_without_a_bag_the_monitor_takes_the_newest_normal_states_only():
    scenario = _scenario('paper.yaml').with_overrides({'bag.record': False})
    monitor = traffic_plan(scenario, OPTIONS)[0]
    assert {t for t, *_ in monitor['take']} == {*(topics.state_topic(i) for i in scenario.normal_ids),
                                                   topics.START_TOPIC}
    assert not any(every for _t, _r, every, _raw in monitor['take'])


def test_cores_come_from_proc_by_thread_kind():
    first = {'me': thread_ticks(os.getpid())}
    deadline = os.times().elapsed + 0.3
    while os.times().elapsed < deadline:
        pass  # keep this (the main) thread busy
    cores = cores_between(first, {'me': thread_ticks(os.getpid())}, 0.3)
    # A busy main thread shows as Python time (not all of the 0.3 s: the machine may be shared).
    # The process and its threads are read one after the other: allow two clock ticks between them.
    slack = 2 / os.sysconf('SC_CLK_TCK') / 0.3
    assert cores['me']['python'] > 0.02 and cores['me']['total'] >= cores['me']['python'] - slack
    assert set(cores['me']) == {'total', 'python', 'other'}
    assert thread_ticks(2 ** 22 + 1) is None
    summed = by_class({'agent 1': {'total': 0.25}, 'agent 3': {'total': 0.5}, 'monitor': {'total': 1.0}})
    assert summed == {'agent': {'processes': 2.0, 'total': 0.75}, 'monitor': {'processes': 1.0, 'total': 1.0}}
