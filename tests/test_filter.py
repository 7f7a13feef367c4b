"""Algorithm 1 (steps 1-3) and eq. (3): hand-worked cases and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftrc_core import compiled
from ftrc_core.kernels import BLOCK_COLUMNS, apply_network, plan_for
from ftrc_core.networks import MAX_SELECT, MAX_WIDTH, selection_network, sorting_network
from ftrc_core.protocol import (
    DBL_MAX,
    NETWORK_MIN_COLUMNS,
    GatherTable,
    Protocol,
    batcher_network,
    control_input,
    control_inputs,
    control_inputs_gathered,
    control_inputs_vectorized,
    ftrc_input,
    sign,
    trim,
)


def literal_algorithm_1(own: float, received: list[float], f: int) -> list[float]:
    """Algorithm 1 read word for word, on a sorted list of (value, index) pairs."""
    values = sorted((v, index) for index, v in enumerate(received) if math.isfinite(v))
    larger = [p for p in values if p[0] > own]
    smaller = [p for p in values if p[0] < own]
    removed = set()
    if len(larger) < f:
        removed.update(larger)
    else:
        removed.update(values[len(values) - f:] if f else [])
    if len(smaller) < f:
        removed.update(smaller)
    else:
        removed.update(values[:f])
    return sorted(v for v, index in values if (v, index) not in removed)


@pytest.mark.parametrize(
    ('own', 'received', 'f', 'kept', 'removed_larger', 'removed_smaller'),
    [
        # fewer than F strictly larger: all of them go (step 2, first branch)
        (5.0, [6.0, 1.0, 2.0, 3.0], 2, (3.0,), 1, 2),
        # exactly F strictly larger: precisely those F go (second branch)
        (5.0, [6.0, 7.0, 4.0, 3.0, 2.0], 2, (4.0,), 2, 2),
        # more than F larger: exactly the F largest go
        (5.0, [6.0, 7.0, 8.0, 9.0], 2, (6.0, 7.0), 2, 0),
        # ties with the own value are kept and never counted as larger or smaller
        (5.0, [5.0, 5.0, 9.0, 1.0], 2, (5.0, 5.0), 1, 1),
        # ties among the largest: exactly F copies go, the third copy stays
        (5.0, [9.0, 9.0, 9.0], 2, (9.0,), 2, 0),
        # all equal: nothing is removed
        (3.0, [3.0, 3.0, 3.0], 2, (3.0, 3.0, 3.0), 0, 0),
        # F = 0 keeps everything
        (0.0, [-1.0, 2.0], 0, (-1.0, 2.0), 0, 0),
        # no neighbours at all
        (1.0, [], 2, (), 0, 0),
    ],
)
def test_trim_hand_worked(own, received, f, kept, removed_larger, removed_smaller):
    result = trim(own, received, f)
    assert result.kept_values == kept
    assert result.removed_larger == removed_larger
    assert result.removed_smaller == removed_smaller
    assert result.dropped_non_finite == 0


def test_non_finite_values_are_dropped_and_counted_before_filtering():
    # NaN must not take a place among the F largest: with it dropped, 8 and 9 go, 7 stays.
    result = trim(5.0, [math.nan, 7.0, 8.0, 9.0, math.inf, -math.inf], 2)
    assert result.kept_values == (7.0,)
    assert result.dropped_non_finite == 3
    u, _ = control_input(Protocol.FTRC, own_value=5.0, received=[math.nan, math.nan], f=1, alpha=2.0)
    assert u == 0.0


def test_sign_and_ftrc_input_use_the_sum_of_differences():
    assert (sign(-3.0), sign(0.0), sign(1e-300)) == (-1.0, 0.0, 1.0)
    # sum of differences: (0 - 2) + (3 - 2) = -1 < 0 although the plain sum 0 + 3 - 2 > 0
    assert ftrc_input(2.0, [0.0, 3.0], 10.0) == -10.0
    assert ftrc_input(2.0, [1.0, 3.0], 10.0) == 0.0


def test_arcp_and_linear_inputs():
    u_arcp, _ = control_input(Protocol.ARCP, own_value=0.0, received=[10.0, 1.0, -1.0, -10.0], f=1, alpha=5.0)
    assert u_arcp == 0.0  # 10 and -10 trimmed, 1 + (-1) = 0
    u_linear, _ = control_input(Protocol.LINEAR, own_value=0.0, received=[10.0, 1.0, -1.0, -12.0], f=1,
                                alpha=5.0)
    assert u_linear == -2.0  # nothing trimmed, no gain


finite_values = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
maybe_bad = st.one_of(finite_values, st.sampled_from([math.nan, math.inf, -math.inf]),
                      st.integers(-3, 3).map(float))


@settings(max_examples=400, deadline=None)
@given(own=st.integers(-3, 3).map(float) | finite_values, received=st.lists(maybe_bad, max_size=12),
       f=st.integers(0, 4))
def test_trim_matches_the_literal_reading(own, received, f):
    assert list(trim(own, received, f).kept_values) == literal_algorithm_1(own, received, f)


@settings(max_examples=300, deadline=None)
@given(own=st.integers(-3, 3).map(float) | finite_values, received=st.lists(maybe_bad, max_size=12),
       f=st.integers(0, 4))
def test_trim_properties(own, received, f):
    result = trim(own, received, f)
    finite = sorted(v for v in received if math.isfinite(v))
    larger = [v for v in finite if v > own]
    smaller = [v for v in finite if v < own]
    assert result.removed_larger == min(len(larger), f)
    assert result.removed_smaller == min(len(smaller), f)
    assert len(result.kept_values) == len(finite) - result.removed_larger - result.removed_smaller
    # every value equal to the own one survives
    assert result.kept_values.count(own) == finite.count(own)
    # a kept larger value is never above a removed larger one
    kept_larger = [v for v in result.kept_values if v > own]
    if kept_larger and result.removed_larger:
        assert max(kept_larger) <= sorted(larger)[-result.removed_larger]


def contract_input(protocol: Protocol, own: float, received: list[float], f: int, alpha: float) -> float:
    """The numeric contract of ftrc_core.protocol in plain Python floats, from trim's kept values.

    (c) a non-finite own value gives 0; (a) trim drops exactly the non-finite values, an
    overflowed difference is clamped to +-DBL_MAX; (b) kept differences summed one by one in
    ascending order; (e) never -0.0.
    """
    if not math.isfinite(own):
        return 0.0
    kept = trim(own, received, 0 if protocol is Protocol.LINEAR else f).kept_values
    total = 0.0
    for value in kept:  # ascending values give ascending differences
        difference = value - own
        total += math.copysign(DBL_MAX, difference) if math.isinf(difference) else difference
    return (alpha * sign(total) if protocol is Protocol.FTRC else total) + 0.0


def bits(values) -> list[int]:
    return np.asarray(values, dtype=np.float64).view(np.uint64).tolist()


extreme = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([DBL_MAX, -DBL_MAX, 1e308, -1e308, 5e-324, -5e-324, 0.0, -0.0, 1e16, -1e16, 1.0, -1.0,
                     math.nan, math.inf, -math.inf]),
    st.integers(-3, 3).map(float),
)


@settings(max_examples=400, deadline=None)
@given(data=st.data(), n=st.integers(1, 6), d=st.integers(0, 9), f=st.integers(0, 3),
       protocol=st.sampled_from(list(Protocol)))
def test_scalar_and_vectorized_inputs_agree_bit_for_bit_at_any_magnitude(data, n, d, f, protocol):
    own = np.array(data.draw(st.lists(extreme, min_size=n, max_size=n)), dtype=np.float64)
    rows = data.draw(st.lists(st.lists(extreme, min_size=n, max_size=n), min_size=d, max_size=d))
    received = np.array(rows, dtype=np.float64).reshape(d, n)
    expected = [contract_input(protocol, float(own[i]), received[:, i].tolist(), f, 3.0) for i in range(n)]
    scalar = [control_input(protocol, own_value=float(own[i]), received=received[:, i].tolist(), f=f,
                            alpha=3.0)[0] for i in range(n)]
    assert bits(scalar) == bits(expected)
    # Few columns (numpy's sort) and many (the comparator network): tile the agents.
    copies = -(-NETWORK_MIN_COLUMNS // n)
    for width in (1, copies):
        wide_own, wide_received = np.tile(own, width), np.tile(received, (1, width))
        dropped = np.zeros(n * width, dtype=np.int64)
        got = control_inputs(protocol, wide_own, wide_received, f, 3.0, dropped=dropped)
        assert bits(got) == bits(expected * width)
        counts = [trim(0.0, received[:, i].tolist(), 0).dropped_non_finite for i in range(n)]
        assert dropped.tolist() == counts * width
    legacy = control_inputs_vectorized(protocol, own, received.T.copy(), f, 3.0)
    assert bits(legacy) == bits(expected)


@pytest.mark.parametrize('protocol', list(Protocol))
def test_a_finite_value_whose_difference_overflows_is_large_not_dropped(protocol):
    own = -1e308
    u, result = control_input(protocol, own_value=own, received=[1e308], f=0, alpha=2.0)
    assert result.dropped_non_finite == 0
    assert u == (2.0 if protocol is Protocol.FTRC else DBL_MAX)  # clamped, not +inf, not dropped
    u_inf, result_inf = control_input(protocol, own_value=own, received=[math.inf], f=0, alpha=2.0)
    assert result_inf.dropped_non_finite == 1 and u_inf == 0.0  # an infinite value itself is dropped


def test_overflowing_sums_are_infinite_never_nan():
    # Ascending: -1e308 + -1e308 overflows to -inf first, and a finite addend cannot bring it back.
    own = np.zeros(1)
    received = np.array([[1e308], [-1e308], [1e308], [-1e308], [1e308]])
    assert control_inputs(Protocol.LINEAR, own, received, 0, 1.0).tolist() == [-math.inf]
    assert control_inputs(Protocol.FTRC, own, received, 0, 1.0).tolist() == [-1.0]
    # Two clamped differences: DBL_MAX + DBL_MAX = +inf.
    clamped = np.array([[1e308], [1e308], [-1e308]])
    assert control_inputs(Protocol.ARCP, np.array([-1e308]), clamped, 0, 1.0).tolist() == [math.inf]


@pytest.mark.parametrize('own', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('protocol', list(Protocol))
def test_an_agent_with_a_non_finite_own_value_does_not_move(own, protocol):
    u, _ = control_input(protocol, own_value=own, received=[1.0, -5.0, 2.0], f=1, alpha=2.0)
    vectorized = control_inputs(protocol, np.array([own, 0.0]), np.array([[1.0, 1.0], [-5.0, 1.0]]), 1, 2.0)
    assert u == 0.0 and vectorized[0] == 0.0 and vectorized[1] != 0.0


@pytest.mark.parametrize('protocol', list(Protocol))
def test_cancellation_gives_the_ascending_sum_in_both_forms(protocol):
    # Exactly 1, but (-1e16 + 1) rounds back to -1e16 (ties to even), then + 1e16 = 0.
    received = [1e16, 1.0, -1e16]
    assert math.fsum(received) == 1.0
    u, _ = control_input(protocol, own_value=0.0, received=received, f=0, alpha=10.0)
    many = control_inputs(protocol, np.zeros(NETWORK_MIN_COLUMNS), np.tile(np.array(received)[:, None],
                                                                           (1, NETWORK_MIN_COLUMNS)), 0, 10.0)
    assert bits([u]) == bits([0.0]) and bits(many) == bits([0.0] * NETWORK_MIN_COLUMNS)
    # Any permutation of the same values: the same input (the order is defined by the values).
    assert control_input(protocol, own_value=0.0, received=[-1e16, 1e16, 1.0], f=0, alpha=10.0)[0] == u


def test_the_input_is_never_negative_zero():
    u = control_inputs(Protocol.ARCP, np.array([0.0, 0.0]), np.array([[-0.0, -0.0], [-0.0, 0.0]]), 0, 1.0)
    assert bits(u) == bits([0.0, 0.0])


def test_the_result_does_not_depend_on_the_layout_or_the_other_agents():
    rng = np.random.default_rng(5)
    scales = 10.0 ** rng.integers(-8, 8, size=(11, 1))
    received = rng.normal(0.0, 1e3, size=(11, 3 * NETWORK_MIN_COLUMNS)) * scales
    own = rng.normal(0.0, 1e3, size=received.shape[1])
    for protocol in Protocol:
        whole = control_inputs(protocol, own, received, 2, 1.0)
        transposed = control_inputs(protocol, own, np.asfortranarray(received), 2, 1.0)
        columns = [control_inputs(protocol, own[i:i + 1], received[:, i:i + 1], 2, 1.0)[0]
                   for i in range(own.size)]
        assert bits(whole) == bits(transposed) == bits(columns)


def test_the_kernel_refuses_a_scratch_that_is_its_input():
    received = np.zeros((2, 3))
    with pytest.raises(ValueError, match='scratch'):
        control_inputs(Protocol.FTRC, np.zeros(3), received, 1, 1.0, scratch=received)


@pytest.mark.parametrize('width', range(1, 17))
def test_the_comparator_network_sorts_every_zero_one_input(width):
    # The 0-1 principle: a comparator network that sorts every 0-1 input sorts every input.
    columns = (np.arange(2 ** width)[None, :] >> np.arange(width)[:, None]) & 1
    rows = [row.astype(float) for row in columns]
    for i, j in batcher_network(width):
        rows[i], rows[j] = np.minimum(rows[i], rows[j]), np.maximum(rows[i], rows[j])
    result = np.array(rows).reshape(width, -1)
    assert np.array_equal(result, np.sort(columns, axis=0))


def test_the_comparator_network_sorts_random_wide_columns():
    rng = np.random.default_rng(11)
    for width in range(17, 25):
        values = rng.integers(-3, 4, size=(width, 500)).astype(float)
        rows = list(values.copy())
        for i, j in batcher_network(width):
            rows[i], rows[j] = np.minimum(rows[i], rows[j]), np.maximum(rows[i], rows[j])
        assert np.array_equal(np.array(rows), np.sort(values, axis=0))


def test_no_agents_and_no_neighbours():
    assert control_inputs(Protocol.FTRC, np.zeros(0), np.zeros((3, 0)), 1, 1.0).shape == (0,)
    assert control_inputs(Protocol.ARCP, np.ones(2), np.zeros((0, 2)), 1, 1.0).tolist() == [0.0, 0.0]
    assert control_input(Protocol.FTRC, own_value=1.0, received=[], f=2, alpha=1.0)[0] == 0.0


# --- The kernel's paths (ftrc_core.kernels): every width and F against the contract, bit for bit. ---

def zero_one_wires(width: int) -> list[np.ndarray]:
    """Wire w over all 2^width 0-1 inputs as packed bits (input k has bit w of k on wire w)."""
    wires = []
    for w in range(width):
        if w < 3:
            byte = sum(((b >> w) & 1) << (7 - b) for b in range(8))  # packbits: input 8q+b at bit 7-b
            wire = np.full(max(1, 2 ** width // 8), byte, dtype=np.uint8)
        else:
            wire = np.tile(np.repeat(np.array([0, 255], dtype=np.uint8), 2 ** (w - 3)), 2 ** (width - w - 1))
        wires.append(wire)
    return wires


def network_on_zero_one(network, width: int) -> list[np.ndarray]:
    wires = zero_one_wires(width)
    for i, j in network:
        wires[i], wires[j] = wires[i] & wires[j], wires[i] | wires[j]
    return wires


def never_above(a: np.ndarray, b: np.ndarray) -> bool:
    """On every 0-1 input the wire a holds at most what b holds."""
    return not (a & ~b).any()


def test_the_zero_one_wires_enumerate_every_input():
    wires = zero_one_wires(5)
    bits_of = np.array([np.unpackbits(w)[:32] for w in wires])  # (wire, input)
    assert [int(sum(int(bits_of[w, k]) << w for w in range(5))) for k in range(32)] == list(range(32))


@pytest.mark.parametrize('width', range(MAX_WIDTH + 1))
def test_every_sorting_network_sorts_by_the_zero_one_principle(width):
    wires = network_on_zero_one(sorting_network(width), width)
    assert all(never_above(wires[p], wires[p + 1]) for p in range(width - 1))


@pytest.mark.parametrize('width', range(MAX_WIDTH + 1))
@pytest.mark.parametrize('f', range(MAX_SELECT + 1))
def test_every_selection_network_selects_by_the_zero_one_principle(width, f):
    # Rows 0..F-1 ascending and below every other row, rows width-F.. ascending and above every other.
    network = selection_network(width, f)
    wires = network_on_zero_one(network, width)
    low, high = list(range(min(f, width))), list(range(max(width - f, 0), width))
    for group in (low, high):
        assert all(never_above(wires[p], wires[p + 1]) for p in group[:-1])
    for p in range(width):
        assert not low or p in low or never_above(wires[low[-1]], wires[p])
        assert not high or p in high or never_above(wires[p], wires[high[0]])
    assert len(network) <= len(sorting_network(width))


def test_a_broken_network_fails_the_zero_one_check():
    # The check can fail: drop the last comparator of the (11, 2) network.
    network = selection_network(11, 2)[:-1]
    wires = network_on_zero_one(network, 11)
    assert not all(never_above(wires[p], wires[p + 1]) for p in (0, 9)) or not all(
        never_above(wires[1], wires[q]) and never_above(wires[q], wires[9]) for q in range(2, 9))


def test_the_paths_chosen_for_each_protocol():
    ftrc = plan_for(11, 2, sign_only=True, columns=BLOCK_COLUMNS)
    assert ftrc.certified and ftrc.network == selection_network(11, 2) and len(ftrc.network) == 25
    assert plan_for(11, 2, sign_only=False, columns=BLOCK_COLUMNS).network == sorting_network(11)
    assert plan_for(11, 0, sign_only=True, columns=BLOCK_COLUMNS).network == ()
    assert plan_for(5, 3, sign_only=True, columns=BLOCK_COLUMNS).certified is False  # 2F >= d: a sort
    assert plan_for(MAX_WIDTH + 1, 2, sign_only=True, columns=BLOCK_COLUMNS).network is None
    assert plan_for(11, 2, sign_only=True, columns=NETWORK_MIN_COLUMNS - 1).network is None


spread = st.builds(lambda s, m, e: s * m * 10.0 ** e, st.sampled_from([-1.0, 1.0]), st.floats(1.0, 10.0),
                   st.integers(-30, 30))


@st.composite
def adversarial_column(draw, width: int, f: int) -> tuple[float, list[float]]:
    """(own, received): extremes, ties, or kept values whose sum nearly cancels (the trimmed ones outside)."""
    kind = draw(st.sampled_from(['extreme', 'ties', 'cancel', 'cancel']))
    if kind == 'extreme':
        return draw(extreme), draw(st.lists(extreme, min_size=width, max_size=width))
    if kind == 'ties':
        own = draw(st.sampled_from([0.0, -0.0, 1.0]))
        return own, draw(st.lists(st.sampled_from([-2.0, -1.0, -0.0, 0.0, 1.0, 2.0, 1e-300, -1e-300]),
                                  min_size=width, max_size=width))
    outside = min(f, width // 2)
    kept = draw(st.lists(spread, min_size=width - 2 * outside, max_size=width - 2 * outside))
    if kept:  # the last kept value nearly cancels the others: the sign hangs on the rounding
        kept[-1] = -math.fsum(kept[:-1]) * draw(st.sampled_from([1.0, 1.0 + 2.0 ** -52, 1.0 - 2.0 ** -53]))
    top = max((abs(v) for v in kept), default=1.0) * 4.0
    received = kept + [top * (k + 2) for k in range(outside)] + [-top * (k + 2) for k in range(outside)]
    return 0.0, draw(st.permutations(received))


def check_against_the_contract(protocol, columns, f, *, copies=None):
    """The kernel on the columns tiled past NETWORK_MIN_COLUMNS, in C and Fortran order and (n, d)."""
    width = len(columns[0][1])
    own = np.array([c[0] for c in columns], dtype=np.float64)
    received = np.array([c[1] for c in columns], dtype=np.float64).reshape(len(columns), width).T
    expected = [contract_input(protocol, float(own[i]), received[:, i].tolist(), f, 3.0)
                for i in range(len(columns))]
    non_finite = [sum(not math.isfinite(v) for v in received[:, i]) for i in range(len(columns))]
    copies = copies or -(-NETWORK_MIN_COLUMNS // len(columns))
    wide_own, wide = np.tile(own, copies), np.tile(received, (1, copies))
    for layout in (np.ascontiguousarray(wide), np.asfortranarray(wide)):
        dropped = np.zeros(wide_own.size, dtype=np.int64)
        got = control_inputs(protocol, wide_own, layout, f, 3.0, scratch=np.empty(layout.shape),
                             dropped=dropped)
        assert bits(got) == bits(expected * copies)
        assert dropped.tolist() == non_finite * copies
    legacy = control_inputs_vectorized(protocol, wide_own, np.ascontiguousarray(wide.T), f, 3.0)
    assert bits(legacy) == bits(expected * copies)
    # Gathered: the values in one vector (shuffled, with spares), each column reading its own entries.
    order = np.random.default_rng(wide.size).permutation(wide.size + 3)
    vector = np.full(wide.size + 3, 7.0)
    vector[order[:wide.size]] = wide.ravel()
    table = GatherTable(order[:wide.size].reshape(wide.shape), vector.size)
    dropped = np.zeros(wide_own.size, dtype=np.int64)
    gathered = control_inputs_gathered(protocol, wide_own, vector, table, f, 3.0, dropped=dropped)
    assert bits(gathered) == bits(expected * copies)
    assert dropped.tolist() == non_finite * copies
    # The compiled path (ftrc_core.compiled) on the same gather: the same bits and counts.
    dropped = np.zeros(wide_own.size, dtype=np.int64)
    fast = control_inputs_gathered(protocol, wide_own, vector, table, f, 3.0, dropped=dropped,
                                   compiled=compiled.load())
    assert bits(fast) == bits(expected * copies)
    assert dropped.tolist() == non_finite * copies


@settings(max_examples=300, deadline=None)
@given(data=st.data(), width=st.integers(0, MAX_WIDTH), f=st.integers(0, MAX_SELECT),
       protocol=st.sampled_from(list(Protocol)))
def test_every_path_matches_the_contract_at_every_width_and_f(data, width, f, protocol):
    columns = data.draw(st.lists(adversarial_column(width, f), min_size=1, max_size=3))
    check_against_the_contract(protocol, columns, f)


@pytest.mark.parametrize('width', range(MAX_WIDTH + 1))
def test_every_width_and_f_on_random_adversarial_columns(width):
    rng = np.random.default_rng(width)
    for f in range(MAX_SELECT + 1):
        columns = []
        for k in range(6):
            values = rng.normal(0.0, 1.0, width) * 10.0 ** rng.integers(-20, 20, width)
            if k % 2 and width > 2 * f:  # a kept value cancels the others (own 0, extremes outside)
                values = np.sort(values)
                values[f + rng.integers(0, width - 2 * f)] = 0.0
                kept = values[f:width - f]
                kept[-1] = -math.fsum(kept[:-1].tolist())
                rng.shuffle(values)
            columns.append((0.0 if k % 2 else float(rng.normal()), values.tolist()))
        for protocol in Protocol:
            check_against_the_contract(protocol, columns, f)


def network_order_sums(received: list[list[float]], f: int) -> list[float]:
    """The kept values of each column summed in the order the selection network leaves them (own 0)."""
    width = len(received[0])
    rows = apply_network(np.array(received, dtype=np.float64).T.copy(), selection_network(width, f))
    total = 0.0 * rows[0]
    with np.errstate(over='ignore'):
        for k, row in enumerate(rows):
            kept = np.minimum(row, 0.0) if k >= width - f else np.maximum(row, 0.0) if k < f else row
            total = total + kept
    return total.tolist()


@pytest.mark.parametrize(('kept', 'outside'), [
    # Ascending: (-1e16 + 1) + 1e16 = 0 (ties to even); in another order 1.
    ([1e16, 1.0, -1e16], 5e16),
    # Ascending: four times -0.3 M overflows to -inf, which stays: sign -1; exactly (and in other orders)
    # +0.1 M.
    ([-0.3 * DBL_MAX] * 4 + [0.26 * DBL_MAX] * 5, 0.35 * DBL_MAX),
])
def test_the_certificate_never_takes_the_sign_of_another_order(kept, outside):
    # Many orders of the values: the network leaves some columns' kept values out of ascending order,
    # so their sums there differ in sign from the ascending ones (checked); the kernel still gives
    # the contract's input.
    rng = np.random.default_rng(3)
    columns = [rng.permutation([*kept, outside, -outside]).tolist() for _ in range(200)]
    ascending = [contract_input(Protocol.ARCP, 0.0, c, 1, 1.0) for c in columns]
    assert any(sign(a) != sign(t) for a, t in zip(ascending, network_order_sums(columns, 1), strict=True))
    check_against_the_contract(Protocol.FTRC, [(0.0, c) for c in columns], 1)


def test_huge_and_tiny_values_go_to_the_reference_path_and_agree():
    # Kept values near 2^1000 (a partial sum could overflow) and subnormal ones: the certificate refuses them.
    for scale in (2.0 ** 1010, 1e-310, 5e-324):
        received = [scale, -scale * 0.5, scale * 0.25, 3 * scale, -3 * scale]
        check_against_the_contract(Protocol.FTRC, [(0.0, received), (scale * 0.1, received)], 1)


def test_a_gather_table_is_checked_once_and_the_gathered_kernel_checks_the_vector():
    with pytest.raises(ValueError, match=r'indices in \[0, 3\)'):
        GatherTable(np.array([[0, 3]]), 3)
    with pytest.raises(ValueError, match='indices'):
        GatherTable(np.array([-1, 0]), 3)
    table = GatherTable(np.array([[0, 2], [1, 1]]), 3)
    with pytest.raises(ValueError, match=r'shape \(3,\)'):
        control_inputs_gathered(Protocol.FTRC, np.zeros(2), np.zeros(4), table, 1, 1.0)
    values = np.array([0.0, 5.0, -2.0])
    few = control_inputs_gathered(Protocol.ARCP, np.array([1.0, 0.0]), values, table, 0, 1.0)
    assert few.tolist() == [(0.0 - 1.0) + (5.0 - 1.0), -2.0 + 5.0]
