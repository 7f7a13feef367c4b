"""The observer-side aggregate: a host's ``/ftrc/<host>/states`` array, packed, serialized, observed.

Pure tests of the layout (ids then states) and of the observer fed from it; the serialized bytes
against rclpy's own; and a real run in agent hosts whose monitor observes the arrays, judged against
the simulator and against the per-agent ``/state`` a plain participant hears meanwhile.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftrc_core import topics
from ftrc_core.observer import Observer, pack_states, unpack_states
from ftrc_core.scenario import load_scenario
from ftrc_core.simulator import simulate

from .ros_helpers import REPO, LiveRun, child_pids, kill_group, ros_env

#: This file's ROS domain (its own range: 80-89).
DOMAIN = 86


def test_pack_and_unpack_are_inverse_and_ids_stay_exact() -> None:
    ids = [1, 3, 4, 999_999]
    states = np.array([0.1, -2.5, 1e300, 49.9423])
    packed = pack_states(ids, states)
    assert packed.shape == (8,) and packed[:4].tolist() == ids
    got_ids, got_states = unpack_states(packed)
    assert got_ids.dtype == np.int64 and got_ids.tolist() == ids
    assert got_states.tolist() == states.tolist()


@pytest.mark.parametrize('data', [[1.0, 2.0, 3.0], [0.0, 5.0], [1.5, 5.0], [float('nan'), 5.0]])
def test_unpack_refuses_what_is_not_ids_then_states(data: list[float]) -> None:
    with pytest.raises(ValueError, match='/states'):
        unpack_states(np.array(data))


def _observer() -> Observer:
    return Observer(normal_ids=(1, 3, 4), m0=0.0, M0=10.0, alpha=1.0, epsilon=0.5, tolerance=0.1, dt_s=0.1,
                    duration_s=5.0, stale_after_ns=10**9)


def test_hearing_an_array_is_hearing_each_agent_at_its_reception_time() -> None:
    one, many = _observer(), _observer()
    for observer in (one, many):
        observer.start(0)
    for k, value in enumerate([4.0, 6.0, 5.0]):
        one.hear(k, value, 100)
    many.hear_many(np.array([0, 1, 2]), np.array([4.0, 6.0, 5.0]), 100)
    assert one.states.tolist() == many.states.tolist()
    assert one.sample(200) == many.sample(200)
    # The same staleness: both fall silent together, 1 s after the reception.
    assert one.silent(100 + 10**9 + 1) == many.silent(100 + 10**9 + 1) == (1, 3, 4)


def test_the_states_topic_has_its_type_and_qos_in_the_one_tables() -> None:
    from ftrc_ros.qos import VALUE_PUBLISHER, publisher_qos
    from ftrc_ros.topic_types import message_type, topic_class

    topic = topics.host_states_topic('agents_1_8')
    assert topic == '/ftrc/agents_1_8/states'
    assert message_type(topic) == 'std_msgs/msg/Float64MultiArray' == topics.FLOAT64_MULTI_ARRAY
    assert topic_class(topic).__name__ == 'Float64MultiArray'
    assert publisher_qos(topic) is VALUE_PUBLISHER


def test_the_hosts_bytes_are_rclpys_own_serialization() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64, Float64MultiArray

    from ftrc_agent.wire import Float64Wire, StatesWire

    values = np.array([0.0, -1.25, 3.5e7])
    assert Float64Wire().encode(values) == [serialize_message(Float64(data=float(v))) for v in values]
    wire = StatesWire((3, 5, 9))
    msg = deserialize_message(wire.encode(np.array([1.0, 2.0, 3.0])), Float64MultiArray)
    assert list(msg.data) == [3.0, 5.0, 9.0, 1.0, 2.0, 3.0]
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        (topics.STATES_ROWS_LABEL, 2, 6), (topics.STATES_COLUMNS_LABEL, 3, 3)]
    assert serialize_message(msg) == wire.encode(np.array([1.0, 2.0, 3.0]))
    assert list(deserialize_message(wire.encode(np.array([7.0, 8.0, 9.0])), Float64MultiArray).data)[3:] == [
        7.0, 8.0, 9.0]


def test_the_monitor_refuses_an_array_whose_ids_are_not_its_hosts() -> None:
    from ftrc_monitor.monitor_node import HostStates

    column = {topics.state_topic(a): k for k, a in enumerate((1, 3, 4))}
    host = HostStates('/ftrc/agents_1_4/states', (1, 3, 4), column, subscription=None)
    observer = _observer()
    assert not host.hear(observer, pack_states([1, 3, 5], np.zeros(3)).tobytes(), 0)
    assert not host.hear(observer, np.array([1.0, 3.0, 4.0]).tobytes(), 0)
    assert host.rejected == 2 and np.isnan(observer.states).all()
    assert host.hear(observer, pack_states([1, 3, 4], np.array([1.0, 2.0, 3.0])).tobytes(), 7)
    assert observer.states.tolist() == [1.0, 2.0, 3.0]


#: A plain participant (as ``ros2 topic echo`` would be): the type of agents_1_8's /states, and for a
#: second each array's agent-3 value (ids 1, 3, ..., 8: column 1) and agent 3's own /state.
ECHO_PROBE = '''
import json, time, rclpy
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64, Float64MultiArray
rclpy.init()
node = rclpy.create_node('states_probe')
arrays, states = [], []
deep = QoSProfile(depth=100)
node.create_subscription(Float64MultiArray, '/ftrc/agents_1_8/states', arrays.append, deep)
node.create_subscription(Float64, '/ftrc/agent_3/state', lambda m: states.append(m.data), deep)
deadline = time.monotonic() + 20
while time.monotonic() < deadline and (len(arrays) < 50 or len(states) < 50):
    rclpy.spin_once(node, timeout_sec=0.05)
types = dict(node.get_topic_names_and_types())
print(json.dumps({'type': types.get('/ftrc/agents_1_8/states'), 'states': states,
                  'labels': [d.label for d in arrays[0].layout.dim] if arrays else [],
                  'ids': list(arrays[0].data[:len(arrays[0].data) // 2]) if arrays else [],
                  'agent_3': [a.data[len(a.data) // 2 + 1] for a in arrays]}))
'''


def _run_in_hosts(out: Path) -> tuple[int | None, dict]:
    """The paper's scenario in 2 hosts without a bag; the probe above while it runs."""
    command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), '--nodes-per-process', '7',
               '--duration', '6', '--set', 'bag.record=false', '--out', str(out), '--domain-id', str(DOMAIN)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=ros_env(DOMAIN), cwd=REPO, start_new_session=True)
    live = LiveRun(process, out)
    try:
        live.wait_progress(1.0)
        probe = subprocess.run([str(REPO / '.venv' / 'bin' / 'python'), '-c', ECHO_PROBE],
                               env=ros_env(DOMAIN), capture_output=True, text=True, timeout=60, check=False)
        seen = json.loads(probe.stdout.strip().splitlines()[-1])
        return live.finish(150.0), seen
    finally:
        kill_group(process)
        for pid in child_pids(out):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGKILL)


@pytest.mark.ros
@pytest.mark.slow
def test_a_monitor_observing_host_arrays_judges_as_the_simulator_and_the_arrays_are_the_states(
        tmp_path: Path) -> None:
    code, seen = _run_in_hosts(tmp_path / 'run')
    assert code == 0
    summary = json.loads((tmp_path / 'run' / 'summary.json').read_text(encoding='utf-8'))
    monitor = json.loads((tmp_path / 'run' / 'monitor_summary.json').read_text(encoding='utf-8'))
    print(json.dumps({k: summary[k] for k in ('t_consensus_s', 'v_final', 'monitor_samples', 'intruders')}))
    assert monitor['observed_from'] == 'host_states' and monitor['states_rejected'] == 0
    assert summary['consensus_reached'] and summary['within_bound'] and summary['invariant_held']
    assert summary['silent_at_end'] == [] and summary['intruders'] == []
    simulated = simulate(load_scenario(REPO / 'scenarios' / 'paper.yaml')).verdict
    assert simulated.t_consensus_s is not None
    assert abs(summary['t_consensus_s'] - simulated.t_consensus_s) <= 0.15 * simulated.t_consensus_s
    # What ros2 topic echo would see: the array's type and layout, and agent 3's value in each array is
    # one its own /state carried (a host publishes both from the same step).
    assert seen['type'] == ['std_msgs/msg/Float64MultiArray']
    assert seen['labels'] == [topics.STATES_ROWS_LABEL, topics.STATES_COLUMNS_LABEL]
    assert seen['ids'] == [1.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert len(seen['agent_3']) >= 50 and len(seen['states']) >= 50
    heard = set(seen['states'])
    common = [x for x in seen['agent_3'] if x in heard]
    assert len(common) >= 0.5 * min(len(seen['agent_3']), len(seen['states'])), (seen['agent_3'][:5],
                                                                                  seen['states'][:5])
