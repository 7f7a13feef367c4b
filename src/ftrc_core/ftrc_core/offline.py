"""The offline verdict: decoded ``/state`` series of a recorded run judged against the paper.

Pure (no ROS import): :mod:`ftrc_runner.offline` reads a bag with
:mod:`ftrc_ros.recording` and hands the series here; ``analyze_bag.py`` and
the runner's report both come from :func:`judge_recorded`.  Trajectories are
rebuilt by sample-and-hold on a grid at the control rate from the start
(what an observer keeping the latest message sees) and judged by
:func:`ftrc_core.analysis.verdict`, the code the monitor and the simulator
use: Definition 6 (i), (ii) and Theorems 4-5, in three states, over what the
record holds (``docs/verdicts.md``).  The start is ``/ftrc/start``, else
recovered (:func:`recover_start`); ``V(0)`` is the scenario's, cross-checked.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType

import numpy as np

from .analysis import Condition, Judgement, Verdict, extremes, sample_and_hold, verdict
from .scenario import Scenario

#: One ``/state`` topic decoded: receive times [ns since the epoch] and values, in time order.
Series = tuple[np.ndarray, np.ndarray]

#: Without the scenario: the grid [s] and epsilon assumed (said in the problems).
_ASSUMED_DT_S, _ASSUMED_EPSILON = 0.02, 1.0
#: Where ``t = 0`` comes from, best first.
START_MESSAGE, START_STATUS, START_FIRST_CHANGE = '/ftrc/start', 'agent status', 'first state change'
#: A recovered start further than this from ``/ftrc/start`` is reported [s] (latency and one step).
_START_DISAGREEMENT_S = 0.1

LATENCY_NOTE = ('not measurable from the bag: std_msgs/Float64 carries no send time, the bag holds receive '
                'times only; inter-arrival gaps of each /state are given instead')


@dataclass(frozen=True, slots=True)
class StatusClock:
    """A status with ``started: true``, received at ``receive_ns`` [ns]; ``elapsed_s`` [s] since the start
    (:class:`ftrc_core.bank.AgentStatus`), so ``receive_ns - elapsed_s`` is the start plus latency."""

    agent: int
    receive_ns: int
    elapsed_s: float


@dataclass(frozen=True, slots=True)
class StartEstimate:
    """The start [ns since the epoch] from ``source``, over ``samples`` (``spread_s``: their range [s])."""

    source: str
    start_ns: int
    samples: int
    spread_s: float
    reason: str

    def as_dict(self) -> dict[str, object]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, slots=True)
class StartRecovery:
    """Every estimate of the start the record allows, and the one used (the first of ``candidates``)."""

    candidates: tuple[StartEstimate, ...]

    @property
    def chosen(self) -> StartEstimate | None:
        return self.candidates[0] if self.candidates else None

    @property
    def source(self) -> str | None:
        return None if self.chosen is None else self.chosen.source

    @property
    def start_ns(self) -> int | None:
        return None if self.chosen is None else self.chosen.start_ns

    def as_dict(self) -> dict[str, object]:
        """``source``, ``start_ns`` and each candidate with its offset from the one used [s]."""
        base = self.start_ns or 0
        return {'source': self.source, 'start_ns': self.start_ns,
                'candidates': [{**c.as_dict(), 'offset_s': (c.start_ns - base) / 1e9}
                               for c in self.candidates]}


@dataclass(frozen=True, slots=True)
class MissingReason:
    """Why part of the run is not in the record: ``kind`` (a key: ``no_metadata``, ``truncated_chunk``,
    ``read_error``, ``missing_start``, ``ends_early``, ``no_scenario``) and what was found."""

    kind: str
    detail: str

    def as_dict(self) -> dict[str, str]:
        return {'kind': self.kind, 'detail': self.detail}


@dataclass(frozen=True, slots=True)
class Coverage:
    """What the record covers, ``[from_s, to_s]`` of ``[0, scenario_end_s]`` [s since the start];
    ``missing_s``: the scenario after the record's end (None: no scenario); ``reasons``: why."""

    from_s: float | None
    to_s: float | None
    scenario_end_s: float | None
    missing_s: float | None
    reasons: tuple[MissingReason, ...]

    def as_dict(self) -> dict[str, object]:
        return {'from_s': self.from_s, 'to_s': self.to_s, 'scenario_end_s': self.scenario_end_s,
                'missing_s': self.missing_s, 'reasons': [r.as_dict() for r in self.reasons]}


@dataclass(frozen=True, slots=True)
class OfflineVerdict:
    """What a record shows (:func:`judge_recorded`); :meth:`as_dict` is ``analyze_bag.py --json``'s core.

    Attributes
    ----------
    scenario, problems
        The run's scenario, if the record embeds one; what could not be read or judged, in order.
    normal, adversaries
        The agents V is taken over, the adversaries.
    times, states, agent_ids, v
        The grid [s from the start], the held states (one column per agent
        of ``agent_ids``), V(t) over the normal agents.
    verdict
        The judgement (None without the scenario: alpha is unknown).
    start, coverage
        Where ``t = 0`` comes from; what the record covers and why the rest is missing.
    achieved_rate_hz, interarrival_p50_ms, interarrival_p99_ms, dropped_non_finite
        Per normal agent: ``/state`` messages per second in the experiment
        [Hz], gaps between them [ms], non-finite values its last status
        reports dropping.
    """

    scenario: Scenario | None
    problems: tuple[str, ...]
    normal: tuple[int, ...] = ()
    adversaries: tuple[int, ...] = ()
    times: np.ndarray = field(default_factory=lambda: np.empty(0))
    states: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    agent_ids: tuple[int, ...] = ()
    v: np.ndarray = field(default_factory=lambda: np.empty(0))
    verdict: Verdict | None = None
    start: StartRecovery = field(default_factory=lambda: StartRecovery(()))
    coverage: Coverage | None = None
    achieved_rate_hz: Mapping[int, float] = field(default_factory=lambda: MappingProxyType({}))
    interarrival_p50_ms: Mapping[int, float | None] = field(default_factory=lambda: MappingProxyType({}))
    interarrival_p99_ms: Mapping[int, float | None] = field(default_factory=lambda: MappingProxyType({}))
    dropped_non_finite: Mapping[int, int | None] = field(default_factory=lambda: MappingProxyType({}))

    def as_dict(self) -> dict[str, object]:
        """The figures, keys as ``analyze_bag.py --json`` prints them (the bag's own keys aside)."""
        out: dict[str, object] = {'problems': list(self.problems), 'start_source': self.start.source,
                                  'start': self.start.as_dict(),
                                  'missing': None if self.coverage is None else self.coverage.as_dict()}
        s = self.scenario
        if s is not None:
            out.update(scenario=s.name, n=s.n, f=s.f, alpha=s.alpha, rate_hz=s.rate_hz, epsilon=s.epsilon)
        if self.normal:
            out.update(normal=list(self.normal), adversaries=list(self.adversaries),
                       duration_analysed_s=float(self.times[-1]) if self.times.size else None)
        judged = self.verdict
        if judged is None or s is None:
            finite = self.v[np.isfinite(self.v)]
            if self.times.size:
                out.update(v0=float(finite[0]) if finite.size else None, v_final=float(self.v[-1]))
            return out
        out.update(judged.as_dict())
        t_c, dt = judged.t_consensus_s, s.dt_s
        after = self.v[self.times >= t_c] if t_c is not None else np.empty(0)
        out.update(
            above_lower_limit=t_c is not None and judged.lower_bound_s is not None
            and t_c >= judged.lower_bound_s - dt,
            final_band_max=float(np.nanmax(after)) if after.size else None,
            sampling_band=s.sampling_band,
            theorem4_slope_ok=judged.decay_slope is not None and judged.decay_slope <= -s.alpha,
            achieved_rate_hz={str(a): r for a, r in self.achieved_rate_hz.items()},
            interarrival_p50_ms={str(a): r for a, r in self.interarrival_p50_ms.items()},
            interarrival_p99_ms={str(a): r for a, r in self.interarrival_p99_ms.items()},
            dropped_non_finite={str(a): r for a, r in self.dropped_non_finite.items()},
            latency=LATENCY_NOTE)
        return out


def _percentile_ms(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q) * 1e3) if values.size else None


def _estimate(source: str, starts_ns: np.ndarray, reason: str) -> StartEstimate:
    """The median of ``starts_ns`` [ns] from ``source``, taken from the smallest (float64: 256 ns)."""
    base = int(starts_ns.min())
    return StartEstimate(source, base + round(float(np.median(starts_ns - base))), int(starts_ns.size),
                         float((starts_ns.max() - starts_ns.min()) / 1e9), reason)


def _start_from_statuses(statuses: Sequence[StatusClock], duration_s: float | None) -> StartEstimate | None:
    """Median of ``receive - elapsed_s`` over statuses strictly inside the experiment (None: none)."""
    longest = np.inf if duration_s is None else duration_s
    inside = [s for s in statuses if 0.0 < s.elapsed_s < longest and np.isfinite(s.elapsed_s)]
    if not inside:
        return None
    starts = np.array([s.receive_ns - round(s.elapsed_s * 1e9) for s in inside], dtype=np.int64)
    return _estimate(START_STATUS, starts, f'receive time - elapsed_s, median of {len(inside)} statuses of '
                     f'{len({s.agent for s in inside})} agents with started: true (late by their latency)')


def _start_from_first_change(scenario: Scenario, series: Mapping[int, Series]) -> StartEstimate | None:
    """Median over normal agents of (first ``/state`` differing from ``x_i(0)``) minus one step."""
    firsts = []
    for agent in scenario.normal_ids:
        if agent not in series:
            continue
        times_ns, values = series[agent]
        x0 = float(scenario.initial_states[agent - 1])
        moved = np.flatnonzero(np.abs(np.asarray(values, dtype=np.float64) - x0) > 1e-12 * max(1.0, abs(x0)))
        if moved.size:
            firsts.append(int(times_ns[moved[0]]) - round(scenario.dt_s * 1e9))
    if not firsts:
        return None
    return _estimate(START_FIRST_CHANGE, np.array(firsts, dtype=np.int64),
                     f'first /state differing from x_i(0) minus one step, median over {len(firsts)} normal '
                     'agents (agents hold x_i(0) until their first tick after the start; late by one step '
                     'at most plus latency)')


def recover_start(scenario: Scenario | None, series: Mapping[int, Series], *, start_ns: int | None,
                  statuses: Sequence[StatusClock] = ()) -> StartRecovery:
    """Every estimate of the run's start the record allows, best first: ``start_ns`` (the stamp of
    ``/ftrc/start`` [ns], if recorded), the ``statuses``, the first state change of ``series`` (needs
    the ``scenario``'s ``x_i(0)``: agent id -> ``/state`` receive times [ns] and values)."""
    found: list[StartEstimate] = []
    if start_ns is not None:
        found.append(StartEstimate(START_MESSAGE, int(start_ns), 1, 0.0, 'the stamp of /ftrc/start'))
    by_status = _start_from_statuses(statuses, None if scenario is None else scenario.duration_s)
    by_change = None if scenario is None else _start_from_first_change(scenario, series)
    return StartRecovery(tuple(found) + tuple(e for e in (by_status, by_change) if e is not None))


def _start_notes(start: StartRecovery) -> list[str]:
    """The problems the start raises: recovered (which way), missing, or disagreeing with the others."""
    chosen = start.chosen
    if chosen is None:
        return ['no /ftrc/start message and no start recovered (no status with started: true, no state '
                'change): time 0 is the first recorded state']
    notes = [] if chosen.source == START_MESSAGE else [
        f'no /ftrc/start message: the start is recovered from the {chosen.source} ({chosen.reason})']
    for other in start.candidates[1:]:
        offset = (other.start_ns - chosen.start_ns) / 1e9
        if chosen.source == START_MESSAGE and abs(offset) > _START_DISAGREEMENT_S:
            notes.append(f'the start from the {other.source} is {offset:+.3f} s from /ftrc/start')
    return notes


def _agents(scenario: Scenario | None, recorded: list[int],
            problems: list[str]) -> tuple[list[int], list[int]]:
    """The normal agents and adversaries among the recorded ones, the problems noted."""
    if scenario is None:
        problems.append('without the scenario every agent with a /state counts as normal, and alpha, the '
                        f'rate and epsilon are unknown (epsilon = {_ASSUMED_EPSILON}, grid '
                        f'{1 / _ASSUMED_DT_S:g} Hz assumed)')
        return recorded, []
    missing = sorted(set(scenario.normal_ids) - set(recorded))
    if missing:
        problems.append(f'no state recorded for normal agents {missing}')
    return [i for i in scenario.normal_ids if i in recorded], list(scenario.adversary_ids)


def _rates(series: Mapping[int, Series], normal: list[int],
           window: tuple[int, int]) -> dict[str, dict[int, float | None]]:
    """Per agent: ``/state`` messages a second inside ``window`` [ns], the median and p99 gaps [ms]."""
    rates: dict[int, float | None] = {}
    p50: dict[int, float | None] = {}
    p99: dict[int, float | None] = {}
    for agent in normal:
        times_ns = series[agent][0]
        inside = times_ns[(times_ns >= window[0]) & (times_ns <= window[1])]
        rates[agent] = float(inside.size / ((window[1] - window[0]) / 1e9)) if window[1] > window[0] else None
        gaps = np.diff(inside) / 1e9
        p50[agent], p99[agent] = _percentile_ms(gaps, 50), _percentile_ms(gaps, 99)
    return {'rate': rates, 'p50': p50, 'p99': p99}


def _coverage(scenario: Scenario | None, start: StartRecovery, span_s: tuple[float, float] | None,
              gaps: Sequence[MissingReason]) -> Coverage:
    """The record's span [s since the start] against the scenario's, and every reason for a gap."""
    reasons = list(gaps)
    if scenario is None:
        reasons.append(MissingReason('no_scenario', 'no loadable scenario in the bag: its end is unknown'))
    if start.source != START_MESSAGE:
        reasons.append(MissingReason('missing_start', 'no /ftrc/start message: ' + (
            f'start recovered from the {start.source}' if start.source else 'no start recovered')))
    end = None if scenario is None else scenario.duration_s
    missing = None
    if scenario is not None and end is not None and span_s is not None:
        missing = max(end - max(span_s[1], 0.0), 0.0)
        if missing > 2.0 * scenario.dt_s:  # the slack of ftrc_core.analysis: two sample periods
            where = ('holds no state after the start' if span_s[1] <= 0.0
                     else f'ends at t = {span_s[1]:.3f} s')
            reasons.append(MissingReason('ends_early', f'the record {where}: {missing:.3f} s of the '
                                         f'scenario ({end:g} s) are missing'))
    return Coverage(None if span_s is None else span_s[0], None if span_s is None else span_s[1], end,
                    missing, tuple(reasons))


def judge_agents(scenario: Scenario, grid_s: np.ndarray, states: np.ndarray, recorded: Sequence[int],
                 agents: Sequence[int], *, record_end_s: float, start_source: str | None) -> Verdict:
    """The verdict of ``agents`` (the normal ones, or a subset a caller treats as normal, such as the
    chaos driver's non-faulty ones) from held states at ``grid_s`` [s], ``states[:, k]`` of agent
    ``recorded[k]``; ``m(0)``, ``M(0)`` over ``agents``.  An agent never recorded is a NaN column (no
    sample is complete, the cross-check says so) and weakens every ``held`` (:func:`_only_recorded`)."""
    present = [a for a in agents if a in recorded]
    every = np.full((grid_s.size, len(agents)), np.nan)
    every[:, [list(agents).index(a) for a in present]] = states[:, [list(recorded).index(a) for a in present]]
    initial = scenario.initial_states[[a - 1 for a in agents]]
    judged = verdict(grid_s, every, alpha=scenario.alpha, epsilon=scenario.epsilon,
                     tolerance=scenario.tolerance, tolerance_s=scenario.dt_s, m0=float(initial.min()),
                     M0=float(initial.max()), end_s=scenario.duration_s, record_end_s=record_end_s,
                     start_source=start_source)
    return judged if len(present) == len(agents) else _only_recorded(judged, len(present), len(agents))


def _only_recorded(judged: Verdict, recorded: int, expected: int) -> Verdict:
    """With normal agents never recorded, V and [m, M] are over the others only: a violation seen is
    one, but nothing can be shown to hold, so every ``held`` becomes ``not_judged``."""
    note = (f'; only {recorded} of the {expected} normal agents are in the record: V over them is a lower '
            'bound of V, so the condition cannot be shown to hold')

    def weakened(condition: Condition) -> Condition:
        if condition.state is not Judgement.HELD:
            return condition
        return Condition(Judgement.NOT_JUDGED, condition.from_s, condition.to_s, condition.reason + note)
    return replace(judged, invariance=weakened(judged.invariance), consensus=weakened(judged.consensus),
                   bound=weakened(judged.bound), t_consensus_s=None, decay_slope=None)


def judge_recorded(scenario: Scenario | None, series: Mapping[int, Series], *, start_ns: int | None,
                   statuses: Sequence[StatusClock] = (),
                   dropped_non_finite: Mapping[int, int | None] | None = None,
                   problems: tuple[str, ...] = (), gaps: Sequence[MissingReason] = ()) -> OfflineVerdict:
    """Judge the recorded ``/state`` series of a run (agent id -> :data:`Series`).

    Parameters
    ----------
    scenario, series
        The scenario the record embeds (None: unknown); each agent's ``/state`` times [ns] and values.
    start_ns, statuses
        The recorded ``/ftrc/start`` [ns since the epoch]; None: recovered from ``statuses``
        (those with ``started: true``) or the first state change (:func:`recover_start`), else
        time 0 is the first recorded state and the verdict says no start time is known.
    dropped_non_finite
        The count each agent's last status reports.
    problems, gaps
        What reading the record already found (kept first), and why part of it is missing.
    """
    found = list(problems)
    recorded = sorted(a for a, (t, _) in series.items() if t.size)
    if not recorded:
        return OfflineVerdict(scenario, (*found, 'no /ftrc/agent_<i>/state topic: no trajectory to analyse'),
                              coverage=_coverage(scenario, StartRecovery(()), None, gaps))
    normal, adversaries = _agents(scenario, recorded, found)
    start = recover_start(scenario, {a: series[a] for a in normal}, start_ns=start_ns, statuses=statuses)
    found += _start_notes(start)
    first_ns = min(int(series[a][0][0]) for a in recorded)
    last_ns = max(int(series[a][0][-1]) for a in recorded)
    origin = first_ns if start.start_ns is None else start.start_ns
    end_ns = last_ns if scenario is None else min(last_ns, origin + int(scenario.duration_s * 1e9))
    record_end_s = (end_ns - origin) / 1e9
    if end_ns < origin:
        found.append(f'no state after the start: the record ends at t = {record_end_s:.3f} s')
    dt = _ASSUMED_DT_S if scenario is None else scenario.dt_s
    grid_s = np.arange(0.0, record_end_s + 1e-9, dt) if record_end_s >= 0.0 else np.empty(0)
    if grid_s.size and record_end_s - grid_s[-1] > 1e-6:  # the last sample holds the last message read
        grid_s = np.append(grid_s, record_end_s)
    grid_ns = origin + np.round(grid_s * 1e9).astype(np.int64)
    states = np.stack([sample_and_hold(series[a][0], series[a][1], grid_ns) for a in recorded], axis=1)
    normal_states = states[:, [recorded.index(a) for a in normal]]
    v = extremes(normal_states)[2]
    coverage = _coverage(scenario, start, ((first_ns - origin) / 1e9, record_end_s), gaps)
    if scenario is None:
        return OfflineVerdict(scenario, tuple(found), tuple(normal), tuple(adversaries), grid_s, states,
                              tuple(recorded), v, start=start, coverage=coverage)
    judged = judge_agents(scenario, grid_s, states, recorded, scenario.normal_ids, record_end_s=record_end_s,
                          start_source=start.source)
    if judged.initial_check is not None and judged.initial_check.mismatch:
        found.append(f'V(0) cross-check: {judged.initial_check.reason}')
    figures = _rates(series, normal, (origin, end_ns))
    dropped = dropped_non_finite or {}
    return OfflineVerdict(
        scenario, tuple(found), tuple(normal), tuple(adversaries), grid_s, states, tuple(recorded), v, judged,
        start=start, coverage=coverage,
        achieved_rate_hz=MappingProxyType({a: r for a, r in figures['rate'].items() if r is not None}),
        interarrival_p50_ms=MappingProxyType(figures['p50']),
        interarrival_p99_ms=MappingProxyType(figures['p99']),
        dropped_non_finite=MappingProxyType({a: dropped.get(a) for a in normal}))
