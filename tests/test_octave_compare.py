"""scripts/octave_compare.py: our simulator against the authors' FTRC.m (jusevitch/FTRC) under GNU Octave.

The real comparison runs when ``octave-cli`` is installed and ``$FTRC_AUTHORS_DIR`` names a checkout of
jusevitch/FTRC (it is never part of this repository); otherwise it is skipped with the reason.  The
rest needs neither: the CSV record is parsed from small synthetic files, the scenario is built from
them, and a synthetic record made by FTRC.m's algorithm written out here (a stand-in for Octave,
summing in FTRC.m's order) is compared end to end.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ftrc_cli.common import CliError
from ftrc_cli.octave_compare import (
    Constants,
    Record,
    authors_sum,
    main,
    read_constants,
    read_record,
    scenario_document,
    write_scenario,
)
from ftrc_core.scenario import load_scenario
from ftrc_core.traces import read_csv_trace

from .conftest import SCRIPTS

#: The lines of FTRC.m that read_constants reads (a synthetic file: not the authors' code).
CONSTANT_LINES = ('maxsteps = 50000;\n', 'dt = .0001;\n', 'g = @identity;\n', 'alpha = 10;\n',
                  '        if abs(sum) < .01\n')


def fake_authors(folder: Path, lines: tuple[str, ...] = CONSTANT_LINES) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / 'FTRC.m').write_text('function outstruct = FTRC(args)\n' + ''.join(lines) + 'end\n')
    return folder


def write_csv(path: Path, header: str, rows: list[list[float]] | np.ndarray) -> None:
    path.write_text(header + '\n' + ''.join(','.join(f'{v:.17g}' for v in row) + '\n' for row in rows))


def synthetic_run(n: int, k: int, f: int, steps: int, bad: tuple[int, ...], seed: int,
                  constants: Constants) -> tuple[np.ndarray, np.ndarray]:
    """FTRC.m's loop on agents that hear i-1, ..., i-k: its order of summing, dead zone, +-500 adversaries."""
    rng = np.random.default_rng(seed)
    adjacency = np.zeros((n, n))
    for i in range(n):
        adjacency[i, [(i - d) % n for d in range(1, k + 1)]] = 1
    data = np.empty((steps + 1, n))
    data[0] = 50 * rng.random(n)
    for s in range(steps):
        x, velocity = data[s], np.zeros(n)
        velocity[np.asarray(bad) - 1] = rng.choice([500.0, -500.0], size=len(bad))
        for i in (j for j in range(n) if j + 1 not in bad):
            total = authors_sum(float(x[i]), x[adjacency[i] != 0], f)
            total = 0.0 if abs(total) < constants.deadband else total
            velocity[i] = constants.alpha * np.sign(total)
        data[s + 1] = x + constants.dt * velocity
    return data, adjacency


def write_record(folder: Path, data: np.ndarray, adjacency: np.ndarray, bad: tuple[int, ...], f: int) -> Path:
    record = folder / 'octave'
    record.mkdir(parents=True)
    n = data.shape[1]
    write_csv(record / 'data.csv', 'step,' + ','.join(f'x{i}' for i in range(1, n + 1)),
              np.column_stack([np.arange(data.shape[0]), data]))
    write_csv(record / 'misbehaving.csv', 'agent', [[a] for a in bad])
    write_csv(record / 'normal.csv', 'agent', [[a] for a in range(1, n + 1) if a not in bad])
    write_csv(record / 'adjacency.csv', ','.join(f'j{j}' for j in range(1, n + 1)), adjacency)
    write_csv(record / 'F.csv', 'F', [[f]])
    return folder


def test_constants_are_read_from_the_lines_of_ftrc_m(tmp_path: Path) -> None:
    assert read_constants(fake_authors(tmp_path / 'a') / 'FTRC.m') == Constants(50000, 1e-4, 10.0, 0.01)
    with pytest.raises(CliError, match='alpha'):
        read_constants(fake_authors(tmp_path / 'b', CONSTANT_LINES[:3] + CONSTANT_LINES[4:]) / 'FTRC.m')
    with pytest.raises(CliError, match='only g = @identity'):
        read_constants(fake_authors(tmp_path / 'c', ('g = @x3;\n', *CONSTANT_LINES[:2], *CONSTANT_LINES[3:]))
                       / 'FTRC.m')


def test_record_is_parsed_at_full_precision(tmp_path: Path) -> None:
    data = np.array([[0.1, 2.0 / 3.0, 50 * np.pi / 7], [0.101, 2.0 / 3.0 - 1e-3, 50 * np.pi / 7 + 0.05]])
    adjacency = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    record = read_record(write_record(tmp_path, data, adjacency, (3,), 0) / 'octave')
    assert np.array_equal(record.states, data) and record.n == 3
    assert record.normal == (1, 2) and record.misbehaving == (3,) and record.f == 0
    assert record.in_neighbours(1) == (3,) and record.in_neighbours(3) == (2,)
    assert np.array_equal(record.v(), np.abs(data[:, 0] - data[:, 1]))


@pytest.mark.parametrize(('file', 'text', 'message'), [
    ('data.csv', 'step,x1,x2,x3\n0,1,2,abc\n', 'row 2: not all numbers'),
    ('data.csv', 'step,x1,x2,x3\n0,1,2,3\n2,1,2,3\n', 'steps must be 0, 1, 2'),
    ('data.csv', 'step,x1,x2,x3\n0,1,2\n', 'row 2 has 3 cells'),
    ('normal.csv', 'agent\n1\n', 'must split the agents'),
    ('misbehaving.csv', 'agent\n4\n', 'ids in 1..3'),
    ('F.csv', 'F\n1.5\n', 'integer F'),
])
def test_bad_record_is_refused_naming_the_file(tmp_path: Path, file: str, text: str, message: str) -> None:
    folder = write_record(tmp_path, np.ones((2, 3)), np.eye(3)[[2, 0, 1]], (3,), 0) / 'octave'
    (folder / file).write_text(text)
    with pytest.raises(CliError, match=message) as caught:
        read_record(folder)
    assert file in str(caught.value) or file == 'normal.csv'


def test_scenario_has_the_run_and_the_traces_hold_each_step(tmp_path: Path) -> None:
    constants = Constants(50000, 1e-4, 10.0, 0.01)
    data, adjacency = synthetic_run(7, 5, 1, 30, (2,), 0, constants)
    record = Record(data, (1, 3, 4, 5, 6, 7), (2,), 1, adjacency != 0)
    document = scenario_document(record, constants, 'circulant', 5, 'adversaries.csv')
    assert document['initial_states'] == data[0].tolist() and document['deadband'] == 0.01
    assert document['graph'] == {'type': 'circulant', 'k': 5} and document['f'] == 1
    assert document['dt_s'] == 1e-4 and round(float(str(document['duration_s'])) / 1e-4) == 30
    write_scenario(record, constants, 'circulant', 5, tmp_path)
    trace = read_csv_trace(tmp_path / 'adversaries.csv', 'x2')
    assert [trace.at(s * 1e-4) for s in range(31)] == data[:, 1].tolist()  # step s holds data(:, s + 1)


def test_synthetic_record_compares_bit_for_bit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    constants = Constants(50000, 1e-4, 10.0, 0.01)
    data, adjacency = synthetic_run(11, 8, 2, 400, (2, 7), 3, constants)
    write_record(tmp_path / 'rec', data, adjacency, (2, 7), 2)
    argv = ['--authors', str(fake_authors(tmp_path / 'authors')), '--from-record', str(tmp_path / 'rec'),
            '--k', '8', '--n', '11', '--out', str(tmp_path / 'out'), '--json']
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['v_bit_for_bit'] and summary['states_bit_for_bit'] and summary['max_abs_dv'] == 0.0
    assert summary['adversaries_replayed_exactly'] and summary['samples'] == 401
    data[200:, 4] += 100.0  # agent 5 is the largest from sample 200 on in "their" record: exit 1, located
    write_record(tmp_path / 'bad', data, adjacency, (2, 7), 2)
    argv[3], argv[9] = str(tmp_path / 'bad'), str(tmp_path / 'out2')
    assert main(argv) == 1
    summary = json.loads(capsys.readouterr().out)
    assert summary['first_state_difference']['sample'] == 200 and not summary['equal']


@pytest.mark.parametrize('case', ['no FTRC.m', 'no octave'])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, python: str, case: str) -> None:
    authors = tmp_path if case == 'no FTRC.m' else fake_authors(tmp_path / 'authors')
    done = subprocess.run([python, str(SCRIPTS / 'octave_compare.py'), '--authors', str(authors),
                           '--octave', str(tmp_path / 'no-octave-cli'), '--out', str(tmp_path / 'out')],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert ('no FTRC.m' if case == 'no FTRC.m' else 'not found') in done.stderr


def _authors_dir() -> Path | None:
    folder = os.environ.get('FTRC_AUTHORS_DIR')
    return Path(folder) if folder and (Path(folder) / 'FTRC.m').is_file() else None


@pytest.mark.skipif(shutil.which('octave-cli') is None, reason='octave-cli is not installed')
@pytest.mark.skipif(_authors_dir() is None, reason='$FTRC_AUTHORS_DIR does not name a folder with FTRC.m '
                    '(a checkout of jusevitch/FTRC)')
def test_authors_ftrc_m_under_octave_gives_our_v(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    authors = _authors_dir()
    assert authors is not None
    argv = ['--authors', str(authors), '--steps', '3000', '--seed', '1', '--out', str(tmp_path), '--json']
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['v_bit_for_bit'] and summary['states_bit_for_bit']
    assert summary['adversaries_replayed_exactly']
    assert summary['samples'] == 3001 and summary['graph_matches']
    assert load_scenario(tmp_path / 'scenario.yaml').n == 15
