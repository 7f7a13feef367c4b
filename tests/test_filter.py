"""Algorithm 1 (steps 1-3) and eq. (3): hand-worked cases and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ftrc_core.protocol import Protocol, control_input, control_inputs_vectorized, ftrc_input, sign, trim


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


# Multiples of 1/8 below 2^40: every sum of a dozen of them is exact in float64, whatever the
# order, so the scalar and vectorized laws must agree to the bit (the sign of a sum that rounding
# could flip is a numerical question, not one of the filter's logic).
exact_values = st.integers(-2**43, 2**43).map(lambda k: k / 8.0)
exact_or_bad = st.one_of(exact_values, st.integers(-3, 3).map(float),
                         st.sampled_from([math.nan, math.inf, -math.inf]))


@settings(max_examples=300, deadline=None)
@given(data=st.data(), n=st.integers(1, 8), d=st.integers(0, 9), f=st.integers(0, 3),
       protocol=st.sampled_from(list(Protocol)))
def test_vectorized_twin_equals_the_scalar_law(data, n, d, f, protocol):
    own = np.array(data.draw(st.lists(st.integers(-3, 3).map(float) | exact_values, min_size=n, max_size=n)))
    received = np.array(
        data.draw(st.lists(st.lists(exact_or_bad, min_size=d, max_size=d), min_size=n, max_size=n)),
        dtype=np.float64,
    ).reshape(n, d)
    expected = [control_input(protocol, own_value=float(own[i]), received=list(received[i]), f=f,
                              alpha=3.0)[0] for i in range(n)]
    got = control_inputs_vectorized(protocol, own, received.copy(), f, 3.0)
    got_transposed = control_inputs_vectorized(protocol, own, received.T.copy(), f, 3.0, neighbour_axis=0)
    assert got.tolist() == expected
    assert got_transposed.tolist() == expected


def test_vectorized_twin_on_seeded_random_rows():
    rng = np.random.default_rng(12345)
    own = rng.integers(-5, 6, size=500).astype(float)
    received = rng.integers(-5, 6, size=(500, 11)).astype(float)
    received[rng.random((500, 11)) < 0.05] = np.nan
    for f in range(4):
        got = control_inputs_vectorized(Protocol.FTRC, own, received.copy(), f, 1.0)
        expected = [control_input(Protocol.FTRC, own_value=own[i], received=list(received[i]), f=f,
                                  alpha=1.0)[0] for i in range(500)]
        assert got.tolist() == expected
