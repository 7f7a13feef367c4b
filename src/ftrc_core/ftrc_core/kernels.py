"""The paths of the input kernel :func:`ftrc_core.protocol.control_inputs`, and why they agree bit for bit.

The kernel works on blocks of columns (one column per agent, its
differences ``d_j = x_j - x_i`` down the rows) small enough to stay in a
core's cache.  Every column gets the number that the module docstring of
:mod:`ftrc_core.protocol` defines, by one of three paths:

Reference path (:func:`reference_sums`).  Rules (a)-(c) literally: non-finite
received values and non-finite own values become 0 (adding nothing), an
overflowed difference is clamped, ``numpy.sort`` orders each column, the
trimmed rows become 0, and ``numpy.add.accumulate`` adds the rows in order.
It is used for narrow blocks, widths beyond the networks, and for every
column the fast paths hand back.

Sorted path (ARC-P, linear consensus; FTRC when no selection network is
shorter).  A sorting network (:mod:`ftrc_core.networks`) orders the rows with
``numpy.minimum``/``numpy.maximum``; then the same clamps and the same
sequential additions, row by row.  On finite columns the network yields the
same values as ``numpy.sort``: comparisons of finite floats, equal floats
have equal bits except +0.0 and -0.0, and a zero of either sign added to a
nonzero partial sum leaves it unchanged, so the sums can differ only in the
sign of a zero result, which rule (e) removes.  A column whose largest minus
smallest difference is not ``<= DBL_MAX`` (a NaN, an infinity, an overflow:
NaN reaches both ends, since every input has a path to the top and the
bottom row and a comparator with a NaN input outputs NaN on both rows) goes to the reference path.

Certified path (FTRC without a dead zone, which needs only the sign of the
sum; a dead zone, rule (f) of :mod:`ftrc_core.protocol`, compares ``|s|`` with
its width, so the caller asks for the sorted path then).  A selection
network places the F smallest and F largest differences (each group
ascending) around the unordered middle; the same clamps remove the trimmed
ones; the rows are added in network order, not ascending.  Let ``S`` be the
exact sum of the kept values, ``s`` the ascending float sum the contract
defines and ``t`` the sum computed here, both of at most ``d`` terms.  With
``u = 2^-53`` and ``g = (d-1) u / (1 - (d-1) u)`` (Higham, *Accuracy and
Stability of Numerical Algorithms*, 2nd ed., eq. 4.4: any order of recursive
summation), ``|t - S|`` and ``|s - S|`` are at most ``g sum |kept|``.  Every
kept value lies between the F-th smallest and the F-th largest difference
or is of the sign that keeps it inside (a kept "larger" value is ``<= 0``),
so ``sum |kept| <= d M`` with ``M`` the larger magnitude of those two order
statistics (of the extremes for F = 0).  If ``|t| > 2 g d M`` then ``S`` has
the sign of ``t`` and ``|S| > g d M >= |s - S|``, so ``s`` has it too: the
same sign, hence bit for bit the same FTRC input.  The test here is
``|t| > 4 d^2 u M + 2^-1022`` (margin for the rounding of the product and
for underflow) with the largest minus the smallest difference at most
``2^1000``.  That span check also refuses NaN and infinities, and it rules
out overflow where the argument needs it: if the kept values have both
signs, each lies within the span, so no partial sum of at most 24 of them
can overflow; if they all have one sign (or are 0), every partial sum in
any order has that sign or is 0, and is 0 only if all are, so ``t`` and
``s`` agree in sign anyway.  Every other column (exact cancellations,
all-equal neighbourhoods, huge values) goes to the reference path.

Compiled path (:mod:`ftrc_core.compiled`, ``_sums.c``; banks of many
agents).  Per column, the reference path's operations in C: the gather,
the differences, rule (a) (a non-finite received value becomes 0 and is
counted, an overflowed difference is clamped to ``+-DBL_MAX``), rule (c),
the sorting network of the sorted path as vector ``min``/``max`` over
columns, the same clamps of the trimmed rows and the sequential addition of
the rows in order.  After rule (a) every value is finite, so the network
orders them as ``numpy.sort`` does up to the signs of zeros, and the sum
is the reference's up to the sign of a zero result (the argument of the
sorted path), which rule (e) removes; a dead zone compares ``|s|``, the
same for both zeros.  Rules (f) and (e) and eq. (3) follow in C as
``protocol`` applies them (``input = alpha sign(s)``, or ``s``, plus 0.0).
The C is compiled without ``-ffast-math`` and without contraction, so every
operation is the IEEE one written.  It takes no certificate: after the
gather, a step's time is memory traffic (the table is read as int32), not
comparators.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .networks import MAX_WIDTH, Network, selection_network, sorting_network

#: Largest finite float64: an overflowed difference of finite values is clamped to +-DBL_MAX.
DBL_MAX = float(np.finfo(np.float64).max)
#: Columns the kernel processes together (a block of d rows stays in a core's cache).
BLOCK_COLUMNS = 8192
#: Fewest columns for which the network paths are used instead of ``numpy.sort``: they make about
#: 80 numpy calls per block, a fixed cost that only wide blocks repay (a speed choice: both paths
#: give the same bits, tests/test_filter.py).
NETWORK_MIN_COLUMNS = 512
_UNIT_ROUNDOFF = 2.0 ** -53
_SMALLEST_NORMAL = 2.0 ** -1022
_LARGEST_CERTIFIED = 2.0 ** 1000
_EMPTY = np.zeros(0, dtype=np.intp)
_EMPTY.flags.writeable = False  # shared by every call: no column to redo


@dataclass(frozen=True, slots=True)
class Plan:
    """How one call computes its sums.

    Attributes
    ----------
    width, cut
        Rows per column (d) and rows trimmed per side (``min(F, d)``, 0 for linear consensus).
    network
        Comparators of the sorted or certified path; None: the reference path for every column.
    certified
        Only the sign of each sum is needed: a selection network and the sign certificate.
    """

    width: int
    cut: int
    network: Network | None
    certified: bool


def plan_for(width: int, cut: int, *, sign_only: bool, columns: int) -> Plan:
    """The path for ``columns`` columns of ``width`` differences, ``cut`` trimmed per side.

    >>> plan = plan_for(11, 2, sign_only=True, columns=8192)
    >>> len(plan.network), plan.certified, plan_for(11, 2, sign_only=True, columns=8).network
    (25, True, None)
    """
    if width == 0 or width > MAX_WIDTH or columns < NETWORK_MIN_COLUMNS:
        return Plan(width, cut, None, False)
    full = sorting_network(width)
    if sign_only:
        select = selection_network(width, cut)
        if len(select) < len(full):
            return Plan(width, cut, select, True)
    return Plan(width, cut, full, False)


def column_sums(received: np.ndarray, own: np.ndarray, cut: int, *, sign_only: bool, total: np.ndarray,
                scratch: np.ndarray | None, dropped: np.ndarray | None) -> None:
    """The sums of the kept differences of every column of ``received`` (d, m) into ``total``, block by block.

    ``scratch`` is a (d, m) buffer or None; ``sign_only``: only the sign of
    each sum is used (FTRC), so the certified path may be taken.
    """
    width, m = received.shape
    block = max(1, min(m, BLOCK_COLUMNS))
    buffer = np.empty((width, block)) if scratch is None else scratch
    plan = plan_for(width, cut, sign_only=sign_only, columns=block) if block >= NETWORK_MIN_COLUMNS else None
    for lo in range(0, m, block):
        hi = min(m, lo + block)
        chunk, counters = received[:, lo:hi], None if dropped is None else dropped[lo:hi]
        diffs = buffer[:, :hi - lo] if scratch is None else buffer[:, lo:hi]
        if plan is None or plan.network is None:
            reference_sums(diffs, chunk, own[lo:hi], cut, total[lo:hi], counters)
            continue
        with np.errstate(over='ignore', invalid='ignore'):  # rule (a): the paths detect them
            np.subtract(chunk, own[lo:hi], out=diffs)
        block_sums(plan, diffs, partial(_columns, chunk), own[lo:hi], total[lo:hi], counters)


@dataclass(frozen=True, slots=True, eq=False)
class GatherTable:
    """A ``(d, m)`` index table into a vector of ``size`` values, checked once: received = values[indices].

    ``compact`` holds the same indices as int32 (None when ``size`` needs
    more), for the compiled path: the table is most of what a step reads.

    >>> GatherTable(np.array([[0, 2]]), 3).indices.flags.writeable, GatherTable(np.zeros((0, 4), int), 1).size
    (False, 1)
    """

    indices: np.ndarray
    size: int
    compact: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        indices = np.array(self.indices, dtype=np.intp, order='C')
        if indices.ndim != 2 or (indices.size and (indices.min() < 0 or indices.max() >= self.size)):
            low, high = (indices.min(), indices.max()) if indices.size else (None, None)
            raise ValueError(f'a gather table must be (d, m) indices in [0, {self.size}), got shape '
                             f'{indices.shape} and range {low}..{high}')
        indices.flags.writeable = False
        object.__setattr__(self, 'indices', indices)
        compact = indices.astype(np.int32) if self.size <= np.iinfo(np.int32).max else None
        if compact is not None:
            compact.flags.writeable = False
        object.__setattr__(self, 'compact', compact)


def gathered_sums(values: np.ndarray, table: GatherTable, own: np.ndarray, cut: int, *, sign_only: bool,
                  total: np.ndarray, dropped: np.ndarray | None) -> None:
    """:func:`column_sums` of ``values[table.indices]``, gathered block by block into a cache-sized buffer."""
    width, m = table.indices.shape
    if values.shape != (table.size,):
        raise ValueError(f'values must have shape ({table.size},) for this gather table, got {values.shape}')
    block = max(1, min(m, BLOCK_COLUMNS))
    buffer = np.empty((width, block))
    plan = plan_for(width, cut, sign_only=sign_only, columns=block) if block >= NETWORK_MIN_COLUMNS else None
    for lo in range(0, m, block):
        hi = min(m, lo + block)
        index, diffs = table.indices[:, lo:hi], buffer[:, :hi - lo]
        counters = None if dropped is None else dropped[lo:hi]
        if plan is None or plan.network is None:
            reference_sums(diffs, _gather(values, index, None), own[lo:hi], cut, total[lo:hi], counters)
            continue
        np.take(values, index, out=diffs, mode='clip')  # no index is clipped: the table is checked
        with np.errstate(over='ignore', invalid='ignore'):  # rule (a): the paths detect them
            np.subtract(diffs, own[lo:hi], out=diffs)
        block_sums(plan, diffs, partial(_gather, values, index), own[lo:hi], total[lo:hi], counters)


def _gather(values: np.ndarray, index: np.ndarray, columns: np.ndarray | None) -> np.ndarray:
    """The received values of a block's columns (all for None), from the value vector."""
    return np.take(values, index if columns is None else index[:, columns], mode='clip')


def _columns(block: np.ndarray, columns: np.ndarray | None) -> np.ndarray:
    """Columns of a block of received values (all for None)."""
    return block if columns is None else block[:, columns]


def block_sums(plan: Plan, diffs: np.ndarray, received: Callable[[np.ndarray | None], np.ndarray],
               own: np.ndarray, total: np.ndarray, dropped: np.ndarray | None) -> None:
    """The sums of one block into ``total``; ``diffs`` holds ``received(None) - own`` on entry (any contents).

    ``received(columns)`` gives the received values of those columns of the
    block (all for None); it is read again only for the columns the fast
    paths hand back to :func:`reference_sums`.
    """
    if plan.network is None:
        reference_sums(diffs, received(None), own, plan.cut, total, dropped)
        return
    redo = network_sums(plan, diffs, total)
    if redo.size:
        values = received(redo)
        exact = np.empty(redo.size)
        counted = np.zeros(redo.size, dtype=np.int64) if dropped is not None else None
        reference_sums(np.empty(values.shape), values, own[redo], plan.cut, exact, counted)
        total[redo] = exact
        if dropped is not None and counted is not None:
            dropped[redo] += counted


def network_sums(plan: Plan, diffs: np.ndarray, total: np.ndarray) -> np.ndarray:
    """The sorted or certified path on a block of differences (rows overwritten); the columns to redo.

    ``total`` receives the ascending sums (sorted path) or sums with the same
    sign (certified path) of the columns not returned.
    """
    width, cut = plan.width, plan.cut
    rows = apply_network(diffs, plan.network if plan.network is not None else ())
    with np.errstate(over='ignore', invalid='ignore'):
        if plan.certified and cut == 0:
            highest, lowest = diffs.max(axis=0), diffs.min(axis=0)
            inner_high, inner_low = highest, lowest
        else:
            highest, lowest = rows[width - 1], rows[0]
            inner_high, inner_low = rows[width - max(cut, 1)], rows[max(cut, 1) - 1]
        # False for NaN and infinities; on the certified path also the guard against overflow.
        ok = np.subtract(highest, lowest) <= (_LARGEST_CERTIFIED if plan.certified else DBL_MAX)
        bound = np.maximum(np.abs(inner_high), np.abs(inner_low)) if plan.certified else None
        for row in rows[width - cut:]:
            np.minimum(row, 0.0, out=row)
        for row in rows[:cut]:
            np.maximum(row, 0.0, out=row)
        np.copyto(total, rows[0])
        for row in rows[1:]:
            np.add(total, row, out=total)
        if bound is not None:
            np.multiply(bound, 4.0 * width * width * _UNIT_ROUNDOFF, out=bound)
            np.add(bound, _SMALLEST_NORMAL, out=bound)
            ok &= np.abs(total) > bound
    return _EMPTY if ok.all() else np.flatnonzero(~ok)


def apply_network(diffs: np.ndarray, network: Network) -> list[np.ndarray]:
    """The rows of ``diffs`` after the comparators, as row arrays (swapped by reference, one spare row).

    A comparator (i, j) puts the elementwise minimum in row i and the maximum
    in row j.  The returned rows may include the spare instead of a row of ``diffs``.
    """
    rows = list(diffs)
    spare = np.empty(diffs.shape[1])
    for i, j in network:
        low, high = rows[i], rows[j]
        np.minimum(low, high, out=spare)
        np.maximum(low, high, out=high)
        rows[i], spare = spare, low
    return rows


def reference_sums(diffs: np.ndarray, received: np.ndarray, own: np.ndarray, cut: int, total: np.ndarray,
                   dropped: np.ndarray | None) -> None:
    """Rules (a)-(c) on a block: ``total`` = the ascending sums of the kept differences (``diffs``: scratch).

    Sorted, the top ``cut`` rows that are positive are exactly what step 2
    removes, the bottom ones that are negative what step 3 removes; a
    removed or dropped value becomes 0, which adds nothing.
    """
    width = diffs.shape[0]
    if width == 0:
        total.fill(0.0)
        return
    with np.errstate(over='ignore', invalid='ignore'):  # overflow and NaN are what (a) handles
        np.subtract(received, own, out=diffs)
        finite = np.isfinite(diffs)
        if not finite.all():
            _drop_and_clamp(diffs, finite, received, own, dropped)
        diffs.sort(axis=0)
        np.minimum(diffs[width - cut:], 0.0, out=diffs[width - cut:])
        np.maximum(diffs[:cut], 0.0, out=diffs[:cut])
        # accumulate is sequential by definition (every partial sum, in order), unlike np.sum.
        np.add.accumulate(diffs, axis=0, out=diffs)
    np.copyto(total, diffs[width - 1])


def _drop_and_clamp(diffs: np.ndarray, finite: np.ndarray, received: np.ndarray, own: np.ndarray,
                    dropped: np.ndarray | None) -> None:
    """Rules (a) and (c) on the differences, where some are not finite."""
    bad_received = ~np.isfinite(received)
    overflowed = ~finite & ~bad_received
    if overflowed.any():
        np.copysign(DBL_MAX, diffs, out=diffs, where=overflowed)
    diffs[bad_received] = 0.0
    bad_own = ~np.isfinite(own)
    if bad_own.any():
        diffs[:, bad_own] = 0.0
    if dropped is not None:
        dropped += bad_received.sum(axis=0)


__all__ = ['BLOCK_COLUMNS', 'DBL_MAX', 'NETWORK_MIN_COLUMNS', 'GatherTable', 'Plan', 'apply_network',
           'block_sums', 'column_sums', 'gathered_sums', 'network_sums', 'plan_for', 'reference_sums']
