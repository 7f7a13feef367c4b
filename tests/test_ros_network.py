"""Multi-process integration tests: real node processes, assertions on what they published and recorded.

Each test runs scripts/run_network.py with its own ROS_DOMAIN_ID and
localhost-only discovery, waits with deadlines, and kills every process group
it started in a finally block.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from ftrc_cli.shm import stale_fastdds_segments

from ftrc_core.scenario import load_scenario
from ftrc_core.simulator import simulate

from .ros_helpers import (
    REPO,
    LiveRun,
    alive,
    bag_topics,
    child_pids,
    fresh_domain,
    kill_group,
    ros_env,
    run_network,
    wait_for,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_paper_scenario_converges_as_16_processes_and_agrees_with_the_simulator(tmp_path):
    result = run_network(tmp_path / 'run')
    assert result.returncode == 0, result.stderr
    summary = result.summary
    print(json.dumps({k: summary[k] for k in ('v0', 'bound_s', 't_consensus_s', 'v_final', 'discovery_s')}))
    assert summary['processes'] == 16
    assert summary['consensus_reached'] and summary['within_bound'] and summary['invariant_held']
    simulated = simulate(load_scenario(REPO / 'scenarios' / 'paper.yaml')).verdict.t_consensus_s
    assert abs(summary['t_consensus_s'] - simulated) <= 0.15 * simulated
    # every normal agent reported its rate and kept it
    assert len(summary['achieved_rate_hz']) == 13
    assert min(summary['achieved_rate_hz'].values()) >= 0.9 * summary['rate_hz']
    topics = bag_topics(result.out / 'bag')
    for agent in range(1, 16):
        assert topics.get(f'/ftrc/agent_{agent}/g', 0) > 100, agent
        assert topics.get(f'/ftrc/agent_{agent}/state', 0) > 100, agent
    assert topics.get('/ftrc/monitor/v', 0) > 100 and topics.get('/ftrc/start') == 1
    assert 'ftrc.scenario' in (result.out / 'bag' / 'metadata.yaml').read_text()
    # The agents' one-hop latency histograms (DDS source timestamp to reception) were merged:
    # 13 agents x 11 in-edges x 50 Hz x 10 s is ~70000 samples; and every node was seen ready.
    hop = summary['hop_latency_ms']
    assert hop['samples'] > 30_000 and 0 < hop['p50_ms'] <= hop['p99_ms'] <= hop['max_ms'] + 0.01
    assert summary['tick_lateness_ms']['samples'] > 13 * 400
    profile = summary['discovery_profile']
    assert len(profile['ready_s']) == 16 and max(profile['ready_s'].values()) <= summary['discovery_s']
    assert not alive(child_pids(result.out))


def test_the_callback_baseline_still_runs_and_converges(tmp_path):
    """--node-io callback: a timer and a callback per message (the benchmarks' baseline)."""
    result = run_network(tmp_path / 'run', '--node-io', 'callback', '--duration', '4')
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert summary['node_io'] == 'callback'
    assert summary['consensus_reached'] and summary['invariant_held']
    assert len(summary['achieved_rate_hz']) == 13
    params = (result.out / 'params' / 'agent_3.yaml').read_text()
    assert 'read_mode: callback' in params and 'loop: executor' in params


@pytest.mark.parametrize('name', ['byzantine_split', 'pathological'])
def test_byzantine_and_pathological_adversaries_do_not_prevent_consensus(tmp_path, name):
    result = run_network(tmp_path / 'run', str(REPO / 'scenarios' / f'{name}.yaml'), '--duration', '5')
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert summary['consensus_reached'] and summary['invariant_held'], summary
    if name == 'byzantine_split':
        topics = bag_topics(result.out / 'bag')
        edges = [t for t in topics if t.startswith('/ftrc/agent_13/g/to_')]
        assert len(edges) == 11 and all(topics[t] > 100 for t in edges)


def test_a_crashed_adversary_is_survived(tmp_path):
    def kill_adversary_mid_run(run: LiveRun) -> None:
        assert wait_for(lambda: run.saw('t =   2.'), 90), ''.join(run.stdout + run.stderr)
        entries = json.loads((run.out / 'processes.json').read_text())
        pid = next(e['pid'] for e in entries if e['label'] == 'adversary 13')
        os.killpg(pid, signal.SIGKILL)

    result = run_network(tmp_path / 'run', '--duration', '6', during=kill_adversary_mid_run)
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert [d['label'] for d in summary['died']] == ['adversary 13']
    assert 'adversary 13' in result.stderr and 'exited' in result.stderr
    assert summary['consensus_reached'] and summary['invariant_held']


def test_nodes_per_process_mode_seen_by_a_plain_ros2_participant(tmp_path):
    """Nodes-per-process mode; meanwhile a participant configured as `ros2 topic echo` would be
    on the same machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no profile) lists the topics
    and receives V."""
    seen: dict = {}

    def echo_like_ros2(run: LiveRun) -> None:
        assert wait_for(lambda: run.saw('t =   1.'), 90), ''.join(run.stdout + run.stderr)
        domain = next(line for line in run.stdout if 'ROS_DOMAIN_ID=' in line).split('ROS_DOMAIN_ID=')[1]
        env = ros_env(int(domain.split(',')[0]))
        probe = subprocess.run([str(REPO / '.venv' / 'bin' / 'python'), '-c', ECHO_PROBE], env=env,
                               capture_output=True, text=True, timeout=60)
        seen.update(json.loads(probe.stdout.strip().splitlines()[-1]))

    result = run_network(tmp_path / 'run', '--nodes-per-process', '7', '--duration', '6', during=echo_like_ros2)
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert summary['processes'] == 2 + 2 + 1  # 13 agents in 2 hosts, 2 adversaries, the monitor
    assert summary['consensus_reached'] and summary['invariant_held']
    assert len(summary['achieved_rate_hz']) == 13
    # The hosts are ROS nodes of their own names, and the monitor knows them: no intruder.
    assert {'agents_1_8', 'agents_9_15'} <= set(seen['nodes'])
    assert summary['intruders'] == []
    assert summary['hop_latency_ms']['samples'] > 0  # edges between the hosts go through DDS
    assert len(seen['v']) >= 10 and all(v >= 0 for v in seen['v'])
    expected = {f'/ftrc/agent_{i}/{kind}' for i in range(1, 16) for kind in ('g', 'state', 'status')}
    assert expected | {'/ftrc/monitor/v', '/ftrc/start'} <= set(seen['topics'])


ECHO_PROBE = '''
import json, time, rclpy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('echo_probe')
values = []
node.create_subscription(Float64, '/ftrc/monitor/v', lambda m: values.append(m.data), 10)
deadline = time.monotonic() + 30
while time.monotonic() < deadline and len(values) < 20:
    rclpy.spin_once(node, timeout_sec=0.1)
# Node names come from ros_discovery_info, which may trail the endpoints: wait for the hosts.
while time.monotonic() < deadline + 20 and not {'agents_1_8', 'agents_9_15'} <= set(node.get_node_names()):
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({'v': values, 'topics': [name for name, _ in node.get_topic_names_and_types()],
                  'nodes': node.get_node_names()}))
'''


def test_ctrl_c_stops_every_child_and_leaves_a_readable_bag(tmp_path):
    def interrupt_mid_run(run: LiveRun) -> None:
        assert wait_for(lambda: run.saw('t =   1.'), 90), ''.join(run.stdout + run.stderr)
        os.kill(run.process.pid, signal.SIGINT)

    result = run_network(tmp_path / 'run', '--duration', '30', during=interrupt_mid_run, timeout_s=90)
    assert result.returncode == 130, result.stderr
    pids = child_pids(result.out)
    assert len(pids) == 16 and not alive(pids)
    topics = bag_topics(result.out / 'bag')  # metadata.yaml written: the monitor closed the bag
    assert topics.get('/ftrc/monitor/v', 0) > 50
    assert topics.get('/ftrc/agent_1/state', 0) > 100
    # no shared-memory file without a living owner (the runner's own go once it has exited)
    assert wait_for(lambda: stale_fastdds_segments() == [], 10), stale_fastdds_segments()


def test_two_runners_on_one_domain_form_one_network(tmp_path):
    """Multi-host on one machine: --only splits the scenario; the runner with the monitor leads."""
    domain = fresh_domain()
    env = ros_env(domain)
    script = str(REPO / 'scripts' / 'run_network.py')
    common = ['--domain-id', str(domain), '--duration', '4']
    follower = subprocess.Popen([sys.executable, script, *common, '--only', 'agents:1-8', '--out',
                                 str(tmp_path / 'follower')], env=env, cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    leader = subprocess.Popen([sys.executable, script, *common, '--only', 'agents:9-15,monitor', '--out',
                               str(tmp_path / 'leader')], env=env, cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        leader_out, _ = leader.communicate(timeout=150)
        follower_out, _ = follower.communicate(timeout=60)
        assert leader.returncode == 0, leader_out
        assert follower.returncode == 0, follower_out
        summary = json.loads((tmp_path / 'leader' / 'summary.json').read_text())
        assert summary['agents_reporting'] == 13 and summary['consensus_reached'], summary
        assert len(child_pids(tmp_path / 'follower')) == 7 + 1  # agents 1, 3..8 and adversary 2
        assert len(child_pids(tmp_path / 'leader')) == 6 + 1 + 1  # agents 9..15 but 13, adversary 13, monitor
    finally:
        for process in (leader, follower):
            kill_group(process)
        for pid in child_pids(tmp_path / 'leader') + child_pids(tmp_path / 'follower'):
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def test_bad_scenario_is_refused_before_any_process_starts(tmp_path):
    result = run_network(tmp_path / 'run', '--set', 'graph.k=3', timeout_s=60)
    assert result.returncode == 2
    assert 'unsound scenario' in result.stderr and 'Traceback' not in result.stderr
    assert not (tmp_path / 'run' / 'processes.json').exists()


def test_callback_io_with_agent_hosts_is_refused_before_any_process_starts(tmp_path):
    result = run_network(tmp_path / 'run', '--node-io', 'callback', '--nodes-per-process', '7', timeout_s=60)
    assert result.returncode == 2
    assert '--node-io callback needs --nodes-per-process 1' in result.stderr and 'Traceback' not in result.stderr
    assert not (tmp_path / 'run' / 'processes.json').exists()


def test_an_agent_runs_standalone_from_its_console_script(tmp_path):
    """The colcon-installed console script, parameters on the command line, read by a probe."""
    domain = fresh_domain()
    env = ros_env(domain)
    script = REPO / 'ros2_ws' / 'install' / 'ftrc_agent' / 'lib' / 'ftrc_agent' / 'ftrc_agent'
    agent = subprocess.Popen([str(script), '--ros-args', '-r', '__node:=agent_4', '-p', 'agent_id:=4',
                              '-p', 'initial_state:=12.5', '-p', "in_topics:=['/ftrc/agent_9/g']"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        probe = subprocess.run([str(REPO / '.venv' / 'bin' / 'python'), '-c', PROBE], env=env,
                               capture_output=True, text=True, timeout=60)
        values = json.loads(probe.stdout.strip().splitlines()[-1])
        assert values['state'] == 12.5
        assert values['g'] == pytest.approx(0.1 * 12.5**3 + 1e-3 * 12.5**5 + 1e-4 * 12.5**7)
        assert values['status']['ready'] is False and values['status']['missing'] == ['/ftrc/agent_9/g']
        assert values['params'] == [12.5, 'paced']
    finally:
        kill_group(agent)
        agent.wait(timeout=10)


PROBE = '''
import json, time, rclpy
from std_msgs.msg import Float64, String
rclpy.init()
node = rclpy.create_node('probe')
got = {}
node.create_subscription(Float64, '/ftrc/agent_4/state', lambda m: got.setdefault('state', m.data), 10)
node.create_subscription(Float64, '/ftrc/agent_4/g', lambda m: got.setdefault('g', m.data), 10)
node.create_subscription(String, '/ftrc/agent_4/status', lambda m: got.setdefault('status', json.loads(m.data)), 10)
deadline = time.monotonic() + 45
while time.monotonic() < deadline and len(got) < 3:
    rclpy.spin_once(node, timeout_sec=0.1)
# The paced loop still serves the node's parameter services (what `ros2 param get` calls).
from rcl_interfaces.srv import GetParameters
client = node.create_client(GetParameters, '/ftrc/agent_4/get_parameters')
if client.wait_for_service(timeout_sec=20):
    future = client.call_async(GetParameters.Request(names=['initial_state', 'loop']))
    while time.monotonic() < deadline + 20 and not future.done():
        rclpy.spin_once(node, timeout_sec=0.1)
    if future.done():
        got['params'] = [future.result().values[0].double_value, future.result().values[1].string_value]
print(json.dumps(got))
'''
