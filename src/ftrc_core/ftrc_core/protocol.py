"""The FTRC protocol (Algorithm 1), the comparison protocols, and the one input kernel.

Every path that computes an agent's input (the agent node, the agent host,
the simulator, through :class:`ftrc_core.bank.AgentBank`) calls
:func:`control_inputs`; :func:`control_input` is that kernel on one agent, so
the live agents and the simulator agree bit for bit.

Numeric contract
----------------
Let ``d_j = x_j - x_i`` be the differences of agent i's received values
with its own (g values for FTRC, states otherwise), in float64.

(a) Drops.  A received value is dropped iff it is itself NaN or +-inf: it
    is removed before trimming and adds nothing.  A difference of two finite
    values that overflows (``1e308 - (-1e308)``) is clamped to
    ``+-DBL_MAX``, keeping its sign: the value is large, not missing.
    Clamping keeps the order of the differences, and for finite values
    ``x_j > x_i`` iff ``d_j > 0`` (gradual underflow: distinct floats never
    differ by 0), so trimming the differences is trimming the values.
(b) Order.  The kept differences are summed in float64, sequentially, in
    ascending order (for every protocol and every F, F = 0 and linear
    consensus included): ``s = ((d_(1) + d_(2)) + d_(3)) + ...``.  The
    result is a function of the values alone, not of how many agents are
    computed together, of the array layout, or of the chunking.  The sum is
    never NaN: every addend is finite after (a), a finite sum of finite
    values is finite or +-inf, and a +-inf accumulator stays the same
    infinity when a finite value is added; NaN needs ``inf - inf``, which
    would take a second infinite addend.  (Any fixed sequential order has
    that property; sorting is what makes the order defined.)  The sum may
    overflow to +-inf: FTRC then takes its sign, ARC-P and linear consensus
    return +-inf.
(c) Own value.  An agent whose own value is NaN or +-inf cannot compare: its
    input is 0.
(d) Cancellation.  Rounding happens in that order and is not compensated.
    For own = 0, received [1e16, 1, -1e16], F = 0 the ascending sum is
    ``(-1e16 + 1) + 1e16 = 0`` (the ulp at 1e16 is 2 and the tie rounds to
    even, back to -1e16), so FTRC gives u = 0 in both forms, where the exact
    sum 1 would give +alpha.  An exact sum (``math.fsum``) has no vectorized
    form fast enough for the simulator; the error is at most about
    ``(d - 1) eps / 2 sum |d_j|``, so it can flip the sign only of a sum that
    is zero to within rounding of the neighbours' spread.
(e) Zero.  The input is never -0.0 (``u + 0.0``), so equal inputs have
    equal bits.
(f) Dead zone.  With ``deadband`` delta > 0 [units of the exchanged values:
    g for FTRC, states otherwise] a sum with ``|s| < delta`` counts as 0,
    so the input is 0 (every protocol), as in the authors' ``FTRC.m``
    (jusevitch/FTRC: ``if abs(sum) < .01, sum = 0``).  It is ``s`` of (b)
    itself that is compared, so no path may stand in a sum of the same sign
    for it (the certified path of :mod:`ftrc_core.kernels` is not taken).
    delta = 0, the default, compares nothing (no ``|s|`` is < 0): every input
    is bit for bit what it is without the option, by the same paths.

:mod:`ftrc_core.kernels` computes these numbers on blocks of agents with
comparator networks (:mod:`ftrc_core.networks`), and for FTRC with a sign
certificate that spares the ordering of the kept values; its docstring
shows why each path gives them bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from .compiled import FTRC_INPUTS, SUM_INPUTS
from .kernels import BLOCK_COLUMNS, DBL_MAX, NETWORK_MIN_COLUMNS, GatherTable, column_sums, gathered_sums
from .networks import batcher_network, sorting_network

if TYPE_CHECKING:
    from .compiled import CompiledSums


class Protocol(str, Enum):
    """Update laws that share the interface of :func:`control_inputs`."""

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
    remove_larger = min(f, len(larger))
    remove_smaller = min(f, len(smaller))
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


def control_inputs(
    protocol: Protocol,
    own: np.ndarray,
    received: np.ndarray,
    f: int,
    alpha: float,
    *,
    scratch: np.ndarray | None = None,
    out: np.ndarray | None = None,
    dropped: np.ndarray | None = None,
    deadband: float = 0.0,
) -> np.ndarray:
    """The inputs ``u_i`` [state units / s] of m agents under ``protocol``: the one kernel every path uses.

    FTRC is eq. (3) of Usevitch & Panagou (ACC 2020),
    ``u_i = alpha sign(sum over kept j of (g(x_j^i) - g(x_i)))`` over the
    values Algorithm 1 keeps (steps 2-3, F per side); ARC-P is that sum without sign or gain;
    linear consensus keeps every finite value.  Numbers: the module's numeric contract (a)-(e).

    Parameters
    ----------
    protocol, f, alpha
        The update law, F of the F-local model (unused by linear consensus)
        and the gain [state units / s] (FTRC only).
    own
        Shape ``(m,)``: each agent's own value (``g(x_i)`` for FTRC, ``x_i`` otherwise).
    received
        Shape ``(d, m)``, neighbour axis first: column i holds agent i's
        received values, NaN where missing (padding, silent, stale).  Never written.
    scratch, out
        Optional float64 buffers: ``(d, m)`` for the differences (not
        ``received``), ``(m,)`` for the result.
    dropped
        Optional ``(m,)`` integer counters, incremented by the number of each
        agent's received values dropped as non-finite.
    deadband
        Rule (f): a sum of magnitude below it gives input 0 [units of the
        exchanged values], finite and >= 0; 0 (the default) changes nothing.

    >>> own = np.array([5.0, 0.0])
    >>> received = np.array([[1.0, 1e16], [7.0, 1.0], [9.0, -1e16], [np.nan, 2.0]])
    >>> control_inputs(Protocol.FTRC, own, received, 1, 10.0)
    array([10., 10.])
    >>> control_inputs(Protocol.FTRC, own, received, 1, 10.0, deadband=2.5)
    array([ 0., 10.])
    """
    _check_deadband(deadband)
    width, m = received.shape
    if own.shape != (m,):
        raise ValueError(f'own has shape {own.shape}, expected ({m},) for received of shape {received.shape}')
    if scratch is not None and (scratch is received or scratch.shape != received.shape):
        raise ValueError(f'scratch must be a ({width}, {m}) buffer other than received (the drop rule reads '
                         f'received after subtracting), got shape {scratch.shape}')
    total = np.empty(m, dtype=np.float64) if out is None else out
    cut = min(f, width) if protocol is not Protocol.LINEAR else 0
    column_sums(received, own, cut, sign_only=_sign_only(protocol, deadband), total=total, scratch=scratch,
                dropped=dropped)
    return _inputs_from_sums(protocol, total, alpha, deadband)


def control_inputs_gathered(protocol: Protocol, own: np.ndarray, values: np.ndarray, table: GatherTable,
                            f: int, alpha: float, *, out: np.ndarray | None = None,
                            dropped: np.ndarray | None = None, deadband: float = 0.0,
                            compiled: CompiledSums | None = None) -> np.ndarray:
    """:func:`control_inputs` with ``received = values[table.indices]``, bit for bit, gathered in blocks.

    A bank keeps every agent's inputs in one vector and a checked
    :class:`~ftrc_core.kernels.GatherTable` of the entries each agent
    reads; gathering one cache-sized block at a time spares writing the
    whole ``(d, m)`` received array and reading it back.  ``compiled``
    (:func:`ftrc_core.compiled.choose`): the compiled path of
    :mod:`ftrc_core.kernels` computes the sums, with the same bits.

    >>> table = GatherTable(np.array([[1, 0], [2, 2]]), 3)
    >>> values = np.array([0.0, 1.0, np.nan])
    >>> control_inputs_gathered(Protocol.ARCP, np.array([0.0, 1.0]), values, table, 0, 1.0)
    array([ 1., -1.])
    """
    _check_deadband(deadband)
    width, m = table.indices.shape
    if own.shape != (m,):
        raise ValueError(f'own has shape {own.shape}, expected ({m},) for a gather table of shape '
                         f'{(width, m)}')
    total = np.empty(m, dtype=np.float64) if out is None else out
    cut = min(f, width) if protocol is not Protocol.LINEAR else 0
    if compiled is not None and width <= compiled.max_rows and table.compact is not None:
        mode = FTRC_INPUTS if protocol is Protocol.FTRC else SUM_INPUTS
        compiled.sums(values, table.compact, own, cut, sorting_network(width), total, dropped, mode=mode,
                      alpha=alpha, deadband=deadband)
        return total
    gathered_sums(values, table, own, cut, sign_only=_sign_only(protocol, deadband), total=total,
                  dropped=dropped)
    return _inputs_from_sums(protocol, total, alpha, deadband)


def _check_deadband(deadband: float) -> None:
    """Refuse a dead zone (rule (f)) that is not a finite number >= 0."""
    if not (math.isfinite(deadband) and deadband >= 0.0):
        raise ValueError(f'deadband must be a finite number >= 0, got {deadband!r}')


def _sign_only(protocol: Protocol, deadband: float) -> bool:
    """Whether only the sign of each sum is used: FTRC without a dead zone (which compares ``|s|``)."""
    return protocol is Protocol.FTRC and deadband == 0.0


def _inputs_from_sums(protocol: Protocol, total: np.ndarray, alpha: float, deadband: float) -> np.ndarray:
    """Eq. (3) from the sums (FTRC: ``alpha sign``), dead zone (rule (f)), never -0.0 (rule (e)); in place."""
    if deadband > 0.0:
        np.copyto(total, 0.0, where=np.abs(total) < deadband)
    if protocol is Protocol.FTRC:
        np.sign(total, out=total)
        np.multiply(total, alpha, out=total)
    np.add(total, 0.0, out=total)
    return total


def control_input(
    protocol: Protocol,
    *,
    own_value: float,
    received: Sequence[float],
    f: int,
    alpha: float,
    deadband: float = 0.0,
) -> tuple[float, FilterResult]:
    """One agent's input ``u_i``: :func:`control_inputs` on one agent (``deadband``: rule (f)).

    For FTRC, ``own_value`` and ``received`` are g values; for ARC-P and
    linear consensus they are states (those scenarios use the identity g).

    Returns
    -------
    tuple
        ``(u_i, filter_result)``: ``u_i`` [state units / s], bit for bit the
        kernel's, and what :func:`trim` kept, for reporting.

    >>> control_input(Protocol.FTRC, own_value=0.0, received=[1e16, 1.0, -1e16], f=0, alpha=10.0)[0]
    0.0
    """
    column = np.asarray(received, dtype=np.float64).reshape(-1, 1)
    u = control_inputs(protocol, np.array([own_value], dtype=np.float64), column, f, alpha, deadband=deadband)
    result = trim(own_value, received, 0 if protocol is Protocol.LINEAR else f)
    return float(u[0]), result


def ftrc_input(own_value: float, kept_values: Sequence[float], alpha: float, deadband: float = 0.0) -> float:
    """Eq. (3) on values already kept by :func:`trim` (no further trimming), via the kernel (rule (f) too).

    .. math:: u_i = \\alpha\\, \\mathrm{sign}\\Big(\\sum_{j \\in J_i \\setminus R_i}
              \\big(g(x_j^i) - g(x_i)\\big)\\Big)

    Eq. (2) is printed loosely as ``sign(sum g(x_j^i) - g(x_i))``; the proofs
    of Theorems 3 and 4 use the sum of the *differences* ``g(x_j^i) - g(x_i)``
    over the kept inclusive neighbours (the own term is zero), and that is
    what is computed.

    >>> ftrc_input(1.0, [0.0, 2.0, 3.0], 10.0)
    10.0
    """
    column = np.asarray(kept_values, dtype=np.float64).reshape(-1, 1)
    own = np.array([own_value], dtype=np.float64)
    return float(control_inputs(Protocol.FTRC, own, column, 0, alpha, deadband=deadband)[0])


def control_inputs_vectorized(protocol: Protocol, own_values: np.ndarray, received: np.ndarray, f: int,
                              alpha: float, *, deadband: float = 0.0) -> np.ndarray:
    """:func:`control_inputs` with one row per agent: ``received`` of shape ``(n, d)``."""
    own = np.asarray(own_values, dtype=np.float64)
    return control_inputs(protocol, own, received.T, f, alpha, deadband=deadband)


__all__ = [
    'BLOCK_COLUMNS',
    'DBL_MAX',
    'NETWORK_MIN_COLUMNS',
    'FilterResult',
    'GatherTable',
    'Protocol',
    'batcher_network',
    'control_input',
    'control_inputs',
    'control_inputs_gathered',
    'control_inputs_vectorized',
    'ftrc_input',
    'sign',
    'trim',
]
