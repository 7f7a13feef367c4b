"""Scenario files nobody wrote by hand are refused fast and cleanly.

In process, hypothesis mutates scenarios/paper.yaml and variants (wrong types, missing and unknown keys
at every level, huge and tiny numbers, NaN/inf, deep nesting, long lists, anchors, alias bombs, non-UTF-8
bytes, truncation) and feeds random bytes: load_scenario returns a Scenario or raises an FtrcError naming
the file, within 5 s and 1 GiB of address space per document.  Out of process, bad files go through every
script that takes a scenario, each under RLIMIT_AS = 1 GiB and a 10 s timeout as the child of a subreaper
(which finds what it leaves behind): exit 2, one stderr line naming the file, no traceback, no process.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import operator
import resource
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from functools import reduce
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from ftrc_core.errors import FtrcError, ScenarioError
from ftrc_core.robustness import MAX_EXACT_N
from ftrc_core.scenario import Scenario, load_scenario
from ftrc_core.yaml_io import load_yaml_document, load_yaml_file

from .conftest import REPO, SCENARIOS

GIB = 2**30
SCRIPT_TIMEOUT_S, SCRIPT_MEMORY = 10.0, GIB  # the bounds of every script run on a bad file
PAPER: dict[str, Any] = yaml.safe_load((SCENARIOS / 'paper.yaml').read_text(encoding='utf-8'))
COMPLETE_15 = {i: [j for j in range(1, 16) if j != i] for i in range(1, 16)}
GRAPH_FILE = yaml.safe_dump({'n': 15, 'in_neighbours': COMPLETE_15})  # 'graph.yaml' beside fuzzed files


def bomb(levels: int = 9, width: int = 9) -> str:
    """``levels`` anchors, each a list of ``width`` aliases of the one before: width**levels leaves."""
    rows = ['  a0: &a0 [' + ', '.join(['lol'] * width) + ']']
    rows += [f'  a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * width) + ']' for i in range(1, levels)]
    return '\n'.join(rows)


def paper_text(**replace: str) -> str:
    """The paper scenario as YAML with some top-level values given as raw YAML text."""
    return ''.join(f'{key}: {replace[key]}\n' if key in replace else yaml.safe_dump({key: value})
                   for key, value in PAPER.items())


BOMB = paper_text(description='\n' + bomb())
RECURSIVE = paper_text(adversaries='\n  - agent: 2\n    signal: &s {model: crash, at_s: 1.0, before: *s}')
SHARED = paper_text(adversaries='\n  - {agent: 2, signal: &s {model: sine, amplitude: 40.0, frequency_hz: 3}}'
                                '\n  - {agent: 13, signal: {<<: *s, offset: 25.0}}')
HUGE_N = paper_text(n='100000000000', graph='{type: complete}')


# --- the bounded loader (each limit at and one past it: the doctest of yaml_io.YamlLimits) ----

def test_a_shared_signal_and_a_merge_key_are_fine(tmp_path: Path) -> None:
    adversary = load_scenario_from(SHARED.encode(), tmp_path).adversary(13)
    assert adversary is not None
    assert adversary.signal == {'model': 'sine', 'amplitude': 40.0, 'frequency_hz': 3, 'offset': 25.0}


@pytest.mark.parametrize('data, words', [
    (BOMB, 'description.a5[0]: line 9, column 12: more than 100000 YAML nodes with aliases expanded'),
    (b'a: 1\nb: "caf\xe9"\n', 'byte 0xe9 at offset 12 (line 2)'), (b'\xff\xfe\x00', 'byte 0xff at offset 0'),
    ('a: &r [1, *r]', 'recursive'), ('a: 1\na: 2', "duplicate key 'a'"),
    ('"a\\n": {b: 1, b: 1}', "'a\\n': line 1, column 15: duplicate key 'b'"),
    ('n: ' + '7' * 5000, 'line 1, column 4: cannot read'), ('seed: 2020-02-30', "cannot read '2020-02-30'"),
    ('x: ' + '[' * 5000 + ']' * 5000, 'nest'), ('- 1\n- 2', 'got a list'), ('', 'empty'),
    ('a: 1\n---\nb: 2', 'single document'), ('a: !!python/object/apply:os.system [echo]', 'constructor'),
    ('a: "\x07"', 'control characters'), ('a: \udcff', 'lone surrogate'), ('a:\n  - b\n c', 'line 3'),
    (Path('/dev/zero'), 'larger than 4194304 bytes, the limit for a scenario'),
    (Path('nope.yaml'), 'cannot read scenario (No such file'),
], ids=lambda value: str(value)[:24] if isinstance(value, (str, Path)) else None)
def test_what_safe_load_chokes_on_is_one_line_naming_the_file(data: str | bytes | Path, words: str) -> None:
    started = time.perf_counter()
    with pytest.raises(ScenarioError) as caught:  # a Path is read, only up to the size limit
        load_yaml_file(data) if isinstance(data, Path) else load_yaml_document(data, source='in.yaml')
    message = str(caught.value)
    assert message.startswith(f'{data}: ' if isinstance(data, Path) else 'in.yaml: ')
    assert words in message and '\n' not in message and time.perf_counter() - started < 1.0


# --- load_scenario, the function every script calls ---------------------------------------------

class OverBudget(BaseException):
    """A document took longer than its budget (BaseException: no ``except Exception`` swallows it)."""


@contextmanager
def bounded(seconds: float, memory: int) -> Iterator[None]:
    """Raise OverBudget after ``seconds`` and MemoryError past ``memory`` more bytes of address space."""
    status = Path('/proc/self/status').read_text().splitlines()
    vm = next(int(line.split()[1]) * 1024 for line in status if line.startswith('VmSize:'))
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = vm + memory if hard == resource.RLIM_INFINITY else min(hard, vm + memory)

    def expire(_signum: int, _frame: object) -> None:
        raise OverBudget(f'still loading after {seconds} s')

    previous = signal.signal(signal.SIGALRM, expire)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGALRM, previous)


def load_scenario_from(data: bytes, folder: Path) -> Scenario:
    """``load_scenario`` on ``data`` written to a file, within 5 s and 1 GiB; a refusal names the file."""
    (folder / 'graph.yaml').write_text(GRAPH_FILE)  # for the variant that reads its graph from a file
    file = folder / f'fuzzed-{time.monotonic_ns()}.yaml'
    file.write_bytes(data)
    try:
        with bounded(5.0, GIB), warnings.catch_warnings():
            warnings.simplefilter('ignore')
            return load_scenario(file)
    except FtrcError as err:
        assert str(file) in str(err), str(err)
        raise
    finally:
        file.unlink()


P = paper_text  # short names for the table


def A(signal: str) -> str:
    """The paper scenario with agent 2 the one adversary, sending ``signal`` (raw YAML)."""
    return paper_text(adversaries=f'[{{agent: 2, signal: {signal}}}]')


RANDOM_BYTES = np.random.default_rng(12).bytes(400)
CORPUS: dict[str, str | bytes] = {  # name: the file
    'alias-bomb': BOMB, 'recursive-alias': RECURSIVE, 'bad-date': P(seed='2020-02-30'),
    'latin-1': P(name='"caf\xe9"').encode('latin-1'), 'random-bytes': RANDOM_BYTES,
    'deep-nesting': P(description='[' * 3000 + ']' * 3000), 'huge-int': P(seed='9' * 5000),
    'duplicate-key': P(alpha='10.0\nalpha: 5.0'), 'int-beyond-float': P(alpha='9' * 400),
    'graph-dev-zero': P(graph='{type: file, path: /dev/zero}'), 'bag-list': P(bag='[mcap]'),
    'graph-bomb': P(graph='{type: file, path: bomb-graph.yaml}'),
    'huge-n': HUGE_N, 'n-1e6': P(n='1000000', graph='{type: complete}'),
    'graph-type-list': P(graph='{type: [circulant], k: 11}'),
    'model-list': A('{model: [sine]}'), 'model-mapping': A('{model: {sine: 1}}'),
    'signal-int-beyond-float': A('{model: constant, value: ' + '9' * 400 + '}'),
    'signal-mixed-keys': A('{model: constant, value: 1, 3: x, a: y}'),
    'margin-int-beyond-float': A('{model: edge_of_trim, margin: ' + '9' * 400 + '}'),
    'trace-int-beyond-float': A('{model: trace, times: [' + '9' * 400 + '], values: [1.0]}'),
    'sine-huge-frequency': A('{model: sine, amplitude: 1.0, frequency_hz: 1.0e+308}'),
    'explicit-long-key': P(graph='{type: explicit, in_neighbours: {"' + '1' * 5000 + '": [2]}}'),
    'noise-overflow': A('{model: uniform_noise, low: -1.0e+308, high: 1.0e+308}'),
    'non-finite-list': A('{model: non_finite, value: [nan]}'),
    'graph-file-word-id': P(graph='{type: file, path: word-graph.yaml}'),
    'negative-graph-seed': P(graph='{type: erdos_renyi, p: 0.9, seed: -1}'),
    'negative-states-seed': P(initial_states='{uniform: [0.0, 50.0], seed: -1}'),
    'uniform-overflow': P(initial_states='{uniform: [-1.0e+308, 1.0e+308]}'),
    'explicit-word-key': P(graph='{type: explicit, in_neighbours: {one: [2]}}'),
    'explicit-inf-id': P(graph='{type: explicit, in_neighbours: {1: [.inf]}}'),
    'newline-in-key': P(graph='{type: circulant, k: 11, "col\\nour": red}'),
    'nan-alpha': P(alpha='.nan'), 'top-level-list': b'- version: 1\n- n: 15\n',
    'unknown-nested-key': P(graph='{type: circulant, k: 11, colour: red}'),
}


def corpus_file(folder: Path, case: str) -> Path:
    (folder / 'bomb-graph.yaml').write_text('n: 15\nlists:\n' + bomb() + '\nin_neighbours: {1: *a8}\n')
    (folder / 'word-graph.yaml').write_text('n: 15\nin_neighbours: {one: [2]}\n')
    data = CORPUS[case]
    (folder / f'{case}.yaml').write_bytes(data.encode() if isinstance(data, str) else data)
    return folder / f'{case}.yaml'


@pytest.mark.parametrize('case', list(CORPUS))
def test_load_scenario_refuses_the_corpus_on_one_line(tmp_path: Path, case: str) -> None:
    with pytest.raises(ScenarioError) as caught:
        load_scenario_from(corpus_file(tmp_path, case).read_bytes(), tmp_path)
    assert '\n' not in str(caught.value)


C1, C2 = {'model': 'constant', 'value': 1.0}, {'model': 'constant', 'value': 2.0}
SIGNALS: dict[str, dict[str, Any]] = {  # one spec of every signal model, numbers in every numeric key
    'constant': {'value': 1.0}, 'ramp': {'start': 0.0, 'slope': 1.0}, 'pathological': {'a': 0.0, 'b': 1.0},
    'uniform_noise': {'low': 0.0, 'high': 1.0}, 'random_walk': {'start': 0.0, 'step_std': 1.0},
    'extreme': {'side': 'high', 'margin': 1.0, 'fallback': 0.0}, 'crash': {'at_s': 1.0, 'before': C2},
    'non_finite': {'value': 'nan', 'every': 2, 'base': C2}}
VARIANTS: dict[str, dict[str, Any]] = {
    'paper': PAPER, 'dt': {**{k: v for k, v in PAPER.items() if k != 'rate_hz'}, 'dt_s': 0.02},
    'explicit': {**PAPER, 'graph': {'type': 'explicit', 'in_neighbours': COMPLETE_15}},
    'graph_file': {**PAPER, 'graph': {'type': 'file', 'path': 'graph.yaml'}},
    'erdos_renyi': {**PAPER, 'graph': {'type': 'erdos_renyi', 'p': 0.9, 'seed': 3}, 'f': 1,
                    'adversaries': []},
    'states': {**PAPER, 'initial_states': [float(i) for i in range(15)], 'adversaries': []},
    'seeded': {**PAPER, 'initial_states': {'uniform': [0.0, 50.0], 'seed': 4}},
    **{model: {**PAPER, 'adversaries': [{'agent': 2, 'signal': {'model': model, **spec}}]}
       for model, spec in SIGNALS.items()},
    'state': {**PAPER, 'adversaries': [{'agent': 2, 'signal': 1.0, 'state': C1}]},
    'byzantine': {**PAPER, 'adversaries': [{'agent': 2, 'kind': 'byzantine', 'signal': C1,
                                            'recipients': {3: C2}}]},
    'split': {**PAPER, 'adversaries': [{'agent': 2, 'kind': 'byzantine', 'signal': {
        'model': 'split', 'high': C1, 'low': 7.5}}]},
}


def paths(node: object, prefix: tuple[Any, ...] = (),
          above: frozenset[int] = frozenset()) -> Iterator[tuple[Any, ...]]:
    """Every path to a value inside ``node``, containers first, not round a cycle that sharing made."""
    yield prefix
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        if id(value) not in above:
            yield from paths(value, (*prefix, key), above | {id(node)})


def get(doc: Any, path: tuple[Any, ...]) -> Any:
    return reduce(operator.getitem, path, doc)


def numeric_fields() -> list[Any]:
    """(variant, path) of every number in every variant; a field outside the adversaries once."""
    seen: set[tuple[Any, ...]] = set()
    out = []
    for name, doc in VARIANTS.items():
        for path in paths(doc):
            value = get(doc, path)
            if (type(value) in (int, float) and 'in_neighbours' not in path  # those: explicit-inf-id
                    and (path not in seen or path[0] == 'adversaries')):
                seen.add(path)
                out.append(pytest.param(name, path, id=f'{name}:' + '.'.join(map(str, path))))
    return out


@pytest.mark.parametrize('variant, path', numeric_fields())
def test_nan_and_inf_are_refused_in_every_numeric_field(tmp_path: Path, variant: str,
                                                        path: tuple[Any, ...]) -> None:
    for bad in (math.nan, math.inf, -math.inf):
        doc = copy.deepcopy(VARIANTS[variant])
        get(doc, path[:-1])[path[-1]] = bad
        with pytest.raises(ScenarioError) as caught:
            load_scenario_from(yaml.safe_dump(doc, sort_keys=False).encode(), tmp_path)
        named = [str(p) for p in path if isinstance(p, str)][-1]
        assert named in str(caught.value).replace('-', '_'), f'{bad} in {path}: {caught.value}'


# --- hypothesis: structured mutations and random bytes ------------------------------------------

RAW_SNIPPETS = st.one_of(  # YAML text put where a value goes: what dumping Python objects cannot make
    st.integers(1, 3000).map(lambda d: '[' * d + ']' * d),
    st.tuples(st.integers(2, 9), st.integers(2, 9)).map(lambda lw: '[' + ', '.join(
        f'&b{i} [' + ', '.join([f'*b{i - 1}' if i else 'lol'] * lw[1]) + ']' for i in range(lw[0])) + ']'),
    st.integers(0, 5000).map(lambda k: '[' + ', '.join(['0.5'] * k) + ']'),
    st.sampled_from(['&r [*r]', '&m {a: *m}', '{<<: {model: constant}, value: 1.0}', '*undefined', '.nan',
                     '-.inf', '!!python/object/apply:os.system [echo]', '2020-02-30', '9' * 5000, '1.0e+400',
                     '0x_ff', '!!binary "not base64"', '{a: 1, a: 2}', '? [k]\n: v']),
)
# n in 19..28 left out: the exact robustness check takes 0.1-28 s there, by design.  The [] and {} drawn are
# copies: a mutation appends to what it drew, and the one list of sampled_from would grow between examples.
WEIRD = st.one_of(
    st.sampled_from([None, True, False, '', 'x', '1', 'nan', '/dev/zero', [], {}, 0, -1, 1, 2, 3, 15, 16,
                     2**31, 2**63, 10**12, 10**100, 0.0, -0.0, 5e-324, 1e-300, 1e300, sys.float_info.max,
                     -sys.float_info.max, math.nan, math.inf, -math.inf]).map(copy.deepcopy),
    st.integers().filter(lambda v: not 19 <= v <= MAX_EXACT_N), st.floats(), st.text(max_size=20),
    st.lists(st.floats() | st.integers(-3, 30), max_size=20),
    st.dictionaries(st.text(max_size=8), st.integers()),
)


def _mutate(draw: st.DrawFn, doc: Any, raw: dict[str, str]) -> None:
    """One mutation at a random path: set, drop, add an unknown key or item, raw YAML, or share an object."""
    path = draw(st.sampled_from(list(paths(doc))))
    parent, key = (get(doc, path[:-1]), path[-1]) if path else (None, None)
    kind = draw(st.sampled_from(['set', 'set', 'drop', 'unknown', 'raw', 'share']))
    target = get(doc, path)
    if kind == 'unknown' and isinstance(target, list):
        target.append(draw(WEIRD))
    elif kind == 'unknown' and isinstance(target, dict):
        target[draw(st.text(max_size=12))] = draw(WEIRD)
    elif parent is None:
        return
    elif kind == 'drop':
        del parent[key]
    elif kind == 'raw':
        placeholder = f'FUZZRAW{len(raw)}X'
        raw[placeholder] = draw(RAW_SNIPPETS)
        parent[key] = placeholder
    elif kind == 'share':
        others = [p for p in paths(doc) if p[:len(path)] != path and path[:len(p)] != p
                  and isinstance(get(doc, p), (dict, list))]
        if others:
            parent[key] = get(doc, draw(st.sampled_from(others)))  # one object twice: an anchor, an alias
    else:
        parent[key] = draw(WEIRD)


@st.composite
def mutated_documents(draw: st.DrawFn) -> bytes:
    """A variant of the paper scenario, 1-5 mutations, dumped (shared objects as aliases), maybe corrupted."""
    doc = copy.deepcopy(draw(st.sampled_from(list(VARIANTS.values()))))
    raw: dict[str, str] = {}
    for _ in range(draw(st.integers(1, 5))):
        _mutate(draw, doc, raw)
    text = yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)
    for placeholder, snippet in raw.items():
        text = text.replace(placeholder, snippet)
    data, corrupt = text.encode(), draw(st.sampled_from(['none', 'none', 'none', 'byte', 'truncate']))
    at = draw(st.integers(0, max(len(data) - 1, 0)))
    if corrupt == 'byte':
        return data[:at] + bytes([draw(st.integers(0, 255))]) + data[at:]
    return data[:at] if corrupt == 'truncate' else data


YAMLISH = st.text(alphabet=':-[]{}&*!|>\'"%@`#,? \n\ta0.<', max_size=120).map(str.encode)
FUZZED = st.one_of(mutated_documents(), mutated_documents(), st.binary(max_size=600), YAMLISH)


@settings(max_examples=400, deadline=None, derandomize=True, database=None,
          phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
@given(data=FUZZED)
@example(data=BOMB.encode())
@example(data=RECURSIVE.encode())
@example(data=HUGE_N.encode())
def test_fuzzed_documents_load_or_are_refused_naming_the_file(tmp_path: Path, data: bytes) -> None:
    with contextlib.suppress(FtrcError):  # load_scenario_from checked that the message names the file
        load_scenario_from(data, tmp_path)


# --- every script that takes a scenario, out of process ----------------------------------------

_SUBREAPER = r'''
import ctypes, json, os, resource, signal, subprocess, sys, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER: what the script leaves behind is ours
limit, timeout, report, cmd = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4:]
child = subprocess.Popen(cmd, preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit)))
try:
    code, timed_out = child.wait(timeout), False
except subprocess.TimeoutExpired:
    child.kill()
    code, timed_out = child.wait(), True
left = []
for _ in range(3):  # the children of a killed orphan are adopted next
    for pid in [int(p) for p in os.listdir('/proc') if p.isdigit()]:
        try:
            if int(open(f'/proc/{pid}/stat').read().rsplit(')', 1)[1].split()[1]) == os.getpid():
                left.append(open(f'/proc/{pid}/cmdline').read().replace('\0', ' ')[:200] or str(pid))
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
        except (OSError, IndexError, ValueError):
            pass  # gone meanwhile
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
json.dump(dict(code=code, timed_out=timed_out, left_behind=left, peak_rss=rss), open(report, 'w'))
'''
SCRIPT_CASES = ['alias-bomb', 'recursive-alias', 'latin-1', 'random-bytes', 'deep-nesting', 'duplicate-key',
                'huge-int', 'huge-n', 'newline-in-key', 'nan-alpha', 'top-level-list', 'unknown-nested-key']
SCRIPTS = ['simulate.py', 'run_network.py', 'robustness.py', 'compare.py', 'attack_search.py', 'sweep.py',
           'chaos.py', 'soak.py']


def _script_arguments(script: str, out: Path) -> list[str]:
    """What each script needs besides the file; small, so that a file that slips through ends fast."""
    # --domain-id 999 is refused right after the scenario loads: a file that slips through
    # fails this test (that message does not name the file) without starting a network.  chaos.py and
    # soak.py check their options first; a file that slips through them starts a network, which the
    # subreaper's timeout ends (and the test fails).
    return {'run_network.py': ['--out', str(out), '--domain-id', '999'],
            'attack_search.py': ['--budget', '1', '--out', str(out.with_suffix('.yaml'))],
            'sweep.py': ['--grid', 'seed=1', '--out', str(out), '--no-plot'],
            'chaos.py': ['--runs', '1', '--duration', '3', '--out', str(out)],
            'soak.py': ['--minutes', '0.1', '--out', str(out)]}.get(script, [])


def _run_one(folder: Path, script: str, case: str) -> dict[str, Any]:
    file, out, report = (folder / f'{case}.yaml', folder / f'out-{script}-{case}',
                         folder / f'{script}-{case}.json')
    flag = ['--scenario'] if script == 'robustness.py' else []
    wrapper = [sys.executable, '-c', _SUBREAPER, str(SCRIPT_MEMORY), str(SCRIPT_TIMEOUT_S), str(report),
               sys.executable, str(REPO / 'scripts' / script), *flag]
    extra = _script_arguments(script, out)
    started = time.monotonic()  # the wrapper's own start (~0.05 s) counts against the script
    proc = subprocess.run([*wrapper, str(file), *extra], check=False, capture_output=True,
                          text=True, errors='replace', timeout=SCRIPT_TIMEOUT_S + 20, cwd=REPO)
    return {**json.loads(report.read_text()), 'seconds': time.monotonic() - started, 'stderr': proc.stderr,
            'file': str(file), 'out': out}


@pytest.fixture(scope='module')
def script_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], dict[str, Any]]:
    """Every script on the corpus files named in SCRIPT_CASES, two at a time (the machine has two cores)."""
    folder = tmp_path_factory.mktemp('corpus')
    for case in SCRIPT_CASES:
        corpus_file(folder, case)
    jobs = [(script, case) for case in SCRIPT_CASES for script in SCRIPTS]  # the bombs, the slowest, first
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(jobs, pool.map(lambda job: _run_one(folder, *job), jobs), strict=True))


@pytest.mark.parametrize('script, case', [pytest.param(script, case, id=f'{script}-{case}')
                                          for script in SCRIPTS for case in SCRIPT_CASES])
def test_every_script_refuses_the_corpus_with_exit_2_and_one_line(
        script_runs: dict[tuple[str, str], dict[str, Any]], script: str, case: str) -> None:
    run = script_runs[(script, case)]
    print(f"{script} {case}: exit {run['code']}, {run['seconds']:.2f} s, RSS {run['peak_rss'] >> 20} MiB")
    assert not run['timed_out'] and run['seconds'] <= SCRIPT_TIMEOUT_S and run['peak_rss'] < SCRIPT_MEMORY
    assert run['left_behind'] == [], f"processes outlived the script: {run['left_behind']}"
    assert 'Traceback' not in run['stderr'], run['stderr'][-2000:]
    lines = run['stderr'].splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {run['file']}: "), run['stderr'][-2000:]
    assert run['code'] == 2
    if script in ('run_network.py', 'chaos.py', 'soak.py'):
        assert not run['out'].exists(), f'{script} made its output folder before refusing the scenario'
