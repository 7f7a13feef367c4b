"""The sections of a scenario file, each validated on its own (the schema of ``docs/scenario.md``).

:func:`ftrc_core.scenario.parse_scenario` reads a scenario through these readers in a fixed order.  Each
refuses what it cannot use with a :class:`~ftrc_core.errors.ScenarioError` whose ``key`` is the dotted
path of the value (``graph.k``, ``adversaries[0].signal``) and whose message says why on one line; no
other exception gets through for input YAML can express (a wrong type, an integer beyond the float
range, a negative seed, a graph too large to build).  Size limits keep a file nobody wrote by hand from
taking the machine (:mod:`ftrc_core.yaml_io` bounds the YAML itself): :data:`MAX_AGENTS`,
:data:`MAX_GRAPH_ENTRIES` in-neighbour entries of a generated graph (``n k`` for a circulant,
``n (n - 1)`` complete, ``n^2`` draws for Erdos-Renyi) and :data:`MAX_STEPS`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from . import graphs
from .bands import DEFAULT_LATENCY_STEPS, default_epsilon, graph_hops
from .errors import FtrcError, ScenarioError
from .gfunctions import GFunction, make_g
from .protocol import Protocol
from .signals import split_recipients, validate_signal

SCHEMA_VERSION = 1
MAX_AGENTS = 1_000_000  #: agents (the initial states, the bank, every per-agent table scale with n)
MAX_GRAPH_ENTRIES = 2_000_000  #: in-neighbour entries (or Erdos-Renyi draws) of a generated graph
MAX_STEPS = 100_000_000  #: control steps, ``duration_s / dt_s``
DEFAULT_DT_S = 0.01  #: the control step when neither ``rate_hz`` nor ``dt_s`` is given [s] (100 Hz)

REQUIRED = frozenset({'version', 'n', 'graph', 'f', 'alpha', 'duration_s', 'initial_states'})
TOP_KEYS = REQUIRED | frozenset({'name', 'description', 'protocol', 'g', 'rate_hz', 'dt_s', 'seed',
                                 'adversaries', 'analysis', 'bag', 'deadband', 'force'})
GRAPH_KEYS: Mapping[str, frozenset[str]] = MappingProxyType({
    'circulant': frozenset({'k'}), 'undirected_circulant': frozenset({'k'}), 'complete': frozenset(),
    'erdos_renyi': frozenset({'p', 'seed'}), 'file': frozenset({'path'}),
    'explicit': frozenset({'in_neighbours'})})
ADVERSARY_KEYS = frozenset({'agent', 'kind', 'signal', 'recipients', 'state'})
ANALYSIS_KEYS = frozenset({'epsilon'})
BAG_KEYS = frozenset({'record', 'storage', 'compression', 'topics'})

_SHOWN = 60  # characters of a value quoted in a message


@dataclass(frozen=True, slots=True)
class Adversary:
    """A misbehaving agent and what it sends.

    Attributes
    ----------
    agent
        1-based agent id.
    kind
        ``malicious`` (one stream to all out-neighbours) or ``byzantine`` (a stream per recipient).
    signal
        Default signal spec (validated), sent to every recipient not listed in ``recipients``.
    recipients
        Per-recipient signal specs (Byzantine only), keyed by agent id.
    state
        Signal the adversary publishes as its own state on ``/state``.
    """

    agent: int
    kind: str
    signal: Mapping[str, object]
    recipients: Mapping[int, Mapping[str, object]]
    state: Mapping[str, object]

    def signal_for(self, recipient: int) -> Mapping[str, object]:
        """The signal spec this adversary sends to ``recipient``."""
        return self.recipients.get(recipient, self.signal)


def shown(value: object) -> str:
    """``repr(value)``, shortened to one readable piece of a message."""
    text = repr(value)
    return text if len(text) <= _SHOWN else text[:_SHOWN - 3] + '...'


def fail(key: str, message: str) -> ScenarioError:
    """The error for ``key`` (a dotted path)."""
    return ScenarioError(message, key=key)


def is_finite_number(value: object) -> bool:
    """An int or float (not a bool) that is a finite float: False for NaN, inf, an int beyond 1.8e308."""
    # abs() <= the largest float: False for NaN and inf, and exact (no overflow) for an int.
    return not isinstance(value, bool) and isinstance(value, int | float) and abs(value) <= sys.float_info.max


def number(raw: Mapping[str, Any], key: str, *, positive: bool = False, minimum: float | None = None,
           path: str | None = None) -> float:
    """``raw[key]`` as a finite float, > 0 when ``positive``, >= ``minimum``; errors name ``path``."""
    where, value = path or key, raw[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, f'must be a number, got {shown(value)}')
    if not is_finite_number(value):
        raise fail(where, f'must be finite, got {shown(value)}')
    if positive and value <= 0:
        raise fail(where, f'must be > 0, got {shown(value)}')
    if minimum is not None and value < minimum:
        raise fail(where, f'must be >= {minimum}, got {shown(value)}')
    return float(value)


def integer(raw: Mapping[str, Any], key: str, *, minimum: int | None = None, maximum: int | None = None,
            path: str | None = None) -> int:
    """``raw[key]`` as an int in ``[minimum, maximum]``; errors name ``path``."""
    where, value = path or key, raw[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f'must be an integer, got {shown(value)}')
    if minimum is not None and value < minimum:
        raise fail(where, f'must be >= {minimum}, got {shown(value)}')
    if maximum is not None and value > maximum:
        raise fail(where, f'must be <= {maximum}, got {shown(value)}')
    return value


def key_name(key: object) -> str:
    """A key as it appears in a path: itself when printable, else its ``repr`` (no newline in a message)."""
    text = str(key)
    return text if text.isprintable() and len(text) <= _SHOWN else shown(key)


def check_keys(section: Mapping[Any, Any], allowed: frozenset[str], where: str) -> None:
    """Refuse the first key of ``section`` (sorted) that is not ``allowed``."""
    unknown = sorted(key_name(k) for k in section if k not in allowed)
    if unknown:
        prefix = f'{where}.' if where else ''
        raise fail(f'{prefix}{unknown[0]}', f'unknown key (allowed: {", ".join(sorted(allowed))})')


def agent_id(value: Any, n: int, where: str) -> int:
    """An agent id in ``1..n``; a string of up to 18 decimal digits (a YAML mapping key) counts."""
    if isinstance(value, str) and value.isascii() and value.isdecimal() and len(value) <= 18:
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(where, f'an agent id must be an integer, got {shown(value)}')
    if not 1 <= value <= n:
        raise fail(where, f'agent {shown(value)} is out of range 1..{n}')
    return value


def read_top(raw: Any, source: str) -> None:
    """The top level: a mapping with known keys, the required ones, and this schema version."""
    if not isinstance(raw, Mapping):
        raise ScenarioError(f'{source}: a scenario is a YAML mapping, got {type(raw).__name__}')
    check_keys(raw, TOP_KEYS, '')
    missing = sorted(REQUIRED - set(raw))
    if missing:
        raise fail(missing[0], 'missing (required keys: ' + ', '.join(sorted(REQUIRED)) + ')')
    if isinstance(raw['version'], bool) or raw['version'] != SCHEMA_VERSION:
        raise fail('version', f'unsupported scenario version {shown(raw["version"])}; '
                   f'this is version {SCHEMA_VERSION}')
    for key in ('name', 'description'):
        value = raw.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (str, int, float))):
            raise fail(key, f'must be text, got a {type(value).__name__}')
    if raw.get('force') is not None and not isinstance(raw['force'], bool):
        raise fail('force', f'must be true or false, got {shown(raw["force"])}')


def _affordable(entries: int, what: str) -> None:
    if entries > MAX_GRAPH_ENTRIES:
        raise fail('graph', f'{what} has {entries} in-neighbour entries to build, more than the limit '
                   f'{MAX_GRAPH_ENTRIES}; use fewer agents or give the graph explicitly')


def _explicit(hood: Any, n: int) -> graphs.Digraph:
    if not isinstance(hood, Mapping):
        raise fail('graph.in_neighbours', 'must map agent ids to lists of in-neighbours')
    checked: dict[int, list[int]] = {}
    for key, row in hood.items():
        agent = agent_id(key, n, f'graph.in_neighbours.{key_name(key)}')
        where = f'graph.in_neighbours.{agent}'
        if agent in checked:
            raise fail(where, f'agent {agent} is listed twice')
        if isinstance(row, (str, bytes)) or not isinstance(row, Sequence):
            raise fail(where, f'must be a list of agent ids, got {shown(row)}')
        checked[agent] = [agent_id(j, n, f'{where}[{index}]') for index, j in enumerate(row)]
    return graphs.from_in_neighbours(checked, n=n)


def _make_graph(kind: str, raw: Mapping[str, Any], n: int, seed: int, base_dir: Path) -> graphs.Digraph:
    if kind in ('circulant', 'undirected_circulant'):
        k = integer(raw, 'k', minimum=0, path='graph.k')
        _affordable(n * min(k, n) * (2 if kind == 'undirected_circulant' else 1), f'{kind} with n={n}, k={k}')
        return graphs.circulant(n, k) if kind == 'circulant' else graphs.undirected_circulant(n, k)
    if kind == 'complete':
        _affordable(n * (n - 1), f'complete with n={n}')
        return graphs.complete(n)
    if kind == 'erdos_renyi':
        p = number(raw, 'p', path='graph.p')
        graph_seed = integer(raw, 'seed', minimum=0, path='graph.seed') if 'seed' in raw else seed
        _affordable(n * n, f'erdos_renyi with n={n} (n^2 draws)')
        return graphs.erdos_renyi(n, p, np.random.default_rng(graph_seed))
    if kind == 'file':
        if not isinstance(raw['path'], str) or not raw['path']:
            raise fail('graph.path', f'must be a file name, got {shown(raw["path"])}')
        return graphs.load_graph_file(base_dir / raw['path'])  # an absolute path replaces base_dir
    return _explicit(raw['in_neighbours'], n)


def read_graph(raw: Any, n: int, seed: int, base_dir: Path) -> graphs.Digraph:
    """The ``graph`` section: a generated, file or explicit digraph on agents ``1..n``."""
    if not isinstance(raw, Mapping) or 'type' not in raw:
        raise fail('graph', f'must be a mapping with key type ({", ".join(GRAPH_KEYS)})')
    kind = raw['type']
    if not isinstance(kind, str) or kind not in GRAPH_KEYS:
        raise fail('graph.type', f'unknown graph type {shown(kind)}; known: {", ".join(GRAPH_KEYS)}')
    check_keys(raw, GRAPH_KEYS[kind] | {'type'}, 'graph')
    missing = sorted(GRAPH_KEYS[kind] - {'seed'} - set(raw))
    if missing:
        raise fail(f'graph.{missing[0]}', f'graph type {kind} needs key {missing[0]}')
    try:
        graph = _make_graph(kind, raw, n, seed, base_dir)
    except ScenarioError:
        raise
    except FtrcError as err:
        raise fail('graph', str(err)) from None
    if graph.n != n:
        raise fail('graph', f'the graph has {graph.n} agents but n is {n}')
    return graph


def read_initial_states(raw: Any, n: int, seed: int) -> np.ndarray:
    """``initial_states``: n finite numbers, or ``{uniform: [low, high], seed: s}`` (a seeded draw)."""
    if isinstance(raw, list):
        if len(raw) != n:
            raise fail('initial_states', f'has {len(raw)} values, expected n={n}')
        for index, value in enumerate(raw):
            if not is_finite_number(value):
                raise fail(f'initial_states[{index}]', f'must be a finite number, got {shown(value)}')
        return np.array(raw, dtype=np.float64)
    if isinstance(raw, Mapping):
        check_keys(raw, frozenset({'uniform', 'seed'}), 'initial_states')
        bounds = raw.get('uniform')
        if (not isinstance(bounds, list) or len(bounds) != 2 or not all(map(is_finite_number, bounds))
                or bounds[0] > bounds[1] or not math.isfinite(float(bounds[1]) - float(bounds[0]))):
            raise fail('initial_states.uniform', f'must be [low, high], finite, with low <= high, '
                       f'got {shown(bounds)}')
        state_seed = integer(raw, 'seed', minimum=0, path='initial_states.seed') if 'seed' in raw else seed
        low, high = float(bounds[0]) + 0.0, float(bounds[1]) + 0.0  # [0.0, -0.0] is the interval [0, 0]
        return np.random.default_rng(state_seed).uniform(low, high, size=n)
    raise fail('initial_states', f'must be a list of n numbers or {{uniform: [low, high]}}, got {shown(raw)}')


def read_law(raw: Mapping[str, Any]) -> tuple[int, float, Protocol, GFunction]:
    """``f``, ``alpha``, ``protocol`` and ``g`` (ARC-P and linear exchange states: g must be identity)."""
    f = integer(raw, 'f', minimum=0)
    alpha = number(raw, 'alpha', positive=True)
    chosen = raw.get('protocol', 'ftrc')
    known = [p.value for p in Protocol]
    if not isinstance(chosen, str) or chosen not in known:
        raise fail('protocol', f'unknown protocol {shown(chosen)}; known: ' + ', '.join(known))
    protocol = Protocol(chosen)
    try:
        g = make_g(raw.get('g', 'paper' if protocol is Protocol.FTRC else 'identity'))
    except FtrcError as err:
        raise fail('g', str(err)) from None
    if protocol is not Protocol.FTRC and not g.is_identity:
        raise fail('g', f'protocol {protocol.value} exchanges states: g must be identity')
    return f, alpha, protocol, g


def read_deadband(raw: Mapping[str, Any]) -> float:
    """``deadband`` [units of g], finite, >= 0: rule (f) of :mod:`ftrc_core.protocol`; default 0."""
    return number(raw, 'deadband', minimum=0.0) if 'deadband' in raw else 0.0


def read_timing(raw: Mapping[str, Any]) -> tuple[float, float]:
    """The control step ``dt`` [s] (from ``dt_s`` or ``rate_hz``, default 100 Hz) and ``duration_s`` [s]."""
    if 'rate_hz' in raw and 'dt_s' in raw:
        raise fail('rate_hz', 'give rate_hz or dt_s, not both')
    if 'dt_s' in raw:
        dt, key = number(raw, 'dt_s', positive=True), 'dt_s'
    elif 'rate_hz' in raw:
        dt, key = 1.0 / number(raw, 'rate_hz', positive=True), 'rate_hz'
    else:
        dt, key = DEFAULT_DT_S, 'rate_hz'
    duration = number(raw, 'duration_s', positive=True)
    if duration < dt:
        raise fail('duration_s', f'{duration} s is shorter than one control step ({dt} s)')
    if duration / dt > MAX_STEPS:
        raise fail(key, f'{duration} s at a step of {dt:.3g} s is {duration / dt:.3g} control steps, '
                   f'more than the limit {MAX_STEPS}')
    return dt, duration


def _signals(entry: Mapping[str, Any], kind: str, where: str, agent: int, graph: graphs.Digraph,
             initial: np.ndarray) -> tuple[dict[str, object], dict[int, Mapping[str, object]]]:
    """The default signal and the per-recipient ones (a ``split`` expanded) of one adversary."""
    default_signal = entry.get('signal', {'model': 'constant', 'value': float(initial[agent - 1])})
    out_neighbours = graph.out_of(agent)
    recipients: dict[int, Mapping[str, object]] = {}
    if isinstance(default_signal, Mapping) and default_signal.get('model') == 'split':
        if kind != 'byzantine':
            raise fail(f'{where}.signal', "model 'split' sends different values to "
                       "different recipients: it needs kind: byzantine")
        check_keys(default_signal, frozenset({'model', 'high', 'low'}), f'{where}.signal')
        if 'high' not in default_signal or 'low' not in default_signal:
            raise fail(f'{where}.signal', "model 'split' needs keys high and low")
        signal = validate_signal(default_signal['high'], f'{where}.signal.high')  # the default: high
        low = validate_signal(default_signal['low'], f'{where}.signal.low')
        recipients.update(split_recipients(out_neighbours, signal, low))
    else:
        signal = validate_signal(default_signal, f'{where}.signal')
    listed = entry.get('recipients', {})
    if listed and kind != 'byzantine':
        raise fail(f'{where}.recipients', 'per-recipient signals need kind: byzantine')
    if not isinstance(listed, Mapping):
        raise fail(f'{where}.recipients', 'must map recipient agent ids to signals')
    for key, spec in listed.items():
        at = f'{where}.recipients.{key_name(key)}'
        recipient = agent_id(key, graph.n, at)
        if recipient not in out_neighbours:
            raise fail(at, f'agent {recipient} does not hear from agent {agent} in this graph')
        recipients[recipient] = validate_signal(spec, at)
    return signal, recipients


def _adversary(entry: Any, where: str, graph: graphs.Digraph, initial: np.ndarray) -> Adversary:
    if not isinstance(entry, Mapping):
        raise fail(where, 'must be a mapping with keys agent, kind, signal')
    check_keys(entry, ADVERSARY_KEYS, where)
    if 'agent' not in entry:
        raise fail(f'{where}.agent', 'missing')
    agent = agent_id(entry['agent'], graph.n, f'{where}.agent')
    kind = entry.get('kind', 'malicious')
    if not isinstance(kind, str) or kind not in ('malicious', 'byzantine'):
        raise fail(f'{where}.kind', f"must be 'malicious' or 'byzantine', got {shown(kind)}")
    try:
        signal, recipients = _signals(entry, kind, where, agent, graph, initial)
        state = validate_signal(entry['state'], f'{where}.state') if 'state' in entry else signal
    except ScenarioError:
        raise
    except FtrcError as err:
        raise ScenarioError(str(err)) from None
    return Adversary(agent=agent, kind=kind, signal=signal, recipients=recipients, state=state)


def read_adversaries(raw: Any, graph: graphs.Digraph, initial: np.ndarray) -> tuple[Adversary, ...]:
    """``adversaries``, sorted by agent; at least one agent must stay normal."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise fail('adversaries', 'must be a list')
    out: dict[int, Adversary] = {}
    for index, entry in enumerate(raw):
        adversary = _adversary(entry, f'adversaries[{index}]', graph, initial)
        if adversary.agent in out:
            raise fail(f'adversaries[{index}].agent', f'agent {adversary.agent} is an adversary twice')
        out[adversary.agent] = adversary
    if len(out) == graph.n:
        raise fail('adversaries', 'every agent is an adversary: no normal agent is left')
    return tuple(out[agent] for agent in sorted(out))


def read_epsilon(raw: Any, alpha: float, dt: float, graph: graphs.Digraph,
                 adversaries: tuple[Adversary, ...]) -> float:
    """``analysis.epsilon``, by default the derived band of :func:`ftrc_core.bands.default_epsilon`.

    The default allows :data:`~ftrc_core.bands.DEFAULT_LATENCY_STEPS` of latency (so that the simulator
    and the live monitor judge with one band) over the hops between normal agents (``docs/verdicts.md``).
    """
    analysis = {} if raw is None else raw
    if not isinstance(analysis, Mapping):
        raise fail('analysis', f'must be a mapping, got {shown(analysis)}')
    check_keys(analysis, ANALYSIS_KEYS, 'analysis')
    if 'epsilon' in analysis:
        return number(analysis, 'epsilon', positive=True, path='analysis.epsilon')
    bad = {a.agent for a in adversaries}
    normal = [i for i in range(1, graph.n + 1) if i not in bad]
    return default_epsilon(alpha, dt, DEFAULT_LATENCY_STEPS, graph_hops(graph, normal))


def read_bag(raw: Any) -> dict[str, Any]:
    """``bag``: what the monitor records, with ``record: true`` and ``storage: mcap`` by default."""
    section = {} if raw is None else raw
    if not isinstance(section, Mapping):
        raise fail('bag', f'must be a mapping, got {shown(section)}')
    check_keys(section, BAG_KEYS, 'bag')
    bag = {'record': True, 'storage': 'mcap', **section}
    if not isinstance(bag['storage'], str) or bag['storage'] not in ('mcap', 'sqlite3'):
        raise fail('bag.storage', f"must be 'mcap' or 'sqlite3', got {shown(bag['storage'])}")
    return bag


__all__ = ['ADVERSARY_KEYS', 'ANALYSIS_KEYS', 'BAG_KEYS', 'DEFAULT_DT_S', 'GRAPH_KEYS', 'MAX_AGENTS',
           'MAX_GRAPH_ENTRIES', 'MAX_STEPS', 'REQUIRED', 'SCHEMA_VERSION', 'TOP_KEYS', 'Adversary',
           'agent_id', 'check_keys', 'fail', 'integer', 'is_finite_number', 'key_name', 'number',
           'read_adversaries', 'read_bag', 'read_deadband', 'read_epsilon', 'read_graph',
           'read_initial_states', 'read_law', 'read_timing', 'read_top', 'shown']
