"""The live observer (ftrc_core.observer), pure: samples, staleness, the live checks, the 3-state verdict."""

from __future__ import annotations

import numpy as np
import pytest

from ftrc_core.analysis import Judgement, invariance_excursion
from ftrc_core.observer import START_SOURCE, Observer
from ftrc_core.run_options import RunOptions
from ftrc_core.scenario import load_scenario
from ftrc_core.views import monitor_view

from .conftest import SCENARIOS

S = 1_000_000_000  # ns per second
STALE_NS = S // 2


def observer(duration_s: float = 1.0, alpha: float = 10.0, epsilon: float = 0.5) -> Observer:
    """Three normal agents with m(0) = 0, M(0) = 6 (tolerance alpha dt = 0.1)."""
    return Observer(normal_ids=(1, 3, 4), m0=0.0, M0=6.0, alpha=alpha, epsilon=epsilon,
                    tolerance=alpha * 0.01, dt_s=0.01, duration_s=duration_s, stale_after_ns=STALE_NS)


def feed(obs: Observer, now_ns: int, states: list[float]) -> None:
    for column, value in enumerate(states):
        obs.hear(column, value, now_ns)


def test_a_sample_is_the_extremes_of_the_fresh_states_only() -> None:
    obs = observer()
    obs.start(10 * S)
    feed(obs, 10 * S, [1.0, 5.0, 3.0])
    first = obs.sample(10 * S)
    assert first is not None
    assert (first.t_s, first.high, first.low, first.v, first.known) == (0.0, 5.0, 1.0, 4.0, 3)
    # Agent 3 (column 1) is heard again, the others go stale: V is over agent 3 alone.
    obs.hear(1, 2.0, 10 * S + STALE_NS)
    late = obs.sample(10 * S + STALE_NS + 1)
    assert late is not None and (late.high, late.low, late.v, late.known) == (2.0, 2.0, 0.0, 1)
    assert obs.silent(10 * S + STALE_NS + 1) == (1, 4)
    assert obs.sample(20 * S) is None  # nothing fresh (and after the end)


def test_no_sample_before_the_start_or_after_the_end() -> None:
    obs = observer(duration_s=1.0)
    feed(obs, 0, [1.0, 2.0, 3.0])
    assert obs.sample(0) is None  # no start known
    obs.start(S)
    feed(obs, S, [1.0, 2.0, 3.0])
    assert obs.sample(S - 1) is None
    assert obs.sample(S) is not None
    feed(obs, 2 * S, [1.0, 2.0, 3.0])
    assert not obs.ended(2 * S) and obs.ended(2 * S + 1)
    assert obs.sample(2 * S + 1) is None and obs.samples == 1


def test_the_excursion_is_the_analysis_one_against_the_scenario_m0_M0() -> None:
    obs = observer()
    obs.start(0)
    for k, states in enumerate([[0.0, 6.0, 3.0], [-0.25, 6.0, 3.0], [1.0, 7.5, 3.0], [1.0, 2.0, 3.0]]):
        feed(obs, k * S // 10, states)
        sample = obs.sample(k * S // 10)
        assert sample is not None
        expected = invariance_excursion(np.array([max(states)]), np.array([min(states)]), 0.0, 6.0)[0]
        assert sample.excursion == expected
    assert obs.largest_excursion == 1.5


def test_consensus_since_is_the_start_of_the_last_stretch_within_epsilon() -> None:
    obs = observer(epsilon=0.5)
    obs.start(0)
    seen = []
    for k, spread in enumerate([4.0, 0.4, 0.3, 0.9, 0.2, 0.1]):
        feed(obs, k * S // 10, [1.0, 1.0 + spread, 1.0])
        obs.sample(k * S // 10)
        seen.append(obs.consensus_since_s)
    assert seen == [None, 0.1, 0.1, None, 0.4, 0.4]


def run(obs: Observer, rows: list[list[float]], period_ns: int) -> None:
    for k, states in enumerate(rows):
        feed(obs, k * period_ns, states)
        obs.sample(k * period_ns)


def test_the_verdict_holds_when_the_states_converge_within_the_bound() -> None:
    obs = observer(duration_s=1.0, alpha=10.0)
    obs.start(0)
    # V(0) = 6: the bound is 0.6 s; V <= 0.5 from t = 0.3 s.
    run(obs, [[0.0, 6.0, 3.0], [1.0, 5.0, 3.0], [2.0, 4.0, 3.0]] + [[2.9, 3.1, 3.0]] * 8, S // 10)
    verdict = obs.verdict()
    assert [c.state for c in (verdict.invariance, verdict.consensus, verdict.bound)] == [Judgement.HELD] * 3
    assert verdict.t_consensus_s == pytest.approx(0.3) and verdict.v0 == 6.0
    assert verdict.start_source == START_SOURCE
    assert verdict.initial_check is not None and not verdict.initial_check.mismatch


def test_the_verdict_reports_a_violation_it_saw() -> None:
    obs = observer(duration_s=1.0)
    obs.start(0)
    run(obs, [[0.0, 6.0, 3.0], [0.0, 6.5, 3.0]] + [[3.0, 3.0, 3.0]] * 9, S // 10)
    verdict = obs.verdict()
    assert verdict.invariance.state is Judgement.VIOLATED and verdict.largest_violation == 0.5


def test_a_record_cut_before_the_end_is_not_judged_for_consensus() -> None:
    obs = observer(duration_s=10.0)
    obs.start(0)
    run(obs, [[0.0, 6.0, 3.0], [1.0, 5.0, 3.0]], S // 10)  # V > epsilon when the record ends at 0.1 s
    verdict = obs.verdict()
    assert verdict.consensus.state is Judgement.NOT_JUDGED
    assert verdict.invariance.state is Judgement.HELD
    assert 'ends at t = 0.100 s' in verdict.consensus.reason


def test_without_a_start_or_samples_nothing_is_judged() -> None:
    verdict = observer().verdict()
    states = {c.state for c in (verdict.invariance, verdict.consensus, verdict.bound)}
    assert states == {Judgement.NOT_JUDGED} and verdict.start_source is None


def test_from_view_takes_m0_M0_and_the_band_from_the_scenario() -> None:
    scenario = load_scenario(SCENARIOS / 'paper.yaml')
    obs = Observer.from_view(monitor_view(scenario, RunOptions()), stale_after_s=0.25)
    normal = scenario.initial_states[[i - 1 for i in scenario.normal_ids]]
    assert obs.normal_ids == scenario.normal_ids
    assert (obs.m0, obs.M0) == (normal.min(), normal.max())
    assert (obs.epsilon, obs.tolerance, obs.stale_after_ns) == (scenario.epsilon, scenario.tolerance,
                                                                250_000_000)


def test_a_record_that_outgrows_its_capacity_gives_the_same_verdict() -> None:
    def run(capacity: int) -> Observer:
        obs = Observer(normal_ids=(1, 3, 4), m0=0.0, M0=6.0, alpha=10.0, epsilon=0.5, tolerance=0.1,
                       dt_s=0.01, duration_s=1.0, stale_after_ns=STALE_NS, capacity=capacity)
        obs.start(0)
        rng = np.random.default_rng(5)
        for k in range(100):  # V falls from about 6 to 0: consensus in the record's second half
            now = k * S // 100
            feed(obs, now, list(6.0 * (1 - k / 80) * rng.random(3) if k < 80 else [3.0, 3.0, 3.0]))
            obs.sample(now)
        return obs

    small, large = run(16), run(4096)  # 16 doubles three times to hold 100 samples
    assert small.samples == large.samples == 100
    assert small.verdict() == large.verdict()
    assert small.verdict().t_consensus_s is not None
