"""Our simulator against the authors' own code: ``FTRC.m`` of jusevitch/FTRC under GNU Octave.

:func:`main` runs ``FTRC(args)`` from the user's checkout of jusevitch/FTRC through
``tools/octave/ftrc_record.m`` (which writes what FTRC returns as CSV, ``%.17g``), builds the same run
as a scenario (the same graph, n, F, alpha, dt, g, dead zone and initial states; each misbehaving
agent a malicious ``trace`` of its recorded path), runs :func:`ftrc_core.simulator.simulate` and
compares V(t) at every sample, and every state too.

Alignment: FTRC.m's ``data(:, tt)`` is the state at ``t = (tt - 1) dt``, and
``data(:, tt + 1) = FTRC_step(data(:, tt))`` uses the adversaries' values of ``data(:, tt)``.  Row
``s`` of ``data.csv`` (step ``s = tt - 1``) becomes the trace sample at ``t = s dt`` (the
simulator's own times), which the sample-and-hold of :mod:`ftrc_core.traces` gives at step ``s``:
the adversaries' states are checked equal at every sample.

What FTRC.m fixes in its text (``maxsteps``, ``dt``, ``alpha``, the dead zone ``abs(sum) < .01``,
``g = @identity``) is read from the file itself (:func:`read_constants`); a file that says otherwise
is refused.  ``--steps`` runs a copy of FTRC.m in which only the line ``maxsteps = ...;`` differs;
``--seed`` a copy of the run folder with an ``rng.m`` that seeds Octave's generator instead of
``rng('shuffle')``.  The authors' files are never copied into this repository.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import re
import shutil
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ftrc_cli.common import REPO, CliError, run
from ftrc_core.analysis import extremes
from ftrc_core.protocol import Protocol, control_input, control_inputs
from ftrc_core.scenario import Scenario, load_scenario
from ftrc_core.simulator import SimulationResult, simulate
from ftrc_core.traces import write_csv_trace

TOOLS = REPO / 'tools' / 'octave'
#: The graph types of FTRC.m's makegraph this compares, and ours (both: agent i hears i-1, ..., i-k).
GRAPH_TYPES = {'kdir': 'circulant', 'kundir': 'undirected_circulant'}
DEFAULT_TOLERANCE = 1e-12  #: largest |V_ours - V_theirs| still called equal [state units]
EXIT_DIFFERENT = 1
_CONSTANTS = {  # name: pattern of its one line in FTRC.m
    'maxsteps': r'^\s*maxsteps\s*=\s*(\d+)\s*;', 'dt': r'^\s*dt\s*=\s*([-+.\deE]+)\s*;',
    'alpha': r'^\s*alpha\s*=\s*([-+.\deE]+)\s*;', 'deadband': r'^\s*if\s+abs\(sum\)\s*<\s*([-+.\deE]+)\s*$',
    'g': r'^\s*g\s*=\s*@(\w+)\s*;'}


@dataclass(frozen=True, slots=True)
class Constants:
    """What FTRC.m fixes in its text: steps, dt [s], alpha [state units / s], dead zone [state units]."""

    maxsteps: int
    dt: float
    alpha: float
    deadband: float


@dataclass(frozen=True, slots=True)
class Record:
    """What FTRC returned: ``states[s]`` = ``data(:, s + 1)'``, the (n,) state at ``t = s dt``."""

    states: np.ndarray
    normal: tuple[int, ...]
    misbehaving: tuple[int, ...]
    f: int
    adjacency: np.ndarray

    @property
    def n(self) -> int:
        return int(self.states.shape[1])

    def in_neighbours(self, agent: int) -> tuple[int, ...]:
        """Whom ``agent`` (1-based) hears in FTRC: ``find(A(agent, :))``."""
        return tuple(int(j) + 1 for j in np.flatnonzero(self.adjacency[agent - 1]))

    def v(self) -> np.ndarray:
        """FTRC's V(t) = max - min over the normal agents, at every sample."""
        return extremes(self.states[:, np.asarray(self.normal) - 1])[2]


def read_constants(ftrc_m: Path) -> Constants:
    """The constants of FTRC.m, each from its one line; refused if missing, repeated or unsupported."""
    text = ftrc_m.read_text(encoding='utf-8', errors='replace')
    found: dict[str, str] = {}
    for name, pattern in _CONSTANTS.items():
        hits = re.findall(pattern, text, flags=re.MULTILINE)
        if len(hits) != 1:
            raise CliError(f'{ftrc_m}: expected one line matching {pattern!r} ({name}), found {len(hits)}: '
                           'not the FTRC.m this compares against')
        found[name] = hits[0]
    if found['g'] != 'identity':
        raise CliError(f'{ftrc_m}: g = @{found["g"]}; only g = @identity is compared')
    return Constants(int(found['maxsteps']), float(found['dt']), float(found['alpha']),
                     float(found['deadband']))


def _rows(path: Path) -> tuple[list[str], list[list[float]]]:
    """A CSV file's header and numeric rows; errors name the file and the row (the header is row 1)."""
    try:
        with path.open(newline='', encoding='utf-8') as handle:
            lines = list(csv.reader(handle))
    except OSError as err:
        raise CliError(f'{path}: cannot read ({err.strerror or err})') from None
    if not lines:
        raise CliError(f'{path}: empty (expected a header row)')
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        if len(line) != len(lines[0]):
            raise CliError(f'{path}: row {number} has {len(line)} cells, the header {len(lines[0])}')
        try:
            rows.append([float(cell) for cell in line])
        except ValueError:
            raise CliError(f'{path}: row {number}: not all numbers ({",".join(line)[:60]!r})') from None
    return lines[0], rows


def _ids(path: Path, n: int) -> tuple[int, ...]:
    header, rows = _rows(path)
    ids = tuple(int(row[0]) for row in rows)
    if header != ['agent'] or any(not 1 <= i <= n or i != row[0] for i, row in zip(ids, rows, strict=True)):
        raise CliError(f'{path}: expected a column "agent" of ids in 1..{n}')
    return ids


def read_record(folder: Path) -> Record:
    """The CSV files ``tools/octave/ftrc_record.m`` wrote into ``folder`` (its docstring has the layout)."""
    header, rows = _rows(folder / 'data.csv')
    n = len(header) - 1
    if n < 2 or header != ['step', *(f'x{i}' for i in range(1, n + 1))] or not rows:
        raise CliError(f'{folder / "data.csv"}: expected a header step,x1,...,xn and at least one row')
    table = np.array(rows)
    if not np.array_equal(table[:, 0], np.arange(len(rows))) or not np.isfinite(table).all():
        raise CliError(f'{folder / "data.csv"}: steps must be 0, 1, 2, ... and every state finite')
    normal, misbehaving = _ids(folder / 'normal.csv', n), _ids(folder / 'misbehaving.csv', n)
    if sorted(normal + misbehaving) != list(range(1, n + 1)) or not normal:
        raise CliError(f'{folder}: normal.csv and misbehaving.csv must split the agents 1..{n}')
    a_header, adjacency = _rows(folder / 'adjacency.csv')
    if len(a_header) != n or len(adjacency) != n:
        raise CliError(f'{folder / "adjacency.csv"}: expected {n} rows of {n} columns')
    _, f_rows = _rows(folder / 'F.csv')
    if len(f_rows) != 1 or f_rows[0][0] < 0 or f_rows[0][0] != int(f_rows[0][0]):
        raise CliError(f'{folder / "F.csv"}: expected one row with an integer F >= 0')
    return Record(table[:, 1:].copy(), normal, tuple(sorted(misbehaving)), int(f_rows[0][0]),
                  np.array(adjacency) != 0)


def scenario_document(record: Record, constants: Constants, graph: str, k: int,
                      trace_file: str) -> dict[str, object]:
    """The scenario of FTRC's run: its graph, n, F, alpha, dt, g, dead zone, initial states, adversaries."""
    steps = record.states.shape[0] - 1
    adversaries = [{'agent': a, 'kind': 'malicious',
                    'signal': {'model': 'trace', 'file': trace_file, 'column': f'x{a}'}}
                   for a in record.misbehaving]
    return {'version': 1, 'name': 'octave_compare',
            'description': "the authors' FTRC.m (jusevitch/FTRC) run under GNU Octave, replayed",
            'n': record.n, 'graph': {'type': graph, 'k': k}, 'protocol': 'ftrc', 'f': record.f,
            'alpha': constants.alpha, 'g': 'identity', 'dt_s': constants.dt,
            'duration_s': steps * constants.dt,
            'deadband': constants.deadband, 'initial_states': [float(x) for x in record.states[0]],
            'adversaries': adversaries, 'force': True}


def write_scenario(record: Record, constants: Constants, graph: str, k: int, folder: Path) -> Path:
    """``folder/scenario.yaml`` and its trace file ``folder/adversaries.csv`` (t = s dt, full precision)."""
    times = np.arange(record.states.shape[0], dtype=np.float64) * constants.dt  # the simulator's times
    write_csv_trace(folder / 'adversaries.csv', times,
                    {f'x{a}': record.states[:, a - 1] for a in record.misbehaving})
    path = folder / 'scenario.yaml'
    document = scenario_document(record, constants, graph, k, 'adversaries.csv')
    path.write_text(yaml.safe_dump(document, sort_keys=False, width=1000), encoding='utf-8')
    return path


def graph_differences(scenario: Scenario, record: Record) -> list[str]:
    """Agents whose in-neighbours differ between our graph and FTRC's adjacency (empty: the same)."""
    agents = range(1, record.n + 1)
    pairs = [(i, sorted(scenario.graph.in_of(i)), list(record.in_neighbours(i))) for i in agents]
    return [f'agent {i} hears {ours} here, {theirs} in FTRC' for i, ours, theirs in pairs if ours != theirs]


def authors_sum(own: float, received: np.ndarray, f: int) -> float:
    """FTRC_step's sum in its order: the kept larger values descending, then the smaller ascending."""
    upper = sorted((float(x) for x in received if x > own), reverse=True)[f:]
    lower = sorted(float(x) for x in received if x < own)[f:]
    total = 0.0
    for value in upper + lower:
        total += value - own
    return total


def first_difference(ours: np.ndarray, theirs: np.ndarray) -> int | None:
    """The first row where two arrays differ in any bit pattern of value (None: equal throughout)."""
    rows = np.flatnonzero((ours != theirs).reshape(ours.shape[0], -1).any(axis=1))
    return int(rows[0]) if rows.size else None


def diagnose(record: Record, ours: np.ndarray, step: int, constants: Constants) -> list[dict[str, object]]:
    """Why the states first differ at ``step``: each differing agent's two sums at step - 1."""
    x = record.states[step - 1]
    found: list[dict[str, object]] = []
    for i in record.normal:
        if ours[step, i - 1] == record.states[step, i - 1]:
            continue
        received = x[np.asarray(record.in_neighbours(i)) - 1]
        ascending, _ = control_input(Protocol.ARCP, own_value=float(x[i - 1]), received=received.tolist(),
                                     f=record.f, alpha=1.0)
        found.append({'agent': i, 'sum_ftrc_m_order': authors_sum(float(x[i - 1]), received, record.f),
                      'sum_ascending': ascending, 'deadband': constants.deadband})
    return found


def sum_orders(record: Record, constants: Constants) -> dict[str, object]:
    """The two orders of summing at every step of FTRC's run: how far apart, how near the dead zone's edge.

    FTRC.m adds the kept larger differences descending, then the smaller ascending (``ones' * v``);
    the kernel adds them all ascending.  The inputs, hence the states, agree while no sum lies
    within that gap of ``+-deadband`` (or of 0 without a dead zone).
    """
    x, f, edge = record.states[:-1], record.f, constants.deadband
    table = np.array([np.asarray(record.in_neighbours(i)) - 1 for i in record.normal])  # (m, d)
    own = x[:, np.asarray(record.normal) - 1].reshape(-1)
    received = x[:, table].reshape(own.size, -1).T.copy()  # column (step, agent), the kernel's layout
    ours = control_inputs(Protocol.ARCP, own, received, f, 1.0)
    theirs = np.array([authors_sum(float(own[c]), received[:, c], f) for c in range(own.size)])
    decided = [np.where(np.abs(s) < edge, 0.0, np.sign(s)) for s in (ours, theirs)]
    return {'evaluations': int(own.size), 'sums_differing': int((ours != theirs).sum()),
            'max_abs_sum_difference': float(np.abs(ours - theirs).max(initial=0.0)),
            'closest_to_edge': float(np.abs(np.abs(theirs) - edge).min(initial=np.inf)),
            'in_dead_zone': int((np.abs(theirs) < edge).sum()),
            'decisions_differing': int((decided[0] != decided[1]).sum())}


def compare(record: Record, result: SimulationResult, constants: Constants,
            tolerance: float) -> dict[str, object]:
    """V(t) and the states of both runs, sample by sample; ``equal`` when max |dV| <= ``tolerance``."""
    assert result.states is not None
    theirs_v, ours_v = record.v(), result.v
    dv = np.abs(ours_v - theirs_v)
    first_v = first_difference(ours_v, theirs_v)
    normal, bad = np.asarray(record.normal) - 1, np.asarray(record.misbehaving) - 1
    first_x = first_difference(result.states[:, normal], record.states[:, normal])
    out: dict[str, object] = {
        'samples': int(theirs_v.size), 'max_abs_dv': float(dv.max()), 'tolerance': tolerance,
        'equal': bool(dv.max() <= tolerance), 'v_bit_for_bit': first_v is None,
        'first_v_difference': None if first_v is None else
        {'sample': first_v, 't_s': first_v * constants.dt, 'v_ours': float(ours_v[first_v]),
         'v_theirs': float(theirs_v[first_v]), 'samples_differing': int((ours_v != theirs_v).sum())},
        'states_bit_for_bit': first_x is None,
        'max_abs_dx_normal': float(np.abs(result.states[:, normal] - record.states[:, normal]).max()),
        'adversaries_replayed_exactly': bool(np.array_equal(result.states[:, bad], record.states[:, bad])),
    }
    if first_x is not None:
        out['first_state_difference'] = {'sample': first_x, 't_s': first_x * constants.dt,
                                         'agents': diagnose(record, result.states, first_x, constants)}
    return out


def octave_copy(authors: Path, work: Path, steps: int | None, seed: int | None, maxsteps: int) -> None:
    """The run folder ``work`` (Octave's current folder, first on its path): what differs from FTRC.m."""
    work.mkdir(parents=True, exist_ok=True)
    if steps is not None and steps != maxsteps:
        text = (authors / 'FTRC.m').read_text(encoding='utf-8')
        line = re.compile(_CONSTANTS['maxsteps'].replace(r'(\d+)', r'\d+'), flags=re.MULTILINE)
        (work / 'FTRC.m').write_text(line.sub(f'maxsteps = {steps};', text, count=1), encoding='utf-8')
    if seed is not None:  # rng('shuffle') becomes a fixed seed of the uniform generator (rand, randperm)
        rng_m = f"function rng(varargin)\n  rand('twister', {seed});\nend\n"
        (work / 'rng.m').write_text(rng_m, encoding='utf-8')


def _quoted(path: Path) -> str:
    return "'" + str(path.resolve()).replace("'", "''") + "'"


def run_octave(octave: str, authors: Path, work: Path, record_dir: Path, n: int, k: int, kind: str) -> None:
    """FTRC(args) through ftrc_record.m, Octave's output passed on to stderr; its error is a CliError."""
    record_dir.mkdir(parents=True, exist_ok=True)
    command = (f"warning('off', 'Octave:shadowed-function'); addpath({_quoted(authors)}); "
               f"addpath({_quoted(TOOLS)}); ftrc_record({n}, {k}, '{kind}', {_quoted(record_dir)});")
    argv = [octave, '--norc', '--quiet', '--no-history', '--no-window-system', '--eval', command]
    pipe = subprocess.PIPE
    with subprocess.Popen(argv, cwd=work, stdout=pipe, stderr=subprocess.STDOUT, text=True) as child:
        assert child.stdout is not None
        tail: list[str] = []
        for line in child.stdout:
            print(f'octave: {line.rstrip()}', file=sys.stderr, flush=True)
            tail = [*tail[-4:], line.strip()]
    if child.returncode != 0:
        raise CliError(f'octave exited with {child.returncode}: ' + ' | '.join(t for t in tail if t))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add = parser.add_argument
    add('--authors', type=Path, required=True, metavar='DIR',
        help='a checkout of jusevitch/FTRC (the folder of FTRC.m)')
    add('--n', type=int, default=15, help='args.n, the number of agents (default 15, as in the README)')
    add('--k', type=int, default=11, help='args.k of the k-circulant graph (default 11, the paper\'s)')
    add('--type', choices=sorted(GRAPH_TYPES), default='kdir', help='args.type (default kdir)')
    add('--steps', type=int, help="run a copy of FTRC.m with maxsteps = STEPS (default: FTRC.m's own)")
    add('--seed', type=int, help="seed Octave's generator instead of rng('shuffle') (default: shuffle)")
    add('--tolerance', type=float, default=DEFAULT_TOLERANCE,
        help='largest |V_ours - V_theirs| called equal (default 1e-12)')
    add('--octave', default='octave-cli', help='the Octave interpreter (default octave-cli)')
    add('--from-record', type=Path, metavar='FOLDER', help="compare a saved record (FOLDER/octave) again, "
        'without running Octave')
    add('--out', type=Path, help='output folder (default out/octave_compare/<UTC time>)')
    add('--json', action='store_true', help='print one JSON object instead of text')


def _checked(args: argparse.Namespace) -> tuple[Constants, str | None]:
    """Constants of the authors' FTRC.m and the Octave executable; bad input is a CliError."""
    if not (args.authors / 'FTRC.m').is_file():
        raise CliError(f'--authors {args.authors}: no FTRC.m there (expected a checkout of jusevitch/FTRC)')
    if args.n < 2 or args.k < 1 or (args.steps is not None and args.steps < 1) or not args.tolerance >= 0:
        raise CliError('--n must be >= 2, --k and --steps >= 1, --tolerance >= 0')
    constants = read_constants(args.authors / 'FTRC.m')
    if args.from_record is not None:
        return constants, None
    octave = shutil.which(args.octave)
    if octave is None:
        raise CliError(f'{args.octave}: not found (install GNU Octave, e.g. apt-get install octave-cli)')
    return constants, octave


def _text(summary: dict[str, object]) -> str:
    last = ('first_state_difference', 'sum_orders')
    lines = [f'{key:<28} {json.dumps(value)}' for key, value in summary.items() if key not in last]
    lines += [f'{key:<28} {json.dumps(summary[key])}' for key in last if key in summary]
    lines.append(f'verdict                      {"EQUAL" if summary["equal"] else "DIFFERENT"} '
                 f'(tolerance {summary["tolerance"]:g} on |V_ours - V_theirs|)')
    return '\n'.join(lines)


def _main(args: argparse.Namespace) -> int:
    constants, octave = _checked(args)
    now = datetime.datetime.now(datetime.UTC)
    out = args.out or Path('out') / 'octave_compare' / now.strftime('%Y%m%dT%H%M%SZ')
    out.mkdir(parents=True, exist_ok=True)
    if args.from_record is not None:
        record = read_record(args.from_record / 'octave')
    else:
        assert octave is not None
        octave_copy(args.authors, out / 'octave_run', args.steps, args.seed, constants.maxsteps)
        run_octave(octave, args.authors, out / 'octave_run', out / 'octave', args.n, args.k, args.type)
        record = read_record(out / 'octave')
    with warnings.catch_warnings(record=True) as caught:  # an unsound set-up is compared all the same
        warnings.simplefilter('always')
        scenario = load_scenario(write_scenario(record, constants, GRAPH_TYPES[args.type], args.k, out))
    for warning in caught:
        print(f'warning: {warning.message}', file=sys.stderr)
    differences = graph_differences(scenario, record)
    if differences:
        raise CliError('our graph is not FTRC\'s: ' + '; '.join(differences[:3]))
    result = simulate(scenario, record_states=True, steps=record.states.shape[0] - 1)
    summary: dict[str, object] = {'authors': str(args.authors), 'n': record.n, 'type': args.type, 'k': args.k,
                                  'f': record.f, 'alpha': constants.alpha, 'dt_s': constants.dt,
                                  'deadband': constants.deadband, 'steps': record.states.shape[0] - 1,
                                  'misbehaving': list(record.misbehaving), 'graph_matches': True}
    summary.update(compare(record, result, constants, args.tolerance))
    summary['sum_orders'] = sum_orders(record, constants)
    summary['out'] = str(out)
    (out / 'compare.json').write_text(json.dumps(summary, indent=2) + '\n', encoding='utf-8')
    write_csv_trace(out / 'v.csv', result.times, {'v_theirs': record.v(), 'v_ours': result.v})
    print(json.dumps(summary, indent=2) if args.json else _text(summary))
    return 0 if summary['equal'] else EXIT_DIFFERENT


def main(argv: list[str] | None = None) -> int:
    """The verb: 0 when V(t) agrees at every sample, 1 when not, 2 on bad input (one line on stderr)."""
    return run(add_arguments, _main, argv, description=__doc__)


__all__ = ['Constants', 'Record', 'authors_sum', 'compare', 'graph_differences', 'main', 'read_constants',
           'read_record', 'scenario_document', 'sum_orders', 'write_scenario']
