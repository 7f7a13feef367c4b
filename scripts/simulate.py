#!/usr/bin/env python3
"""Run a scenario in the vectorized reference simulator and judge it against the paper.

Prints V(0), the settling-time bound V(0)/alpha (Theorem 5), the first time
after which V stays within epsilon, the final V and whether condition (i)
(invariance of [m(0), M(0)]) held.  Exit code 0 on success (whatever the
verdict), 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ftrc_cli.common import add_scenario_arguments, run, scenario_from_args

from ftrc_core.scenario import Scenario
from ftrc_core.simulator import SimulationResult, simulate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser)
    parser.add_argument('--json', action='store_true', help='print one JSON object instead of text')
    parser.add_argument('--plot', type=Path, metavar='FILE.png',
                        help="draw the paper's Figure 1 and V(t) against V(0) - alpha t")


def summary(scenario: Scenario, result: SimulationResult) -> dict[str, object]:
    """The JSON summary; keys v0, bound_s, t_consensus_s, v_final, invariant_held first."""
    verdict = result.verdict
    return {
        'v0': verdict.v0,
        'bound_s': verdict.bound_s,
        't_consensus_s': verdict.t_consensus_s,
        'v_final': verdict.v_final,
        'invariant_held': verdict.invariant_held,
        'consensus_reached': verdict.consensus_reached,
        'within_bound': verdict.within_bound,
        'lower_bound_s': verdict.lower_bound_s,
        'largest_violation': verdict.largest_violation,
        'decay_slope': verdict.decay_slope,
        'epsilon': verdict.epsilon,
        'tolerance': verdict.tolerance,
        'scenario': scenario.source,
        'name': scenario.name,
        'protocol': scenario.protocol.value,
        'n': scenario.n,
        'f': scenario.f,
        'alpha': scenario.alpha,
        'rate_hz': scenario.rate_hz,
        'duration_s': scenario.duration_s,
        'normal': list(scenario.normal_ids),
        'adversaries': list(scenario.adversary_ids),
        'forced': bool(scenario.warnings),
    }


def _text(data: dict[str, object]) -> str:
    t_c = data['t_consensus_s']
    lines = [
        f"scenario   {data['scenario']} ({data['name']}): n={data['n']}, F={data['f']}, "
        f"alpha={data['alpha']:g}, protocol {data['protocol']}, {data['rate_hz']:g} Hz, "
        f"{data['duration_s']:g} s, adversaries {data['adversaries']}",
        f"V(0)       {data['v0']:.4f}",
        f"bound      V(0)/alpha = {data['bound_s']:.3f} s (lower limit V(0)/(2 alpha) = "
        f"{data['lower_bound_s']:.3f} s)",
        (f"consensus  V <= {data['epsilon']:g} from t = {t_c:.3f} s on "
         f"({'within' if data['within_bound'] else 'NOT within'} the bound)")
        if t_c is not None else f"consensus  NOT reached (V > {data['epsilon']:g} at the end)",
        f"final V    {data['v_final']:.4f}",
        f"invariance [m(0), M(0)] {'held' if data['invariant_held'] else 'VIOLATED'} "
        f"(largest excursion {data['largest_violation']:.4f}, tolerance alpha*dt = {data['tolerance']:g})",
    ]
    return '\n'.join(lines)


def main(args: argparse.Namespace) -> int:
    scenario = scenario_from_args(args)
    result = simulate(scenario, record_states=True)
    data = summary(scenario, result)
    if args.plot is not None:
        from ftrc_cli.plots import plot_figure1

        assert result.states is not None
        path = plot_figure1(args.plot, times=result.times, states=result.states,
                            agent_ids=list(range(1, scenario.n + 1)), adversary_ids=scenario.adversary_ids,
                            alpha=scenario.alpha, v=result.v, epsilon=scenario.epsilon,
                            title=f'{scenario.name}: FTRC-P simulation ({scenario.protocol.value})')
        data['plot'] = str(path)
    if args.json:
        json.dump(data, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        print(_text(data))
        if args.plot is not None:
            print(f"plot       {data['plot']}")
    return 0


if __name__ == '__main__':
    raise SystemExit(run(add_arguments, main, description=__doc__))
