"""The issue-15 targets table judges each target from one run's rows and says when a benchmark is missing."""

from __future__ import annotations

from typing import Any

from ftrc_cli.bench_targets import Row, second_round_table


def _results(*, discovery: float, pss: float, rate: float, plain: float, sat_s: float, ratio: float,
             live: float | None, simulated: float) -> dict[str, list[Row]]:
    mode: dict[str, Any] = {'runs': 5, 'failed': [], 'discovery_s': [discovery] * 5,
                            'discovery_median_s': discovery, 'pss_mib_median': pss, 'rss_mib_median': 3 * pss}
    spawn = dict(mode, discovery_s=[3.7] * 5, discovery_median_s=3.7, pss_mib_median=560.0)
    return {
        'startup': [{'benchmark': 'startup', 'modes': {'fork': mode, 'spawn': spawn}}],
        'simulator': [{'n': 100000, 'k': 11, 'agent_steps_per_s': rate,
                       'plain_sort_agent_steps_per_s': plain}],
        'robustness': [{'n': 25, 'family': 'DP baseline', 'seconds': 2.5, 'graph': 'g25'},
                       {'n': 40, 'family': 'erdos_renyi p=0.5', 'seconds': sat_s, 'graph': 'er40'},
                       {'n': 40, 'family': 'in_degree k=3', 'seconds': 0.1, 'graph': 'k40'}],
        'floor': [{'traffic': 'network', 'floor_cores': 1.2, 'network_cores': 1.2 * ratio, 'ratio': ratio,
                   'ratio_per_tick': ratio, 'saturated': False, 'runs': [{}, {}]}],
        'network': [{'case': 'n1000-50-hosts', 'n': 1000, 'consensus_reached': live is not None,
                     't_consensus_s': live, 'simulated_t_consensus_s': simulated, 'cpu_cores': 1.5}],
    }


def _verdicts(table: str) -> list[str]:
    return [line.rsplit('|', 2)[1].strip() for line in table.splitlines()[2:]]


def test_every_target_met() -> None:
    table = second_round_table(_results(discovery=1.8, pss=380, rate=31e6, plain=14e6, sat_s=19, ratio=1.2,
                                        live=10.5, simulated=10.0))
    assert _verdicts(table) == ['met'] * 6
    assert 'baseline (a fresh interpreter per node, same run): median 3.70 s' in table
    assert '(2.21x)' in table


def test_each_target_missed_by_its_own_figure() -> None:
    table = second_round_table(_results(discovery=2.1, pss=410, rate=29e6, plain=14e6, sat_s=61, ratio=1.3,
                                        live=11.6, simulated=10.0))
    assert _verdicts(table) == ['**NOT met**'] * 6


def test_the_simulator_must_beat_the_plain_sort_of_its_own_run_too() -> None:
    table = second_round_table(_results(discovery=1.8, pss=380, rate=31e6, plain=15e6, sat_s=19, ratio=1.2,
                                        live=None, simulated=10.0))
    verdicts = _verdicts(table)
    assert verdicts[2] == '**NOT met**'  # 31 M/s is 30 M/s but only 2.07x the plain sort
    assert verdicts[5] == '**NOT met**' and 'live not reached' in table


def test_a_benchmark_that_did_not_run_is_a_row_not_met() -> None:
    table = second_round_table({})
    assert len(_verdicts(table)) == 5
    assert set(_verdicts(table)) == {'**NOT met**'}
    assert table.count('did not run') == 5


def test_a_saturated_floor_comparison_needs_the_cpu_per_tick_within_the_ratio_too() -> None:
    results = _results(discovery=1.8, pss=380, rate=31e6, plain=14e6, sat_s=19, ratio=1.0, live=10.5,
                       simulated=10.0)
    results['floor'][0].update(saturated=True, ratio_per_tick=1.4)
    table = second_round_table(results)
    assert _verdicts(table)[4] == '**NOT met**' and 'per agent tick 1.40x' in table
    results['floor'][0].update(ratio_per_tick=1.2)
    assert _verdicts(second_round_table(results))[4] == 'met'


def test_a_failed_start_up_run_is_not_met() -> None:
    results = _results(discovery=1.8, pss=380, rate=31e6, plain=14e6, sat_s=19, ratio=1.0, live=10.5,
                       simulated=10.0)
    results['startup'][0]['modes']['fork']['failed'] = ['run 3: no summary.json']
    table = second_round_table(results)
    assert _verdicts(table)[0] == '**NOT met**' and '1 runs failed' in table
