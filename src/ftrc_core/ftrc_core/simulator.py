"""Vectorized reference simulator of a scenario (forward Euler at the control rate).

It calls the same vectorized control law that a test proves equal to the
per-agent one (:func:`ftrc_core.protocol.control_inputs_vectorized`), and
the same adversary signal models as the live adversary node.  At step k
(time ``t = k dt``) every agent sends ``g(x(t))``, every normal agent
computes ``u_i`` from what it received, and ``x_i(t + dt) = x_i(t) + dt u_i``.
"""

from __future__ import annotations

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
    d_max = max((len(graph.in_of(i)) for i in agents), default=0)
    table = np.full((d_max, len(agents)), graph.n, dtype=np.intp)
    for column, agent in enumerate(agents):
        row = graph.in_of(agent)
        table[:len(row), column] = row
        table[:len(row), column] -= 1
    return table


@dataclass(frozen=True, slots=True)
class _AdversaryEdge:
    slot: int
    column: int
    sender: int
    signal: Signal


def simulate(scenario: Scenario, *, record_states: bool = True, steps: int | None = None) -> SimulationResult:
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
    received = np.empty(table.shape, dtype=np.float64)
    times = np.arange(total_steps + 1, dtype=np.float64) * dt
    history = np.empty((total_steps + 1, n)) if record_states else None
    high = np.empty(total_steps + 1)
    low = np.empty(total_steps + 1)
    g = scenario.g
    protocol = scenario.protocol
    identity = protocol is not Protocol.FTRC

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
        np.take(values, table, out=received)
        claims = {k: signal.value(step, t, heard.get(k)) for k, signal in broadcasts.items()}
        for edge in edges:
            if edge.sender in claims:
                claimed = claims[edge.sender]
            else:
                claimed = edge.signal.value(step, t, heard.get(edge.sender))
            if claimed is None:
                received[edge.slot, edge.column] = np.nan
            else:
                received[edge.slot, edge.column] = claimed if identity else float(g(claimed))
        own = values[normal_index]
        u = control_inputs_vectorized(protocol, own, received, scenario.f, scenario.alpha,
                                      neighbour_axis=0, overwrite_received=True)
        x[normal_index] = normal_x + dt * u

    judged = verdict_from_extremes(times, high, low, alpha=scenario.alpha, epsilon=scenario.epsilon,
                                   tolerance=scenario.alpha * dt, tolerance_s=dt)
    return SimulationResult(times=times, states=history, v=high - low, high=high, low=low,
                            normal_ids=normal, verdict=judged)


__all__ = ['SimulationResult', 'in_neighbour_index', 'simulate']
