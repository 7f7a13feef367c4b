"""Replayed data on a live domain (issue 12, item 6): refused without --force, reported by the run's monitor
with it.  Real processes: one paper run, two replays onto its domain, a listener on a probe topic."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from rosbags.typesys import Stores, get_typestore

from ftrc_core import topics
from ftrc_ros.bag import BagWriter

from .ros_helpers import REPO, LiveRun, kill_group, ros_env, run_network

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
#: Nothing in a run reads this topic: the listener sees only what a replay publishes on it.
PROBE = '/ftrc/replay_probe'
STATE_3 = topics.state_topic(3)
MESSAGES = 100  # per topic, at 50 Hz: 2 s


def _cdr(msgtype: str, **fields: Any) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[msgtype](**fields), msgtype))


def _write_bag(path: Path) -> None:
    """Agent 3's state held at 25 (inside [m(0), M(0)]) and the probe, 100 messages each at 50 Hz."""
    t0 = time.time_ns() - 3_600 * 10**9
    with BagWriter(path=path, storage='mcap', topics=[(STATE_3, topics.FLOAT64), (PROBE, topics.STRING)],
                   scenario_yaml='name: replayed\n') as bag:
        for k in range(MESSAGES):
            bag.write(STATE_3, t0 + k * 20_000_000, _cdr(topics.FLOAT64, data=25.0))
            bag.write(PROBE, t0 + k * 20_000_000, _cdr(topics.STRING, data=f'replayed {k}'))


LISTENER = f'''
import json, os, sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('probe_listener')
got = []
node.create_subscription(String, {PROBE!r}, lambda m: got.append(time.time_ns()), 100)
print('ready', flush=True)
end = time.monotonic() + 60
while time.monotonic() < end and not os.path.exists(sys.argv[1]):
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(got), flush=True)
'''


def _replay(bag: Path, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(REPO / 'scripts' / 'replay_bag.py'), str(bag), *extra],
                          capture_output=True, text=True, env=env, timeout=90, cwd=REPO, check=False)


def test_a_replay_onto_a_live_run_is_refused_and_when_forced_reported_as_an_intruder(tmp_path):
    bag = tmp_path / 'recorded'
    _write_bag(bag)
    seen: dict[str, Any] = {}

    def replay_twice(run: LiveRun) -> None:
        run.wait_progress(0.5)
        env = ros_env(run.domain)
        stop = tmp_path / 'stop-listening'
        listener = subprocess.Popen([sys.executable, '-c', LISTENER, str(stop)], env=env,
                                    stdout=subprocess.PIPE, text=True, start_new_session=True)
        try:
            assert listener.stdout is not None and listener.stdout.readline().strip() == 'ready'
            time.sleep(1.0)  # the listener is discovered
            seen['refused'] = _replay(bag, env)
            seen['forced_from_ns'] = time.time_ns()
            # Publishers made after the graph wait must match the listener first: on a loaded 2-core
            # machine a new endpoint reaches every participant of a 17-process run in 1-2 s.
            seen['forced'] = _replay(bag, env, '--force', '--wait', '3')
            seen['forced_to_ns'] = time.time_ns()
            time.sleep(1.0)  # the monitor's audit runs every 0.5 s
            stop.touch()
            seen['probe_ns'] = json.loads(listener.communicate(timeout=40)[0].strip().splitlines()[-1])
        finally:
            kill_group(listener)

    result = run_network(tmp_path / 'run', '--duration', '16', during=replay_twice)
    assert result.returncode == 0, result.stderr
    refused, forced = seen['refused'], seen['forced']
    print(refused.stderr.strip(), forced.stderr.strip(), sep='\n')
    domain = json.loads((tmp_path / 'run' / 'summary.json').read_text())['domain_id']
    assert refused.returncode == 2 and 'Traceback' not in refused.stderr
    assert f'ROS_DOMAIN_ID={domain} has live /ftrc nodes' in refused.stderr
    assert '/ftrc/agent_1' in refused.stderr and 'nothing was published' in refused.stderr
    assert 'replayed' not in refused.stderr
    assert forced.returncode == 0, forced.stderr
    assert f'warning: publishing onto ROS_DOMAIN_ID={domain}' in forced.stderr
    assert f'replayed {2 * MESSAGES} messages on 2 topics' in forced.stderr
    probe = seen['probe_ns']
    assert len(probe) >= 0.9 * MESSAGES  # the listener hears a replay that publishes
    assert min(probe) >= seen['forced_from_ns']  # and heard nothing from the refused one
    intruders = {(i['topic'], i['node']) for i in result.summary['intruders']}
    print(sorted(intruders))
    assert {(STATE_3, '/ftrc/replay_bag'), (PROBE, '/ftrc/replay_bag')} <= intruders
    assert all(node == '/ftrc/replay_bag' for _, node in intruders)
