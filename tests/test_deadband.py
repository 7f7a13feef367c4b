"""The dead zone of the input kernel (rule (f) of ftrc_core.protocol): a sum below ``deadband`` gives 0.

The authors' FTRC.m (jusevitch/FTRC) sets ``sum = 0`` when ``abs(sum) < .01``; ``deadband: 0.01``
reproduces it.  Checked here: 0 (the default) changes no input by a bit on every path of the kernel,
the one-agent form and the block forms agree bit for bit with a dead zone, the edge is strict, and a
bad width is refused (by the kernel with ValueError, by the scenario schema naming the key).
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from ftrc_core.errors import ScenarioError
from ftrc_core.protocol import (
    NETWORK_MIN_COLUMNS,
    GatherTable,
    Protocol,
    control_input,
    control_inputs,
    control_inputs_gathered,
    control_inputs_vectorized,
    ftrc_input,
    trim,
)
from ftrc_core.scenario import Scenario, parse_scenario
from ftrc_core.scenario_schema import read_deadband
from ftrc_core.simulator import simulate

from .conftest import SCRIPTS

#: Column counts that take the reference path, the network paths, and more than one block.
WIDTHS = (1, 7, NETWORK_MIN_COLUMNS + 88, 9000)


def bits(values: np.ndarray) -> np.ndarray:
    """The float64 bit patterns (so that -0.0 and 0.0 differ)."""
    return np.ascontiguousarray(values, dtype=np.float64).view(np.int64)


def near_band(rng: np.random.Generator, d: int, m: int, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Own values and ``(d, m)`` received values whose kept sums fall near 0 and near +-delta.

    Values on a grid of delta / 4 around the own value make many sums exactly 0, +-delta and
    +-delta / 2; a few columns get NaN (dropped) and values of very different magnitude.
    """
    own = rng.uniform(-50.0, 50.0, m)
    steps = rng.integers(-6, 7, size=(d, m)).astype(np.float64)
    received = own + steps * (delta / 4.0)
    received[:, ::17] += rng.normal(0.0, 1e3, size=(d, received[:, ::17].shape[1]))
    received[0, ::29] = np.nan
    return own, received


def scalar_inputs(protocol: Protocol, own: np.ndarray, received: np.ndarray, f: int,
                  delta: float) -> np.ndarray:
    """:func:`control_input` agent by agent (one column each: the reference path)."""
    return np.array([control_input(protocol, own_value=float(own[i]), received=received[:, i].tolist(),
                                   f=f, alpha=10.0, deadband=delta)[0] for i in range(own.size)])


def literal_input(protocol: Protocol, own: float, received: list[float], f: int, alpha: float,
                  delta: float) -> float:
    """Rules (a)-(f) read word for word: trim, add the kept differences ascending, dead zone, eq. (3)."""
    kept = trim(own, received, 0 if protocol is Protocol.LINEAR else f).kept_values
    total = 0.0
    for value in kept:  # ascending: kept_values are sorted
        total += value - own
    if abs(total) < delta:
        total = 0.0
    u = alpha * float((total > 0) - (total < 0)) if protocol is Protocol.FTRC else total
    return u + 0.0


@pytest.mark.parametrize('protocol', list(Protocol))
@pytest.mark.parametrize('m', WIDTHS)
def test_zero_deadband_changes_no_bit(protocol: Protocol, m: int) -> None:
    rng = np.random.default_rng(m)
    own, received = near_band(rng, 11, m, 0.01)
    plain = control_inputs(protocol, own, received, 2, 10.0)
    zero = control_inputs(protocol, own, received, 2, 10.0, deadband=0.0)
    assert np.array_equal(bits(plain), bits(zero))
    values = np.concatenate([received.ravel(), [np.nan]])
    table = GatherTable(np.arange(received.size).reshape(received.shape), values.size)
    gathered = control_inputs_gathered(protocol, own, values, table, 2, 10.0, deadband=0.0)
    assert np.array_equal(bits(plain), bits(gathered))


@pytest.mark.parametrize('protocol', list(Protocol))
@pytest.mark.parametrize('m', WIDTHS)
def test_scalar_and_block_forms_agree_with_a_deadband(protocol: Protocol, m: int) -> None:
    rng = np.random.default_rng(100 + m)
    delta = 0.01
    own, received = near_band(rng, 11, m, delta)
    block = control_inputs(protocol, own, received, 2, 10.0, deadband=delta)
    assert np.array_equal(bits(block), bits(scalar_inputs(protocol, own, received, 2, delta)))
    values = np.concatenate([received.ravel(), [np.nan]])
    table = GatherTable(np.arange(received.size).reshape(received.shape), values.size)
    gathered = control_inputs_gathered(protocol, own, values, table, 2, 10.0, deadband=delta)
    assert np.array_equal(bits(block), bits(gathered))
    vectorized = control_inputs_vectorized(protocol, own, received.T.copy(), 2, 10.0, deadband=delta)
    assert np.array_equal(bits(block), bits(vectorized))


@pytest.mark.parametrize('protocol', list(Protocol))
def test_block_form_is_the_literal_rule(protocol: Protocol) -> None:
    rng = np.random.default_rng(7)
    delta = 0.25
    own, received = near_band(rng, 9, 2 * NETWORK_MIN_COLUMNS, delta)
    block = control_inputs(protocol, own, received, 2, 3.0, deadband=delta)
    literal = [literal_input(protocol, float(own[i]), received[:, i].tolist(), 2, 3.0, delta)
               for i in range(own.size)]
    assert np.array_equal(bits(block), bits(np.array(literal)))
    dead = np.abs(control_inputs(Protocol.ARCP, own, received, 2, 3.0)) < delta
    assert dead.any() and (~dead).any()  # the data reach both sides of the edge


def test_the_edge_is_strict() -> None:
    # |s| == delta keeps the input (FTRC.m: abs(sum) < .01); just below gives 0.
    assert control_input(Protocol.FTRC, own_value=0.0, received=[0.01], f=0, alpha=10.0,
                         deadband=0.01)[0] == 10.0
    below = math.nextafter(0.01, 0.0)
    assert control_input(Protocol.FTRC, own_value=0.0, received=[-below], f=0, alpha=10.0,
                         deadband=0.01)[0] == 0.0
    assert ftrc_input(1.0, [1.004, 1.005], 10.0, deadband=0.01) == 0.0
    assert ftrc_input(1.0, [1.004, 1.005], 10.0) == 10.0
    u = control_inputs(Protocol.FTRC, np.array([0.0]), np.array([[-0.005]]), 0, 10.0, deadband=0.01)
    assert bits(u)[0] == 0  # +0.0, not -0.0 (rule (e))


@pytest.mark.parametrize('bad', [-1e-9, -1.0, math.nan, math.inf, -math.inf])
def test_kernel_refuses_a_bad_deadband(bad: float) -> None:
    with pytest.raises(ValueError, match='deadband'):
        control_inputs(Protocol.FTRC, np.array([0.0]), np.array([[1.0]]), 0, 1.0, deadband=bad)


def test_schema_reads_the_deadband() -> None:
    assert read_deadband({}) == 0.0
    assert read_deadband({'deadband': 0}) == 0.0
    assert read_deadband({'deadband': 0.01}) == 0.01
    assert isinstance(read_deadband({'deadband': 1}), float)


@pytest.mark.parametrize('bad', [-0.5, math.nan, math.inf, 'wide', True, None, [0.01], 10**400])
def test_schema_refuses_a_bad_deadband_naming_the_key(bad: object) -> None:
    with pytest.raises(ScenarioError) as caught:
        read_deadband({'deadband': bad})
    assert caught.value.key == 'deadband'
    assert str(caught.value).startswith('deadband: ')


def _scenario(**extra: object) -> Scenario:
    sine = {'model': 'sine', 'offset': 1.0, 'amplitude': 4.0, 'frequency_hz': 3.0}
    raw: dict[str, object] = {'version': 1, 'n': 7, 'graph': {'type': 'circulant', 'k': 5}, 'f': 1,
                              'alpha': 10.0, 'g': 'identity', 'dt_s': 1e-3, 'duration_s': 0.5,
                              'initial_states': [0.0, 0.31, 0.7, 1.2, 1.5, 2.25, 3.0],
                              'adversaries': [{'agent': 3, 'signal': sine}]}
    raw.update(extra)
    return parse_scenario(raw)


def test_simulator_zero_deadband_is_bit_for_bit_and_a_band_stops_agents() -> None:
    plain, zero = simulate(_scenario()), simulate(_scenario(deadband=0))
    band = simulate(_scenario(deadband=0.5))
    assert plain.states is not None and zero.states is not None and band.states is not None
    assert np.array_equal(bits(plain.states), bits(zero.states))
    assert not np.array_equal(plain.states, band.states)
    assert band.v[-1] > plain.v[-1]  # agents stop once their kept sums are inside the band


def test_simulate_script_refuses_a_bad_deadband(python: str) -> None:
    done = subprocess.run([python, str(SCRIPTS / 'simulate.py'), '--set', 'deadband=-1'],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2
    assert 'deadband' in done.stderr and len(done.stderr.strip().splitlines()) == 1
