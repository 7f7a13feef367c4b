"""Records that end early: the start recovered, V(0) from the scenario, and monitors SIGKILLed for real.

Unit tests: the simulator's states as a recorder receives them.  Real processes (``ros``, ``slow``;
under ``flock /tmp/ftrc/ros.lock``): 3 s paper runs whose monitor is SIGKILLed at a moment set on
the runner's ``start`` event; ``analyze_bag.py --json`` on the bag left must claim no violation or
failure to converge (none happened), give the scenario's V(0), the interval covered and the start.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ftrc_cli.bag_analysis import text_report
from ftrc_core.analysis import Judgement, Verdict
from ftrc_core.offline import OfflineVerdict, Series, StatusClock, judge_recorded, recover_start
from ftrc_core.scenario import Scenario, load_scenario, parse_scenario_text
from ftrc_core.simulator import simulate
from ftrc_ros.recording import read_run
from ftrc_runner.offline import judge_recording

from .ros_helpers import REPO, LiveRun, events, find_event, run_marker, run_network, wait_for

DURATION_S = 3.0  # consensus at about 1.7 s, the bound 3.07 s: a kill at 2 s may see consensus


@pytest.fixture(scope='module')
def paper() -> Scenario:
    return load_scenario(REPO / 'scenarios' / 'paper.yaml')


def _recorded(scenario: Scenario, start_ns: int, until_s: float) -> dict[int, Series]:
    """The simulator's trajectories as a recorder would have received them, up to ``until_s``."""
    run = simulate(scenario)
    assert run.states is not None
    keep = run.times <= until_s
    stamps = start_ns + (run.times[keep] * 1e9).astype(np.int64) + LATENCY_NS  # 1 ms after each step
    return {i: (stamps, run.states[keep, i - 1]) for i in range(1, scenario.n + 1)}


START = 1_700_000_000_000_000_000
LATENCY_NS = 1_000_000


def _before_start(scenario: Scenario, series: dict[int, Series], lead_s: float) -> dict[int, Series]:
    """``series`` with the agents' ``x_i(0)`` published at every step for ``lead_s`` [s] before the start."""
    dt_ns = round(scenario.dt_s * 1e9)
    steps = round(lead_s / scenario.dt_s)
    early = START - dt_ns * np.arange(steps, 0, -1) + LATENCY_NS
    return {i: (np.concatenate([early, t]),
                np.concatenate([np.full(steps, scenario.initial_states[i - 1]), x]))
            for i, (t, x) in series.items()}


def _judge(scenario: Scenario, series: dict[int, Series], **options: Any) -> tuple[OfflineVerdict, Verdict]:
    judged = judge_recorded(scenario, series, **options)
    assert judged.verdict is not None and judged.coverage is not None
    return judged, judged.verdict


def _kinds(judged: OfflineVerdict) -> list[str]:
    assert judged.coverage is not None
    return [r.kind for r in judged.coverage.reasons]


def _status_clocks(scenario: Scenario, until_s: float, period_s: float = 0.5) -> list[StatusClock]:
    """Every normal agent's status each ``period_s`` after the start, received 1 ms after it is sent."""
    sent = np.arange(period_s, until_s, period_s)
    return [StatusClock(a, START + round(t * 1e9) + LATENCY_NS, float(t)) for a in scenario.normal_ids
            for t in sent]


def test_the_start_is_recovered_from_the_statuses_else_from_the_first_state_change(paper):
    series = _before_start(paper, _recorded(paper, START, paper.duration_s), 1.0)
    told, known = _judge(paper, series, start_ns=START)
    by_status = _judge(paper, series, start_ns=None, statuses=_status_clocks(paper, paper.duration_s))
    by_change = _judge(paper, series, start_ns=None)
    assert (told.start.source, by_status[0].start.source, by_change[0].start.source) == (
        '/ftrc/start', 'agent status', 'first state change')
    assert by_status[0].start.start_ns == START + LATENCY_NS  # late by the status's latency
    assert START <= (by_change[0].start.start_ns or 0) <= START + round(paper.dt_s * 1e9) + LATENCY_NS
    for judged, verdict in (by_status, by_change):
        assert verdict.start_source == judged.start.source
        assert any(f'recovered from the {judged.start.source}' in p for p in judged.problems)
        assert _kinds(judged) == ['missing_start']
        for key in ('invariance', 'consensus', 'bound'):
            assert getattr(verdict, key).state is getattr(known, key).state is Judgement.HELD
        assert verdict.v0 == known.v0 and verdict.t_consensus_s and known.t_consensus_s
        # one step at most: the grid moves with the start
        assert abs(verdict.t_consensus_s - known.t_consensus_s) <= 1.01 * paper.dt_s
    assert not told.problems and _kinds(told) == []


def test_statuses_outside_the_experiment_do_not_give_a_start(paper):
    clocks = [StatusClock(1, START + 10**9, 0.0), StatusClock(1, START + 9 * 10**9, paper.duration_s)]
    assert recover_start(paper, {}, start_ns=None, statuses=clocks).source is None


def test_a_record_with_no_start_and_no_state_change_is_judged_without_a_time_origin(paper):
    before = _before_start(paper, _recorded(paper, START, -1.0), 1.0)
    judged, verdict = _judge(paper, before, start_ns=None)
    assert judged.start.source is None and verdict.start_source is None
    assert any('no start recovered' in p for p in judged.problems)
    assert verdict.invariance.state is Judgement.HELD  # the states are x(0): no false excursion
    assert verdict.consensus.state is verdict.bound.state is Judgement.NOT_JUDGED
    assert 'no start time' in verdict.consensus.reason and 'no start time' in verdict.bound.reason
    assert verdict.v0 == pytest.approx(30.661, abs=1e-3)


def test_a_record_that_ends_before_the_start_judges_nothing_but_knows_v0(paper):
    before = _before_start(paper, _recorded(paper, START, -1.0), 1.0)
    judged, verdict = _judge(paper, before, start_ns=START + 100_000_000)  # the start message came early
    figures: dict[str, Any] = judged.as_dict()
    assert verdict.v0 == pytest.approx(30.661, abs=1e-3) and verdict.v0_source == 'scenario'
    for key in ('invariance', 'consensus', 'bound'):
        assert figures[key]['state'] == 'not_judged', figures[key]
    assert figures['record_end_s'] < 0 and figures['missing']['missing_s'] == paper.duration_s
    assert 'ends_early' in [r['kind'] for r in figures['missing']['reasons']]
    assert any('no state after the start' in p for p in judged.problems)


def test_an_agent_heard_one_sample_late_keeps_the_scenarios_v0(paper):
    series = _recorded(paper, START, paper.duration_s)
    late = paper.normal_ids[0]
    series[late] = (series[late][0][1:], series[late][1][1:])  # its x(0) lost: first heard at t = dt
    _, verdict = _judge(paper, series, start_ns=START)
    assert verdict.v0 == pytest.approx(30.661, abs=1e-3) and verdict.v0_source == 'scenario'
    assert verdict.initial_check is not None
    # every message lands 1 ms after its step, so the agent's first (the k = 1 state) is held from t = 2 dt
    assert verdict.initial_check.t_s == pytest.approx(2 * paper.dt_s) and not verdict.initial_check.mismatch
    assert verdict.invariant_held and verdict.consensus_reached and verdict.within_bound


def test_a_first_observation_far_from_the_scenario_is_reported_as_a_mismatch(paper):
    series = _recorded(paper, START, paper.duration_s)
    top = max(paper.normal_ids, key=lambda i: paper.initial_states[i - 1])
    series[top] = (series[top][0], series[top][1] + 5.0)  # not the scenario's x(0)
    judged, verdict = _judge(paper, series, start_ns=START)
    assert verdict.initial_check is not None and verdict.initial_check.mismatch
    assert verdict.v0 == pytest.approx(30.661, abs=1e-3)
    assert any('V(0) cross-check' in p and 'MISMATCH' in p for p in judged.problems)


def test_the_text_report_of_a_truncated_record_claims_nothing_it_did_not_see(paper):
    bag = {'bag': 'killed', 'storage': 'mcap', 'messages': 1, 'complete': False}
    for until in (-1.0, 0.5, 2.0):
        series = _before_start(paper, _recorded(paper, START, until), 1.0)
        figures = {**bag, **judge_recorded(paper, series, start_ns=START).as_dict()}
        text = text_report(figures)
        assert 'VIOLATED' not in text and 'NOT' not in text, text
        assert 'V(0)       30.6610 from the scenario' in text
        assert 'start      t = 0 from /ftrc/start' in text and 'covered    ' in text
        if until < 1.7:  # consensus at 1.7 s: not yet in the record
            assert '(ii)       not judged (' in text
            assert f"record ends at t = {figures['record_end_s']:.3f} s" in text
        else:
            assert '(ii)       held over [1.7' in text


def test_a_record_missing_normal_agents_shows_violations_but_nothing_held(paper):
    series = _recorded(paper, START, paper.duration_s)
    kept = {i: series[i] for i in paper.normal_ids[:4]}  # nine normal agents never recorded
    _, partial = _judge(paper, kept, start_ns=START)
    _, full = _judge(paper, series, start_ns=START)
    assert full.invariant_held and full.consensus_reached and full.within_bound
    for key in ('invariance', 'consensus', 'bound'):
        condition = getattr(partial, key)
        assert condition.state is Judgement.NOT_JUDGED
        assert 'only 4 of the 13 normal agents' in condition.reason
    assert partial.t_consensus_s is None and partial.v0 == full.v0 and partial.initial_check is not None
    assert not partial.initial_check.mismatch  # not checked: no sample holds every agent
    agent = paper.normal_ids[0]
    kept[agent] = (kept[agent][0], kept[agent][1] + np.where(kept[agent][0] > START + 10**9, 100.0, 0.0))
    _, violated = _judge(paper, kept, start_ns=START)  # a state seen far outside [m(0), M(0)]
    assert violated.invariance.state is violated.consensus.state is violated.bound.state is Judgement.VIOLATED


def test_the_last_sample_is_the_last_message_read(paper):
    series = _recorded(paper, START, 1.0)  # messages 1 ms after each step: the record ends at 1.001 s
    judged, verdict = _judge(paper, series, start_ns=START)
    assert judged.times[-1] == verdict.record_end_s == pytest.approx(1.0 + LATENCY_NS / 1e9)
    assert judged.states[-1, 0] == series[1][1][-1]


# --- the monitor SIGKILLed for real ---------------------------------------------------------------------

@dataclass(frozen=True)
class KilledRun:
    """A paper run whose monitor was SIGKILLed ``killed_s`` [s] after the start (negative: before it)."""

    out: Path
    returncode: int | None
    start_ns: int
    killed_s: float
    stderr: str


def _states_recorded(bag: Path) -> int:
    """How many of the paper's normal agents have /state in the bag flushed so far (0 while unreadable)."""
    try:
        floats = read_run(bag).floats
    except Exception:  # noqa: BLE001 - a bag being created or flushed reads as not there yet
        return 0
    return sum(1 for topic in floats if topic.endswith('/state') and topic != '/ftrc/agent_2/state'
               and topic != '/ftrc/agent_13/state')


def _monitor_pid(out: Path) -> int:
    """The monitor's pid from ``out/processes.json`` (written once every node is spawned)."""
    assert wait_for(lambda: (out / 'processes.json').exists(), 90.0), 'no processes.json'
    processes = json.loads((out / 'processes.json').read_text(encoding='utf-8'))
    return next(int(p['pid']) for p in processes if p['label'] == 'monitor')


def _kill_monitor_at(offset_s: float, moments: dict[str, int]):
    """A ``during`` for :func:`run_network`: SIGKILL the monitor ``offset_s`` [s] after the start."""
    def kill(run: LiveRun) -> None:
        started = wait_for(lambda: find_event(run.out, 'start') is not None or run.process.poll() is not None,
                           120.0, interval_s=0.005)
        assert started and run.process.poll() is None, \
            f'no start event: {[e["event"] for e in events(run.out)]}\n{run.output()}'
        start = find_event(run.out, 'start')
        assert start is not None
        start_ns = int(start['start_ns'])  # the stamp /ftrc/start carries
        pid = _monitor_pid(run.out)
        target_ns = start_ns + round(offset_s * 1e9)
        while (left := target_ns - time.time_ns()) > 0:
            time.sleep(min(left / 1e9, 0.002))
        os.kill(pid, signal.SIGKILL)
        moments.update(start_ns=start_ns, killed_ns=time.time_ns())
    return kill


@pytest.fixture(scope='module')
def killed_runs(tmp_path_factory):
    """``killed(offset_s)``: one run per offset, made the first time a test asks for it."""
    made: dict[float, KilledRun] = {}

    def killed(offset_s: float) -> KilledRun:
        if offset_s not in made:
            out = tmp_path_factory.mktemp('killed') / 'run'
            moments: dict[str, int] = {}
            result = run_network(out, '--duration', str(DURATION_S),
                                 during=_kill_monitor_at(offset_s, moments))
            assert moments, f'the monitor was not killed: {result.stderr[-2000:]}'
            made[offset_s] = KilledRun(out, result.returncode, moments['start_ns'],
                                       (moments['killed_ns'] - moments['start_ns']) / 1e9, result.stderr)
        return made[offset_s]
    return killed


def _analyse(bag: Path) -> dict:
    command = [sys.executable, str(REPO / 'scripts' / 'analyze_bag.py'), str(bag), '--json', '--no-simulator']
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=REPO, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def _scenario_v0(out: Path) -> float:
    ran = parse_scenario_text((out / 'scenario.yaml').read_text(encoding='utf-8'), force=True)
    return float(np.ptp(ran.initial_states[[i - 1 for i in ran.normal_ids]]))


def _summary(run: KilledRun, figures: dict) -> str:
    states = ', '.join(f"{k} {figures[k]['state']}" for k in ('invariance', 'consensus', 'bound'))
    return (f"killed at {run.killed_s:+.3f} s: {figures['messages']} messages, record ends at "
            f"{figures['record_end_s']:+.3f} s, missing {figures['missing']['missing_s']:.3f} s, start from "
            f"{figures['start_source']}, V(0) {figures['v0']:.4f} ({figures['v0_source']}); {states}; "
            f"t_consensus {figures['t_consensus_s']}")


def _check_what_any_killed_bag_says(run: KilledRun, figures: dict) -> None:
    """What every case must show: the runner failed, no claim beyond the data, the scenario's V(0)."""
    assert run.returncode == 1, run.stderr[-2000:]  # the monitor died: no verdict, the run failed
    marker = run_marker(run.out)
    assert (marker['state'], marker['exit_code']) == ('failed', 1) and 'monitor' in marker['reason']
    died = [e for e in events(run.out) if e['event'] == 'died']
    assert [(e['label'], e['returncode']) for e in died] == [('monitor', -signal.SIGKILL)]
    assert not (run.out / 'monitor_summary.json').exists()
    states = {k: figures[k]['state'] for k in ('invariance', 'consensus', 'bound')}
    assert 'violated' not in states.values(), states  # a fault-free run: nothing was violated
    old = {'invariant_held': 'invariance', 'consensus_reached': 'consensus', 'within_bound': 'bound'}
    assert all(figures[flag] is (states[key] == 'held') for flag, key in old.items())  # true only when held
    text = text_report(figures)
    assert 'VIOLATED' not in text and 'NOT reached' not in text and 'NOT within' not in text, text
    assert figures['v0'] == pytest.approx(_scenario_v0(run.out), abs=1e-9) == pytest.approx(30.661, abs=1e-3)
    assert figures['v0_source'] == 'scenario' and not figures['complete']
    assert figures['missing']['reasons'][0]['kind'] == 'no_metadata'


def _check_start_and_coverage(run: KilledRun, figures: dict) -> None:
    """The start found in the bag (flushed at once) and the interval the bag covers, stated."""
    assert (figures['start_source'], figures['start']['start_ns']) == ('/ftrc/start', run.start_ns)
    kinds = [r['kind'] for r in figures['missing']['reasons']]
    assert kinds[0] == 'no_metadata' and 'ends_early' in kinds and 'missing_start' not in kinds
    end = figures['record_end_s']
    assert end * 1e9 + run.start_ns <= run.killed_s * 1e9 + run.start_ns  # nothing after the kill
    assert end >= run.killed_s - 0.5 - 0.2  # flushed every 0.5 s (and at the start)
    assert figures['scenario_end_s'] == DURATION_S
    assert figures['missing']['missing_s'] == pytest.approx(DURATION_S - max(end, 0.0))
    for key in ('invariance', 'consensus', 'bound'):
        judged = figures[key]
        assert judged['state'] == 'held' or judged['reason'], judged
        assert judged['to_s'] is None or judged['to_s'] == pytest.approx(end)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('offset_s', [-0.1, 0.1, 0.5, 2.0])
def test_a_monitor_killed_around_the_start_leaves_a_bag_that_claims_nothing_unseen(killed_runs, offset_s):
    run = killed_runs(offset_s)
    figures = _analyse(run.out / 'bag')
    print(_summary(run, figures))
    assert run.killed_s == pytest.approx(offset_s, abs=0.05)
    _check_what_any_killed_bag_says(run, figures)
    states = {k: figures[k]['state'] for k in ('invariance', 'consensus', 'bound')}
    if offset_s < 0 and figures['start_source'] is None:
        # the start is announced 0.5 s ahead; on a loaded machine the monitor may not have taken it yet
        assert 'missing_start' in [r['kind'] for r in figures['missing']['reasons']]
        assert states['consensus'] == states['bound'] == 'not_judged' and states['invariance'] != 'violated'
        assert 'no start time' in figures['consensus']['reason'] and figures['start']['candidates'] == []
        return
    _check_start_and_coverage(run, figures)
    end = figures['record_end_s']
    if end < 0:  # killed before the next flush after the start: no state after it on disk
        assert set(states.values()) == {'not_judged'}, states
        assert figures['invariance']['reason'].startswith('no sample')
    else:
        assert states['invariance'] == 'held' and figures['invariance']['from_s'] == 0.0
    assert end < 0 or offset_s > 0
    if figures['t_consensus_s'] is None:  # not reached in what the bag holds: not judged, never "not reached"
        assert states['consensus'] == states['bound'] == 'not_judged'
        assert end < 0 or f'record ends at t = {end:.3f} s' in figures['consensus']['reason']
    else:  # seen in the record: (ii) over [t_c, end], within the bound
        assert states['consensus'] == states['bound'] == 'held'
        assert figures['t_consensus_s'] <= figures['bound_s'] + 0.02 and offset_s == 2.0


@pytest.mark.ros
@pytest.mark.slow
def test_the_start_of_a_killed_bag_is_recovered_from_its_statuses_and_its_states(killed_runs):
    run = killed_runs(2.0)
    recording = read_run(run.out / 'bag')
    found = [judge_recording(replace(recording, start_ns=None), run_simulator=False).verdict,
             judge_recording(replace(recording, start_ns=None, statuses={}), run_simulator=False).verdict]
    assert [j.start.source for j in found] == ['agent status', 'first state change']
    by_status, by_change = (((j.start.start_ns or 0) - run.start_ns) / 1e9 for j in found)
    print(f'start from the statuses {by_status * 1e3:+.2f} ms ({found[0].start.candidates[0].samples} '
          f'statuses), from the first state change {by_change * 1e3:+.2f} ms')
    assert 0.0 <= by_status < 0.02  # late by the statuses' latency
    assert -0.005 <= by_change < 0.02 + 0.02  # one step (50 Hz) plus latency
    for judged in found:
        assert judged.verdict is not None and judged.coverage is not None
        assert judged.verdict.v0 == pytest.approx(30.661, abs=1e-3)
        assert judged.verdict.invariance.state is Judgement.HELD
        assert judged.verdict.consensus.state is not Judgement.VIOLATED
        assert 'missing_start' in [r.kind for r in judged.coverage.reasons]


@pytest.mark.ros
@pytest.mark.slow
def test_a_monitor_killed_before_the_start_is_announced_leaves_a_bag_with_no_start(tmp_path):
    """Killed in discovery, every node heard: the bag holds only x(0), no start, no status started."""
    moments: dict[str, int] = {}

    def kill(run: LiveRun) -> None:
        # Freeze the runner as soon as its nodes are spawned, so that it cannot announce the start
        # however fast discovery goes; the nodes go on publishing x(0) and the recorder flushes what it
        # heard (every 0.5 s).  The monitor is killed once its flushed bag holds every normal state.
        run.wait_event('spawned', 90)
        os.kill(run.process.pid, signal.SIGSTOP)
        try:
            bag = run.out / 'bag'
            assert wait_for(lambda: _states_recorded(bag) >= 13, 90.0, interval_s=0.5), 'x(0) never recorded'
            os.kill(_monitor_pid(run.out), signal.SIGKILL)
            moments['killed_ns'] = time.time_ns()
        finally:
            os.kill(run.process.pid, signal.SIGCONT)

    result = run_network(tmp_path / 'run', '--duration', str(DURATION_S), during=kill)
    assert moments and result.returncode == 1, result.stderr[-2000:]
    marker = run_marker(tmp_path / 'run')
    assert (marker['state'], marker['exit_code']) == ('failed', 1) and 'monitor' in marker['reason']
    assert find_event(tmp_path / 'run', 'start') is None  # the runner gave up before announcing it
    figures = _analyse(tmp_path / 'run' / 'bag')
    states = {k: figures[k]['state'] for k in ('invariance', 'consensus', 'bound')}
    print(f"killed in discovery: {figures['messages']} messages, record {figures['missing']['from_s']:.3f} "
          f"to {figures['missing']['to_s']:.3f} s from its first state, start {figures['start_source']}, "
          f"V(0) {figures['v0']:.4f}; {states}")
    assert figures['start_source'] is None and figures['start']['candidates'] == []
    assert 'missing_start' in [r['kind'] for r in figures['missing']['reasons']]
    assert figures['v0'] == pytest.approx(30.661, abs=1e-3) and figures['v0_source'] == 'scenario'
    assert states == {'invariance': 'held' if len(figures['normal']) == 13 else 'not_judged',
                      'consensus': 'not_judged', 'bound': 'not_judged'}
    assert 'no start time' in figures['consensus']['reason'] and 'no start time' in figures['bound']['reason']
    assert 'VIOLATED' not in text_report(figures) and 'NOT reached' not in text_report(figures)
