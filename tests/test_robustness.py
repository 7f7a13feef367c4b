"""Exact robustness against brute force on small graphs, papers' graphs and seeded random ones."""

from __future__ import annotations

import itertools
import json
import subprocess

import numpy as np
import pytest

from ftrc_core import graphs
from ftrc_core.errors import GraphError
from ftrc_core.robustness import (
    DP_MAX_N,
    MAX_DP_N,
    MAX_EXACT_N,
    dp_robustness,
    f_local_violations,
    is_r_robust,
    max_f_for_r,
    reach,
    robustness,
    rs_robustness,
    x_set,
)
from ftrc_core.robustness_sat import RobustnessTimeoutError, pair_formula, sat_robustness


def brute_force_r(graph: graphs.Digraph) -> int:
    """min over all disjoint nonempty pairs of max(reach): every pair, by assigning 3 labels."""
    best = graph.n
    agents = range(1, graph.n + 1)
    for labels in itertools.product((0, 1, 2), repeat=graph.n):
        first = [i for i, label in zip(agents, labels, strict=True) if label == 1]
        second = [i for i, label in zip(agents, labels, strict=True) if label == 2]
        if first and second:
            best = min(best, max(reach(graph, first), reach(graph, second)))
    return best


def brute_force_rs(graph: graphs.Digraph, r: int, s: int) -> bool:
    agents = range(1, graph.n + 1)
    for labels in itertools.product((0, 1, 2), repeat=graph.n):
        first = [i for i, label in zip(agents, labels, strict=True) if label == 1]
        second = [i for i, label in zip(agents, labels, strict=True) if label == 2]
        if not first or not second:
            continue
        x1, x2 = x_set(graph, first, r), x_set(graph, second, r)
        if len(x1) < len(first) and len(x2) < len(second) and len(x1) + len(x2) < s:
            return False
    return True


def check_witness(graph: graphs.Digraph, r: int, witness: tuple[tuple[int, ...], tuple[int, ...]]) -> None:
    """Independent re-check: disjoint, nonempty, in range, neither (r+1)-reachable."""
    first, second = (set(w) for w in witness)
    assert first and second and not first & second
    assert all(1 <= i <= graph.n for i in first | second)
    for subset in (first, second):
        for i in subset:
            outside = [j for j in graph.in_of(i) if j not in subset]
            assert len(outside) <= r, f'agent {i} has {len(outside)} > {r} in-neighbours outside {subset}'


def small_graphs() -> list[tuple[str, graphs.Digraph]]:
    cases = [(f'circulant({n},{k})', graphs.circulant(n, k)) for n in range(2, 8) for k in range(0, n)]
    cases += [(f'complete({n})', graphs.complete(n)) for n in range(2, 8)]
    cases += [(f'undirected_circulant({n},{k})', graphs.undirected_circulant(n, k))
              for n in range(3, 8) for k in range(0, (n + 1) // 2)]
    rng = np.random.default_rng(2020)
    for index in range(25):
        n = int(rng.integers(2, 8))
        cases.append((f'erdos_renyi#{index}', graphs.erdos_renyi(n, float(rng.uniform(0.2, 0.95)), rng)))
    return cases


@pytest.mark.parametrize(('name', 'graph'), small_graphs(), ids=[c[0] for c in small_graphs()])
def test_exact_r_equals_brute_force(name, graph):
    result = robustness(graph)
    assert result.r == brute_force_r(graph), name
    check_witness(graph, result.r, result.witness)
    assert is_r_robust(graph, result.r) and not is_r_robust(graph, result.r + 1)


def test_sat_r_equals_brute_force_with_both_encodings():
    for name, graph in small_graphs():
        expected = brute_force_r(graph)
        for dense in (False, True):
            result = sat_robustness(graph, dense=dense, seed=graph.n)
            assert (result.r, result.method) == (expected, 'sat'), (name, dense)
            check_witness(graph, result.r, result.witness)


def seeded_families(count: int, rng: np.random.Generator) -> list[tuple[str, graphs.Digraph]]:
    """Erdos-Renyi p in {0.3, 0.5, 0.8}, k random in-neighbours k in {3, 4, 5}, circulants, n in 8..22."""
    cases = []
    for index in range(count):
        n = 8 + index % 15
        kind = index // 15 % 4
        if kind == 0:
            p = (0.3, 0.5, 0.8)[index % 3]
            cases.append((f'erdos_renyi({n},{p})#{index}', graphs.erdos_renyi(n, p, rng)))
        elif kind == 1:
            k = 3 + index % 3
            cases.append((f'in_degree({n},{k})#{index}', graphs.random_in_degree(n, k, rng)))
        elif kind == 2:
            k = int(rng.integers(1, n))
            cases.append((f'circulant({n},{k})#{index}', graphs.circulant(n, k)))
        else:
            p = float(rng.uniform(0.1, 0.95))
            cases.append((f'erdos_renyi({n},{p:.2f})#{index}', graphs.erdos_renyi(n, p, rng)))
    return cases


def test_sat_agrees_with_the_dp_on_210_seeded_graphs():
    cases = seeded_families(210, np.random.default_rng(15))
    assert len(cases) >= 200 and max(graph.n for _, graph in cases) == 22
    for index, (name, graph) in enumerate(cases):
        expected = dp_robustness(graph).r
        # The encoding chosen by density on every graph, and both of them on every fifth graph.
        for dense in [None] + ([False, True] if index % 5 == 0 else []):
            result = sat_robustness(graph, dense=dense, seed=1)
            assert result.r == expected, (name, dense, graph.in_neighbours)
            check_witness(graph, result.r, result.witness)
        assert robustness(graph).method == ('subset-dp' if graph.n <= DP_MAX_N else 'sat')


def test_the_formula_is_satisfiable_exactly_from_r_on():
    """The certificate: no witness pair at t = r - 1, one at t = r (checked against the DP's r)."""
    from pysat.solvers import Glucose4

    rng = np.random.default_rng(3)
    for graph in [graphs.erdos_renyi(14, p, rng) for p in (0.3, 0.5, 0.8)] + [graphs.circulant(16, 9)]:
        r = dp_robustness(graph).r
        for dense in (False, True):
            for t, expected in ((r - 1, False), (r, True)):
                if t < 0:
                    continue
                cnf, _, _ = pair_formula(graph, t, dense)
                with Glucose4(bootstrap_with=cnf.clauses) as solver:
                    assert solver.solve() is expected, (graph.in_neighbours, t, dense)


@pytest.mark.parametrize('case', ['erdos_renyi p=0.8', 'in_degree k=3', 'in_degree k=5', 'circulant k=15'])
def test_sat_at_n40_returns_a_valid_witness(case):
    rng = np.random.default_rng(1)
    graph = {'erdos_renyi p=0.8': lambda: graphs.erdos_renyi(40, 0.8, rng),
             'in_degree k=3': lambda: graphs.random_in_degree(40, 3, rng),
             'in_degree k=5': lambda: graphs.random_in_degree(40, 5, rng),
             'circulant k=15': lambda: graphs.circulant(40, 15)}[case]()
    result = robustness(graph)
    assert result.method == 'sat'
    check_witness(graph, result.r, result.witness)
    assert result.r <= max(int(graph.in_degrees().min()), 1)


def test_time_limit_raises_with_the_best_bound():
    graph = graphs.erdos_renyi(40, 0.5, np.random.default_rng(1))  # its proof takes seconds, not 0.3 s
    with pytest.raises(RobustnessTimeoutError, match=r'n=40 .*within 0\.3 s') as caught:
        sat_robustness(graph, time_limit_s=0.3)
    assert caught.value.upper <= int(graph.in_degrees().min())


def test_known_values_from_the_literature():
    # K_n is ceil(n/2)-robust and no more (LeBlanc et al. 2013, Lemma 7).
    for n in range(2, 12):
        assert robustness(graphs.complete(n)).r == (n + 1) // 2
    # The paper's graph (Sec. IV): 11-circulant on 15 agents is 6-robust, so F = 2.
    result = robustness(graphs.circulant(15, 11))
    assert (result.r, result.max_f) == (6, 2)
    check_witness(graphs.circulant(15, 11), 6, result.witness)
    # A directed cycle is 1-robust; an empty graph is 0-robust.
    assert robustness(graphs.circulant(6, 1)).r == 1
    assert robustness(graphs.circulant(6, 0)).r == 0


@pytest.mark.parametrize('seed', range(4))
def test_seeded_random_digraphs_of_moderate_size_recheck_witness(seed):
    rng = np.random.default_rng(seed)
    graph = graphs.erdos_renyi(16, 0.7, rng)
    result = robustness(graph)
    check_witness(graph, result.r, result.witness)
    # r cannot exceed the smallest in-degree (take S1 = {i}, S2 = the rest) unless the rest reach i.
    assert result.r <= max(int(graph.in_degrees().min()), 1)


def test_rs_robustness_equals_brute_force():
    rng = np.random.default_rng(7)
    cases = [graphs.circulant(6, 3), graphs.complete(5), graphs.undirected_circulant(7, 2)]
    cases += [graphs.erdos_renyi(6, 0.6, rng) for _ in range(6)]
    for graph in cases:
        for r in range(0, 4):
            for s in range(1, graph.n + 1):
                result = rs_robustness(graph, r, s)
                assert result.robust == brute_force_rs(graph, r, s), (graph, r, s)
                if not result.robust:
                    assert result.witness is not None, (graph, r, s)
                    first, second = result.witness
                    x1, x2 = x_set(graph, first, r), x_set(graph, second, r)
                    assert not set(first) & set(second)
                    assert len(x1) < len(first) and len(x2) < len(second) and len(x1) + len(x2) < s
    # (r, 1)-robust is r-robust
    assert rs_robustness(graphs.circulant(15, 11), 6, 1).robust


def test_f_local_names_the_offending_agent():
    graph = graphs.circulant(15, 11)
    assert f_local_violations(graph, [2, 13], 2) == []
    violations = f_local_violations(graph, [2, 3, 4], 2)
    assert violations and all(len(v.adversary_in_neighbours) == 3 for v in violations)
    assert violations[0].agent == 5 and violations[0].adversary_in_neighbours == (2, 3, 4)


def test_errors_are_clear():
    with pytest.raises(GraphError, match='at least 2 agents'):
        robustness(graphs.complete(1))
    with pytest.raises(GraphError, match=f'n={MAX_EXACT_N + 1} exceeds the limit of {MAX_EXACT_N}'):
        robustness(graphs.circulant(MAX_EXACT_N + 1, 3))
    with pytest.raises(GraphError, match=r'tabulated over all 2\^n subsets.*exceeds the limit'):
        dp_robustness(graphs.circulant(MAX_DP_N + 1, 3))
    with pytest.raises(GraphError, match='exceeds the limit'):
        rs_robustness(graphs.circulant(MAX_DP_N + 1, 3), 1, 1)
    with pytest.raises(GraphError, match='at least 2 agents'):
        sat_robustness(graphs.complete(1))
    with pytest.raises(GraphError, match='out of range'):
        graphs.from_in_neighbours({1: [5]}, n=2)
    with pytest.raises(GraphError, match='self loop'):
        graphs.from_in_neighbours({1: [1], 2: [1]})
    assert max_f_for_r(0) == -1


def test_cli_json_on_the_paper_graph(python, repo):
    out = subprocess.run([python, str(repo / 'scripts' / 'robustness.py'), '--graph', 'circulant',
                          '--n', '15', '--k', '11', '--json'], capture_output=True, text=True, check=True,
                         timeout=120)
    data = json.loads(out.stdout)
    assert data['n'] == 15 and data['r'] == 6 and data['max_f'] == 2
    first, second = data['witness']
    check_witness(graphs.circulant(15, 11), 6, (tuple(first), tuple(second)))


@pytest.mark.slow
def test_cli_json_at_n40(python, repo):
    """Issue 15's acceptance line: the exact r, max_f and a witness for ER(40, 0.5), seed 1.

    Its time (under 60 s) is measured by bench/bench_robustness.py, not asserted here: other
    work on the machine changes it.
    """
    out = subprocess.run([python, str(repo / 'scripts' / 'robustness.py'), '--graph', 'erdos_renyi',
                          '--n', '40', '--p', '0.5', '--seed', '1', '--json'], capture_output=True, text=True,
                         check=True, timeout=600)
    data = json.loads(out.stdout)
    assert set(data) == {'n', 'r', 'max_f', 'witness', 'seconds'}
    graph = graphs.erdos_renyi(40, 0.5, np.random.default_rng(1))
    assert data['n'] == 40 and data['max_f'] == max_f_for_r(data['r'])
    first, second = data['witness']
    check_witness(graph, data['r'], (tuple(first), tuple(second)))


def test_cli_scenario_and_bad_input(python, repo, tmp_path):
    out = subprocess.run([python, str(repo / 'scripts' / 'robustness.py'), '--scenario',
                          str(repo / 'scenarios' / 'paper.yaml')], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and 'F-local' in out.stdout and 'sound      yes' in out.stdout
    bad = tmp_path / 'graph.yaml'
    bad.write_text('n: 3\nin_neighbours: {1: [2], 2: [7]}\n')
    out = subprocess.run([python, str(repo / 'scripts' / 'robustness.py'), '--file', str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert 'graph.yaml' in out.stderr and 'out of range' in out.stderr and 'Traceback' not in out.stderr
