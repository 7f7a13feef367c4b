"""The FTRC protocol (Algorithm 1) and the comparison protocols.

Everything here is a pure function of the values one agent holds at one
instant.  The live agent node calls :func:`control_input` at each tick; the
vectorized simulator calls :func:`control_inputs_vectorized`, which a test
proves equal to it on random inputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np


class Protocol(str, Enum):
    """Update laws that share the interface of :func:`control_input`."""

    FTRC = 'ftrc'
    """Usevitch & Panagou's finite-time resilient consensus, eq. (3)."""
    ARCP = 'arcp'
    """LeBlanc et al.'s ARC-P: ``u_i = sum over kept j of (x_j - x_i)``."""
    LINEAR = 'linear'
    """Plain linear consensus, no filtering: ``u_i = sum_j (x_j - x_i)``."""


@dataclass(frozen=True, slots=True)
class FilterResult:
    """Values an agent keeps after steps 2-3 of Algorithm 1.

    Attributes
    ----------
    kept_values
        The received values not removed (sorted ascending); the agent's own
        value is implicit and never removed.
    removed_larger
        How many strictly larger values were removed (step 2).
    removed_smaller
        How many strictly smaller values were removed (step 3).
    dropped_non_finite
        How many received values were NaN or +-inf and dropped before
        filtering.
    """

    kept_values: tuple[float, ...]
    removed_larger: int
    removed_smaller: int
    dropped_non_finite: int


def trim(own_value: float, received: Sequence[float], f: int) -> FilterResult:
    """Steps 1-3 of Algorithm 1 on the values an agent received.

    Non-finite values are dropped (and counted) first: NaN does not order,
    so sorting with it silently breaks trimming.  Then, if fewer than F
    values are strictly larger than ``own_value``, all strictly larger ones
    are removed, else exactly the F largest; the same for smaller ones.
    Values equal to ``own_value`` are always kept.

    Parameters
    ----------
    own_value
        The agent's own value ``g(x_i)``.
    received
        The values ``g(x_j^i)`` from its in-neighbours, in any order.
    f
        The parameter F of the F-local model.

    Examples
    --------
    Three larger values with F = 2: the two largest go, 7 stays; the one
    smaller value (fewer than F) goes too.

    >>> trim(5.0, [1.0, 5.0, 7.0, 8.0, 9.0], 2).kept_values
    (5.0, 7.0)

    Fewer than F larger values: all of them go.

    >>> trim(5.0, [9.0, 4.0, 3.0, 2.0], 2).kept_values
    (4.0,)
    """
    finite = [float(v) for v in received if math.isfinite(v)]
    dropped = len(received) - len(finite)
    ordered = sorted(finite)
    larger = [v for v in ordered if v > own_value]
    smaller = [v for v in ordered if v < own_value]
    equal = [v for v in ordered if v == own_value]
    remove_larger = len(larger) if len(larger) < f else f
    remove_smaller = len(smaller) if len(smaller) < f else f
    kept_larger = larger[:len(larger) - remove_larger]
    kept_smaller = smaller[remove_smaller:]
    return FilterResult(
        kept_values=tuple(kept_smaller + equal + kept_larger),
        removed_larger=remove_larger,
        removed_smaller=remove_smaller,
        dropped_non_finite=dropped,
    )


def sign(value: float) -> float:
    """The paper's sign function (eq. 1): ``sign(0) = 0``.

    >>> sign(-2.5), sign(0.0), sign(3.0)
    (-1.0, 0.0, 1.0)
    """
    return float((value > 0) - (value < 0))


def ftrc_input(own_value: float, kept_values: Sequence[float], alpha: float) -> float:
    """The FTRC-P control law, eq. (3) of Usevitch & Panagou (ACC 2020).

    .. math:: u_i = \\alpha\\, \\mathrm{sign}\\Big(\\sum_{j \\in J_i \\setminus R_i}
              \\big(g(x_j^i) - g(x_i)\\big)\\Big)

    Eq. (2) is printed loosely as ``sign(sum g(x_j^i) - g(x_i))``; the proofs
    of Theorems 3 and 4 use the sum of the *differences* ``g(x_j^i) - g(x_i)``
    over the kept inclusive neighbours (the own term is zero), and that is
    what is computed.

    Parameters
    ----------
    own_value
        ``g(x_i)``.
    kept_values
        Values kept by :func:`trim`.
    alpha
        Gain ``alpha > 0`` [state units / s].

    Returns
    -------
    float
        ``u_i`` in ``{-alpha, 0, alpha}`` [state units / s].

    >>> ftrc_input(1.0, [0.0, 2.0, 3.0], 10.0)
    10.0
    """
    return alpha * sign(math.fsum(v - own_value for v in kept_values))


def control_input(
    protocol: Protocol,
    *,
    own_value: float,
    received: Sequence[float],
    f: int,
    alpha: float,
) -> tuple[float, FilterResult]:
    """One agent's input ``u_i`` under ``protocol``.

    For FTRC, ``own_value`` and ``received`` are g values and the result is
    eq. (3).  For ARC-P and linear consensus they are states (scenarios with
    these protocols use the identity g) and the result is
    ``sum over kept j of (x_j - x_i)`` (no gain), with ARC-P trimming as in
    Algorithm 1 and linear consensus keeping every finite value; ``alpha``
    is then unused.

    Returns
    -------
    tuple
        ``(u_i, filter_result)``; ``u_i`` in [state units / s].
    """
    if protocol is Protocol.LINEAR:
        result = trim(own_value, received, 0)
    else:
        result = trim(own_value, received, f)
    if protocol is Protocol.FTRC:
        return ftrc_input(own_value, result.kept_values, alpha), result
    return math.fsum(v - own_value for v in result.kept_values), result


def control_inputs_vectorized(
    protocol: Protocol,
    own_values: np.ndarray,
    received: np.ndarray,
    f: int,
    alpha: float,
    *,
    neighbour_axis: int = 1,
    overwrite_received: bool = False,
) -> np.ndarray:
    """:func:`control_input` for many agents at once.

    Parameters
    ----------
    own_values
        Shape ``(n,)``: each agent's own value.
    received
        Shape ``(n, d)``: values received by each agent; a missing or silent
        in-neighbour is NaN (rows may be padded with NaN).  Non-finite entries
        are dropped.
    f
        F of the F-local model.
    alpha
        Gain [state units / s].
    neighbour_axis
        1 for ``received`` of shape ``(n, d)``; 0 for shape ``(d, n)``, the
        layout the simulator uses because numpy sorts it about twice as fast.
    overwrite_received
        Compute in the ``received`` buffer (saves a copy per call).

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``: the inputs ``u_i``.

    Notes
    -----
    A dropped value is replaced by the agent's own value: a value equal to
    the own one is never removed, adds nothing to the sum, and does not
    change how many values are strictly larger or smaller, so the result is
    exactly that of dropping it.  Sorting the differences then puts the
    candidates for removal at the ends: the top ``F`` positions that are
    strictly positive are precisely the values step 2 removes (all larger
    ones if fewer than F, else the F largest); likewise for step 3.
    """
    if neighbour_axis == 1:
        received = received.T
    # Layout (d, n) from here on: diffs[j, i] = j-th value of agent i minus its own.
    if overwrite_received:
        diffs = np.subtract(received, own_values[None, :], out=received)
    else:
        diffs = received - own_values[None, :]
    finite = np.isfinite(diffs)
    if not finite.all():
        diffs[~finite] = 0.0
    width = diffs.shape[0]
    if protocol is not Protocol.LINEAR and f > 0 and width > 0:
        diffs.sort(axis=0)
        cut = min(f, width)
        np.minimum(diffs[width - cut:], 0.0, out=diffs[width - cut:])
        np.maximum(diffs[:cut], 0.0, out=diffs[:cut])
    total = diffs.sum(axis=0)
    if protocol is Protocol.FTRC:
        return alpha * np.sign(total)
    return total
