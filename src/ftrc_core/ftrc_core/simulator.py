"""Vectorized reference simulator of a scenario (forward Euler at the control rate).

It calls the same vectorized control law that a test proves equal to the
per-agent one (:func:`ftrc_core.protocol.control_inputs_vectorized`), and
the same adversary signal models as the live adversary node.  At step k
(time ``t = k dt``) every agent sends ``g(x(t))``, every normal agent
computes ``u_i`` from what it received, and ``x_i(t + dt) = x_i(t) + dt u_i``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .analysis import Verdict, verdict_from_extremes
from .graphs import Digraph
from .protocol import Protocol, control_inputs_vectorized
from .scenario import Scenario
from .signals import Signal, compile_signal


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
    rows = [graph.in_of(i) for i in agents]
    degrees = np.fromiter((len(row) for row in rows), dtype=np.intp, count=len(rows))
    d_max = int(degrees.max()) if len(rows) else 0
    table = np.full((d_max, len(agents)), graph.n, dtype=np.intp)
    if len(rows) and (degrees == d_max).all():
        # Regular in-degree (circulants, complete graphs): one array copy, no Python per agent.
        table[:] = np.asarray(rows, dtype=np.intp).reshape(len(rows), d_max).T - 1
        return table
    for column, row in enumerate(rows):
        table[:len(row), column] = row
        table[:len(row), column] -= 1
    return table


#: Below this many normal agents the simulator uses one thread: chunking costs more than it saves.
PARALLEL_MIN_AGENTS = 20_000


def default_workers(normal_agents: int) -> int:
    """Threads for a run of ``normal_agents``: up to 2 (or ``$FTRC_SIM_WORKERS``) for large runs.

    numpy releases the GIL in ``take``, ``sort`` and the ufuncs the control law uses, so the
    agents' columns split across threads run in parallel; the result is identical (every
    column is computed by the same operations whatever the chunking).
    """
    configured = os.environ.get('FTRC_SIM_WORKERS')
    if configured:
        return max(1, int(configured))
    if normal_agents < PARALLEL_MIN_AGENTS:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


@dataclass(frozen=True, slots=True)
class _AdversaryEdge:
    slot: int
    column: int
    sender: int
    signal: Signal


def simulate(scenario: Scenario, *, record_states: bool = True, steps: int | None = None,
             workers: int | None = None) -> SimulationResult:
    """Run ``scenario`` in the vectorized simulator.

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
    n = scenario.n
    dt = scenario.dt_s
    total_steps = scenario.steps if steps is None else steps
    normal = scenario.normal_ids
    normal_index = np.asarray(normal, dtype=np.intp) - 1
    table = in_neighbour_index(scenario.graph, normal)
    adversary_ids = scenario.adversary_ids
    by_id = {a.agent: a for a in scenario.adversaries}
    # A malicious adversary sends one stream to all (seeded with recipient 0, like its own
    # state); a Byzantine one a stream per recipient j, seeded with (seed, k, j).  The live
    # adversary node seeds the same way.
    broadcasts = {a.agent: compile_signal(a.signal, [scenario.seed, a.agent, 0])
                  for a in scenario.adversaries if a.kind == 'malicious'}
    edges: list[_AdversaryEdge] = []
    adversary_slots = np.isin(table, np.asarray(adversary_ids, dtype=np.intp) - 1)
    for slot, column in zip(*np.nonzero(adversary_slots), strict=True):
        agent = normal[int(column)]
        sender = int(table[slot, column]) + 1
        signal = broadcasts.get(sender) or compile_signal(by_id[sender].signal_for(agent),
                                                          [scenario.seed, sender, agent])
        edges.append(_AdversaryEdge(slot=int(slot), column=int(column), sender=sender, signal=signal))
    edges.sort(key=lambda e: (e.column, e.slot))
    own_signals = {a.agent: compile_signal(a.state, [scenario.seed, a.agent, 0]) for a in scenario.adversaries}
    adversary_in = {k: np.asarray(scenario.graph.in_of(k), dtype=np.intp) - 1 for k in adversary_ids}
    uses_heard = any(e.signal.model == 'extreme' for e in edges) or any(
        s.model == 'extreme' for s in own_signals.values())

    x = np.asarray(scenario.initial_states, dtype=np.float64).copy()
    values = np.empty(n + 1, dtype=np.float64)
    values[n] = np.nan
    n_workers = max(1, min(workers if workers is not None else default_workers(len(normal)), len(normal)))
    bounds = np.linspace(0, len(normal), n_workers + 1).astype(int)
    chunks = [(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo]
    # Each chunk owns contiguous copies of its columns: strided views sort slower.
    tables = [np.ascontiguousarray(table[:, lo:hi]) for lo, hi in chunks]
    buffers = [np.empty(t.shape, dtype=np.float64) for t in tables]
    # Adversary edges by chunk, with the column local to the chunk's buffer.
    edges_by_chunk: list[list[tuple[_AdversaryEdge, int]]] = [[] for _ in chunks]
    for edge in edges:
        index = next(c for c, (lo, hi) in enumerate(chunks) if lo <= edge.column < hi)
        edges_by_chunk[index].append((edge, edge.column - chunks[index][0]))
    times = np.arange(total_steps + 1, dtype=np.float64) * dt
    history = np.empty((total_steps + 1, n)) if record_states else None
    high = np.empty(total_steps + 1)
    low = np.empty(total_steps + 1)
    g = scenario.g
    protocol = scenario.protocol
    identity = protocol is not Protocol.FTRC

    edge_values: dict[tuple[int, int], float] = {}
    x_next = np.empty(len(normal), dtype=np.float64)
    pool = ThreadPoolExecutor(len(chunks) - 1) if len(chunks) > 1 else None
    for step in range(total_steps + 1):
        t = step * dt
        heard = {k: x[idx] for k, idx in adversary_in.items()} if uses_heard else {}
        for k, signal in own_signals.items():
            claimed = signal.value(step, t, heard.get(k))
            x[k - 1] = np.nan if claimed is None else claimed
        if history is not None:
            history[step] = x
        normal_x = x[normal_index]
        high[step] = normal_x.max()
        low[step] = normal_x.min()
        if step == total_steps:
            break
        values[:n] = x if identity else g(x)
        claims = {k: signal.value(step, t, heard.get(k)) for k, signal in broadcasts.items()}
        for chunk_edges in edges_by_chunk:
            for edge, _column in chunk_edges:
                if edge.sender in claims:
                    claimed = claims[edge.sender]
                else:
                    claimed = edge.signal.value(step, t, heard.get(edge.sender))
                edge_values[(edge.slot, edge.column)] = (
                    np.nan if claimed is None else claimed if identity else float(g(claimed)))
        own = values[normal_index]

        def control_chunk(index: int) -> None:
            lo, hi = chunks[index]
            buffer = buffers[index]
            np.take(values, tables[index], out=buffer)
            for edge, column in edges_by_chunk[index]:
                buffer[edge.slot, column] = edge_values[(edge.slot, edge.column)]
            u = control_inputs_vectorized(protocol, own[lo:hi], buffer, scenario.f, scenario.alpha,
                                          neighbour_axis=0, overwrite_received=True)
            x_next[lo:hi] = normal_x[lo:hi] + dt * u

        if pool is None:
            control_chunk(0)
        else:
            futures = [pool.submit(control_chunk, index) for index in range(1, len(chunks))]
            control_chunk(0)
            for future in futures:
                future.result()
        x[normal_index] = x_next
    if pool is not None:
        pool.shutdown()
    judged = verdict_from_extremes(times, high, low, alpha=scenario.alpha, epsilon=scenario.epsilon,
                                   tolerance=scenario.alpha * dt, tolerance_s=dt)
    return SimulationResult(times=times, states=history, v=high - low, high=high, low=low,
                            normal_ids=normal, verdict=judged)


__all__ = ['SimulationResult', 'in_neighbour_index', 'simulate']
