"""The live observer: V, M, m of the normal agents as the run goes, and its verdict at the end.

Pure (no ROS import): the monitor node feeds it the newest state of each
normal agent with the time it was heard (:meth:`Observer.hear`) and asks for
a sample at its own rate (:meth:`Observer.sample`).  A sample is taken over
the *fresh* states only (the one staleness rule,
:func:`ftrc_core.bank.fresh_inputs`): liveness comes from data, not from the
ROS graph, which keeps a dead node for many seconds.

At each sample it keeps ``M(t)``, ``m(t)``, ``V(t) = M(t) - m(t)`` (eq. (7)
of Usevitch & Panagou, ACC 2020), the invariance excursion of Definition
6 (i) against the scenario's ``m(0)``, ``M(0)``
(:func:`ftrc_core.analysis.invariance_excursion`, the one definition) and the
time since which ``V <= epsilon`` (the consensus time as it happens).  At the
end :meth:`Observer.verdict` judges the samples in three states with
:func:`ftrc_core.analysis.verdict_from_extremes`.

Examples
--------
>>> observer = Observer(normal_ids=(1, 2), m0=0.0, M0=4.0, alpha=1.0, epsilon=0.5, tolerance=0.1,
...                     dt_s=0.1, duration_s=1.0, stale_after_ns=10**9)
>>> observer.start(0)
True
>>> observer.hear(0, 0.0, 0); observer.hear(1, 4.0, 0)
>>> observer.sample(0)
Sample(t_s=0.0, high=4.0, low=0.0, v=4.0, known=2, excursion=0.0)
>>> observer.hear(1, 0.25, 900_000_000); observer.sample(900_000_000).v, observer.consensus_since_s
(0.25, 0.9)
>>> observer.verdict().consensus.state.value
'held'

An agent host also publishes all its agents' states in one array per tick
(:func:`ftrc_core.topics.host_states_topic`); the monitor unpacks it
(:func:`unpack_states`) and hears each agent's state from it
(:meth:`Observer.hear_many`), with the array's reception time for all of
them, as if each had come on its own ``/state``:

>>> ids, states = unpack_states(pack_states([1, 2], np.array([0.5, 3.0])))
>>> ids.tolist(), states.tolist()
([1, 2], [0.5, 3.0])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .analysis import Verdict, invariance_excursion, verdict_from_extremes
from .bank import NEVER_NS, fresh_inputs

if TYPE_CHECKING:
    from .views import MonitorView

#: What the verdict says ``t = 0`` is when the observer was started from ``/ftrc/start``.
START_SOURCE = '/ftrc/start'


@dataclass(frozen=True, slots=True)
class Sample:
    """One sample: time since the start [s], ``M``, ``m``, ``V`` over the fresh normal states
    [state units], how many were fresh, and how far outside ``[m(0), M(0)]`` they were."""

    t_s: float
    high: float
    low: float
    v: float
    known: int
    excursion: float


class Observer:
    """V, M, m of the normal agents at each sample, Definition 6 watched live, the verdict at the end.

    Parameters
    ----------
    normal_ids
        The normal agents (column k of :meth:`hear` is ``normal_ids[k]``).
    m0, M0
        The scenario's ``m(0)``, ``M(0)`` over the normal agents [state units].
    alpha, epsilon, tolerance
        Gain [state units / s], consensus band and the overshoot allowed
        for (i), ``alpha dt`` [state units].
    dt_s, duration_s
        Control step (the slack on the bound) and the experiment's length [s].
    stale_after_ns
        A state not heard for this long is left out of a sample [ns].
    capacity
        Samples the record holds before it must grow: the monitor passes the run's
        ``duration_s x sample rate`` (:meth:`from_view`), so that its memory is
        taken at the start and does not grow while the run goes on (a record
        that fills up doubles).
    """

    def __init__(self, *, normal_ids: Sequence[int], m0: float, M0: float, alpha: float, epsilon: float,
                 tolerance: float, dt_s: float, duration_s: float, stale_after_ns: int,
                 capacity: int = 1024) -> None:
        self.normal_ids = tuple(normal_ids)
        self.m0, self.M0 = float(m0), float(M0)
        self.alpha, self.epsilon, self.tolerance = float(alpha), float(epsilon), float(tolerance)
        self.dt_s, self.duration_s = float(dt_s), float(duration_s)
        self.stale_after_ns = int(stale_after_ns)
        self._values = np.full(len(self.normal_ids), np.nan)
        self._heard = np.full(len(self.normal_ids), NEVER_NS, dtype=np.int64)
        self._fresh = np.empty(len(self.normal_ids))
        # The record behind the verdict, 28 bytes a sample (a 30-minute run at 50 Hz: 2.5 MB), written
        # in full now (np.full touches every page) so that a long run allocates nothing as it goes.
        self._record = _Record(max(int(capacity), 16))
        self.start_ns: int | None = None
        self.largest_excursion = 0.0
        self.consensus_since_s: float | None = None
        self.latest: Sample | None = None

    @classmethod
    def from_view(cls, view: MonitorView, *, stale_after_s: float) -> Observer:
        """The observer of the monitor ``view`` (:func:`ftrc_core.views.monitor_view`)."""
        return cls(normal_ids=view.normal_ids, m0=view.m0, M0=view.M0, alpha=view.alpha, epsilon=view.epsilon,
                   tolerance=view.tolerance, dt_s=view.dt_s, duration_s=view.duration_s,
                   stale_after_ns=round(stale_after_s * 1e9),
                   capacity=math.ceil(view.duration_s * view.sample_rate_hz) + 16)

    @property
    def states(self) -> np.ndarray:
        """The newest state heard of each normal agent (NaN: never heard), a copy."""
        return self._values.copy()

    @property
    def samples(self) -> int:
        """Samples taken so far."""
        return self._record.size

    def start(self, start_ns: int) -> bool:
        """Time 0 of the experiment [ns since the epoch]; False when it is the one already known."""
        if start_ns == self.start_ns:
            return False
        self.start_ns = start_ns
        return True

    def hear(self, column: int, value: float, heard_ns: int) -> None:
        """The newest state of normal agent ``normal_ids[column]``, heard at ``heard_ns`` [ns]."""
        self._values[column] = value
        self._heard[column] = heard_ns

    def hear_many(self, columns: np.ndarray, values: np.ndarray, heard_ns: int) -> None:
        """:meth:`hear` for each ``(columns[k], values[k])``, all heard at ``heard_ns`` [ns]."""
        self._values[columns] = values
        self._heard[columns] = heard_ns

    def silent(self, now_ns: int) -> tuple[int, ...]:
        """The normal agents never heard or not heard within the staleness limit at ``now_ns``."""
        stale = fresh_inputs(self._values, self._heard, now_ns, self.stale_after_ns, self._fresh)
        if stale is None:
            return ()
        return tuple(agent for agent, quiet in zip(self.normal_ids, stale.tolist(), strict=True) if quiet)

    def ended(self, now_ns: int) -> bool:
        """The experiment is over at ``now_ns`` (start + ``duration_s`` passed)."""
        return self.start_ns is not None and now_ns - self.start_ns > round(self.duration_s * 1e9)

    def sample(self, now_ns: int) -> Sample | None:
        """A sample at ``now_ns`` over the fresh states; None outside the experiment or with none fresh."""
        if self.start_ns is None or now_ns < self.start_ns or self.ended(now_ns):
            return None
        fresh_inputs(self._values, self._heard, now_ns, self.stale_after_ns, self._fresh)
        known = self._fresh[np.isfinite(self._fresh)]
        if not known.size:
            return None
        high, low = float(known.max()), float(known.min())
        t = (now_ns - self.start_ns) / 1e9
        excursion = float(invariance_excursion(np.array([high]), np.array([low]), self.m0, self.M0)[0])
        self.largest_excursion = max(self.largest_excursion, excursion)
        v = high - low
        if v > self.epsilon:
            self.consensus_since_s = None
        elif self.consensus_since_s is None:
            self.consensus_since_s = t
        self._record.append(t, high, low, int(known.size))
        self.latest = Sample(t_s=t, high=high, low=low, v=v, known=int(known.size), excursion=excursion)
        return self.latest

    def verdict(self, *, record_end_s: float | None = None) -> Verdict:
        """The three-state verdict on the samples so far (Definition 6, Theorem 5).

        ``record_end_s`` is where the observation ends [s since the start]
        (default: the last sample); a record that ends before the scenario's
        end is judged only over what it holds.  Without a start every
        condition is not judged.
        """
        times, highs, lows, known = self._record.columns()
        return verdict_from_extremes(
            times, highs, lows, alpha=self.alpha,
            epsilon=self.epsilon, tolerance=self.tolerance, tolerance_s=self.dt_s, m0=self.m0, M0=self.M0,
            end_s=self.duration_s, record_end_s=record_end_s,
            start_source=START_SOURCE if self.start_ns is not None else None,
            known=known, expected_agents=len(self.normal_ids))


def pack_states(ids: Sequence[int], states: np.ndarray) -> np.ndarray:
    """The data of a host's ``/states``: 2 x m row-major, the agent ids then their states, flat.

    Ids are small integers, exact as float64 (below 2**53).
    """
    packed = np.empty(2 * len(ids))
    packed[:len(ids)] = ids
    packed[len(ids):] = states
    return packed


def unpack_states(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The agent ids (int64) and states of a host's ``/states`` data (:func:`pack_states`).

    Raises
    ------
    ValueError
        ``data`` is not two rows of equal length, or a row 0 entry is not a
        positive whole number (an id).
    """
    flat = np.asarray(data, dtype=np.float64).ravel()
    if flat.size % 2:
        raise ValueError(f'a /states array of {flat.size} values: not 2 rows (ids, states) of equal length')
    half = flat.size // 2
    ids = flat[:half]
    if not (np.isfinite(ids).all() and (ids >= 1).all() and (ids == np.floor(ids)).all()):
        raise ValueError(f'a /states array whose row 0 is not agent ids: {ids[:5].tolist()}...')
    return ids.astype(np.int64), flat[half:]


class _Record:
    """Samples (t [s], M, m, how many known) in preallocated columns; doubles when full."""

    def __init__(self, capacity: int) -> None:
        self.size = 0
        self._columns = np.full((3, capacity), np.nan)
        self._known = np.full(capacity, -1, dtype=np.int64)

    def append(self, t_s: float, high: float, low: float, known: int) -> None:
        if self.size == self._known.size:
            self._columns = np.concatenate([self._columns, np.full_like(self._columns, np.nan)], axis=1)
            self._known = np.concatenate([self._known, np.full_like(self._known, -1)])
        self._columns[:, self.size] = (t_s, high, low)
        self._known[self.size] = known
        self.size += 1

    def columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the times, highs, lows and known counts so far."""
        times, highs, lows = self._columns[:, :self.size].copy()
        return times, highs, lows, self._known[:self.size].copy()


__all__ = ['START_SOURCE', 'Observer', 'Sample', 'pack_states', 'unpack_states']
