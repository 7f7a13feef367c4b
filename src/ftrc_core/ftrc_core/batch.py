"""The batch simulator: many scenarios on one graph in one :class:`~ftrc_core.bank.AgentBank`.

The attack search and the sweeps run thousands of scenarios that differ only
in their seeds, attacks or initial states.  :func:`simulate_batch` stacks B
copies of the normal agents into one bank whose input table is
block-diagonal: copy b's columns read only copy b's wire values and copy
b's adversary claims.  Every column is computed by the same operations as in
a single run (numeric contract (b) of :mod:`ftrc_core.protocol`: the input
is a function of the column's values alone, not of how many columns are
computed together), and the adversaries' signals are the ones
:func:`ftrc_core.simulator.simulate` builds, seeded the same way, so each
scenario's trajectory is bit for bit its single run's.

The scenarios must share what the bank shares: the graph, n, dt, the
protocol, F, alpha and g (:func:`batch_key`).  Seeds, initial states,
adversaries (which agents, what they send), epsilon and the duration may
differ.

Examples
--------
>>> from ftrc_core.scenario import parse_scenario
>>> raw = {'version': 1, 'n': 4, 'graph': {'type': 'complete'}, 'f': 0, 'alpha': 1.0,
...        'g': 'identity', 'rate_hz': 100, 'duration_s': 2.0, 'initial_states': [0.0, 0.2, 0.6, 1.0]}
>>> one, two = parse_scenario(raw), parse_scenario({**raw, 'initial_states': [0.0, 0.1, 0.2, 0.3]})
>>> [r.verdict.consensus_reached for r in simulate_batch([one, two])]
[True, True]
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .attacks import ATTACK_MODELS, WorldView
from .bank import AgentBank, ControlLaw
from .errors import FtrcError
from .protocol import Protocol
from .scenario import Scenario
from .signals import Signal, compile_signal
from .simulator import SimulationResult, default_workers, in_neighbour_index, simulation_verdict
from .timing import StepClock


class BatchError(FtrcError):
    """Scenarios that cannot share one bank (a different graph, n, dt, protocol, F, alpha, g or deadband)."""


def batch_key(scenario: Scenario) -> tuple[object, ...]:
    """What scenarios must share to run in one batch: graph, n, dt [s], protocol, F, alpha, g, deadband.

    Group scenarios by this key (a sweep over ``n`` or ``graph.k`` needs one
    batch per value).
    """
    g_spec = scenario.g.spec()
    return (scenario.graph, scenario.n, scenario.dt_s, scenario.protocol, scenario.f, scenario.alpha,
            g_spec if isinstance(g_spec, str) else repr(sorted(g_spec.items())), scenario.deadband)


_KEY_NAMES = ('graph', 'n', 'dt_s', 'protocol', 'f', 'alpha', 'g', 'deadband')


def check_batchable(scenarios: Sequence[Scenario]) -> None:
    """Refuse scenarios that do not share :func:`batch_key`, naming the first difference.

    Raises
    ------
    BatchError
        Naming the scenario (index and source) and the key that differs.
    """
    if not scenarios:
        return
    first = batch_key(scenarios[0])
    for index, scenario in enumerate(scenarios[1:], start=1):
        key = batch_key(scenario)
        for name, mine, theirs in zip(_KEY_NAMES, key, first, strict=True):
            if mine != theirs:
                shown = (f'{mine!r} != {theirs!r}' if name != 'graph'
                         else 'the in-neighbour lists differ')
                raise BatchError(f'scenario {index} ({scenario.source}) cannot share a batch with scenario 0 '
                                 f'({scenarios[0].source}): {name} differs ({shown}); group by batch_key()')


@dataclass(frozen=True, slots=True)
class _Remote:
    """One stream of an adversary: a malicious broadcast or its own state (``recipient`` None), or one
    Byzantine edge; ``omniscient`` when the signal reads a :class:`~ftrc_core.attacks.WorldView`."""

    sender: int
    recipient: int | None
    signal: Signal
    omniscient: bool

    @classmethod
    def of(cls, sender: int, recipient: int | None, spec: Mapping[str, object],
           seed: Sequence[int]) -> _Remote:
        signal = compile_signal(spec, seed)
        return cls(sender, recipient, signal, signal.needs_world)

    def value(self, step: int, t: float, heard: Mapping[int, np.ndarray], world: WorldView | None) -> float:
        """The claimed state (NaN: silent): omniscient models see ``world``, the others what the
        sender hears."""
        if self.omniscient:
            assert world is not None
            claimed = self.signal.value_seen(world.to(self.recipient, sender=self.sender))
        else:
            claimed = self.signal.value(step, t, heard.get(self.sender))
        return math.nan if claimed is None else claimed


#: Open-loop models whose value is a function of the spec, the sample and what the sender hears alone
#: (no seed): one evaluation serves every edge of a sender that carries the same spec.
_SHARED_MODELS = frozenset({'constant', 'ramp', 'sine', 'square', 'pathological', 'extreme', 'trace'})


@dataclass(frozen=True, slots=True)
class _Group:
    """Streams of one sender whose claims one evaluation gives: a single stream, the edges of one
    deterministic spec (one value for all), or a Byzantine omniscient fan (``recipients``: one
    :meth:`~ftrc_core.signals.Signal.values_seen` pass, the same numbers as one call per edge)."""

    stream: _Remote
    slots: np.ndarray
    recipients: tuple[int, ...] | None
    slot: int

    def write(self, claims: np.ndarray, step: int, t: float, heard: Mapping[int, np.ndarray],
              world: WorldView | None) -> None:
        """Write this group's claims at ``step`` into the bank's claim vector."""
        if self.recipients is None:
            value = self.stream.value(step, t, heard, world)
            if self.slot >= 0:
                claims[self.slot] = value
            else:
                claims[self.slots] = value
            return
        assert world is not None
        claimed = self.stream.signal.values_seen(world.to(None, sender=self.stream.sender), self.recipients)
        claims[self.slots] = [math.nan if c is None else c for c in claimed]


def _groups(remote: Sequence[_Remote], offset: int) -> list[_Group]:
    """The remote streams grouped by (sender, spec) where one evaluation serves several slots; the
    slots are the bank's (``offset`` + the element's)."""
    grouped: dict[tuple[object, ...], list[int]] = {}
    for slot, stream in enumerate(remote):
        fan = stream.omniscient and stream.recipient is not None and stream.signal.model in ATTACK_MODELS
        shared = not stream.omniscient and stream.signal.model in _SHARED_MODELS
        key: tuple[object, ...] = ((fan, stream.sender, id(stream.signal.spec)) if fan or shared else (slot,))
        grouped.setdefault(key, []).append(slot)
    return [_Group(remote[slots[0]], offset + np.array(slots, dtype=np.intp),
                   tuple(int(remote[s].recipient or 0) for s in slots) if key[0] is True else None,
                   offset + slots[0] if len(slots) == 1 else -1)
            for key, slots in grouped.items()]


@dataclass(slots=True)
class _Element:
    """One scenario's place in the batch: its bank columns, remote slots, signals and records."""

    scenario: Scenario
    steps: int
    normal: np.ndarray
    columns: slice
    slots: slice
    groups: list[_Group]
    own: list[_Remote]
    adversary_in: dict[int, np.ndarray]
    uses_heard: bool
    omniscient: bool
    x: np.ndarray
    history: np.ndarray | None


def _signals(scenario: Scenario, raw: np.ndarray) -> tuple[list[_Remote], np.ndarray]:
    """The remote inputs of one scenario and each table entry's slot (-1: an in-bank edge).

    Seeds as :func:`ftrc_core.simulator.simulate` (and the live adversary node): a
    malicious stream ``(seed, k, 0)``, a Byzantine edge ``(seed, k, j)``.
    """
    normal = scenario.normal_ids
    remote: list[_Remote] = []
    slot_of: dict[int, int] = {}
    for a in scenario.adversaries:
        if a.kind == 'malicious':
            slot_of[a.agent] = len(remote)
            remote.append(_Remote.of(a.agent, None, a.signal, [scenario.seed, a.agent, 0]))
    slots = np.full(raw.shape, -1, dtype=np.intp)
    entries = np.isin(raw, np.asarray(scenario.adversary_ids, dtype=np.intp) - 1)
    for row, column in sorted(zip(*np.nonzero(entries), strict=True), key=lambda e: (e[1], e[0])):
        sender, agent = int(raw[row, column]) + 1, normal[int(column)]
        if sender not in slot_of:
            adversary = scenario.adversary(sender)
            assert adversary is not None
            spec = adversary.signal_for(agent)
            slots[row, column] = len(remote)
            remote.append(_Remote.of(sender, agent, spec, [scenario.seed, sender, agent]))
        else:
            slots[row, column] = slot_of[sender]
    return remote, slots


def _element(scenario: Scenario, steps: int, columns: int, slots: int,
             record_states: bool) -> tuple[_Element, np.ndarray, np.ndarray]:
    """One element, its raw in-neighbour table (0-based agents) and the slot of each entry."""
    raw = in_neighbour_index(scenario.graph, scenario.normal_ids)
    remote, slot_table = _signals(scenario, raw)
    own = [_Remote.of(a.agent, None, a.state, [scenario.seed, a.agent, 0]) for a in scenario.adversaries]
    streams = [*own, *remote]
    m = len(scenario.normal_ids)
    element = _Element(
        scenario=scenario, steps=steps, normal=np.asarray(scenario.normal_ids, dtype=np.intp) - 1,
        columns=slice(columns, columns + m), slots=slice(slots, slots + len(remote)),
        groups=_groups(remote, slots), own=own,
        adversary_in={k: np.asarray(scenario.graph.in_of(k), dtype=np.intp) - 1
                      for k in scenario.adversary_ids},
        uses_heard=any(s.signal.model == 'extreme' for s in streams),
        omniscient=any(s.omniscient for s in streams),
        x=np.asarray(scenario.initial_states, dtype=np.float64).copy(),
        history=np.empty((steps + 1, scenario.n)) if record_states else None)
    return element, raw, slot_table


def _build(scenarios: Sequence[Scenario], record_states: bool,
           workers: int | None) -> tuple[AgentBank, list[_Element], int]:
    """The block-diagonal bank: input vector ``[all claims (R) | all wire values (M) | NaN]``."""
    parts = []
    columns = slots = 0
    total_steps = max(s.steps for s in scenarios)
    for scenario in scenarios:
        element, raw, slot_table = _element(scenario, scenario.steps, columns, slots, record_states)
        parts.append((element, raw, slot_table))
        columns, slots = element.columns.stop, element.slots.stop
    r, m = slots, columns
    depth = max(raw.shape[0] for _, raw, _ in parts)
    table = np.full((depth, m), r + m, dtype=np.intp)
    for element, raw, slot_table in parts:
        n = element.scenario.n
        lookup = np.full(n + 1, r + m, dtype=np.intp)  # agent index -> the element's wire slot (n: padding)
        lookup[element.normal] = r + element.columns.start + np.arange(element.normal.size, dtype=np.intp)
        block = np.where(slot_table >= 0, slot_table + element.slots.start, lookup[raw])
        table[:raw.shape[0], element.columns] = block
    first = scenarios[0]
    initial = np.concatenate([e.x[e.normal] for e, _, _ in parts])
    ids = range(1, m + 1)  # bank positions; the elements map them back to their agents
    n_workers = max(1, min(workers if workers is not None else default_workers(m), m))
    bank = AgentBank(ids, initial, ControlLaw.from_scenario(first), dt_s=first.dt_s, table=table,
                     remote_inputs=r, stale_after_ns=None, workers=n_workers)
    return bank, [e for e, _, _ in parts], total_steps


def simulate_batch(scenarios: Sequence[Scenario], *, record_states: bool = False,
                   workers: int | None = None) -> list[SimulationResult]:
    """Run ``scenarios`` together: element i is :func:`~ftrc_core.simulator.simulate` of scenario i.

    Bit for bit: the same states, V, M, m and verdict.

    Parameters
    ----------
    scenarios
        Validated scenarios sharing :func:`batch_key` (graph, n, dt, protocol, F,
        alpha, g); each runs for its own ``steps``.
    record_states
        Keep every agent's trajectory in each result (``T * n`` floats each).
    workers
        Threads over disjoint chunks of the bank's columns (default
        :func:`~ftrc_core.simulator.default_workers` of all columns); the result
        does not depend on it.

    Raises
    ------
    BatchError
        The scenarios do not share :func:`batch_key`.
    """
    if not scenarios:
        return []
    check_batchable(scenarios)
    bank, elements, total_steps = _build(scenarios, record_states, workers)
    high = np.empty((total_steps + 1, len(elements)))
    low = np.empty((total_steps + 1, len(elements)))
    with bank:
        _run(bank, elements, high, low)
    return [_result(e, high[:e.steps + 1, b], low[:e.steps + 1, b]) for b, e in enumerate(elements)]


def _run(bank: AgentBank, elements: list[_Element], high: np.ndarray, low: np.ndarray) -> None:
    """Steps 0..T on the logical clock, as :func:`ftrc_core.simulator.simulate` for every element."""
    first = elements[0].scenario
    dt, dt_ns = first.dt_s, round(first.dt_s * 1e9)
    total_steps = high.shape[0] - 1
    starts = np.array([e.columns.start for e in elements], dtype=np.intp)
    claims = np.full(max(e.slots.stop for e in elements), np.nan)
    all_slots = np.arange(claims.size, dtype=np.intp)
    bank.start(StepClock(dt_ns=dt_ns, total_steps=total_steps, anchor_ns=0), start_ns=0)
    for step in range(total_steps + 1):
        now_ns = step * dt_ns
        bank.advance(now_ns)
        x = bank.x
        # max and min are exact: one reduceat over the bank gives each element's M and m.
        np.maximum.reduceat(x, starts, out=high[step])
        np.minimum.reduceat(x, starts, out=low[step])
        t = step * dt
        for element in elements:
            if step <= element.steps:
                _claims(element, step, t, x, claims)
        if step == total_steps:
            return
        bank.hear(all_slots, bank.law.wire(claims), now_ns)
        bank.update(now_ns)


def _world(element: _Element, step: int, t: float) -> WorldView:
    """What an omniscient adversary of ``element`` knows at ``step``, as
    :func:`~ftrc_core.simulator.simulate` builds it: the normal agents' states (the adversaries'
    NaN), the recipients' F (0 under linear consensus) and g."""
    scenario = element.scenario
    states = np.full(scenario.n, np.nan)
    states[element.normal] = element.x[element.normal]
    f = 0 if scenario.protocol is Protocol.LINEAR else scenario.f
    return WorldView(step, t, states, scenario.graph, 0, None, f, scenario.g)


def _claims(element: _Element, step: int, t: float, x: np.ndarray, claims: np.ndarray) -> None:
    """The element's adversary states at ``step`` (its record) and, before its end, its claims."""
    x_full = element.x
    x_full[element.normal] = x[element.columns]
    world = _world(element, step, t) if element.omniscient else None
    heard = {k: x_full[idx] for k, idx in element.adversary_in.items()} if element.uses_heard else {}
    # What an adversary publishes as its state reaches no normal agent: evaluated only for the
    # record and for an `extreme` model, which hears the other adversaries' published states.
    for own in element.own if element.history is not None or element.uses_heard else ():
        x_full[own.sender - 1] = own.value(step, t, heard, world)
    if element.history is not None:
        element.history[step] = x_full
    if step == element.steps:
        return
    for group in element.groups:
        group.write(claims, step, t, heard, world)


def _result(element: _Element, high: np.ndarray, low: np.ndarray) -> SimulationResult:
    """The element's :class:`~ftrc_core.simulator.SimulationResult`, judged as a single run is."""
    scenario = element.scenario
    times = np.arange(element.steps + 1, dtype=np.float64) * scenario.dt_s
    high, low = high.copy(), low.copy()
    return SimulationResult(times, element.history, high - low, high, low, scenario.normal_ids,
                            simulation_verdict(scenario, times, high, low))


@dataclass(frozen=True, slots=True)
class Outcome:
    """What the search and the sweeps read from a run.

    Attributes
    ----------
    ratio
        ``T / (V(0)/alpha)``: the consensus time over Theorem 5's bound; ``inf``
        when consensus is not reached (0 when ``V(0) = 0``).
    t_consensus_s, bound_s
        ``T`` (None: not reached) and ``V(0)/alpha`` [s].
    v0, v_final
        ``V(0)`` and the last ``V`` [state units].
    excursion
        The invariance excursion: how far a normal state left ``[m(0), M(0)]`` [state units].
    mean_v
        The mean of ``V(t) / V(0)`` over the run: a tie-break between runs with the same T.
    invariant_held, consensus_reached, within_bound
        Conditions (i), (ii) and ``T <= V(0)/alpha`` held.
    """

    ratio: float
    t_consensus_s: float | None
    bound_s: float | None
    v0: float | None
    v_final: float | None
    excursion: float
    mean_v: float
    invariant_held: bool
    consensus_reached: bool
    within_bound: bool


def outcome(result: SimulationResult) -> Outcome:
    """The :class:`Outcome` of a simulated run."""
    verdict = result.verdict
    t_c, bound, v0 = verdict.t_consensus_s, verdict.bound_s, verdict.v0
    if t_c is None or bound is None or (bound <= 0 < t_c):
        ratio = math.inf
    else:
        ratio = t_c / bound if bound > 0 else 0.0
    mean_v = float(np.mean(result.v) / v0) if v0 else 0.0
    return Outcome(ratio=ratio, t_consensus_s=t_c, bound_s=bound, v0=v0, v_final=verdict.v_final,
                   excursion=verdict.largest_violation, mean_v=mean_v, invariant_held=verdict.invariant_held,
                   consensus_reached=verdict.consensus_reached, within_bound=verdict.within_bound)


__all__ = ['BatchError', 'Outcome', 'batch_key', 'check_batchable', 'outcome', 'simulate_batch']
