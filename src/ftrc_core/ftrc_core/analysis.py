"""Analysis of trajectories against the paper's definitions and theorems.

Shared by the simulator, the live monitor and the offline bag analysis.
Conventions: ``times`` in [s], shape ``(T,)``; ``states`` of the *normal*
agents, shape ``(T, |N|)``.  NaN marks a state not known at a sample (an
agent not heard yet); it is ignored, never sorted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def extremes(states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``M(t)``, ``m(t)`` and ``V(t) = M(t) - m(t)`` over the normal agents (eq. 7).

    Samples where no state is known give NaN.

    >>> M, m, V = extremes(np.array([[1.0, 4.0], [2.0, np.nan]]))
    >>> V.tolist()
    [3.0, 0.0]
    """
    values = np.asarray(states, dtype=np.float64)
    known = np.isfinite(values)
    any_known = known.any(axis=1)
    high = np.where(known, values, -np.inf).max(axis=1)
    low = np.where(known, values, np.inf).min(axis=1)
    high = np.where(any_known, high, np.nan)
    low = np.where(any_known, low, np.nan)
    return high, low, high - low


def sample_and_hold(event_times: np.ndarray, event_values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The latest value at or before each grid time (NaN before the first event).

    This is what an observer that keeps the latest message sees.

    >>> sample_and_hold(np.array([1.0, 3.0]), np.array([10.0, 30.0]), np.array([0.0, 1.0, 2.5, 4.0])).tolist()
    [nan, 10.0, 10.0, 30.0]
    """
    index = np.searchsorted(np.asarray(event_times), np.asarray(grid), side='right') - 1
    values = np.asarray(event_values, dtype=np.float64)
    out = np.full(len(grid), np.nan)
    known = index >= 0
    out[known] = values[index[known]]
    return out


def consensus_time(times: np.ndarray, v: np.ndarray, epsilon: float) -> float | None:
    """First time after which ``V <= epsilon`` holds to the end of the record.

    This is condition (ii) of Definition 6 with the exact zero replaced by a
    band ``epsilon`` that sampling and latency make unavoidable.  ``None``
    when the record ends with ``V > epsilon``.

    >>> consensus_time(np.array([0., 1., 2., 3.]), np.array([5., 0.1, 2., 0.1]), 0.5)
    3.0
    """
    values = np.asarray(v, dtype=np.float64)
    outside = ~(values <= epsilon)  # NaN counts as outside
    if outside.size == 0 or outside[-1]:
        return None
    last_outside = np.flatnonzero(outside)
    index = int(last_outside[-1]) + 1 if last_outside.size else 0
    return float(times[index])


def largest_invariance_violation(states: np.ndarray, low: float, high: float) -> float:
    """How far any normal state ever left ``[low, high]`` (0 when it never did).

    >>> largest_invariance_violation(np.array([[0.0, 5.5], [1.0, 2.0]]), 0.0, 5.0)
    0.5
    """
    values = np.asarray(states, dtype=np.float64)
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 0.0
    return float(max(0.0, finite.max() - high, low - finite.min()))


@dataclass(frozen=True, slots=True)
class Verdict:
    """What a run shows about Definition 6 and Theorems 3-5.

    Attributes
    ----------
    v0
        ``V(0)`` over the normal agents [state units].
    bound_s
        Theorem 5's settling time ``V(0) / alpha`` [s].
    lower_bound_s
        ``V(0) / (2 alpha)`` [s]: no run can be faster, each agent moves at
        most alpha.
    t_consensus_s
        First time after which ``V <= epsilon`` to the end [s], or None.
    v_final
        ``V`` at the last sample.
    invariant_held
        Condition (i): every normal state stayed in ``[m(0), M(0)]`` up to
        ``tolerance``.
    largest_violation
        Largest excursion outside ``[m(0), M(0)]`` [state units].
    within_bound
        ``t_consensus_s <= bound_s + tolerance_s``.
    decay_slope
        Mean slope of V from 0 to the consensus time [state units / s];
        Theorem 4 says at most ``-alpha``.
    epsilon
        The band used for consensus [state units].
    tolerance
        Allowed overshoot for condition (i): one control step ``alpha * dt``.
    """

    v0: float
    bound_s: float
    lower_bound_s: float
    t_consensus_s: float | None
    v_final: float
    invariant_held: bool
    largest_violation: float
    within_bound: bool
    decay_slope: float | None
    epsilon: float
    tolerance: float

    @property
    def consensus_reached(self) -> bool:
        return self.t_consensus_s is not None

    def as_dict(self) -> dict[str, object]:
        """Plain dict, with ``consensus_reached`` added, for JSON."""
        out = asdict(self)
        out['consensus_reached'] = self.consensus_reached
        return out


def verdict(times: np.ndarray, normal_states: np.ndarray, *, alpha: float, epsilon: float,
            tolerance: float, tolerance_s: float = 0.0) -> Verdict:
    """Judge a trajectory of the normal agents against Definition 6.

    Parameters
    ----------
    times
        Sample times [s], 0 at the experiment's start.
    normal_states
        Shape ``(T, |N|)``.
    alpha
        The gain [state units / s].
    epsilon
        Consensus band [state units].
    tolerance
        Overshoot allowed for condition (i) [state units].
    tolerance_s
        Slack on the settling-time bound [s] (one step, or latency).
    """
    high, low, _ = extremes(normal_states)
    return verdict_from_extremes(times, high, low, alpha=alpha, epsilon=epsilon,
                                 tolerance=tolerance, tolerance_s=tolerance_s)


def verdict_from_extremes(times: np.ndarray, high: np.ndarray, low: np.ndarray, *, alpha: float,
                          epsilon: float, tolerance: float, tolerance_s: float = 0.0) -> Verdict:
    """:func:`verdict` from ``M(t)`` and ``m(t)`` alone.

    Condition (i) needs only these: every normal state lies in
    ``[m(t), M(t)]``, so it stayed in ``[m(0), M(0)]`` iff ``M`` never rose
    above ``M(0)`` and ``m`` never fell below ``m(0)``.
    """
    v = high - low
    known = np.flatnonzero(np.isfinite(v))
    first = int(known[0]) if known.size else 0
    v0 = float(v[first])
    t_c = consensus_time(times, v, epsilon)
    finite_high = high[np.isfinite(high)]
    finite_low = low[np.isfinite(low)]
    violation = 0.0
    if finite_high.size and finite_low.size:
        violation = float(max(0.0, finite_high.max() - high[first], low[first] - finite_low.min()))
    bound = v0 / alpha
    slope = None
    if t_c is not None and t_c > times[first]:
        index = int(np.searchsorted(times, t_c))
        slope = float((v[index] - v0) / (times[index] - times[first]))
    return Verdict(
        v0=v0, bound_s=bound, lower_bound_s=v0 / (2.0 * alpha), t_consensus_s=t_c,
        v_final=float(v[-1]), invariant_held=violation <= tolerance, largest_violation=violation,
        within_bound=t_c is not None and t_c <= bound + tolerance_s, decay_slope=slope,
        epsilon=epsilon, tolerance=tolerance,
    )
