"""The compiled path of the input kernel (``_sums.c``) against the numpy reference, bit for bit.

The library must be built (``make setup`` builds it): a missing or stale one fails here rather than
letting the simulator silently fall back to the slower numpy paths.
"""

from __future__ import annotations

import importlib.machinery
import math
import shutil
import warnings

import numpy as np
import pytest
import yaml

from ftrc_core import compiled
from ftrc_core.bank import euler_step
from ftrc_core.batch import simulate_batch
from ftrc_core.gfunctions import make_g
from ftrc_core.kernels import reference_sums
from ftrc_core.networks import MAX_WIDTH, sorting_network
from ftrc_core.protocol import DBL_MAX, GatherTable, Protocol, control_inputs_gathered
from ftrc_core.scenario import Scenario, parse_scenario
from ftrc_core.simulator import simulate

from .conftest import SCENARIOS

HARD = np.array([0.0, -0.0, 1.0, -1.0, 2.0, 1e16, -1e16, 1e308, -1e308, DBL_MAX, -DBL_MAX, 5e-324, -5e-324,
                 1e-300, math.nan, math.inf, -math.inf])


def bits(values: np.ndarray) -> list[int]:
    return np.asarray(values, dtype=np.float64).view(np.uint64).tolist()


def hard_values(rng: np.random.Generator, size: int) -> np.ndarray:
    """Values mixing ordinary numbers, ties, signed zeros, huge, subnormal and non-finite ones."""
    kind = rng.integers(0, 4, size)
    return np.where(kind == 0, rng.choice(HARD, size),
                    np.where(kind == 1, rng.integers(-2, 3, size).astype(float),
                             rng.normal(0.0, 1.0, size) * 10.0 ** rng.integers(-30, 30, size)))


def test_the_library_is_built_and_current():
    kernel = compiled.load()
    assert kernel.max_rows == MAX_WIDTH
    assert kernel.path.name.startswith('_sums') and kernel.path.with_name('_sums.c').is_file()


@pytest.mark.parametrize('width', range(MAX_WIDTH + 1))
def test_the_sums_are_the_reference_paths_on_hard_columns(width):
    # Columns of every kind, m around the 16-column blocks, and a table whose rows are views into a
    # wider one (a row stride other than m): the sums equal reference_sums' up to a zero's sign.
    kernel, rng = compiled.load(), np.random.default_rng(width)
    for m in (1, 15, 16, 17, 100):
        values = hard_values(rng, 3 * m + 1)
        wide = rng.integers(0, values.size, (width, m + 5)).astype(np.int32)
        indices = wide[:, 2:m + 2]
        own = np.where(rng.random(m) < 0.3, values[indices[0]] if width else 0.0, hard_values(rng, m))
        for cut in sorted({0, 1, 2, width // 2, width} & set(range(width + 1))):
            expected, counted = np.empty(m), np.zeros(m, dtype=np.int64)
            reference_sums(np.empty((width, m)), values[indices], own, cut, expected, counted)
            got, dropped = np.empty(m), np.zeros(m, dtype=np.int64)
            kernel.sums(values, indices, own, cut, sorting_network(width), got, dropped)
            assert bits(got + 0.0) == bits(expected + 0.0)
            assert dropped.tolist() == counted.tolist()


@pytest.mark.parametrize('protocol', list(Protocol))
@pytest.mark.parametrize('deadband', [0.0, 1e-300, 0.5, 3.0])
def test_the_inputs_are_the_numpy_paths_with_any_dead_zone(protocol, deadband):
    kernel, rng = compiled.load(), np.random.default_rng(7)
    for width in (0, 1, 5, 11, 24):
        m = 700  # past NETWORK_MIN_COLUMNS: the numpy side takes its network paths too
        values = np.where(rng.random(3 * m) < 0.9, rng.normal(0.0, 2.0, 3 * m), hard_values(rng, 3 * m))
        table = GatherTable(rng.integers(0, values.size, (width, m)), values.size)
        own = values[:m].copy()
        for f in (0, 2, 4):
            numpy_dropped, compiled_dropped = np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)
            reference = control_inputs_gathered(protocol, own, values, table, f, 3.0, deadband=deadband,
                                                dropped=numpy_dropped)
            fast = control_inputs_gathered(protocol, own, values, table, f, 3.0, deadband=deadband,
                                           dropped=compiled_dropped, compiled=kernel)
            assert bits(fast) == bits(reference)
            assert compiled_dropped.tolist() == numpy_dropped.tolist()


@pytest.mark.parametrize('g', ['paper', 'identity', {'polynomial': [1.0, 2.0, 0.0, 0.5]},
                               {'affine': {'slope': 3.0, 'offset': -1.0}}, {'tanh': {'scale': 20.0}}])
@pytest.mark.parametrize('ftrc', [True, False])
def test_the_compiled_euler_step_and_wire_values_are_numpys(g, ftrc):
    kernel, rng = compiled.load(), np.random.default_rng(11)
    function = make_g(g)
    lead_first = compiled.wire_polynomial(ftrc, function)
    if lead_first is None:  # a g that is not a polynomial: the bank leaves it to numpy
        assert ftrc and not function.is_polynomial
        return
    for steps in (1, 2, 3):
        x0, u = hard_values(rng, 999), np.where(rng.random(999) < 0.8, rng.choice([-10.0, 0.0, 10.0], 999),
                                                hard_values(rng, 999))
        expected_x = x0.copy()
        with np.errstate(all='ignore'):  # huge and non-finite states overflow, as they may
            euler_step(expected_x, u, 0.01, steps)
            expected_wire = function(expected_x) if ftrc else expected_x
        x, wire = x0.copy(), np.empty(999)
        kernel.integrate(x, u, 0.01 * steps, lead_first, wire)
        assert bits(x) == bits(expected_x) and bits(wire) == bits(expected_wire)


def test_the_kernel_refuses_what_it_cannot_take():
    kernel, values = compiled.load(), np.zeros(4)
    out, own = np.empty(2), np.zeros(2)
    with pytest.raises(ValueError, match='refused width 25'):
        kernel.sums(values, np.zeros((25, 2), dtype=np.int32), own, 0, sorting_network(24), out, None)
    with pytest.raises(ValueError, match='network'):
        kernel.sums(values, np.zeros((2, 2), dtype=np.int32), own, 0, ((0, 2),), out, None)
    with pytest.raises(ValueError, match='own must be a contiguous float64'):
        kernel.sums(values, np.zeros((2, 2), dtype=np.int32), np.zeros(4)[::2], 0, ((0, 1),), out, None)
    with pytest.raises(ValueError, match='indices must be int32'):
        kernel.sums(values, np.zeros((2, 2), dtype=np.intp), own, 0, ((0, 1),), out, None)
    with pytest.raises(ValueError, match='x, u and wire must have one shape'):
        kernel.integrate(np.zeros(3), np.zeros(2), 0.1, np.zeros(0), np.zeros(3))


def test_the_environment_chooses_the_kernel(monkeypatch):
    monkeypatch.delenv(compiled.KERNEL_ENV, raising=False)
    assert compiled.choose(compiled.COMPILED_MIN_AGENTS - 1, 11) is None  # small banks: numpy
    assert compiled.choose(compiled.COMPILED_MIN_AGENTS, 11) is not None
    assert compiled.choose(10**6, MAX_WIDTH + 1) is None  # wider than the library takes
    monkeypatch.setenv(compiled.KERNEL_ENV, 'numpy')
    assert compiled.kernel_name(compiled.choose(10**6, 11)) == 'numpy'
    monkeypatch.setenv(compiled.KERNEL_ENV, 'compiled')
    assert compiled.kernel_name(compiled.choose(1, 11)) == 'compiled'
    with pytest.raises(compiled.KernelUnavailable, match='in-degrees up to 24'):
        compiled.choose(1, MAX_WIDTH + 1)
    monkeypatch.setenv(compiled.KERNEL_ENV, 'fortran')
    with pytest.raises(ValueError, match=r"FTRC_KERNEL must be one of auto, numpy, compiled, got 'fortran'"):
        compiled.choose(1, 11)


def test_a_library_older_than_its_source_is_not_used(monkeypatch, tmp_path):
    built = compiled.load().path
    copy = tmp_path / f'_sums{importlib.machinery.EXTENSION_SUFFIXES[0]}'
    shutil.copy(built, copy)
    (tmp_path / '_sums.c').write_text(built.with_name('_sums.c').read_text() + '/* edited */\n')
    monkeypatch.setattr(compiled, 'library_path', lambda: copy)
    with pytest.raises(compiled.KernelUnavailable, match=r'older than _sums\.c'):
        compiled.load()
    monkeypatch.delenv(compiled.KERNEL_ENV, raising=False)
    with pytest.warns(RuntimeWarning, match='using the numpy kernel'):
        assert compiled.choose(10**6, 11) is None
    monkeypatch.setattr(compiled, 'library_path', lambda: None)
    with pytest.raises(compiled.KernelUnavailable, match='not built'):
        compiled.load()


def large_paper(n: int, **changes: object) -> Scenario:
    """The paper's scenario on n agents (a bank past COMPILED_MIN_AGENTS), with ``changes``."""
    raw = yaml.safe_load((SCENARIOS / 'paper.yaml').read_text())
    raw.update({'n': n, 'duration_s': 0.6, **changes})
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # n > 28: robustness is not tabulated
        return parse_scenario(raw)


def runs_with_each_kernel(monkeypatch, run):
    results = []
    for choice in ('numpy', 'compiled'):
        monkeypatch.setenv(compiled.KERNEL_ENV, choice)
        results.append(run())
    return results


@pytest.mark.parametrize('changes', [
    {},
    {'deadband': 0.05},
    {'g': {'tanh': {'scale': 20.0}}},
    {'protocol': 'arcp', 'g': 'identity'},
    {'protocol': 'linear', 'g': 'identity'},
    {'adversaries': [{'agent': 2, 'kind': 'byzantine',
                      'signal': {'model': 'non_finite', 'value': 'nan', 'every': 2,
                                 'base': {'model': 'constant', 'value': 90.0}}},
                     {'agent': 300, 'kind': 'malicious', 'signal': {'model': 'edge_of_trim'}}]},
])
@pytest.mark.parametrize('workers', [1, 2])
def test_the_simulator_gives_the_same_bits_with_either_kernel(monkeypatch, changes, workers):
    scenario = large_paper(600, **changes)
    numpy_run, compiled_run = runs_with_each_kernel(monkeypatch, lambda: simulate(scenario, workers=workers))
    assert numpy_run.states is not None and compiled_run.states is not None
    assert np.array_equal(numpy_run.states, compiled_run.states, equal_nan=True)
    assert bits(numpy_run.v) == bits(compiled_run.v)
    assert numpy_run.verdict == compiled_run.verdict


def test_the_batch_simulator_gives_the_same_bits_with_either_kernel(monkeypatch):
    # Banks of 52 columns: FTRC_KERNEL=compiled takes the compiled path below COMPILED_MIN_AGENTS too.
    signal = {'model': 'non_finite', 'value': 'inf', 'every': 3, 'base': {'model': 'constant', 'value': 90.0}}
    inf_sender = [{'agent': 2, 'kind': 'byzantine', 'signal': signal}]
    scenarios = [large_paper(15, seed=seed) for seed in (1, 2, 3)] + [large_paper(15, adversaries=inf_sender)]
    numpy_runs, compiled_runs = runs_with_each_kernel(
        monkeypatch, lambda: simulate_batch(scenarios, record_states=True))
    for a, b in zip(numpy_runs, compiled_runs, strict=True):
        assert a.states is not None and b.states is not None
        assert np.array_equal(a.states, b.states, equal_nan=True)
