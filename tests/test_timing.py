"""The control-loop timing core: the tick grid, step counting, latency histograms."""

from __future__ import annotations

import numpy as np
import pytest

from ftrc_core.timing import (
    BIN_NS,
    LatencyHistogram,
    StepClock,
    TickSchedule,
    merged,
    next_tick_ns,
    phase_ns,
)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_histogram_quantiles_are_within_one_bin_of_numpy(seed):
    rng = np.random.default_rng(seed)
    delays = rng.lognormal(mean=np.log(300_000), sigma=1.0, size=5000).astype(np.int64)
    histogram = LatencyHistogram()
    for delay in delays:
        histogram.add(int(delay))
    assert histogram.count == delays.size
    for q in (0.5, 0.9, 0.99):
        exact_ms = np.quantile(delays, q, method='inverted_cdf') / 1e6
        assert exact_ms <= histogram.quantile_ms(q) <= exact_ms + BIN_NS / 1e6 + 1e-12
    assert histogram.max_ns == delays.max()


def test_merging_sparse_forms_equals_one_histogram_of_everything():
    rng = np.random.default_rng(7)
    parts = [rng.integers(0, 3_000_000, size=400) for _ in range(3)]
    whole = LatencyHistogram()
    sparse = []
    for part in parts:
        histogram = LatencyHistogram()
        for delay in part:
            histogram.add(int(delay))
            whole.add(int(delay))
        sparse.append(histogram.to_sparse())
    combined = merged(sparse)
    assert combined.counts == whole.counts and combined.count == whole.count == 1200
    assert combined.summary() == whole.summary()
    assert combined.fraction_within(2_000_000) == whole.fraction_within(2_000_000)


def test_negative_and_huge_delays_are_counted_not_lost():
    histogram = LatencyHistogram()
    histogram.add(-5)
    histogram.add(10**12)
    assert histogram.count == 2 and histogram.negative == 1
    assert histogram.quantile_ms(0.0001) == BIN_NS / 1e6
    assert histogram.quantile_ms(1.0) == 100.0  # the overflow bin's upper edge
    assert LatencyHistogram().quantile_ms(0.5) is None


def test_a_histogram_with_another_bin_width_is_refused():
    with pytest.raises(ValueError, match='bin_ns'):
        LatencyHistogram.from_sparse({'bin_ns': 1000, 'bins': []})


def test_the_tick_grid_is_strictly_after_now_and_on_the_anchor_phase():
    rng = np.random.default_rng(3)
    for _ in range(200):
        period = int(rng.integers(1, 10**7))
        anchor = int(rng.integers(-10**12, 10**12))
        now = int(rng.integers(-10**12, 10**12))
        tick = next_tick_ns(now, anchor, period)
        assert now < tick <= now + period
        assert (tick - anchor) % period == 0


def test_phases_spread_the_nodes_over_one_period():
    offsets = [phase_ns(i / 15, 5_000_000) for i in range(15)]
    assert offsets == sorted(offsets) and offsets[0] == 0 and offsets[-1] < 5_000_000
    assert len(set(offsets)) == 15


def test_a_stall_is_counted_and_integrated_one_step_at_a_time():
    dt = 5_000_000
    clock = StepClock(dt_ns=dt, total_steps=100, anchor_ns=0, max_catch_up=1)
    assert clock.advance(-dt) == 0 and clock.step == 0
    integrated = [clock.advance(k * dt + 100_000) for k in range(1, 11)]  # on time, 0.1 ms late
    assert integrated == [1] * 10 and clock.missed_periods == 0
    assert clock.advance(30 * dt) == 1  # a 100 ms stall: 20 periods elapsed, one step integrated
    assert clock.step == 30 and clock.missed_periods == 19
    assert clock.late_fraction == pytest.approx(19 / 30)
    wide = StepClock(dt_ns=dt, total_steps=100, anchor_ns=0, max_catch_up=5)
    assert wide.advance(20 * dt) == 5
    assert clock.advance(10**12) == 1 and clock.finished and clock.step == 100


def test_the_schedule_measures_only_the_experiment_and_adopts_a_start_once():
    dt = 10_000_000
    schedule = TickSchedule(dt_ns=dt, total_steps=3, phase_ns=2_500_000, now_ns=0)
    assert schedule.next_tick_ns == 2_500_000
    schedule.record_hop(0, 900_000, now_ns=1_000)  # before any start: not counted
    assert schedule.start(100 * dt, now_ns=50 * dt) and not schedule.start(100 * dt, now_ns=60 * dt)
    assert (schedule.next_tick_ns - 2_500_000) % dt == 0  # still on this node's phase
    anchor = 100 * dt + 2_500_000
    schedule.record_hop(0, 900_000, now_ns=anchor)
    assert schedule.hop_latency.count == 1
    for k in range(4):
        schedule.next_tick_ns = anchor + k * dt
        schedule.begin_tick(anchor + k * dt + 1_000)
        schedule.clock.advance(anchor + k * dt + 1_000)
    assert schedule.finished and schedule.tick_lateness.count == 4  # wakes of steps 0..3
    schedule.begin_tick(anchor + 4 * dt)
    assert schedule.tick_lateness.count == 4  # after the last step: not counted
    schedule.record_hop(0, 900_000, now_ns=anchor + 10 * dt)
    assert schedule.hop_latency.count == 1
