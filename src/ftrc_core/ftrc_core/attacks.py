"""Omniscient adversaries: claims computed from the normal agents' current states.

The F-local model (Usevitch & Panagou, ACC 2020, Sec. II) limits how many
adversaries a normal agent hears from, not what they know: an adversary may
know every state, the graph and the protocol.  The models here use all of it.
Each returns the *state* an adversary claims, to one recipient (Byzantine) or
to all its out-neighbours (malicious, one value); the sender applies g.

They rest on one consequence of steps 2-3 of Algorithm 1 (derived in
``docs/attack_lab.md``).  Let agent i receive, from its in-neighbours other
than the adversary, values of which ``l`` are strictly larger than its own
``g(x_i)``.  If ``l < F``, every larger value the adversary adds is removed
(with it there are at most F larger values, and step 2 removes them all).
If ``l >= F``, a value ``v`` the adversary adds above ``g(x_i)``
leaves kept either itself (``v`` at most ``b``, the F-th largest of the ``l``)
or, by taking a removal slot, ``b`` (``v`` above ``b``): its pull on the sum of
eq. (3) is at most ``b - g(x_i)``, reached by sending ``b`` itself, the
farthest value that is not removed.  The same holds downward with the F-th
smallest.  So the strongest claim in a direction is that *edge of trim* (own
value when nothing survives, as that value adds nothing and takes no slot),
and the models differ only in the direction they choose.

Models (``model`` key; optional keys in brackets):

``mirror``          each recipient its own state: kept, adds nothing, and the
                    recipient still trims F honest values per side [fallback]
``edge_of_trim``    the edge of trim opposite to the recipient's own input
                    (the sign of eq. (3) over its honest values) [margin, fallback]
``push_apart``      the edge of trim on the recipient's side of the normal
                    agents' median [margin, fallback]
``stall_extremes``  the outward edge to the recipients at the normal maximum
                    (within ``band``) or minimum, ``others`` (mirror,
                    edge_of_trim or push_apart) to the rest [band, others,
                    margin, fallback]

A malicious sender has one value for all its recipients.  It sends, of the
candidates (each recipient's edge in the model's direction, each recipient's
state, the midpoints between consecutive recipient states), the one that
moves the most recipients the model's way: the largest
``sum_j dir_j sign(eq. (3) sum of j)``, computed with the agents' kernel;
ties go to the recipients farthest from the normal agents' median (mirror:
the median of its recipients' states).  With F = 0 nothing is trimmed and
the edge is ``margin`` beyond the farthest state the recipient hears.  A
recipient whose state is unknown gets the median of the known states, or
``fallback`` (default 0) when none is known.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from .errors import SignalError
from .exact_polynomials import finite_number
from .gfunctions import GFunction
from .graphs import Digraph
from .protocol import Protocol, control_inputs

_COMMON = frozenset({'margin', 'fallback'})

#: model: (required keys, optional keys), merged into :data:`ftrc_core.signals.MODELS`.
ATTACK_MODELS: Mapping[str, tuple[frozenset[str], frozenset[str]]] = MappingProxyType({
    'mirror': (frozenset(), frozenset({'fallback'})),
    'edge_of_trim': (frozenset(), _COMMON),
    'push_apart': (frozenset(), _COMMON),
    'stall_extremes': (frozenset(), _COMMON | {'band', 'others'}),
})

#: What ``stall_extremes`` may send to the recipients it does not target.
STALL_OTHERS = ('mirror', 'edge_of_trim', 'push_apart')


@dataclass(slots=True)
class Instant:
    """What every recipient of one instant shares, computed once: the states padded with NaN, their g,
    the median and the range of the known ones."""

    padded: np.ndarray
    g_padded: np.ndarray
    median: float
    high: float
    low: float


@dataclass(frozen=True, slots=True, eq=False)
class WorldView:
    """What an omniscient adversary knows at one step.

    Attributes
    ----------
    step
        Sample index, 0 at the start.
    t
        Time since the start [s].
    states
        Shape ``(n,)``: ``states[k - 1]`` is agent k's current state, NaN
        where unknown.  The adversaries' entries must be NaN: what another
        adversary sends a recipient is not its published state.
    graph
        The communication digraph.
    sender
        The adversary's 1-based id (excluded from its recipients' inputs).
    recipient
        The recipient of a Byzantine stream (1-based), or None for a
        malicious broadcast and for the adversary's own published state.
    f
        The F the recipients trim with (0 under the linear protocol).
    g
        The g the recipients apply (identity for ARC-P and linear).
    shared
        Filled on first use with the :class:`Instant` of ``states``; views
        made with :meth:`to` share it, so do not modify ``states`` after
        building a view (pass a copy).
    """

    step: int
    t: float
    states: np.ndarray
    graph: Digraph
    sender: int
    recipient: int | None
    f: int
    g: GFunction
    shared: list[Instant] = field(default_factory=list, repr=False)

    def to(self, recipient: int | None, sender: int | None = None) -> WorldView:
        """The same instant seen for another recipient (and sender); the derived values are shared."""
        return replace(self, recipient=recipient, sender=self.sender if sender is None else sender)

    def instant(self) -> Instant:
        """The derived values of ``states`` (computed by the first caller)."""
        if not self.shared:
            padded = np.append(self.states, np.nan)
            g_padded = self.g(padded)
            # A value whose g is not finite is dropped by its recipient (numeric contract (a)): unknown here.
            padded[~np.isfinite(g_padded)] = np.nan
            g_padded[~np.isfinite(g_padded)] = np.nan
            known = padded[np.isfinite(padded)]
            middle = float(np.median(known)) if known.size else math.nan
            self.shared.append(Instant(padded=padded, g_padded=g_padded, median=middle,
                                       high=float(known.max(initial=-np.inf)),
                                       low=float(known.min(initial=np.inf))))
        return self.shared[0]


@dataclass(slots=True)
class AttackMemo:
    """Per-signal cache of in-neighbour tables (one graph per signal)."""

    graph: Digraph | None = None
    tables: dict[tuple[int, ...], np.ndarray] = field(default_factory=dict)
    recipients: np.ndarray | None = None

    def check(self, graph: Digraph) -> None:
        """Forget the cache if the graph changed."""
        if self.graph is not graph:
            self.graph = graph
            self.tables.clear()
            self.recipients = None


@dataclass(frozen=True, slots=True, eq=False)
class _Block:
    """Recipients ``ids`` (R,) at one instant: own states ``x``, honest inputs ``states`` (w, R), their g."""

    ids: np.ndarray
    x: np.ndarray
    gx: np.ndarray
    states: np.ndarray
    g_states: np.ndarray
    median: float
    high: float
    low: float


def _block(world: WorldView, ids: np.ndarray, memo: AttackMemo) -> _Block:
    memo.check(world.graph)
    key = tuple(int(j) for j in ids)
    table = memo.tables.get(key)
    if table is None:
        rows = [[k - 1 for k in world.graph.in_of(j) if k != world.sender] for j in key]
        # Padding points at index n, a slot that always holds NaN.
        table = np.full((max((len(r) for r in rows), default=0), len(rows)), world.graph.n, dtype=np.intp)
        for column, row in enumerate(rows):
            table[:len(row), column] = row
        memo.tables[key] = table
    instant = world.instant()
    return _Block(ids=ids, x=instant.padded[ids - 1], gx=instant.g_padded[ids - 1],
                  states=instant.padded[table], g_states=instant.g_padded[table], median=instant.median,
                  high=instant.high, low=instant.low)


def _honest_signs(block: _Block, f: int) -> np.ndarray:
    """Sign of eq. (3) for each recipient over its honest values, by the agents' own kernel."""
    return control_inputs(Protocol.FTRC, block.gx, block.g_states, f, 1.0)


def _edges(block: _Block, dirs: np.ndarray, f: int, margin: float) -> np.ndarray:
    """Per recipient: the farthest claimed state in ``dirs`` (+1, -1, 0) that survives its trim."""
    x, states, g_states = block.x, block.states, block.g_states
    width = states.shape[0]
    if f == 0:
        top = np.fmax(np.where(np.isnan(states), -np.inf, states).max(axis=0, initial=-np.inf), x)
        bottom = np.fmin(np.where(np.isnan(states), np.inf, states).min(axis=0, initial=np.inf), x)
        return np.where(dirs > 0, top + margin, np.where(dirs < 0, bottom - margin, x))
    if width < f:
        return x.copy()
    columns = np.arange(x.size)
    # Compared in g, as the recipient does: a float g may tie two distinct close states.
    above, below = g_states > block.gx, g_states < block.gx
    up = states[np.argsort(np.where(above, g_states, -np.inf), axis=0, kind='stable')[width - f], columns]
    down = states[np.argsort(np.where(below, g_states, np.inf), axis=0, kind='stable')[f - 1], columns]
    up_ok = (dirs > 0) & (above.sum(axis=0) >= f)
    down_ok = (dirs < 0) & (below.sum(axis=0) >= f)
    return np.where(up_ok, up, np.where(down_ok, down, x))


def _directions(model: str, spec: Mapping[str, object], block: _Block, f: int) -> np.ndarray:
    """Which edge ``model`` sends each recipient: +1 up, -1 down, 0 its own state."""
    x = block.x
    outward = np.where(x >= block.median, 1.0, -1.0)
    if model == 'mirror':
        return np.zeros(x.size)
    if model == 'push_apart':
        return np.sign(x - block.median)
    if model == 'edge_of_trim':
        against = -_honest_signs(block, f)
        return np.where(against != 0.0, against, outward)  # already still: away from the median
    band = _number(spec, 'band', 0.0)
    at_high, at_low = x >= block.high - band, x <= block.low + band
    nearer = np.where(block.high - x <= x - block.low, 1.0, -1.0)
    rest = _directions(str(spec.get('others', 'mirror')), spec, block, f)
    return np.where(at_high & at_low, nearer, np.where(at_high, 1.0, np.where(at_low, -1.0, rest)))


def _number(spec: Mapping[str, object], key: str, default: float) -> float:
    """``spec[key]`` as a float (:func:`validate_attack` checked it is a finite number), else ``default``."""
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SignalError(f'{key}: must be a finite number, got {value!r}')
    return float(value)


def _recipients(world: WorldView, memo: AttackMemo) -> np.ndarray:
    """The sender's out-neighbours with a known state (1-based ids)."""
    memo.check(world.graph)
    if memo.recipients is None:
        memo.recipients = np.asarray(world.graph.out_of(world.sender), dtype=np.intp)
    ids = memo.recipients
    return ids[np.isfinite(world.instant().padded[ids - 1])] if ids.size else ids


def edge_value(world: WorldView, recipient: int, direction: float, *, margin: float = 1.0,
               memo: AttackMemo | None = None) -> float:
    """The claimed state that pulls ``recipient`` hardest in ``direction`` and survives its trim.

    Parameters
    ----------
    world
        The instant.
    recipient
        1-based id of a normal agent with a known state.
    direction
        ``+1`` up, ``-1`` down, 0 neutral (the recipient's own state).
    margin
        With F = 0 (nothing trimmed): how far beyond the farthest state the
        recipient hears [state units].
    memo
        The signal's table cache.

    Returns
    -------
    float
        The F-th largest (up) or smallest (down) honest state strictly
        beyond the recipient's own in g, or the own state when fewer than F
        lie there (steps 2-3 of Algorithm 1 remove every such claim).
    """
    block = _block(world, np.array([recipient], dtype=np.intp), memo if memo is not None else AttackMemo())
    return float(_edges(block, np.array([float(direction)]), world.f, margin)[0])


def honest_sign(world: WorldView, recipient: int, memo: AttackMemo | None = None) -> float:
    """Sign of eq. (3)'s sum for ``recipient`` over its honest values (the sender neutral)."""
    block = _block(world, np.array([recipient], dtype=np.intp), memo if memo is not None else AttackMemo())
    return float(_honest_signs(block, world.f)[0])


def attack_values(spec: Mapping[str, object], world: WorldView, recipients: np.ndarray,
                  memo: AttackMemo) -> np.ndarray:
    """What a Byzantine sender claims to each of ``recipients`` (1-based ids) at ``world``, shape (R,)."""
    ids = np.asarray(recipients, dtype=np.intp)
    if math.isnan(world.instant().median):
        return np.full(ids.size, _number(spec, 'fallback', 0.0))
    block = _block(world, ids, memo)
    if spec['model'] == 'mirror':
        return np.where(np.isfinite(block.x), block.x, block.median)
    dirs = _directions(str(spec['model']), spec, block, world.f)
    claims = _edges(block, dirs, world.f, _number(spec, 'margin', 1.0))
    return np.where(np.isfinite(block.x), claims, block.median)


def attack_value(spec: Mapping[str, object], world: WorldView, memo: AttackMemo) -> float:
    """The state an omniscient model claims at ``world`` (see the module docstring).

    >>> from ftrc_core.graphs import complete
    >>> from ftrc_core.gfunctions import make_g
    >>> world = WorldView(0, 0.0, np.array([1.0, 2.0, 3.0, 4.0, np.nan]), complete(5), 5, 2, 1,
    ...                   make_g('identity'))
    >>> attack_value({'model': 'mirror'}, world, AttackMemo())
    2.0
    >>> attack_value({'model': 'push_apart'}, world, AttackMemo())  # below the median 2.5: down
    1.0
    """
    if world.recipient is not None:
        return float(attack_values(spec, world, np.array([world.recipient]), memo)[0])
    instant = world.instant()
    if math.isnan(instant.median):
        return _number(spec, 'fallback', 0.0)
    ids = _recipients(world, memo)
    if ids.size == 0:
        return instant.median
    return _broadcast(str(spec['model']), spec, world, ids, memo)


def _broadcast(model: str, spec: Mapping[str, object], world: WorldView, ids: np.ndarray,
               memo: AttackMemo) -> float:
    """The one value a malicious sender sends to ``ids`` (see the module docstring)."""
    states = world.states[ids - 1]
    if model == 'mirror':
        return float(np.median(states))
    ids = ids[np.argsort(-np.abs(states - world.instant().median), kind='stable')]
    block = _block(world, ids, memo)
    dirs = _directions(model, spec, block, world.f)
    if not dirs.any():
        return float(np.median(states))
    levels = np.unique(block.x)
    edges = _edges(block, dirs, world.f, _number(spec, 'margin', 1.0))
    candidates = np.concatenate([edges, block.x, 0.5 * (levels[1:] + levels[:-1])])
    candidates = candidates[np.sort(np.unique(candidates, return_index=True)[1])]  # first of each, in order
    # One kernel call: column c * R + r is recipient r hearing candidate c in place of the sender.
    width, count = block.states.shape[0] + 1, ids.size
    received = np.full((width, candidates.size * count), np.nan)
    received[:width - 1] = np.tile(block.g_states, (1, candidates.size))
    received[width - 1] = np.repeat(world.g(candidates), count)
    u = control_inputs(Protocol.FTRC, np.tile(block.gx, candidates.size), received, world.f, 1.0)
    return float(candidates[int(np.argmax(u.reshape(candidates.size, count) @ dirs))])


def validate_attack(spec: Mapping[str, object], where: str) -> dict[str, object]:
    """Check the values of an omniscient model's keys (the key names are checked by the caller).

    >>> validate_attack({'model': 'stall_extremes', 'others': 'sine'}, 'signal')
    Traceback (most recent call last):
    ...
    ftrc_core.errors.SignalError: signal.others: must be one of mirror, edge_of_trim, push_apart, got 'sine'
    """
    for key in ('margin', 'fallback', 'band'):
        if key not in spec:
            continue
        value = finite_number(spec[key])
        if value is None:
            raise SignalError(f'{where}.{key}: must be a finite number, got {spec[key]!r}')
        if key in ('margin', 'band') and value < 0:
            raise SignalError(f'{where}.{key}: must be >= 0 [state units], got {spec[key]!r}')
    if 'others' in spec and spec['others'] not in STALL_OTHERS:
        raise SignalError(f'{where}.others: must be one of {", ".join(STALL_OTHERS)}, got {spec["others"]!r}')
    return dict(spec)


__all__ = ['ATTACK_MODELS', 'STALL_OTHERS', 'AttackMemo', 'WorldView', 'attack_value', 'attack_values',
           'edge_value', 'honest_sign', 'validate_attack']
