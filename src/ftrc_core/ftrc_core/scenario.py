"""Scenario files: one versioned YAML file that fully determines a run.

The runner, the simulator and the offline analysis all read scenarios with
:func:`load_scenario`, which validates every key and refuses, naming the key
and the reason, anything malformed, and anything that breaks a hypothesis of
Theorem 5 (a graph that is not (2F+1)-robust, an adversary set that is not
F-local) unless ``force`` is set.  See ``docs/scenario.md`` for the schema.

A run applies its overrides with :meth:`Scenario.with_overrides` and embeds
:meth:`Scenario.run_yaml`, a self-contained text that
:func:`parse_scenario_text` reads back without the original file's folder.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import graphs
from . import scenario_schema as schema
from .errors import ScenarioError, SignalError, UnsoundScenarioError
from .gfunctions import GFunction
from .protocol import Protocol
from .robustness import MAX_EXACT_N, f_local_violations, robustness
from .scenario_schema import SCHEMA_VERSION, Adversary
from .traces import BagLoader, embed_traces
from .yaml_io import load_yaml_document, load_yaml_file, load_yaml_value


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario.  Build it with :func:`load_scenario` or :func:`parse_scenario`."""

    raw: Mapping[str, Any]
    source: str
    name: str
    description: str
    graph: graphs.Digraph
    protocol: Protocol
    f: int
    alpha: float
    g: GFunction
    dt_s: float
    duration_s: float
    seed: int
    initial_states: np.ndarray
    adversaries: tuple[Adversary, ...]
    epsilon: float
    bag: Mapping[str, Any]
    force: bool
    warnings: tuple[str, ...]
    base_dir: Path | None = None
    deadband: float = 0.0  #: the input kernel's dead zone, rule (f) of :mod:`ftrc_core.protocol` [units of g]

    @property
    def n(self) -> int:
        return self.graph.n

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.dt_s

    @property
    def adversary_ids(self) -> tuple[int, ...]:
        return tuple(sorted(a.agent for a in self.adversaries))

    @property
    def normal_ids(self) -> tuple[int, ...]:
        bad = set(self.adversary_ids)
        return tuple(i for i in range(1, self.n + 1) if i not in bad)

    @property
    def tolerance(self) -> float:
        """Allowed overshoot of condition (i) of Definition 6: ``alpha dt`` [state units].

        Between two samples an agent moves by ``u dt`` with ``|u| <= alpha``
        (eq. (3)), so a sampled run can leave ``[m(0), M(0)]`` by one step.
        """
        return self.alpha * self.dt_s

    @property
    def sampling_band(self) -> float:
        """``2 alpha dt`` [state units]: two agents that agree but chatter in opposite phase are this far
        apart.  Reported beside epsilon in ``summary.json``; epsilon, not this band, judges consensus."""
        return 2.0 * self.tolerance

    @property
    def steps(self) -> int:
        """Number of control steps in ``duration_s``."""
        return round(self.duration_s / self.dt_s)

    def adversary(self, agent: int) -> Adversary | None:
        return next((a for a in self.adversaries if a.agent == agent), None)

    def with_overrides(self, overrides: Mapping[str, object]) -> Scenario:
        """This scenario with dotted keys set (a None value removes the key), validated again.

        For ``--storage`` (``{'bag.storage': 'sqlite3'}``), the command-line
        overrides, and a node whose ROS parameter overrides a scenario value.
        ``force`` carries over unless ``overrides`` sets it.  The soundness
        warnings are emitted again only if the graph, F or the adversary set
        changed.

        Raises
        ------
        ScenarioError
            The changed scenario is invalid; the message names the source and the key.
        """
        raw: dict[str, Any] = copy.deepcopy(dict(self.raw))
        for dotted, value in overrides.items():
            _set_dotted(raw, dotted, copy.deepcopy(value))
        force = True if self.force and 'force' not in overrides else None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            try:
                changed = parse_scenario(raw, source=self.source, base_dir=self.base_dir, force=force)
            except UnsoundScenarioError:
                raise
            except ScenarioError as err:
                raise _located(err, self.source) from None
        if (changed.graph, changed.f, changed.adversary_ids) != (self.graph, self.f, self.adversary_ids):
            for caught_warning in caught:
                warnings.warn(str(caught_warning.message), caught_warning.category, stacklevel=2)
        return changed

    def run_yaml(self) -> str:
        """The self-contained YAML of what runs, for ``<out>/scenario.yaml`` and the bag.

        The raw mapping with the overrides applied, ``force: true`` when the
        run was forced, and a ``graph: {type: file}`` replaced by its explicit
        in-neighbours, so that :func:`parse_scenario_text` reads it back with
        no base folder.  No YAML anchors or aliases.
        """
        raw: dict[str, Any] = copy.deepcopy(dict(self.raw))
        graph = raw.get('graph')
        if isinstance(graph, Mapping) and graph.get('type') == 'file':
            raw['graph'] = {'type': 'explicit',
                            'in_neighbours': {i: list(self.graph.in_of(i)) for i in range(1, self.n + 1)}}
        if self.force:
            raw['force'] = True
        return yaml.dump(raw, Dumper=_PlainDumper, sort_keys=False)

    def to_yaml(self) -> str:
        """The same text as :meth:`run_yaml`."""
        return self.run_yaml()


class _PlainDumper(yaml.SafeDumper):
    """Writes repeated objects out in full: no anchors or aliases."""

    def ignore_aliases(self, data: object) -> bool:
        return True


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, str]) -> dict[str, Any]:
    """Apply ``--set key=value`` overrides; dotted keys reach into sections.

    Values are parsed as YAML (within the limits of :mod:`.yaml_io`), so
    ``--set alpha=5`` sets a number; an empty or null value (``--set
    dt_s=``) removes the key.

    >>> apply_overrides({'graph': {'type': 'circulant', 'k': 11}}, {'graph.k': '7'})['graph']['k']
    7
    """
    out: dict[str, Any] = copy.deepcopy(dict(raw))
    for dotted, text in overrides.items():
        _set_dotted(out, dotted, load_yaml_value(text, source=f'--set {dotted}', what='override value'))
    return out


def _set_dotted(raw: dict[str, Any], dotted: str, value: object) -> None:
    """Set ``raw[a][b]...`` for ``dotted`` = ``a.b...``, creating sections; None removes the key."""
    parts = dotted.split('.')
    cursor = raw
    for depth, part in enumerate(parts[:-1]):
        nxt = cursor.get(part)
        if nxt is None:
            nxt = {}
            cursor[part] = nxt
        if not isinstance(nxt, dict):
            raise schema.fail('.'.join(parts[:depth + 1]), f'cannot set {dotted}: not a section')
        cursor = nxt
    if value is None:
        cursor.pop(parts[-1], None)
    else:
        cursor[parts[-1]] = value


def _embedded_adversaries(raw: Mapping[str, Any], base_dir: Path, bag_loader: BagLoader | None) -> object:
    """The ``adversaries`` section with every file or bag trace read in and replaced by its samples."""
    try:
        return embed_traces(raw.get('adversaries'), 'adversaries', base_dir=base_dir, bag_loader=bag_loader)
    except SignalError as err:
        raise ScenarioError(str(err)) from None


def parse_scenario(raw: Any, *, source: str = '<scenario>', base_dir: Path | None = None,
                   force: bool | None = None, bag_loader: BagLoader | None = None) -> Scenario:
    """Validate a scenario mapping and build a :class:`Scenario`.

    Parameters
    ----------
    raw
        The mapping read from YAML.
    source
        Where it came from (used in messages).
    base_dir
        Folder against which relative paths (graph files, trace files and
        bags) resolve; default the working directory.
    force
        Run an unsound scenario anyway (overrides the file's ``force`` key).
    bag_loader
        Reads a topic of a recorded bag for a ``{model: trace, bag: ...}``
        signal (:data:`.traces.BagLoader`); without it such a trace is refused.

    Raises
    ------
    ScenarioError
        Malformed input, naming the key.
    UnsoundScenarioError
        A hypothesis of Theorem 5 fails and ``force`` is not set.
    """
    schema.read_top(raw, source)
    n = schema.integer(raw, 'n', minimum=2, maximum=schema.MAX_AGENTS)
    seed = schema.integer(raw, 'seed', minimum=0) if 'seed' in raw else 0
    folder = base_dir or Path.cwd()
    graph = schema.read_graph(raw['graph'], n, seed, folder)
    f, alpha, protocol, g = schema.read_law(raw)
    deadband = schema.read_deadband(raw)
    dt, duration = schema.read_timing(raw)
    initial = schema.read_initial_states(raw['initial_states'], n, seed)
    embedded = _embedded_adversaries(raw, folder, bag_loader)
    adversaries = schema.read_adversaries(embedded, graph, initial)
    epsilon = schema.read_epsilon(raw.get('analysis'), alpha, dt, graph, adversaries)
    bag = schema.read_bag(raw.get('bag'))
    forced = bool(raw.get('force')) if force is None else force
    problems = soundness_problems(graph, f, [a.agent for a in adversaries])
    if problems and not forced:
        raise UnsoundScenarioError(
            f'{source}: unsound scenario (Theorem 5 assumes a (2F+1)-robust graph and an F-local '
            'adversary set): ' + '; '.join(problems) + '. Set force: true (or --force) to run it anyway.',
        )
    for problem in problems:
        warnings.warn(f'{source}: running an unsound scenario: {problem}', stacklevel=2)
    stored = copy.deepcopy(dict(raw))
    if 'adversaries' in stored:
        stored['adversaries'] = copy.deepcopy(embedded)  # traces inline: run_yaml needs no other file
    return Scenario(
        raw=stored, source=source, name=str(raw.get('name') or Path(source).stem),
        description=str(raw.get('description') or ''), graph=graph, protocol=protocol, f=f,
        alpha=alpha, g=g, dt_s=dt, duration_s=duration, seed=seed, initial_states=initial,
        adversaries=adversaries, epsilon=epsilon, bag=bag, force=forced, warnings=tuple(problems),
        base_dir=base_dir, deadband=deadband,
    )


def soundness_problems(graph: graphs.Digraph, f: int, adversaries: list[int]) -> list[str]:
    """Hypotheses of Theorem 5 that fail, as sentences (empty when sound).

    Graphs larger than the exact limit are not checked for robustness (the
    returned list then says so only through a warning).
    """
    problems = []
    if graph.n <= MAX_EXACT_N:
        result = robustness(graph)
        if result.r < 2 * f + 1:
            problems.append(
                f'the graph is {result.r}-robust but F={f} needs {2 * f + 1}-robust (Theorem 5); '
                f'the largest F it supports is {max(result.max_f, 0) if result.r >= 1 else "none"}; '
                f'witness sets {list(result.witness[0])} and {list(result.witness[1])} are not '
                f'{result.r + 1}-reachable',
            )
    else:
        warnings.warn(f'n={graph.n} > {MAX_EXACT_N}: (2F+1)-robustness is not checked', stacklevel=3)
    for violation in f_local_violations(graph, adversaries, f) if adversaries else ():
        problems.append(
            f'the adversary set is not {f}-local: agent {violation.agent} hears from '
            f'{len(violation.adversary_in_neighbours)} adversaries '
            f'{list(violation.adversary_in_neighbours)}',
        )
    return problems


def load_scenario(path: str | Path, *, overrides: Mapping[str, str] | None = None,
                  force: bool | None = None, bag_loader: BagLoader | None = None) -> Scenario:
    """Read, override and validate a scenario file.

    The file is read with :func:`.yaml_io.load_yaml_file` (hard limits on
    size, nesting and aliases); relative graph, trace and bag paths resolve
    against its folder; ``bag_loader`` as for :func:`parse_scenario`.

    Raises
    ------
    ScenarioError
        The file cannot be read, is not YAML, or fails validation; the
        message names the file and the key.
    """
    file = Path(path)
    raw = load_yaml_file(file)
    try:
        if overrides:
            raw = apply_overrides(raw, overrides)
        return parse_scenario(raw, source=str(file), base_dir=file.parent, force=force, bag_loader=bag_loader)
    except UnsoundScenarioError:
        raise
    except ScenarioError as err:
        raise _located(err, str(file)) from None


def parse_scenario_text(text: str, *, source: str = '<scenario text>', force: bool | None = None) -> Scenario:
    """Read and validate a scenario given as YAML text (a node's parameter, a bag's embedded scenario).

    Text has no folder: a ``graph: {type: file}`` must give an absolute
    path.  :meth:`Scenario.run_yaml` writes the graph out and the traces
    inline, so a run's embedded scenario always parses here.  The text is
    read with :func:`.yaml_io.load_yaml_document` (hard limits).

    Raises
    ------
    ScenarioError
        Not YAML, not a mapping, a relative graph file, or invalid; the
        message names ``source`` and the key.
    """
    raw = load_yaml_document(text, source=source)
    graph = raw.get('graph')
    if isinstance(graph, Mapping) and graph.get('type') == 'file' and 'path' in graph \
            and not Path(str(graph['path'])).is_absolute():
        raise _located(ScenarioError(f'{schema.shown(graph["path"])} is relative and a scenario given as '
                                     'text has no folder; give an absolute path or the explicit '
                                     'in_neighbours', key='graph.path'), source)
    try:
        return parse_scenario(raw, source=source, force=force)
    except UnsoundScenarioError:
        raise
    except ScenarioError as err:
        raise _located(err, source) from None


def _located(err: ScenarioError, source: str) -> ScenarioError:
    """``err`` with ``source`` in front of its message (once), keeping its key."""
    if str(err).startswith(source):
        return err
    located = ScenarioError(f'{source}: {err}')
    located.key = err.key
    return located


__all__ = ['SCHEMA_VERSION', 'Adversary', 'Scenario', 'apply_overrides', 'load_scenario', 'parse_scenario',
           'parse_scenario_text', 'soundness_problems']
