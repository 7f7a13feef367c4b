"""The runner's engine in-process: summary, statuses, discovery, supervisor, events, the offline verdict.

No ROS node is started here: the coordinator's bookkeeping is fed synthetic
status messages, the supervisor spawns plain Python children.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import runpy
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ftrc_core.analysis import Condition, Judgement
from ftrc_core.run_options import NodeIdentity, Role, RunOptions
from ftrc_core.scenario import Scenario, load_scenario
from ftrc_core.summary import (
    AgentFigures,
    DiscoveryProfile,
    MonitorVerdict,
    ProcessUsage,
    Resources,
    RunFacts,
    SummaryError,
    build_summary,
)
from ftrc_core.timing import LatencyHistogram
from ftrc_core.views import node_parameters
from ftrc_runner.environment import DdsSettings, Discovery, RunnerError, Transport
from ftrc_runner.events import Event, EventLog, RunMarker, RunState
from ftrc_runner.output import node_command, prepare_output, process_label, write_params
from ftrc_runner.progress import (
    CLEAR_TO_END,
    DETAILS_AFTER_S,
    NODES_SHOWN,
    DiscoveryLine,
    discovery_view,
    render,
)
from ftrc_runner.run import RunRequest, plan_run
from ftrc_runner.shm import stale_fastdds_segments
from ftrc_runner.statuses import DiscoveryBook, NodeStatus, decode_status, status_sources
from ftrc_runner.supervisor import ORPHANED_AT_BIRTH, Supervisor, parent_death_preexec
from ftrc_runner.viewer import LAYOUT, spawn_viewer, viewer_died
from ftrc_viewer.plan import DEFAULT_PORT
from ftrc_viewer.ports import port_is_free

from .conftest import SCENARIOS
from .ros_helpers import alive, wait_for

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def paper() -> Scenario:
    return load_scenario(SCENARIOS / 'paper.yaml')


# --- the summary ------------------------------------------------------------------------------------

#: summary.json keys that docs/runner.md promises.
OLD_KEYS = {'v0', 'bound_s', 't_consensus_s', 'v_final', 'invariant_held', 'consensus_reached',
            'within_bound', 'lower_bound_s', 'largest_violation', 'decay_slope', 'epsilon',
            'sampling_band', 'achieved_rate_hz', 'late_tick_fraction', 'dropped_non_finite',
            'stale_values', 'agents_reporting', 'bag', 'simulated', 'scenario', 'name', 'rate_hz',
            'duration_s', 'domain_id', 'discovery_s', 'discovery_profile', 'processes',
            'nodes_per_process', 'executor', 'node_io', 'died', 'monitor_samples', 'intruders',
            'silent_at_end', 'resources', 'hop_latency_ms', 'tick_lateness_ms', 'hop_latency_under_2ms'}


def _histogram(delays_ns: list[int]) -> LatencyHistogram:
    histogram = LatencyHistogram()
    for delay in delays_ns:
        histogram.add(delay)
    return histogram


def _summary(paper: Scenario, tmp_path: Path, verdict: MonitorVerdict | None):
    agents = [AgentFigures(agent=i, achieved_rate_hz=49.0 + i / 10, late_tick_fraction=i / 1000,
                           dropped_non_finite=0, stale_values=i,
                           hop_latency=_histogram([100_000 * i, 3_000_000]),
                           tick_lateness=_histogram([50_000]))
              for i in paper.normal_ids]
    agents.append(AgentFigures(agent=paper.adversary_ids[0]))  # not a normal agent: left out
    start = {'monitor': ProcessUsage(1.0, 80.0)}
    end = {'monitor': ProcessUsage(2.0, 90.0), 'agent 1': ProcessUsage(0.5, 40.0)}
    resources = Resources.between(start, end, 4.0)
    return build_summary(paper, verdict=verdict, agents=agents,
                         simulated={'t_consensus_s': 2.5, 'v_final': 0.3, 'invariant_held': True},
                         facts=RunFacts(42, 1.25, 16, RunOptions(stale_after_s=0.25), tmp_path),
                         discovery=DiscoveryProfile({'agent 1': 0.5}, {'agent 1': 0.75},
                                                    {'agent 1': ('/x',)}),
                         resources=resources)


def test_the_summary_keeps_every_old_key_and_merges_the_agents_figures(paper, tmp_path):
    verdict = MonitorVerdict.from_json({'v0': 30.0, 'bound_s': 3.0, 'lower_bound_s': 1.5,
                                        't_consensus_s': 2.4, 'v_final': 0.2, 'largest_violation': 0.01,
                                        'decay_slope': -11.0, 'invariant_held': True,
                                        'consensus_reached': True, 'within_bound': True,
                                        'samples': 500, 'silent_at_end': [7], 'bag': '/b',
                                        'intruders': [{'topic': '/t', 'node': '/evil', 'first_seen_s': 1.0}]})
    data = _summary(paper, tmp_path, verdict).as_json()
    json.dumps(data)  # plain JSON
    assert set(data) >= OLD_KEYS
    assert data['agents_reporting'] == 13
    assert set(data['achieved_rate_hz']) == {str(i) for i in paper.normal_ids}
    assert data['hop_latency_ms']['samples'] == 26  # two delays from each of the 13 normal agents
    assert data['hop_latency_under_2ms'] == pytest.approx(13 / 26)  # 0.1-1.5 ms in, the 3 ms ones out
    assert data['resources']['cpu_cores_by_process'] == {'monitor': 0.25}  # agent 1 has no first sample
    assert data['resources']['rss_mib_total'] == 130.0
    assert data['silent_at_end'] == [7] and data['bag'] == '/b' and data['domain_id'] == 42
    assert data['intruders'] == [{'topic': '/t', 'node': '/evil', 'first_seen_s': 1.0}]
    assert data['invariance'] is None  # the monitor gave no three-state conditions here


def test_the_summary_text_says_what_the_monitor_found(paper, tmp_path):
    verdict = MonitorVerdict.from_json({'v0': 30.0, 'bound_s': 3.0, 't_consensus_s': 2.4, 'v_final': 0.2,
                                        'largest_violation': 0.0, 'invariant_held': True,
                                        'consensus_reached': True, 'within_bound': False,
                                        'silent_at_end': [7]})
    text = _summary(paper, tmp_path, verdict).text()
    lines = text.splitlines()
    assert lines[0] == 'summary' and lines[1] == '  V(0)                30.0000'
    assert '  consensus           V <= 1 from t = 2.400 s (NOT within the bound; simulated 2.500 s)' in lines
    assert '  agents              13 reporting, rate 49.1-50.5 Hz (target 50), late ticks 1.50% at most' \
        in lines
    assert '  silent at the end   agents [7] (no state for 0.25 s)' in lines
    assert lines[-1] == f'  summary             {tmp_path / "summary.json"}'


def test_conditions_not_judged_are_said_so_not_called_failures(paper, tmp_path):
    verdict = MonitorVerdict.from_json({
        'v0': 30.0, 'bound_s': 3.0, 't_consensus_s': None, 'v_final': 25.0, 'largest_violation': 0.0,
        'invariant_held': True, 'consensus_reached': False, 'within_bound': False,
        'consensus': {'state': 'not_judged', 'from_s': 0.0, 'to_s': 0.6,
                      'reason': 'the record ends at t = 0.6 s'},
        'invariance': {'state': 'held', 'from_s': 0.0, 'to_s': 0.6, 'reason': 'within'}})
    assert verdict.conditions['consensus'] == Condition(Judgement.NOT_JUDGED, 0.0, 0.6,
                                                        'the record ends at t = 0.6 s')
    summary = _summary(paper, tmp_path, verdict)
    text = summary.text()
    assert 'consensus           not judged (the record ends at t = 0.6 s)' in text and 'NOT' not in text
    assert summary.as_json()['consensus']['state'] == 'not_judged'


def test_a_run_without_a_verdict_still_summarises(paper, tmp_path):
    summary = _summary(paper, tmp_path, None)
    assert summary.as_json()['v0'] is None and 'V(0)' not in summary.text()
    empty = MonitorVerdict.from_json({'samples': 0, 'error': 'no state of any normal agent was received'})
    assert 'no figures: no state of any normal agent' in _summary(paper, tmp_path, empty).text()


@pytest.mark.parametrize(('data', 'words'), [
    ([], 'must be a JSON object'),
    ({'v0': 'big'}, 'v0: must be a number'),
    ({'invariant_held': 1}, 'invariant_held: must be true, false or null'),
    ({'consensus': {'state': 'maybe'}}, 'consensus.state: must be one of held, violated, not_judged'),
    ({'silent_at_end': ['7']}, 'silent_at_end: must be a list of agent ids'),
])
def test_a_malformed_verdict_is_refused_naming_the_key(data, words):
    with pytest.raises(SummaryError, match=words):
        MonitorVerdict.from_json(data)


# --- statuses and discovery ---------------------------------------------------------------------------

def _status(source_label: str, paper: Scenario, **fields) -> NodeStatus:
    source = next(s for s in status_sources(paper) if s.label == source_label)
    status = decode_status(source, json.dumps(fields))
    assert status is not None
    return status


def test_statuses_are_decoded_once_into_typed_records(paper):
    sources = {s.label: s for s in status_sources(paper)}
    assert len(sources) == paper.n + 1 and sources['adversary 13'].topic == '/ftrc/agent_13/status'
    histogram = _histogram([120_000, 480_000]).to_sparse()
    agent = decode_status(sources['agent 3'], json.dumps({
        'role': 'agent', 'ready': True, 'missing': [], 'finished': True, 'achieved_rate_hz': 50,
        'late_tick_fraction': 0.01, 'dropped_non_finite': 2, 'stale_values': True, 'hop_latency': histogram,
        'pid': 1234, 'run': 'r1'}))
    assert agent is not None and agent.ready and agent.finished and agent.pid == 1234 and agent.run == 'r1'
    assert agent.figures is not None and agent.figures.agent == 3 and agent.figures.achieved_rate_hz == 50.0
    assert agent.figures.stale_values is None  # a bool is not a count
    assert agent.figures.hop_latency is not None and agent.figures.hop_latency.count == 2
    adversary = decode_status(sources['adversary 13'], '{"role": "adversary", "ready": true, "sent": 9}')
    assert adversary is not None and adversary.figures is None
    monitor = decode_status(sources['monitor'], '{"role": "monitor", "ready": "yes", "error": "disk full"}')
    assert monitor is not None and not monitor.ready and monitor.error == 'disk full'
    assert decode_status(sources['agent 1'], 'not json') is None
    assert decode_status(sources['agent 1'], '[1, 2]') is None


def test_discovery_bookkeeping_follows_the_statuses(paper):
    book = DiscoveryBook(['agent 1', 'adversary 2', 'monitor'], began_s=100.0)
    assert not book.connected and book.progress().started == 0
    assert book.failure() == ('agent 1: no status received; adversary 2: no status received; '
                              'monitor: no status received')
    book.observe(_status('agent 1', paper, ready=False, missing=['/ftrc/agent_2/g']), 100.5)
    book.observe(_status('adversary 2', paper, ready=True), 100.6)
    progress = book.progress()
    assert (progress.started, progress.ready, progress.of) == (2, 1, 3)
    assert dict(progress.waiting) == {'agent 1': ('/ftrc/agent_2/g',)} and progress.waiting_count == 1
    assert 'agent 1: has not heard /ftrc/agent_2/g' in book.failure()
    book.observe(_status('agent 1', paper, ready=True), 101.25)
    assert not book.connected  # the monitor is still missing
    book.observe(_status('monitor', paper, ready=True), 102.0)
    assert book.connected and book.failure() == ''
    profile = book.profile()
    assert dict(profile.first_status_s) == {'adversary 2': pytest.approx(0.6), 'agent 1': 0.5, 'monitor': 2.0}
    assert dict(profile.ready_s) == {'adversary 2': pytest.approx(0.6), 'agent 1': 1.25, 'monitor': 2.0}
    # What the last three ready waited for in their last status before being ready.
    assert dict(profile.last_missing) == {'adversary 2': (), 'agent 1': ('/ftrc/agent_2/g',), 'monitor': ()}
    # A node that reports not ready again after being ready keeps its first ready time.
    book.observe(_status('agent 1', paper, ready=False, missing=['/x']), 103.0)
    assert not book.connected and book.profile().ready_s['agent 1'] == 1.25


def test_the_plan_splits_leader_and_follower(paper):
    dds = DdsSettings(5)
    leader = plan_run(RunRequest(paper, RunOptions(), dds, only='agents:9-15,monitor', out=Path('/tmp/x')))
    follower = plan_run(RunRequest(paper, RunOptions(), dds, only='agents:1-8', out=Path('/tmp/y')))
    assert leader.leader and not follower.leader
    assert len(leader.expected) == paper.n + 1  # the leader waits for the whole scenario
    assert follower.expected == tuple(f'{"adversary" if i == 2 else "agent"} {i}' for i in range(1, 9))
    assert leader.nodes[0].role is Role.MONITOR


# --- environment, output, events ------------------------------------------------------------------------

def test_dds_settings(tmp_path):
    with pytest.raises(RunnerError, match='--transport udp needs --discovery subnet'):
        DdsSettings(3, Discovery.LOCALHOST, Transport.UDP)
    env = DdsSettings(7).environment({'FASTRTPS_DEFAULT_PROFILES_FILE': '/other.xml', 'FTRC_EXECUTOR': 'x',
                                      'HOME': '/root'})
    assert env['ROS_DOMAIN_ID'] == '7'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'].endswith('fastdds_localhost.xml')
    assert env['HOME'] == '/root' and Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).exists()
    mine = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/other.xml'}
    DdsSettings(8, Discovery.SUBNET).apply(mine)
    assert mine == {'ROS_DOMAIN_ID': '8', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}


def test_params_files_never_hold_yaml_aliases(paper, tmp_path):
    options = RunOptions(nodes_per_process=7)
    host = NodeIdentity(Role.HOST, (1, 3, 4, 5, 6, 7, 8))
    shared = [1, 2, 3]
    path = write_params(tmp_path, host, {'agent_ids': shared, 'also': shared, **options.to_parameters()})
    text = path.read_text()
    assert '&' not in text and '*' not in text  # rcl refuses anchors and aliases
    assert yaml.safe_load(text) == {'/ftrc/agents_1_8': {'ros__parameters': {
        'agent_ids': shared, 'also': shared, **options.to_parameters()}}}
    assert node_command('py', host, path)[:6] == ['py', '-m', 'ftrc_agent.agent_host', '--ros-args',
                                                         '-r', '__node:=agents_1_8']
    assert process_label(host) == 'agents 1,3,4,5,6,7,8'


def test_the_output_folder_is_checked_up_front(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(RunnerError, match='exists and is not empty'):
        prepare_output(tmp_path / 'full', 0)
    with pytest.raises(RunnerError, match='free on its disk'):
        prepare_output(tmp_path / 'run', 1e18)
    assert prepare_output(tmp_path / 'ok', 0).is_dir() and (tmp_path / 'latest').resolve() == tmp_path / 'ok'


def test_events_are_on_disk_as_they_happen_and_the_marker_says_how_the_run_ended(tmp_path):
    with EventLog(tmp_path / 'events.jsonl') as events:
        events.emit(Event.START, start_ns=5, out=tmp_path)
        line = json.loads((tmp_path / 'events.jsonl').read_text().splitlines()[-1])  # read while still open
        assert line['event'] == 'start' and line['start_ns'] == 5 and line['out'] == str(tmp_path)
    marker = RunMarker.begin(tmp_path)
    on = json.loads((tmp_path / 'run.json').read_text())
    assert on['state'] == 'running' and on['pid'] == os.getpid() and on['ended_utc'] is None
    for code, state in ((0, RunState.COMPLETED), (1, RunState.FAILED), (130, RunState.INTERRUPTED)):
        assert marker.end(code, 'why').state is state
        assert json.loads((tmp_path / 'run.json').read_text())['exit_code'] == code
    assert not list(tmp_path.glob('*.partial'))


def test_a_full_disk_stops_the_event_stream_not_the_run():
    full = Path('/dev/full')  # every write fails with ENOSPC
    if not full.exists():
        pytest.skip('/dev/full is not there to stand for a full disk')
    events = EventLog(full)
    events.emit(Event.RUN, pid=1)
    assert events.error is not None and "'run' event" in events.error and 'No space left' in events.error
    first = events.error
    events.emit(Event.PROGRESS, t=1.0, v=None)  # neither raises nor replaces the first reason
    events.close()
    assert events.error == first


# --- the supervisor ---------------------------------------------------------------------------------------

SLEEPER = 'import signal, sys, time\n{setup}\nprint("up", flush=True)\ntime.sleep(60)\n'


def _sleeper(setup: str = '') -> list[str]:
    return [sys.executable, '-c', SLEEPER.format(setup=setup)]


def test_the_supervisor_spawns_watches_stops_and_reaps(tmp_path):
    supervisor = Supervisor(env=os.environ, cwd=tmp_path)
    polite = supervisor.spawn('polite', _sleeper(), tmp_path / 'polite.log')
    stubborn = supervisor.spawn('stubborn', _sleeper('signal.signal(signal.SIGINT, signal.SIG_IGN)'),
                                tmp_path / 'stubborn.log')
    quitter = supervisor.spawn('quitter', [sys.executable, '-c', 'raise SystemExit(3)'], tmp_path / 'q.log')
    try:
        assert wait_for(lambda: 'up' in polite.tail() and 'up' in stubborn.tail(), 20)
        assert os.getpgid(polite.pid) == polite.pid != os.getpgid(0)  # its own process group
        assert wait_for(lambda: not quitter.alive(), 10)
        deaths = [death for _, death in supervisor.newly_dead()]
        assert [(d.label, d.returncode) for d in deaths] == [('quitter', 3)]
        assert supervisor.newly_dead() == []  # reported once
        usage = supervisor.usage()
        assert set(usage) == {'polite', 'stubborn'} and all(u.rss_mib > 1 for u in usage.values())
        began = time.monotonic()
        killed = supervisor.stop(grace_s=1.0)
        assert [c.label for c in killed] == ['stubborn'] and time.monotonic() - began < 5
        assert all(c.process.returncode is not None for c in supervisor.children)  # reaped: no zombie
        assert polite.process.returncode == -signal.SIGINT or polite.process.returncode == 1
        assert stubborn.process.returncode == -signal.SIGKILL
    finally:
        supervisor.stop(grace_s=0.1)


PARENT = '''
import sys, time
from pathlib import Path
from ftrc_runner.supervisor import Supervisor
sleeper = [sys.executable, '-c', 'import time; time.sleep(60)']
child = Supervisor(env={}, cwd=Path('.')).spawn('child', sleeper, Path(sys.argv[1]))
print(child.pid, flush=True)
time.sleep(60)
'''


def test_a_child_dies_within_a_second_of_its_supervisors_sigkill(tmp_path):
    parent = subprocess.Popen([sys.executable, '-c', PARENT, str(tmp_path / 'child.log')],
                              stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert alive([child]) == [child]
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=5)
        killed_at = time.monotonic()
        assert wait_for(lambda: not alive([child]), 1.0, interval_s=0.01), 'the orphan outlived its runner'
        print(f'child gone {time.monotonic() - killed_at:.3f} s after the SIGKILL of its parent')
    finally:
        for pid in (parent.pid, locals().get('child')):
            if pid:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


def test_a_child_whose_parent_is_already_gone_exits_at_once(tmp_path):
    """The race: the runner dies between the fork and prctl; the child sees another parent and leaves."""
    wrong_parent = os.getpid() + 1_000_000  # not our pid: as if we were gone and the child reparented
    arm = parent_death_preexec(wrong_parent)
    process = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],
                               preexec_fn=arm)  # noqa: PLW1509 - the code under test
    assert process.wait(timeout=10) == ORPHANED_AT_BIRTH


def test_the_cleaner_outlives_its_runner_then_ends(tmp_path):
    runner = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(1.0)'])
    cleaner = subprocess.Popen([sys.executable, '-m', 'ftrc_runner.cleaner', str(runner.pid), '--children',
                                str(tmp_path / 'processes.json')])
    try:
        time.sleep(0.5)
        assert cleaner.poll() is None  # still waiting for the runner
        runner.wait(timeout=10)
        assert cleaner.wait(timeout=10) == 0
    finally:
        cleaner.kill()


def test_stale_segments_are_those_whose_lock_nobody_holds(tmp_path):
    import fcntl

    (tmp_path / 'fastrtps_dead').write_bytes(b'')
    (tmp_path / 'fastrtps_dead_el').write_bytes(b'')
    (tmp_path / 'fastrtps_live_el').write_bytes(b'')
    with (tmp_path / 'fastrtps_live_el').open('rb') as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        assert stale_fastdds_segments(tmp_path) == [tmp_path / 'fastrtps_dead_el']


# --- the verb refuses bad input before anything starts -----------------------------------------------

@pytest.mark.parametrize(('args', 'words'), [
    (['--node-io', 'callback', '--nodes-per-process', '7'], '--node-io callback needs --nodes-per-process 1'),
    (['--set', 'graph.k=3'], 'unsound scenario'),
    (['--only', 'agents:1-4', '--nodes-per-process', '7'], 'select all of them or none'),
    (['--discovery', 'localhost', '--transport', 'udp'], '--transport udp needs'),
    (['--end-grace', '-1'], 'end_grace_s: must be a finite number >= 0'),
])
def test_the_verb_refuses_bad_input_before_any_file_or_process(tmp_path, capsys, args, words):
    main = runpy.run_path(str(REPO / 'scripts' / 'run_network.py'), run_name='run_network')['main']
    assert main([*args, '--out', str(tmp_path / 'run'), '--domain-id', '3']) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


# --- the discovery progress line -----------------------------------------------------------------------

def _discovering(paper):
    """A book of the paper network after three statuses: agent 1 waits for two in-edges, adversary 2 ready."""
    book = DiscoveryBook([s.label for s in status_sources(paper)], began_s=50.0)
    book.observe(_status('agent 1', paper, ready=False, missing=['/ftrc/agent_5/g', '/ftrc/agent_13/g/to_1']),
                 50.4)
    book.observe(_status('adversary 2', paper, ready=True), 50.5)
    book.observe(_status('agent 3', paper, ready=True), 50.6)
    return book


def test_the_discovery_line_counts_then_names_who_is_silent_and_what_the_waiting_miss(paper):
    book = _discovering(paper)
    early = render(discovery_view(book, 51.0))
    assert early == 'run: discovery  1.0 s: 3/16 nodes started, 2/16 ready'  # counts only at first
    late = render(discovery_view(book, 50.0 + DETAILS_AFTER_S + 0.5))
    assert late.startswith('run: discovery  3.5 s: 3/16 nodes started, 2/16 ready; no status yet: ')
    silent = [s.label for s in status_sources(paper) if s.label not in ('agent 1', 'adversary 2', 'agent 3')]
    named = ', '.join(silent[:NODES_SHOWN])
    assert f'no status yet: {named} (+{len(silent) - NODES_SHOWN} more nodes)' in late
    assert late.endswith('; agent 1 misses agent_5/g, agent_13/g/to_1')
    event = discovery_view(book, 53.5).as_event()
    waiting = {'agent 1': ['/ftrc/agent_5/g', '/ftrc/agent_13/g/to_1']}
    assert json.loads(json.dumps(event)) == {'started': 3, 'ready': 2, 'of': 16, 'waiting_count': 1,
                                             'waiting': waiting, 'silent': silent}
    for label in silent:
        book.observe(_status(label, paper, ready=True), 54.0)
    book.observe(_status('agent 1', paper, ready=True), 54.0)
    assert render(discovery_view(book, 54.5)) == 'run: discovery  4.5 s: 16/16 nodes started, 16/16 ready'


def test_on_a_terminal_the_discovery_line_is_redrawn_in_place_within_the_width(paper):
    book, screen = _discovering(paper), io.StringIO()
    with DiscoveryLine(screen, tty=True, columns=lambda: 60) as line:
        for k in range(25):  # 0.0 .. 4.8 s, as the runner's 0.2 s polls
            line.show(discovery_view(book, 50.0 + 0.2 * k))
        assert '\n' not in screen.getvalue(), 'one line, redrawn'
    text = screen.getvalue()
    draws = text.rstrip('\n').split('\r')[1:]
    assert text.startswith('\r') and text.endswith(CLEAR_TO_END + '\n')  # ended once, on leaving
    assert len(draws) == 25 and all(d.endswith(CLEAR_TO_END) for d in draws)
    assert all(len(d.removesuffix(CLEAR_TO_END)) <= 59 for d in draws), 'a full-width line would wrap'
    assert draws[0].startswith('run: discovery  0.0 s: 3/16')
    assert draws[-1].startswith('run: discovery  4.8 s:')
    assert draws[-1].removesuffix(CLEAR_TO_END).endswith('...')  # the details, cut to the width
    same = io.StringIO()
    with DiscoveryLine(same, tty=True, columns=lambda: 200) as line:
        for _ in range(3):
            line.show(discovery_view(book, 51.0))
    assert same.getvalue().count('\r') == 1, 'an unchanged line is not redrawn'


def test_in_a_log_the_discovery_line_is_printed_once_a_second(paper):
    book, log = _discovering(paper), io.StringIO()
    with DiscoveryLine(log, tty=False) as line:
        for k in range(24):  # 0.0 .. 4.6 s every 0.2 s: lines at 0, 1, 2, 3, 4 s
            line.show(discovery_view(book, 50.0 + 0.2 * k))
    lines = log.getvalue().splitlines(keepends=True)
    assert '\r' not in log.getvalue() and CLEAR_TO_END not in log.getvalue()
    assert [ln[:22] for ln in lines] == [f'run: discovery  {t:.1f} s:' for t in (0, 1, 2, 3, 4)]
    assert all(ln.endswith('\n') for ln in lines)
    assert 'no status yet' not in lines[2] and 'agent 1 misses agent_5/g' in lines[3]  # details from 3 s
    quiet = io.StringIO()
    with DiscoveryLine(quiet, tty=True, quiet=True) as line:
        line.show(discovery_view(book, 51.0))
    assert quiet.getvalue() == '', '--quiet shows nothing'


def test_the_line_is_there_from_the_first_spawn_on(paper):
    book, log, screen = _discovering(paper), io.StringIO(), io.StringIO()
    for stream, tty in ((log, False), (screen, True)):
        line = DiscoveryLine(stream, tty=tty, columns=lambda: 100)
        for k in range(16):  # 16 spawns over 0.75 s, then discovery polls from 0.8 s on
            line.spawning(k + 1, 16, 0.05 * k)
        line.close()
        with line:
            for k in range(4, 11):
                line.show(discovery_view(book, 50.0 + 0.2 * k))
    lines = log.getvalue().splitlines()
    assert lines == ['run: discovery  0.0 s: 1/16 nodes spawned',  # at once, then on the grid of 1 s
                     'run: discovery  1.0 s: 3/16 nodes started, 2/16 ready',
                     'run: discovery  2.0 s: 3/16 nodes started, 2/16 ready']
    drawn = screen.getvalue()
    assert drawn.startswith('\rrun: discovery  0.0 s: 1/16 nodes spawned' + CLEAR_TO_END)
    assert drawn.count('\n') == 2  # the spawning line ended, then the discovery line
    assert '16/16 nodes spawned' + CLEAR_TO_END + '\n\rrun: discovery  0.8 s: 3/16 nodes started' in drawn


# --- the Foxglove viewer ---------------------------------------------------------------------------------

def _verb():
    return runpy.run_path(str(REPO / 'scripts' / 'run_network.py'), run_name='run_network')


def test_a_foxglove_port_in_use_is_refused_before_any_file_or_process(tmp_path, capsys):
    main = _verb()['main']
    with socket.socket() as held:
        held.bind(('127.0.0.1', 0))
        held.listen()
        port = held.getsockname()[1]
        assert main(['--foxglove-port', str(port), '--out', str(tmp_path / 'run'), '--domain-id', '3']) == 2
    err = capsys.readouterr().err
    assert f'error: --foxglove-port {port}: 127.0.0.1:{port} is in use; choose another port' in err
    assert not (tmp_path / 'run').exists()
    assert main(['--foxglove-port', '65536', '--out', str(tmp_path / 'run'), '--domain-id', '3']) == 2
    assert '--foxglove-port 65536: must be an integer in 0..65535' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


@pytest.mark.parametrize(('args', 'port'), [([], None), (['--foxglove'], DEFAULT_PORT),
                                            (['--foxglove-port', '9000'], 9000),
                                            (['--foxglove', '--foxglove-port', '0'], 0)])
def test_foxglove_port_alone_implies_foxglove(args, port):
    verb = _verb()
    parser = argparse.ArgumentParser()
    verb['add_arguments'](parser)
    assert verb['request_from_args'](parser.parse_args([*args, '--domain-id', '3'])).foxglove_port == port


def test_the_viewer_is_started_with_the_monitors_parameters_and_its_death_is_a_warning(tmp_path, capsys):
    supervisor = Supervisor(env=os.environ, cwd=tmp_path)
    scenario_file = tmp_path / 'scenario.yaml'
    # /bin/false stands for the interpreter: the command is checked, nothing of ROS starts.
    entry = spawn_viewer(supervisor, tmp_path, python='/bin/false', options=RunOptions(), port=0,
                         scenario_file=scenario_file)
    printed = capsys.readouterr().out
    section = yaml.safe_load((tmp_path / 'params' / 'viewer.yaml').read_text())['/ftrc/viewer']
    params = section['ros__parameters']
    port = params['port']
    assert 0 < port <= 65535 and port_is_free(port), 'port 0 is resolved to a free port, so it can be printed'
    assert printed == f'run: Foxglove: open connection ws://127.0.0.1:{port} (layout {LAYOUT})\n'
    assert LAYOUT == 'docs/foxglove/ftrc.json'
    assert (REPO / LAYOUT).is_file()
    monitor = node_parameters(NodeIdentity(Role.MONITOR), RunOptions(), scenario_file=str(scenario_file))
    assert params == {**monitor, 'port': port}
    assert entry == {'label': 'viewer', 'node': 'viewer', 'pid': supervisor.children[0].pid,
                     'log': str(tmp_path / 'logs' / 'viewer.log')}
    assert supervisor.children[0].process.args == [
        '/bin/false', '-m', 'ftrc_viewer.foxglove_node', '--ros-args', '-r', '__node:=viewer',
        '--params-file', str(tmp_path / 'params' / 'viewer.yaml')]
    assert wait_for(lambda: not supervisor.children[0].alive(), 10)
    (child, death), = supervisor.newly_dead()
    with EventLog(tmp_path / 'events.jsonl') as events:
        assert viewer_died(child, death, events)
    died = json.loads((tmp_path / 'events.jsonl').read_text())
    assert (died['event'], died['label'], died['returncode'], died['fatal']) == ('died', 'viewer', 1, False)
    assert 'warning: the Foxglove viewer' in capsys.readouterr().err
    other = supervisor.spawn('agent 1', ['/bin/false'], tmp_path / 'a.log')
    assert wait_for(lambda: not other.alive(), 10)
    (child, death), = supervisor.newly_dead()
    with EventLog(tmp_path / 'other.jsonl') as events:
        assert not viewer_died(child, death, events), 'only the viewer'
    supervisor.stop()
