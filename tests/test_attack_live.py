"""The attack lab live: an omniscient adversary node and the worst attack found, as real processes.

Each test runs scripts/run_network.py (own ROS_DOMAIN_ID, localhost discovery, deadlines, process
groups killed in ``finally``: :func:`tests.ros_helpers.run_network`) and asserts on what the bag
recorded and the summary said.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ftrc_core import topics
from ftrc_core.gfunctions import GFunction
from ftrc_core.scenario import load_scenario
from ftrc_core.simulator import simulate
from ftrc_ros.recording import read_run

from .ros_helpers import REPO, run_network

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The paper's network with agent 13 an omniscient Byzantine adversary that tells each recipient
#: its own current value (``mirror``); agent 2 keeps the paper's sine.
MIRROR_13 = {'model': 'mirror'}


def _mirror_scenario(folder: Path) -> Path:
    raw = yaml.safe_load((REPO / 'scenarios' / 'paper.yaml').read_text())
    raw['name'] = 'paper_mirror'
    raw['duration_s'] = 5.0
    for adversary in raw['adversaries']:
        if adversary['agent'] == 13:
            adversary['kind'], adversary['signal'] = 'byzantine', MIRROR_13
    path = folder / 'paper_mirror.yaml'
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _mirrored_share(stream: tuple[np.ndarray, np.ndarray], state: tuple[np.ndarray, np.ndarray],
                    g: GFunction, window_ns: int) -> float:
    """Of the stream's samples, the share equal (to 1e-12) to g of a state the recipient published
    in the ``window_ns`` before it was received."""
    stream_t, stream_v = stream
    state_t, state_v = state
    g_state = np.array([g.scalar(x) for x in state_v])
    matched = 0
    for t, value in zip(stream_t, stream_v, strict=True):
        recent = g_state[(state_t <= t) & (state_t >= t - window_ns)]
        matched += bool(recent.size and np.isclose(recent, value, rtol=1e-12, atol=0.0).any())
    return matched / max(len(stream_t), 1)


def test_an_omniscient_adversary_node_follows_the_states_it_hears_and_consensus_holds(tmp_path):
    scenario_file = _mirror_scenario(tmp_path)
    scenario = load_scenario(scenario_file)
    result = run_network(tmp_path / 'run', str(scenario_file))
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert summary['consensus_reached'] and summary['within_bound'] and summary['invariant_held'], summary
    run = read_run(result.out / 'bag')
    recipients = sorted(j for j in range(1, 16) if 13 in scenario.graph.in_of(j) and j not in (2, 13))
    assert len(recipients) == 10  # the 11 out-neighbours of agent 13 but agent 2, an adversary
    start = run.start_ns
    assert start is not None
    distinct = []
    for j in recipients:
        times, values = run.floats[topics.edge_topic(13, j)].arrays()
        keep = times >= start + 500_000_000  # from 0.5 s on: the adversary has heard everyone
        assert keep.sum() > 100, j
        share = _mirrored_share((times[keep], values[keep]), run.floats[topics.state_topic(j)].arrays(),
                                scenario.g, window_ns=200_000_000)
        assert share >= 0.95, (j, share)  # each stream is its recipient's own recent g(x_j)
        distinct.append(values[keep][0])
    assert len(set(distinct)) == len(recipients)  # per recipient: one lie each, not one broadcast


def test_the_worst_attack_found_runs_live_within_15_percent_of_the_simulator(tmp_path):
    scenario_file = REPO / 'scenarios' / 'found' / 'paper_worst.yaml'
    simulated = simulate(load_scenario(scenario_file)).verdict
    assert simulated.t_consensus_s is not None and simulated.bound_s is not None
    result = run_network(tmp_path / 'run', str(scenario_file))
    assert result.returncode == 0, result.stderr
    summary = result.summary
    assert summary['consensus_reached'] and summary['within_bound'] and summary['invariant_held'], summary
    live_t = summary['t_consensus_s']
    print(f'worst attack: live T = {live_t:.3f} s, simulated {simulated.t_consensus_s:.3f} s, '
          f'bound {simulated.bound_s:.3f} s')
    assert abs(live_t - simulated.t_consensus_s) <= 0.15 * simulated.t_consensus_s
