"""The zygote (``--start fork``): single-threaded before every fork, supervision as with spawned nodes.

The unit-level tests start a real zygote (it imports rclpy, numpy and the
node modules, as in a run) through :class:`ftrc_runner.supervisor.Supervisor`
and fork small modules written into the test's folder (the zygote's working
folder is on its ``sys.path``, as ``python -m`` has it).  The network tests run
the paper's 16 processes in both modes and read the machine-readable record.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ftrc_core.scenario import load_scenario
from ftrc_core.simulator import simulate
from ftrc_runner.chaos_driver import held_fastdds_files
from ftrc_runner.forkclient import ForkServerError
from ftrc_runner.forkserver import NotForkSafe, check_fork_safe
from ftrc_runner.supervisor import StartMethod, Supervisor

from .ros_helpers import REPO, alive, child_pids, events, run_network, wait_for

SLEEPER = 'import os, time\nprint("up", os.environ.get("OPENBLAS_NUM_THREADS"), flush=True)\ntime.sleep(60)\n'
QUITTER = 'import sys\nprint("argv", sys.argv[1:], flush=True)\nraise SystemExit(3)\n'


def _threads(pid: int) -> int:
    return len(os.listdir(f'/proc/{pid}/task'))


def _forking(tmp_path: Path, env: dict[str, str] | None = None) -> Supervisor:
    (tmp_path / 'ftrc_test_sleeper.py').write_text(SLEEPER)
    (tmp_path / 'ftrc_test_quitter.py').write_text(QUITTER)
    return Supervisor(env=os.environ if env is None else env, cwd=tmp_path, start=StartMethod.FORK,
                      zygote_log=tmp_path / 'forkserver.log')


def test_the_zygote_has_one_thread_and_no_participant_though_rclpy_is_loaded(tmp_path):
    supervisor = _forking(tmp_path)
    try:
        assert supervisor.zygote is not None
        supervisor.zygote.wait_ready()
        zygote = supervisor.zygote.process.pid
        maps = Path(f'/proc/{zygote}/maps').read_text()
        assert 'librcl.so' in maps and 'libfastrtps' in maps and '_multiarray_umath' in maps
        assert _threads(zygote) == 1
        assert held_fastdds_files([zygote]) == set()  # no participant: no Fast DDS segment or port
        child = supervisor.spawn('sleeper', [sys.executable, '-m', 'ftrc_test_sleeper'], tmp_path / 's.log')
        assert wait_for(lambda: 'up' in child.tail(), 20)
        assert _threads(zygote) == 1  # checked again by the zygote right before each fork
        status = Path(f'/proc/{child.pid}/status').read_text()
        assert f'PPid:\t{zygote}\n' in status and Path(f'/proc/{child.pid}/comm').read_text() == 'sleeper\n'
        # The zygote's single-thread settings are not the node's (a fresh interpreter would not have them).
        assert f'up {os.environ.get("OPENBLAS_NUM_THREADS")}' in child.tail()
    finally:
        supervisor.stop(grace_s=1.0)


def test_a_thread_before_fork_is_refused_loudly(tmp_path):
    probe = ('import threading, time\nfrom ftrc_runner.forkserver import NotForkSafe, check_fork_safe\n'
             'threading.Thread(target=time.sleep, args=(5,), daemon=True).start()\n'
             'try:\n    check_fork_safe()\nexcept NotForkSafe as err:\n    print(err)\n')
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, timeout=60)
    assert '2 threads before fork' in done.stdout and 'refusing to fork' in done.stdout, done
    # OpenBLAS allowed its pool: the zygote has threads after its imports and says so instead of forking.
    supervisor = _forking(tmp_path, {**os.environ, 'OPENBLAS_NUM_THREADS': '2'})
    try:
        with pytest.raises(ForkServerError, match=r'threads after the imports.*not fork-safe'):
            supervisor.spawn('sleeper', [sys.executable, '-m', 'ftrc_test_sleeper'], tmp_path / 's.log')
    finally:
        supervisor.stop(grace_s=0.1)
    if _threads(os.getpid()) > 1:  # pytest's own process, when a plugin started a thread
        with pytest.raises(NotForkSafe):
            check_fork_safe()


def test_forked_nodes_exit_codes_signals_groups_and_logs_reach_the_supervisor(tmp_path):
    supervisor = _forking(tmp_path)
    try:
        sleeper = supervisor.spawn('sleeper', [sys.executable, '-m', 'ftrc_test_sleeper'], tmp_path / 's.log')
        quitter = supervisor.spawn('quitter', [sys.executable, '-m', 'ftrc_test_quitter', 'a', '--b'],
                                   tmp_path / 'q.log')
        assert wait_for(lambda: 'up' in sleeper.tail(), 20)
        assert os.getpgid(sleeper.pid) == sleeper.pid != os.getpgid(0)  # its own process group
        assert os.getsid(sleeper.pid) == sleeper.pid
        assert wait_for(lambda: not quitter.alive(), 10)
        assert "argv ['a', '--b']" in quitter.tail()
        assert [(d.label, d.returncode) for _, d in supervisor.newly_dead()] == [('quitter', 3)]
        supervisor.all_started()  # the zygote becomes the reaper: reports go on
        os.killpg(sleeper.pid, signal.SIGTERM)
        assert wait_for(lambda: not sleeper.alive(), 10)
        assert [(d.label, d.returncode) for _, d in supervisor.newly_dead()] == [('sleeper', -signal.SIGTERM)]
        late = supervisor.spawn('late', [sys.executable, '-m', 'ftrc_test_sleeper'], tmp_path / 'late.log')
        assert isinstance(late.process, subprocess.Popen)  # after the retirement: spawned
    finally:
        supervisor.stop(grace_s=1.0)
    assert supervisor.zygote is not None and supervisor.zygote.process.poll() is not None


PARENT = '''
import os, sys, time
from pathlib import Path
from ftrc_runner.supervisor import StartMethod, Supervisor
folder = Path(sys.argv[1])
supervisor = Supervisor(env=os.environ, cwd=folder, start=StartMethod.FORK, zygote_log=folder / 'z.log')
child = supervisor.spawn('child', [sys.executable, '-m', 'ftrc_test_sleeper'], folder / 'child.log')
if sys.argv[2] == 'retired':
    supervisor.all_started()
print(child.pid, supervisor.zygote.process.pid, flush=True)
time.sleep(60)
'''


@pytest.mark.parametrize('zygote', ['serving', 'retired'])
def test_forked_nodes_die_within_a_second_of_the_runners_sigkill(tmp_path, zygote):
    (tmp_path / 'ftrc_test_sleeper.py').write_text(SLEEPER)
    parent = subprocess.Popen([sys.executable, '-c', PARENT, str(tmp_path), zygote], stdout=subprocess.PIPE,
                              text=True, start_new_session=True)
    pids: list[int] = []
    try:
        assert parent.stdout is not None
        pids = [int(word) for word in parent.stdout.readline().split()]
        assert alive(pids) == pids
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=5)
        killed_at = time.monotonic()
        assert wait_for(lambda: not alive(pids), 1.0, interval_s=0.01), 'a node outlived its runner'
        print(f'child and zygote gone {time.monotonic() - killed_at:.3f} s after the SIGKILL of the runner')
    finally:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('mode', ['fork', 'spawn'])
def test_the_paper_network_is_ready_and_judged_alike_forked_or_spawned(tmp_path, mode):
    out = tmp_path / 'run'
    done = run_network(out, '--quiet', '--duration', '3', '--set', 'bag.record=false', '--start', mode,
                       timeout_s=120)
    assert done.returncode == 0, done.stderr
    record = events(out)
    spawned = next(e for e in record if e['event'] == 'spawned')
    assert spawned['start'] == mode and len(spawned['processes']) == 16
    zygote = (spawned['forkserver'] or {}).get('pid')
    assert (zygote is not None) == (mode == 'fork')
    connected = next(e for e in record if e['event'] == 'connected')
    summary = json.loads((out / 'summary.json').read_text())
    ready = summary['discovery_profile']['ready_s']
    assert set(ready) == {f'agent {i}' for i in (1, *range(3, 13), 14, 15)} | {
        'adversary 2', 'adversary 13', 'monitor'}
    assert connected['discovery_s'] == summary['discovery_s'] >= max(ready.values())
    # The verdict of either mode is the one the simulator gives the same run.
    scenario = load_scenario(REPO / 'scenarios' / 'paper.yaml').with_overrides({'duration_s': 3.0})
    verdict = simulate(scenario, record_states=False).verdict
    assert (summary['consensus_reached'], summary['invariant_held'], summary['within_bound']) == (
        True, verdict.invariant_held, True)
    assert verdict.t_consensus_s is not None
    assert abs(summary['t_consensus_s'] - verdict.t_consensus_s) <= 0.15 * verdict.t_consensus_s
    assert [e for e in record if e['event'] == 'died'] == []
    assert not alive([*child_pids(out), *([zygote] if zygote else [])])
    print(f'{mode}: discovery {summary["discovery_s"]:.2f} s, t_consensus {summary["t_consensus_s"]:.3f} s')
