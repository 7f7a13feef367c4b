"""The agent bank: m >= 1 normal agents stepping together, the one agent step of every path.

An agent node is a bank of 1, an agent host a bank of m, the simulator a bank
of all normal agents.  The bank owns the staleness rule (:func:`fresh_inputs`),
the catch-up rule (through the :class:`~ftrc_core.timing.StepClock` it is
started with), the Euler step (:func:`euler_step`), what goes on the wire
(:meth:`ControlLaw.wire`), the counters and a typed status per agent; the
inputs come from :func:`ftrc_core.protocol.control_inputs`.

Inputs are read through a table of shape ``(d, m)``: entry ``[j, i]`` is
where agent i's j-th in-edge value comes from, an index into the input
vector ``[remote inputs (r) | the bank's own wire values (m) | NaN]``.  A
remote input is one the caller hears (a subscription, an adversary's
claim); an in-bank edge reads the sender's wire value at this tick, from
memory; index ``r + m`` pads short columns.

Examples
--------
Agents 1 and 2 in one bank; agent 1 also hears agent 3 from outside.

>>> from ftrc_core.gfunctions import make_g
>>> from ftrc_core.timing import StepClock
>>> law = ControlLaw(Protocol.FTRC, f=0, alpha=1.0, g=make_g('identity'))
>>> table, remote = input_table([['g3', 'g2'], ['g1']], local={'g1': 0, 'g2': 1})
>>> table.tolist(), remote
([[0, 1], [2, 3]], ('g3',))
>>> bank = AgentBank((1, 2), [0.0, 1.0], law, dt_s=0.1, table=table, remote_inputs=1,
...                  stale_after_ns=500_000_000)
>>> bank.start(StepClock(dt_ns=100_000_000, total_steps=2, anchor_ns=0), start_ns=0)
>>> bank.hear(0, 5.0, heard_ns=0)
>>> bank.tick(0), bank.u            # step 0: inputs from x(0), nothing integrated yet
(array([0., 1.]), array([ 1., -1.]))
>>> bank.tick(100_000_000)          # step 1: x += u dt, new inputs
array([0.1, 0.9])
>>> bank.tick(200_000_000), bank.finished
(array([0.2, 0.8]), True)
>>> bank.status(200_000_000)[0].updates, bank.status(200_000_000)[1].x
(2, 0.8)
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Hashable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Self

import numpy as np

from .compiled import choose, kernel_name, wire_polynomial
from .gfunctions import GFunction
from .protocol import GatherTable, Protocol, control_inputs_gathered
from .timing import StepClock

if TYPE_CHECKING:
    from .scenario import Scenario

#: ``heard_ns`` of a remote input never heard: stale under any ``stale_after_ns``.
NEVER_NS = int(np.iinfo(np.int64).min)


@dataclass(frozen=True, slots=True)
class ControlLaw:
    """The update law every agent of a bank applies: eq. (3), ARC-P or linear consensus."""

    protocol: Protocol
    f: int
    alpha: float
    g: GFunction
    deadband: float = 0.0  #: the kernel's dead zone, rule (f) of :mod:`ftrc_core.protocol` [units of g]

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ControlLaw:
        """The law of ``scenario`` (protocol, F, alpha [state units / s], g, deadband [units of g])."""
        return cls(scenario.protocol, scenario.f, scenario.alpha, scenario.g, scenario.deadband)

    def wire(self, x: np.ndarray | float) -> np.ndarray:
        """What an agent at state ``x`` sends: ``g(x)`` for FTRC, else ``x`` itself (a new array)."""
        return self.g(x) if self.protocol is Protocol.FTRC else np.array(x, dtype=np.float64)


def fresh_inputs(values: np.ndarray, heard_ns: np.ndarray, now_ns: int, stale_after_ns: int | None,
                 out: np.ndarray) -> np.ndarray | None:
    """The staleness rule: ``out`` = ``values``, NaN where not heard within ``stale_after_ns`` of ``now_ns``.

    An input is stale iff ``now_ns - heard_ns > stale_after_ns`` [ns] or it
    was never heard (``heard_ns == NEVER_NS``).  ``stale_after_ns`` None: no
    input is ever stale (the simulator writes every remote input at every
    step), and no mask is computed.

    Returns
    -------
    numpy.ndarray or None
        The boolean stale mask, None when nothing is stale.

    >>> out = np.empty(3)
    >>> fresh_inputs(np.array([1.0, 2.0, 3.0]), np.array([0, 90, NEVER_NS]), 100, 50, out).tolist(), out
    ([True, False, True], array([nan,  2., nan]))
    """
    np.copyto(out, values)
    if stale_after_ns is None:
        return None
    stale = heard_ns < now_ns - stale_after_ns
    if not stale.any():
        return None
    out[stale] = np.nan
    return stale


def euler_step(x: np.ndarray, u: np.ndarray, dt_s: float, steps: int,
               scratch: np.ndarray | None = None) -> None:
    """The forward Euler step ``x += u dt steps`` in place, ``u`` held over ``steps`` periods of ``dt_s`` [s].

    >>> x = np.array([1.0, 2.0]); euler_step(x, np.array([10.0, -10.0]), 0.01, 2); x
    array([1.2, 1.8])
    """
    delta = np.multiply(u, dt_s * steps, out=scratch)
    np.add(x, delta, out=x)


def input_table[K: Hashable](in_edges: Sequence[Sequence[K]],
                             local: Mapping[K, int]) -> tuple[np.ndarray, tuple[K, ...]]:
    """A bank's input table from each agent's in-edge keys (topics, sender ids, ...).

    A key in ``local`` (key -> bank index) is an in-bank edge; any other key
    is a remote input, numbered in order of first appearance.

    Returns
    -------
    tuple
        ``(table, remote_keys)``: the ``(d, m)`` table (see the module) and
        the remote inputs' keys in slot order.
    """
    m = len(in_edges)
    for key, index in local.items():
        if not 0 <= index < m:
            raise ValueError(f'local input {key!r} -> bank index {index}, outside [0, {m})')
    remote: dict[K, int] = {}
    for key in itertools.chain.from_iterable(in_edges):
        if key not in local:
            remote.setdefault(key, len(remote))
    r = len(remote)
    table = np.full((max((len(e) for e in in_edges), default=0), m), r + m, dtype=np.intp)
    for column, edges in enumerate(in_edges):
        for row, key in enumerate(edges):
            table[row, column] = r + local[key] if key in local else remote[key]
    return table, tuple(remote)


@dataclass(frozen=True, slots=True)
class AgentStatus:
    """One agent's status, as the agent node and the agent host publish it.

    Attributes
    ----------
    agent, x
        1-based id; the state.
    ready, missing_inputs
        Every remote input heard at least once; the remote slots never heard (a node names them).
    started, finished
        Now at or after the start; all steps taken.
    updates, elapsed_s, achieved_rate_hz
        Inputs computed (one per tick in the experiment); time since the start, at most the
        experiment's length [s]; their ratio [Hz] (0 before the start).
    late_ticks, late_tick_fraction
        Periods missed (:attr:`StepClock.missed_periods`) and their share of the periods elapsed.
    dropped_non_finite
        Fresh in-edge values that were NaN or +-inf (stale and padding slots not counted).
    stale_values
        In-edge values not used because stale (never heard counts as stale).
    """

    agent: int
    ready: bool
    missing_inputs: tuple[int, ...]
    started: bool
    finished: bool
    x: float
    updates: int
    elapsed_s: float
    achieved_rate_hz: float
    late_ticks: int
    late_tick_fraction: float
    dropped_non_finite: int
    stale_values: int

    def fields(self, input_names: Sequence[str]) -> dict[str, object]:
        """The status message's fields (``missing`` as the names of the missing remote inputs).

        The node adds ``role``, ``run``, ``host``, ``hop_latency_ms``, ``loop``,
        ``read_mode`` and, once finished, the histograms.
        """
        return {'agent': self.agent, 'ready': self.ready,
                'missing': [input_names[s] for s in self.missing_inputs], 'started': self.started,
                'finished': self.finished, 'x': self.x, 'updates': self.updates, 'elapsed_s': self.elapsed_s,
                'achieved_rate_hz': self.achieved_rate_hz, 'late_tick_fraction': self.late_tick_fraction,
                'dropped_non_finite': self.dropped_non_finite, 'stale_values': self.stale_values}


class AgentBank:
    """m >= 1 agents with one clock: ``tick`` = integrate the steps due, then compute the new inputs.

    Parameters
    ----------
    agent_ids
        1-based ids, in bank order.
    initial_states
        ``x_i(0)``, shape ``(m,)``.
    law
        The update law.
    dt_s
        Control period [s]; the clock given to :meth:`start` must have
        ``dt_ns == round(dt_s * 1e9)``.
    table
        ``(d, m)`` input table (module docstring, :func:`input_table`).
    remote_inputs
        ``r``, how many remote inputs the caller hears.
    stale_after_ns
        A remote input not heard for this long is stale [ns]; None: never.
    workers
        Threads computing disjoint chunks of agents; the result does not depend on it.
    """

    def __init__(self, agent_ids: Sequence[int], initial_states: Sequence[float] | np.ndarray,
                 law: ControlLaw, *, dt_s: float, table: np.ndarray, remote_inputs: int,
                 stale_after_ns: int | None, workers: int = 1) -> None:
        m = len(agent_ids)
        self.ids = tuple(map(int, agent_ids))
        self.law = law
        self.dt_s = float(dt_s)
        self.stale_after_ns = stale_after_ns
        self._x = np.array(initial_states, dtype=np.float64).reshape(-1)
        self._check(m, table, remote_inputs)
        self._r = r = remote_inputs
        self._table = np.asarray(table, dtype=np.intp)
        self._u, self._delta = np.zeros(m), np.empty(m)
        self._inputs = np.full(r + m + 1, np.nan)
        self._wire = self._inputs[r:r + m]
        np.copyto(self._wire, law.wire(self._x))
        self._remote, self._heard = np.full(r, np.nan), np.full(r, NEVER_NS, dtype=np.int64)
        self._stale_flags = np.zeros(r + m + 1, dtype=bool)
        self._padding = (self._table == r + m).sum(axis=0).astype(np.int64)
        self._non_finite, self._stale = np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)
        self.updates = 0
        self.clock: StepClock | None = None
        self.start_ns: int | None = None
        # Agents lo:hi of each thread, with their own contiguous, checked gather table (views are slower).
        bounds = np.linspace(0, m, max(1, min(workers, m)) + 1).astype(int)
        self._chunks = [(int(lo), int(hi), GatherTable(self._table[:, lo:hi], remote_inputs + m + 1))
                        for lo, hi in itertools.pairwise(bounds) if hi > lo]
        self._kernel = choose(m, self._table.shape[0])
        self._horner = wire_polynomial(law.protocol is Protocol.FTRC, law.g) if self._kernel else None
        self._pool = ThreadPoolExecutor(len(self._chunks) - 1) if len(self._chunks) > 1 else None

    def _check(self, m: int, table: np.ndarray, remote_inputs: int) -> None:
        if m < 1 or self._x.shape != (m,):
            raise ValueError(f'a bank needs m >= 1 agents and one initial state each: {m} ids, '
                             f'initial_states of shape {self._x.shape}')
        if (remote_inputs < 0 or table.ndim != 2 or table.shape[1] != m
                or not np.issubdtype(table.dtype, np.integer)):
            raise ValueError(f'table must be an integer array of shape (d, {m}) and remote_inputs >= 0, got '
                             f'{table.dtype} {table.shape} and remote_inputs={remote_inputs}')
        if table.size and (table.min() < 0 or table.max() > remote_inputs + m):
            raise ValueError(f'table entries must lie in [0, {remote_inputs + m}] (r + m is the NaN slot), '
                             f'got {table.min()}..{table.max()}')

    @property
    def x(self) -> np.ndarray:
        """The states ``x_i``, shape ``(m,)`` (read-only view)."""
        return _read_only(self._x)

    @property
    def u(self) -> np.ndarray:
        """The inputs held since the last update [state units / s] (read-only view)."""
        return _read_only(self._u)

    @property
    def wire(self) -> np.ndarray:
        """What each agent sends now, :meth:`ControlLaw.wire` of ``x`` (read-only view)."""
        return _read_only(self._wire)

    @property
    def kernel(self) -> str:
        """``'compiled'`` or ``'numpy'``: the input kernel's path (:func:`ftrc_core.compiled.choose`)."""
        return kernel_name(self._kernel)

    @property
    def finished(self) -> bool:
        """All steps taken (never before :meth:`start`)."""
        return self.clock is not None and self.clock.finished

    @property
    def ready(self) -> bool:
        """Every remote input heard at least once."""
        return bool((self._heard != NEVER_NS).all())

    def hear(self, slot: int | np.ndarray, value: float | np.ndarray, heard_ns: int | np.ndarray) -> None:
        """The newest sample of remote input(s) ``slot``, heard at ``heard_ns`` [ns]."""
        self._remote[slot] = value
        self._heard[slot] = heard_ns

    def start(self, clock: StepClock, *, start_ns: int) -> None:
        """Step on ``clock`` (the run's, anchored at the start plus this node's phase) from ``start_ns``."""
        if clock.dt_ns != round(self.dt_s * 1e9):
            raise ValueError(f'clock dt_ns={clock.dt_ns} does not match the bank dt_s={self.dt_s}')
        self.clock = clock
        self.start_ns = start_ns

    def advance(self, now_ns: int) -> int:
        """Integrate the steps due at ``now_ns`` (the catch-up rule); return how many."""
        clock = self.clock
        if clock is None or clock.finished:
            return 0
        steps = clock.advance(now_ns)
        if steps:  # elementwise, so each thread integrates its own chunk
            self._each_chunk(lambda lo, hi, _: self._integrate(lo, hi, steps))
        return steps

    def _integrate(self, lo: int, hi: int, steps: int) -> None:
        x, u, wire = self._x[lo:hi], self._u[lo:hi], self._wire[lo:hi]
        if self._kernel is not None and self._horner is not None:
            self._kernel.integrate(x, u, self.dt_s * steps, self._horner, wire)  # the same operations
        else:
            euler_step(x, u, self.dt_s, steps, self._delta[lo:hi])
            np.copyto(wire, self.law.wire(x))

    def update(self, now_ns: int) -> np.ndarray:
        """New inputs from the fresh remote inputs and this tick's wire values (in the experiment only)."""
        clock = self.clock
        if clock is None or clock.finished or not clock.begun(now_ns):
            return self.wire
        stale = fresh_inputs(self._remote, self._heard, now_ns, self.stale_after_ns, self._inputs[:self._r])
        if stale is not None:
            self._stale_flags[:self._r] = stale
            self._stale += self._stale_flags[self._table].sum(axis=0)
        self._each_chunk(self._compute)
        self.updates += 1
        return self.wire

    def _each_chunk(self, work: Callable[[int, int, GatherTable], None]) -> None:
        """``work(lo, hi, table)`` on every chunk: the first in this thread, the others in the pool."""
        futures = [self._pool.submit(work, *chunk) for chunk in self._chunks[1:]] if self._pool else []
        work(*self._chunks[0])
        for future in futures:
            future.result()

    def tick(self, now_ns: int) -> np.ndarray:
        """:meth:`advance` then :meth:`update`; returns what goes on the wire now."""
        self.advance(now_ns)
        return self.update(now_ns)

    def _compute(self, lo: int, hi: int, table: GatherTable) -> None:
        control_inputs_gathered(self.law.protocol, self._wire[lo:hi], self._inputs, table, self.law.f,
                                self.law.alpha, out=self._u[lo:hi], dropped=self._non_finite[lo:hi],
                                deadband=self.law.deadband, compiled=self._kernel)

    def status(self, now_ns: int) -> tuple[AgentStatus, ...]:
        """Every agent's :class:`AgentStatus` at ``now_ns``."""
        clock, start = self.clock, self.start_ns
        elapsed_s = 0.0
        if clock is not None and start is not None and now_ns > start:
            elapsed_s = min(now_ns - start, clock.total_steps * clock.dt_ns) / 1e9
        never = self._heard == NEVER_NS
        dropped = self._non_finite - self._padding * self.updates - self._stale
        statuses = []
        for index, agent in enumerate(self.ids):
            column = self._table[:, index]
            missing = tuple(int(s) for s in column if s < self._r and never[s])
            statuses.append(AgentStatus(
                agent=agent, ready=not missing, missing_inputs=missing, x=float(self._x[index]),
                started=start is not None and now_ns >= start, finished=self.finished,
                updates=self.updates, elapsed_s=elapsed_s,
                achieved_rate_hz=self.updates / elapsed_s if elapsed_s > 0 else 0.0,
                late_ticks=clock.missed_periods if clock is not None else 0,
                late_tick_fraction=clock.late_fraction if clock is not None else 0.0,
                dropped_non_finite=int(dropped[index]), stale_values=int(self._stale[index])))
        return tuple(statuses)

    def close(self) -> None:
        """Stop the worker threads (a bank of one chunk has none)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


__all__ = ['NEVER_NS', 'AgentBank', 'AgentStatus', 'ControlLaw', 'euler_step', 'fresh_inputs', 'input_table']
