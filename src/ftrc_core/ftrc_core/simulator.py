"""Reference simulator of a scenario: one :class:`~ftrc_core.bank.AgentBank` of all normal agents.

The bank is the one the agent nodes and hosts step (same input kernel, same
Euler step, same wire values), driven here by a logical clock: step k is
due at ``k dt`` and is always on time, so no input is ever stale.  The
adversaries are remote inputs of the bank, written at each step from the
same signal models as the live adversary node.  At step k (time
``t = k dt``) every agent sends its wire value (``g(x(t))`` for FTRC), every
normal agent computes ``u_i`` from what it received, and
``x_i(t + dt) = x_i(t) + dt u_i``.

Omniscient adversaries (:mod:`.attacks`, allowed by the F-local model of
Sec. II) read a :class:`~.attacks.WorldView` of step k: the normal agents'
states ``x(t)`` (the adversaries' entries NaN), the graph, the F the
recipients trim with (0 under linear consensus) and g; a Byzantine sender's
claims to all the recipients of one spec come from one vectorised call.
Signals that do not read the world are evaluated as before, so their runs
do not change by a bit.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass

import numpy as np

from .analysis import Verdict, verdict_from_extremes
from .attacks import WorldView
from .bank import AgentBank, ControlLaw
from .graphs import Digraph
from .protocol import Protocol
from .scenario import Scenario
from .signals import Signal, compile_signal
from .timing import StepClock


@dataclass(frozen=True, slots=True)
class SimulationResult:
    """Trajectories of a simulated run.

    Attributes
    ----------
    times
        Sample times ``k dt`` [s], shape ``(T,)``.
    states
        States of all agents (adversaries: the state they publish; NaN once
        crashed), shape ``(T, n)``; None when not recorded.
    v
        ``V(t)`` over the normal agents, shape ``(T,)``.
    high, low
        ``M(t)`` and ``m(t)`` over the normal agents, shape ``(T,)``.
    normal_ids
        1-based ids of the normal agents.
    verdict
        Conditions (i) and (ii) checked on the run.
    """

    times: np.ndarray
    states: np.ndarray | None
    v: np.ndarray
    high: np.ndarray
    low: np.ndarray
    normal_ids: tuple[int, ...]
    verdict: Verdict


def in_neighbour_index(graph: Digraph, agents: tuple[int, ...]) -> np.ndarray:
    """Padded in-neighbour table of shape ``(d_max, len(agents))`` (0-based).

    Missing entries point at index ``n``, a slot that always holds NaN.
    """
    in_lists = graph.in_neighbours
    rows = [in_lists[i - 1] for i in agents]
    d_max = max(map(len, rows), default=0)
    table = np.full((d_max, len(agents)), graph.n, dtype=np.intp)
    flat = np.fromiter(itertools.chain.from_iterable(rows), dtype=np.intp)
    if rows and flat.size == len(rows) * d_max:
        # Regular in-degree (circulants, complete graphs; no row is longer than d_max, so the count
        # says every row has d_max): one flat read, no Python per agent.
        table[:] = flat.reshape(len(rows), d_max).T - 1
        return table
    for column, row in enumerate(rows):
        table[:len(row), column] = row
        table[:len(row), column] -= 1
    return table


#: Below this many normal agents the simulator uses one thread: chunking costs more than it saves.
PARALLEL_MIN_AGENTS = 20_000


def default_workers(normal_agents: int) -> int:
    """Threads for a run of ``normal_agents``: up to 2 (or ``$FTRC_SIM_WORKERS``) for large runs.

    numpy releases the GIL in ``take``, ``sort`` and the ufuncs the control law uses, and ctypes
    during the compiled kernel (:mod:`ftrc_core.compiled`), so the
    agents' columns split across threads run in parallel; the result is identical (every
    column is computed by the same operations whatever the chunking, numeric contract (b) of
    :mod:`ftrc_core.protocol`).
    """
    configured = os.environ.get('FTRC_SIM_WORKERS')
    if configured:
        return max(1, int(configured))
    if normal_agents < PARALLEL_MIN_AGENTS:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


@dataclass(frozen=True, slots=True)
class _RemoteInput:
    """One remote input of the bank: a malicious broadcast (``recipient`` None), or one Byzantine edge."""

    sender: int
    signal: Signal
    recipient: int | None


@dataclass(frozen=True, slots=True)
class _WorldGroup:
    """Remote inputs that read the world and whose claims one call gives.

    A malicious broadcast alone (``recipients`` None, one slot), or one
    Byzantine sender's edges that carry the same spec (a slot per recipient).
    """

    sender: int
    signal: Signal
    recipients: tuple[int, ...] | None
    slots: np.ndarray

    def claims(self, world: WorldView) -> list[float | None]:
        seen = world.to(None, sender=self.sender)
        if self.recipients is None:
            return [self.signal.value_seen(seen)]
        return self.signal.values_seen(seen, self.recipients)


def _world_groups(remote: list[_RemoteInput]) -> list[_WorldGroup]:
    """The remote inputs whose signal reads the world, grouped by (sender, spec) in slot order."""
    grouped: dict[tuple[int, int], list[int]] = {}
    for slot, r in enumerate(remote):
        if r.signal.needs_world:
            # Edges of one sender with the same spec object (its default, one split half) share a call.
            key = (r.sender, -1 - slot) if r.recipient is None else (r.sender, id(r.signal.spec))
            grouped.setdefault(key, []).append(slot)
    groups = []
    for slots in grouped.values():
        first = remote[slots[0]]
        ids = tuple(j for j in (remote[s].recipient for s in slots) if j is not None)
        groups.append(_WorldGroup(first.sender, first.signal, None if first.recipient is None else ids,
                                  np.asarray(slots, dtype=np.intp)))
    return groups


def _adversary_inputs(scenario: Scenario, raw_table: np.ndarray,
                      normal: tuple[int, ...]) -> tuple[list[_RemoteInput], np.ndarray]:
    """The bank's remote inputs and, for every entry of ``raw_table``, its remote slot (-1: none).

    A malicious adversary sends one stream to all (seeded with recipient 0, like its own
    state): one slot; a Byzantine one a stream per recipient j, seeded with (seed, k, j):
    a slot per edge.  The live adversary node seeds the same way.
    """
    by_id = {a.agent: a for a in scenario.adversaries}
    inputs: list[_RemoteInput] = []
    slot_of_sender: dict[int, int] = {}
    for a in scenario.adversaries:
        if a.kind == 'malicious':
            slot_of_sender[a.agent] = len(inputs)
            inputs.append(_RemoteInput(a.agent, compile_signal(a.signal, [scenario.seed, a.agent, 0]), None))
    slots = np.full(raw_table.shape, -1, dtype=np.intp)
    is_adversary = np.zeros(scenario.n + 1, dtype=bool)  # index n: the padding of short columns
    is_adversary[np.asarray(scenario.adversary_ids, dtype=np.intp) - 1] = True
    adversary_entries = is_adversary[raw_table]  # a lookup: np.isin sorts all n d entries
    for row, column in sorted(zip(*np.nonzero(adversary_entries), strict=True), key=lambda e: (e[1], e[0])):
        sender = int(raw_table[row, column]) + 1
        if sender in slot_of_sender:
            slots[row, column] = slot_of_sender[sender]
            continue
        agent = normal[int(column)]
        signal = compile_signal(by_id[sender].signal_for(agent), [scenario.seed, sender, agent])
        slots[row, column] = len(inputs)
        inputs.append(_RemoteInput(sender, signal, agent))
    return inputs, slots


def _bank_for(scenario: Scenario, normal: tuple[int, ...],
              workers: int | None) -> tuple[AgentBank, list[_RemoteInput]]:
    """All normal agents (``normal``) in one bank: in-bank edges between them, the adversaries' remote."""
    raw = in_neighbour_index(scenario.graph, normal)
    remote, slots = _adversary_inputs(scenario, raw, normal)
    r, m, n = len(remote), len(normal), scenario.n
    # Agent index (0-based) -> input vector index: normal agents read the bank's wire values.
    lookup = np.full(n + 1, r + m, dtype=np.intp)
    lookup[np.asarray(normal, dtype=np.intp) - 1] = r + np.arange(m, dtype=np.intp)
    table = np.where(slots >= 0, slots, lookup[raw])
    n_workers = max(1, min(workers if workers is not None else default_workers(m), m))
    bank = AgentBank(normal, scenario.initial_states[np.asarray(normal, dtype=np.intp) - 1],
                     ControlLaw.from_scenario(scenario), dt_s=scenario.dt_s, table=table, remote_inputs=r,
                     stale_after_ns=None, workers=n_workers)
    return bank, remote


def simulate(scenario: Scenario, *, record_states: bool = True, steps: int | None = None,
             workers: int | None = None) -> SimulationResult:
    """Run ``scenario`` in the simulator.

    Parameters
    ----------
    scenario
        A validated scenario.
    record_states
        Keep every agent's trajectory (memory ``T * n`` floats); V is
        always recorded.
    steps
        Number of control steps; default ``scenario.steps``.
    workers
        Threads that compute the control law over disjoint chunks of agents
        (default :func:`default_workers`); the result does not depend on it.

    Examples
    --------
    >>> from ftrc_core.scenario import parse_scenario
    >>> s = parse_scenario({'version': 1, 'n': 4, 'graph': {'type': 'complete'}, 'f': 0,
    ...                     'alpha': 1.0, 'g': 'identity', 'rate_hz': 100, 'duration_s': 2.0,
    ...                     'initial_states': [0.0, 0.2, 0.6, 1.0]})
    >>> result = simulate(s)
    >>> result.verdict.consensus_reached, result.verdict.invariant_held
    (True, True)
    """
    total_steps = scenario.steps if steps is None else steps
    times = np.arange(total_steps + 1, dtype=np.float64) * scenario.dt_s
    history = np.empty((total_steps + 1, scenario.n)) if record_states else None
    high = np.empty(total_steps + 1)
    low = np.empty(total_steps + 1)
    normal = scenario.normal_ids  # a property that walks all n agents: once per run
    bank, remote = _bank_for(scenario, normal, workers)
    with bank:
        _run(scenario, bank, remote, history, high, low, normal)
    return SimulationResult(times=times, states=history, v=high - low, high=high, low=low, normal_ids=normal,
                            verdict=simulation_verdict(scenario, times, high, low, normal=normal))


def simulation_verdict(scenario: Scenario, times: np.ndarray, high: np.ndarray, low: np.ndarray, *,
                       normal: tuple[int, ...] | None = None) -> Verdict:
    """The verdict on a simulated run of ``scenario``: ``M(t)``, ``m(t)`` at ``times = k dt`` [s].

    ``m(0)``, ``M(0)`` are the scenario's (its normal agents' initial
    states), the record ends at the last simulated step, and the logical
    clock starts the run at ``t = 0`` with every normal agent known at every
    sample; the overshoot allowed is ``scenario.tolerance`` and one step on
    the bound.  The batch simulator judges its elements with it too.
    ``normal``: the scenario's normal ids when the caller has them.
    """
    dt = scenario.dt_s
    normal = scenario.normal_ids if normal is None else normal
    x0 = scenario.initial_states[np.asarray(normal, dtype=np.intp) - 1]
    return verdict_from_extremes(times, high, low, alpha=scenario.alpha, epsilon=scenario.epsilon,
                                 tolerance=scenario.tolerance, tolerance_s=dt, m0=float(x0.min()),
                                 M0=float(x0.max()), end_s=(times.size - 1) * dt,
                                 start_source='logical clock',
                                 known=np.full(times.size, len(normal)), expected_agents=len(normal))


def _world(scenario: Scenario, step: int, t: float, normal_index: np.ndarray,
           x_normal: np.ndarray) -> WorldView:
    """What an omniscient adversary knows at ``step``: a fresh state vector.

    The view caches what it derives, so each step needs a view of its own.
    """
    known = np.full(scenario.n, np.nan)
    known[normal_index] = x_normal
    f_seen = 0 if scenario.protocol is Protocol.LINEAR else scenario.f
    return WorldView(step, t, known, scenario.graph, 0, None, f_seen, scenario.g)


def _run(scenario: Scenario, bank: AgentBank, remote: list[_RemoteInput], history: np.ndarray | None,
         high: np.ndarray, low: np.ndarray, normal: tuple[int, ...]) -> None:
    """Steps 0..T on the logical clock: advance, the adversaries' claims, the new inputs."""
    dt = scenario.dt_s
    dt_ns = round(dt * 1e9)
    total_steps = high.size - 1
    normal_index = np.asarray(normal, dtype=np.intp) - 1
    own_signals = {a.agent: compile_signal(a.state, [scenario.seed, a.agent, 0])
                   for a in scenario.adversaries}
    own_world = {k for k, signal in own_signals.items() if signal.needs_world}
    adversary_in = {k: np.asarray(scenario.graph.in_of(k), dtype=np.intp) - 1 for k in scenario.adversary_ids}
    uses_heard = any(s.model == 'extreme' for s in [*own_signals.values(), *(i.signal for i in remote)])
    groups = _world_groups(remote)
    plain = [slot for slot, remote_input in enumerate(remote) if not remote_input.signal.needs_world]
    x = np.asarray(scenario.initial_states, dtype=np.float64).copy()
    all_slots = np.arange(len(remote), dtype=np.intp)
    claims = np.empty(len(remote))
    bank.start(StepClock(dt_ns=dt_ns, total_steps=total_steps, anchor_ns=0), start_ns=0)
    for step in range(total_steps + 1):
        now_ns = step * dt_ns
        bank.advance(now_ns)
        if history is not None or uses_heard:  # else x only carries the adversaries' own claims
            x[normal_index] = bank.x
        t = step * dt
        world = _world(scenario, step, t, normal_index, bank.x) if groups or own_world else None
        heard = {k: x[idx] for k, idx in adversary_in.items()} if uses_heard else {}
        for k, signal in own_signals.items():
            claimed = (signal.value_seen(world.to(None, sender=k)) if world is not None and k in own_world
                       else signal.value(step, t, heard.get(k)))
            x[k - 1] = np.nan if claimed is None else claimed
        if history is not None:
            history[step] = x
        high[step] = bank.x.max()
        low[step] = bank.x.min()
        if step == total_steps:
            return
        for slot in plain:
            claimed = remote[slot].signal.value(step, t, heard.get(remote[slot].sender))
            claims[slot] = np.nan if claimed is None else claimed
        for group in groups:
            assert world is not None
            claims[group.slots] = [np.nan if c is None else c for c in group.claims(world)]
        bank.hear(all_slots, bank.law.wire(claims), now_ns)
        bank.update(now_ns)


__all__ = ['SimulationResult', 'in_neighbour_index', 'simulate', 'simulation_verdict']
