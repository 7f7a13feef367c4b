"""Digraph generators and graph files.

A digraph on agents ``1..n`` (numbered as in the paper) is represented by
its in-neighbour lists: ``in_neighbours[i]`` is the sorted tuple of agents
``j`` with an edge ``(j, i)``, i.e. the agents that ``i`` hears from
(Usevitch & Panagou, ACC 2020, Sec. II: :math:`\\mathcal V_i`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GraphError, ScenarioError
from .yaml_io import load_yaml_file

#: Agents a graph file may describe (the scenario's own limit on ``n``), checked before anything is built.
MAX_FILE_AGENTS = 1_000_000


@dataclass(frozen=True, slots=True)
class Digraph:
    """A directed graph on agents ``1..n`` given by in-neighbour lists.

    Parameters
    ----------
    n
        Number of agents.
    in_neighbours
        ``in_neighbours[i - 1]`` is the sorted tuple of in-neighbours of
        agent ``i`` (1-based ids).
    """

    n: int
    in_neighbours: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        if self.n < 1:
            raise GraphError(f'a graph needs at least one agent, got n={self.n}')
        if len(self.in_neighbours) != self.n:
            raise GraphError(
                f'in-neighbour lists for {len(self.in_neighbours)} agents, expected n={self.n}',
            )
        for i, row in enumerate(self.in_neighbours, start=1):
            for j in row:
                if not 1 <= j <= self.n:
                    raise GraphError(f'agent {i}: in-neighbour {j} is out of range 1..{self.n}')
                if j == i:
                    raise GraphError(f'agent {i}: self loop (an agent is not its own in-neighbour)')
            if len(set(row)) != len(row):
                raise GraphError(f'agent {i}: repeated in-neighbour in {list(row)}')

    def in_of(self, agent: int) -> tuple[int, ...]:
        """In-neighbours of ``agent`` (1-based)."""
        return self.in_neighbours[agent - 1]

    def out_of(self, agent: int) -> tuple[int, ...]:
        """Out-neighbours of ``agent``: the agents that hear from it."""
        return tuple(i for i in range(1, self.n + 1) if agent in self.in_neighbours[i - 1])

    def in_degrees(self) -> np.ndarray:
        """In-degree of every agent, shape ``(n,)``."""
        return np.array([len(row) for row in self.in_neighbours], dtype=np.int64)

    def edges(self) -> list[tuple[int, int]]:
        """All edges ``(j, i)``: agent ``i`` hears from ``j``."""
        return [(j, i) for i, row in enumerate(self.in_neighbours, start=1) for j in row]

    def in_masks(self) -> list[int]:
        """In-neighbourhoods as bit masks, bit ``j - 1`` set for in-neighbour ``j``."""
        return [sum(1 << (j - 1) for j in row) for row in self.in_neighbours]


def _agent_id(value: object, where: str, what: str = 'an agent id') -> int:
    """An agent id: an int (not a bool) or a string of decimal digits (a quoted YAML key)."""
    if isinstance(value, str) and value.isascii() and value.isdecimal() and len(value) <= 18:
        return int(value)  # 18 digits: int() refuses more than 4300, and no graph has 10**18 agents
    if isinstance(value, bool) or not isinstance(value, int):
        shown = repr(value)  # at most 40 characters of it: a message stays one short line
        raise GraphError(f'{where}: {what} must be an integer, got '
                         f'{shown if len(shown) <= 40 else shown[:37] + "..."}')
    return value


def from_in_neighbours(in_neighbours: Mapping[int, Sequence[int]], n: int | None = None) -> Digraph:
    """Build a digraph from a mapping ``agent -> in-neighbours`` (1-based).

    Agents missing from the mapping have no in-neighbours.  Ids are ints or
    strings of decimal digits (``'3'``, a quoted YAML key); anything else,
    an agent given twice (``1`` and ``'1'``) and an id out of range are
    refused with a :class:`~ftrc_core.errors.GraphError` naming the agent.

    >>> from_in_neighbours({1: [2], 2: [1]}).in_neighbours
    ((2,), (1,))
    """
    rows: dict[int, tuple[int, ...]] = {}
    for key, row in in_neighbours.items():
        agent = _agent_id(key, 'in_neighbours key')
        if agent in rows:
            raise GraphError(f'agent {agent} is listed twice')
        if isinstance(row, (str, bytes)) or not isinstance(row, Sequence):
            raise GraphError(f'agent {agent}: in-neighbours must be a list of agent ids, got a '
                             f'{type(row).__name__}')
        rows[agent] = tuple(sorted(_agent_id(j, f'agent {agent}: in-neighbour') for j in row))
    size = n if n is not None else max(rows, default=0)
    for agent in rows:
        if not 1 <= agent <= size:
            raise GraphError(f'agent {agent} is out of range 1..{size}')
    return Digraph(n=size, in_neighbours=tuple(rows.get(i, ()) for i in range(1, size + 1)))


def circulant(n: int, k: int) -> Digraph:
    """Directed k-circulant digraph: agent ``i`` hears from ``i-1, ..., i-k`` (mod n).

    This is the graph of the paper's simulation (n = 15, k = 11) as built in
    the authors' code.

    >>> circulant(4, 2).in_of(1)
    (3, 4)
    """
    if not 0 <= k < n:
        raise GraphError(f'circulant needs 0 <= k < n, got n={n}, k={k}')
    rows = tuple(
        tuple(sorted(((i - 1 - s) % n) + 1 for s in range(1, k + 1))) for i in range(1, n + 1)
    )
    return Digraph(n=n, in_neighbours=rows)


def undirected_circulant(n: int, k: int) -> Digraph:
    """Undirected circulant: agent ``i`` hears from ``i +- 1, ..., i +- k`` (mod n).

    >>> undirected_circulant(5, 1).in_of(1)
    (2, 5)
    """
    if not 0 <= 2 * k < n:
        raise GraphError(f'undirected_circulant needs 0 <= 2k < n, got n={n}, k={k}')
    rows = []
    for i in range(n):
        hood = {(i + s) % n for s in range(1, k + 1)} | {(i - s) % n for s in range(1, k + 1)}
        rows.append(tuple(sorted(j + 1 for j in hood)))
    return Digraph(n=n, in_neighbours=tuple(rows))


def complete(n: int) -> Digraph:
    """Complete digraph: every agent hears from every other.

    >>> complete(3).in_of(2)
    (1, 3)
    """
    return Digraph(
        n=n, in_neighbours=tuple(tuple(j for j in range(1, n + 1) if j != i) for i in range(1, n + 1)),
    )


def erdos_renyi(n: int, p: float, rng: np.random.Generator) -> Digraph:
    """Directed Erdos-Renyi digraph: each ordered pair is an edge with probability ``p``.

    Parameters
    ----------
    n
        Number of agents.
    p
        Edge probability in [0, 1].
    rng
        Source of randomness; pass ``numpy.random.default_rng(seed)``.
    """
    if not 0.0 <= p <= 1.0:
        raise GraphError(f'erdos_renyi needs 0 <= p <= 1, got p={p}')
    adjacency = rng.random((n, n)) < p
    np.fill_diagonal(adjacency, False)
    rows = tuple(tuple(int(j) + 1 for j in np.flatnonzero(adjacency[i])) for i in range(n))
    return Digraph(n=n, in_neighbours=rows)


def random_in_degree(n: int, k: int, rng: np.random.Generator) -> Digraph:
    """Every agent hears from ``min(k, n - 1)`` agents drawn uniformly from the others.

    The second benchmark family of Usevitch & Panagou's robustness study (beside Erdos-Renyi).

    >>> random_in_degree(5, 2, np.random.default_rng(1)).in_degrees().tolist()
    [2, 2, 2, 2, 2]
    """
    rows = tuple(tuple(sorted(int(j) + 1 for j in rng.choice(np.delete(np.arange(n), i), size=min(k, n - 1),
                                                              replace=False))) for i in range(n))
    return Digraph(n=n, in_neighbours=rows)


def load_graph_file(path: Path, *, max_agents: int = MAX_FILE_AGENTS) -> Digraph:
    """Read explicit in-neighbour lists from a YAML file.

    The file holds ``n`` (optional: the largest agent id listed) and
    ``in_neighbours``, a mapping from agent id to the list of agents it
    hears from::

        n: 3
        in_neighbours: {1: [2, 3], 2: [1], 3: [1, 2]}

    The YAML is read with :func:`.yaml_io.load_yaml_file` (hard limits on
    size, nesting and aliases, so ``/dev/zero`` or an alias bomb is refused
    at once); a graph of more than ``max_agents`` agents is refused before
    it is built.

    Raises
    ------
    GraphError
        The file cannot be read, is refused by the YAML limits, or does not
        describe a digraph; the message names the file.
    """
    try:
        data = load_yaml_file(path, what='graph file')
    except ScenarioError as err:
        raise GraphError(str(err)) from None
    if 'in_neighbours' not in data:
        raise GraphError(f'{path}: a graph file needs a mapping with key in_neighbours')
    hood = data['in_neighbours']
    if not isinstance(hood, dict):
        raise GraphError(f'{path}: in_neighbours must map agent ids to lists')
    try:
        n = _agent_id(data['n'], 'n', 'the number of agents') if 'n' in data else None
        size = n if n is not None else max((_agent_id(k, 'in_neighbours key') for k in hood), default=0)
        if size > max_agents:
            raise GraphError(f'{"n" if n is not None else "the largest agent id"} is {size}, more than '
                             f'the limit of {max_agents} agents')
        return from_in_neighbours(hood, n=n)
    except GraphError as err:
        raise GraphError(f'{path}: {err}') from None
