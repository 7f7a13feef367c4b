"""The processes of a chaos run (:mod:`ftrc_runner.chaos`): the runner started, the plan carried out, the
run's leftovers gathered for :func:`ftrc_runner.chaos.check_run`.

A series lays out ``DIR/run_<k>/``: ``chaos.json`` (the plan, written before
the run and rewritten with what was done and every check after it),
``runner.log`` (the runner's output) and ``run/`` (the runner's output
folder).  ``DIR/series.json`` totals the series.  With ``lock`` each run
holds that file's ``flock`` from its first look at ``/dev/shm`` to its last
check, so that other real-process runs on the machine wait between runs,
not for the whole series.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path

from ftrc_core.offline import OfflineVerdict, judge_agents
from ftrc_core.scenario import Scenario

from .chaos import (
    RUNNER,
    ChaosPlan,
    Check,
    Done,
    Kind,
    Observed,
    Phase,
    as_json,
    check_run,
    faulty_set,
    plan_chaos,
)
from .cleaner import process_alive as _alive
from .environment import REPO
from .events import EventReader
from .shm import SHM, lockless_fastdds_ports, stale_fastdds_segments
from .supervisor import parent_death_preexec

#: How long after the runner's end its nodes and its cleaner may live [s].
ORPHAN_S, CLEANER_S = 3.0, 20.0
Step = tuple[int, int, signal.Signals]  # (due [ns since the epoch], action index, signal)


@dataclass(frozen=True, slots=True)
class ChaosRun:
    """One run of a series: its plan, what was done, the checks, its folder."""

    plan: ChaosPlan
    done: tuple[Done, ...]
    checks: tuple[Check, ...]
    folder: Path

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]


def _events(out: Path) -> list[dict[str, object]]:
    try:
        lines = (out / 'events.jsonl').read_text(encoding='utf-8').splitlines(keepends=True)
    except OSError:
        return []
    return [json.loads(line) for line in lines if line.endswith('\n')]


def _json(path: Path) -> dict[str, object] | None:
    try:
        value = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def run_processes(out: Path) -> tuple[list[int], list[int]]:
    """Live processes of the run in ``out``: (the pids of ``processes.json`` and every other process whose
    command line names ``out``, the cleaner apart; the cleaner)."""
    try:
        listed = [int(p['pid']) for p in json.loads((out / 'processes.json').read_text(encoding='utf-8'))]
    except (OSError, ValueError, KeyError, TypeError):
        listed = []
    nodes, cleaners = {p for p in listed if _alive(p)}, set[int]()
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            command = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if str(out) in command and _alive(int(entry.name)):
            (cleaners if 'ftrc_runner.cleaner' in command else nodes).add(int(entry.name))
    return sorted(nodes), sorted(cleaners)


def fastdds_files(root: Path = SHM) -> set[str]:
    """The names of the Fast DDS files in ``root`` (segments, locks, ports, port mutexes)."""
    return {p.name for p in root.glob('*fastrtps_*')} if root.is_dir() else set()


def _base(name: str) -> str:
    """The segment or port a Fast DDS file belongs to (its lock, its mutex: the same)."""
    return name.removeprefix('sem.').removesuffix('_mutex').removesuffix('_el').removesuffix('_sl')


def held_fastdds_files(pids: Sequence[int]) -> set[str]:
    """The segments and ports (by :func:`_base` name) whose files the live processes ``pids`` have open.

    An owner keeps its segment's and its ports' lock files open while alive, so this finds every segment
    and port a process owns (its descriptors: a tenth of the cost of reading its memory maps).
    """
    found = set()
    for pid in pids:
        try:
            paths = [os.readlink(fd) for fd in Path(f'/proc/{pid}/fd').iterdir()]
        except OSError:
            continue
        found |= {_base(path.rsplit('/', 1)[1]) for path in paths
                  if path.startswith(f'{SHM}/') and 'fastrtps_' in path}
    return found


def stale_of_run(mine: set[str], domain_id: int, root: Path = SHM) -> tuple[str, ...]:
    """Stale Fast DDS files (:mod:`ftrc_runner.shm`) of the run: of a segment or port its processes held
    (``mine``, :func:`held_fastdds_files`) or of a port of its domain."""
    ports = {f'fastrtps_port{7400 + 250 * domain_id + k}' for k in range(250)}
    stale = {p.name for p in (*stale_fastdds_segments(root), *lockless_fastdds_ports(root))}
    return tuple(sorted(n for n in stale if _base(n) in mine | ports))


def _steps(plan: ChaosPlan, phase: Phase, origin_ns: int) -> list[Step]:
    out: list[Step] = []
    for index, action in enumerate(plan.actions):
        if action.phase is phase:
            due = origin_ns + int(action.at_s * 1e9)
            out.append((due, index, signal.SIGKILL if action.kind is Kind.KILL else signal.SIGSTOP))
            if action.kind is not Kind.KILL:
                out.append((due + int(action.hold_s * 1e9), index, signal.SIGCONT))
    return out


def _send(target: str, pid: int | None, signum: signal.Signals) -> bool:
    try:
        if pid is None:
            return False
        (os.kill if target == RUNNER else os.killpg)(pid, signum)  # a node is its process group's leader
    except (ProcessLookupError, PermissionError):
        return False
    return True


def _due(plan: ChaosPlan, events: EventReader, pids: dict[str, int], origins: dict[Phase, int]) -> list[Step]:
    """The steps of the phases whose origin (the spawn, the start) the new lines of ``events.jsonl`` show."""
    steps: list[Step] = []
    for event in events.new_events():
        if event['event'] == 'spawned' and Phase.DISCOVERY not in origins:
            processes = event['processes']
            listed = processes if isinstance(processes, list) else []
            pids.update({str(p['label']): int(p['pid']) for p in listed})
            origins[Phase.DISCOVERY] = int(str(event['wall_ns']))
            steps += _steps(plan, Phase.DISCOVERY, origins[Phase.DISCOVERY])
        elif event['event'] == 'start' and Phase.EXPERIMENT not in origins:
            origins[Phase.EXPERIMENT] = int(str(event['start_ns']))
            steps += _steps(plan, Phase.EXPERIMENT, origins[Phase.EXPERIMENT])
    return steps


def drive(plan: ChaosPlan, runner: subprocess.Popen[bytes], out: Path) -> tuple[tuple[Done, ...], set[str]]:
    """Carry out the plan on a running runner until it ends; what was done and the Fast DDS segments and
    ports the run's processes held meanwhile (looked at every 0.5 s)."""
    pids: dict[str, int] = {RUNNER: runner.pid}
    pending: list[Step] = []
    origins: dict[Phase, int] = {}
    done: dict[int, Done] = {}
    mine: set[str] = set()
    deadline, next_look = time.monotonic() + plan.duration_s + 150.0, 0.0
    events = EventReader(out / 'events.jsonl')
    while runner.poll() is None and time.monotonic() < deadline:
        if len(origins) < 2:
            pending += _due(plan, events, pids, origins)
        now = time.time_ns()
        for step in sorted(s for s in pending if s[0] <= now):
            pending.remove(step)
            action = plan.actions[step[1]]
            sent = _send(action.target, pids.get(action.target), step[2])
            start = origins.get(Phase.EXPERIMENT)
            if step[2] is not signal.SIGCONT:
                done[step[1]] = Done(action, pids.get(action.target) if sent else None,
                                     None if start is None or now < start else round((now - start) / 1e9, 3),
                                     'done' if sent else 'process gone')
        if time.monotonic() >= next_look:
            mine |= held_fastdds_files(list(pids.values()))
            next_look = time.monotonic() + 0.5
        time.sleep(0.02)
    for step in pending:  # the run ended with a stop pending: nothing stays stopped
        if step[2] is signal.SIGCONT:
            _send(plan.actions[step[1]].target, pids.get(plan.actions[step[1]].target), signal.SIGCONT)
    return tuple(done.get(i, Done(a, None, None, 'not reached: the run ended first'))
                 for i, a in enumerate(plan.actions)), mine


def _wait_gone(out: Path, node_s: float, cleaner_s: float) -> tuple[list[int], list[int]]:
    """Wait up to ``node_s`` [s] for the run's nodes and ``cleaner_s`` for its cleaner; SIGKILL and return
    those still alive then."""
    began = time.monotonic()
    nodes, cleaners = run_processes(out)

    def waiting() -> bool:
        age = time.monotonic() - began
        return bool(nodes and age < node_s) or bool(cleaners and age < cleaner_s)

    while waiting():
        time.sleep(0.1)
        nodes_now, cleaners = run_processes(out)
        nodes = nodes_now if time.monotonic() - began < node_s else nodes
    for pid in {*nodes, *cleaners}:  # reported; then gone, so that the next run starts clean
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return nodes, cleaners


def _subset(recorded: OfflineVerdict, scenario: Scenario,
            agents: Sequence[int]) -> Mapping[str, object] | None:
    """The verdict (``as_dict``) of the bag's held states of ``agents`` alone (None: no trajectories)."""
    judged, times = recorded.verdict, recorded.times
    if judged is None or not set(agents) & set(recorded.agent_ids) or not times.size:
        return None
    return judge_agents(scenario, times, recorded.states, recorded.agent_ids, agents,
                        record_end_s=float(times[-1]), start_source=judged.start_source).as_dict()


def _bag(bag: Path, python: str) -> tuple[int | None, dict[str, object] | None]:
    """``analyze_bag.py BAG --json --no-simulator``: its exit code and JSON."""
    try:
        done = subprocess.run([python, str(REPO / 'scripts' / 'analyze_bag.py'), str(bag), '--json',
                               '--no-simulator'], capture_output=True, text=True, timeout=180, check=False)
    except subprocess.TimeoutExpired:
        return None, None
    try:
        figures = json.loads(done.stdout)
    except ValueError:
        figures = None
    return done.returncode, figures if isinstance(figures, dict) else None


def observe(scenario: Scenario, plan: ChaosPlan, done: Sequence[Done], runner: subprocess.Popen[bytes],
            out: Path, mine: set[str], began: float, *, python: str) -> Observed:
    """Everything the post-conditions look at, once the runner has ended (or was killed)."""
    returncode = None if any(d.action.target == RUNNER and d.action.kind is Kind.KILL and d.pid is not None
                             for d in done) else runner.returncode
    elapsed = time.monotonic() - began
    remaining, cleaners = _wait_gone(out, ORPHAN_S, CLEANER_S)
    stale = stale_of_run(mine, plan.domain_id)
    summary, started = _json(out / 'summary.json'), any(e['event'] == 'start' for e in _events(out))
    bag_exit, figures = _bag(out / 'bag', python) if started and (out / 'bag').exists() else (None, None)
    theorem = live = None
    if bag_exit == 0:
        from .offline import analyze_bag  # reads rosbags: only when there is a bag

        recorded = analyze_bag(out / 'bag', run_simulator=False).verdict
        phi = set(faulty_set(scenario, done))
        theorem = _subset(recorded, scenario, [a for a in scenario.normal_ids if a not in phi])
        silent = summary.get('silent_at_end') if summary is not None else None
        quiet = set(silent) if isinstance(silent, list) else set()
        live = _subset(recorded, scenario, [a for a in scenario.normal_ids if a not in quiet])
    return Observed(runner.pid, returncode, elapsed, _json(out / 'run.json'), summary, started,
                    tuple(remaining), tuple(cleaners), stale, bag_exit, figures, theorem, live, len(mine))


@contextmanager
def _held(lock: Path) -> Iterator[None]:
    with lock.open('a') as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _write(folder: Path, plan: ChaosPlan, done: Sequence[Done] = (), checks: Sequence[Check] = ()) -> None:
    record = {'plan': as_json(plan), 'done': as_json(done), 'checks': as_json(checks),
              'passed': bool(checks) and all(c.ok for c in checks)}
    (folder / 'chaos.json').write_text(json.dumps(record, indent=2) + '\n', encoding='utf-8')


def chaos_run(scenario_file: Path, scenario: Scenario, plan: ChaosPlan, folder: Path, *,
              python: str = sys.executable, say: Callable[[str], None] = print) -> ChaosRun:
    """Start ``run_network.py`` with the plan's domain and duration in ``folder/run``, drive, check."""
    folder.mkdir(parents=True, exist_ok=False)
    _write(folder, plan)
    out, began = folder / 'run', time.monotonic()
    command = [python, str(REPO / 'scripts' / 'run_network.py'), str(scenario_file), '--duration',
               f'{plan.duration_s:g}', '--domain-id', str(plan.domain_id), '--out', str(out), '--quiet']
    with (folder / 'runner.log').open('wb') as log:
        runner = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                  cwd=REPO, start_new_session=True,
                                  preexec_fn=parent_death_preexec(os.getpid()))  # noqa: PLW1509 - prctl only
    try:
        done, mine = drive(plan, runner, out)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
    for entry in done:
        when = f' (pid {entry.pid}, t = {entry.t_s} s)' if entry.pid and entry.t_s is not None else ''
        say(f'    {entry.action.text()}: {entry.note}{when}')
    checks = tuple(check_run(scenario, plan, done, observe(scenario, plan, done, runner, out, mine, began,
                                                           python=python)))
    _write(folder, plan, done, checks)
    return ChaosRun(plan, done, checks, folder)


def run_series(scenario_file: Path, scenario: Scenario, *, runs: int, seed: int, out: Path, first: int = 0,
               agents: int = 1, duration_s: float | None = None, lock: Path | None = None,
               python: str = sys.executable, say: Callable[[str], None] = print) -> list[ChaosRun]:
    """``runs`` chaos runs of series ``seed`` from index ``first``; ``out/series.json`` totals them."""
    results: list[ChaosRun] = []
    for index in range(first, first + runs):
        plan = plan_chaos(scenario, seed, index, agents=agents, duration_s=duration_s)
        say(f'chaos run {index} (seed {seed}, run {index}; domain {plan.domain_id}, {plan.duration_s:g} s): '
            + ('; '.join(a.text() for a in plan.actions) or 'no fault'))
        with _held(lock) if lock is not None else nullcontext():
            result = chaos_run(scenario_file, scenario, plan, out / f'run_{index:03d}', python=python,
                               say=say)
        results.append(result)
        say(f'  run {index}: ' + (f'all {len(result.checks)} checks passed' if not result.failed else
                                  'FAILED ' + '; '.join(f'{c.name}: {c.detail}' for c in result.failed)))
        (out / 'series.json').write_text(json.dumps(series_totals(results, seed), indent=2) + '\n',
                                         encoding='utf-8')
    return results


def series_totals(results: Sequence[ChaosRun], seed: int) -> dict[str, object]:
    """Runs, faults done by kind and target class, post-conditions evaluated and failed by name."""
    faults: dict[str, int] = {}
    for result in results:
        for entry in result.done:
            if entry.pid is not None:
                who = entry.action.target.split()[0]
                key = f'{entry.action.kind.value} {who}'
                faults[key] = faults.get(key, 0) + 1
    evaluated: dict[str, int] = {}
    failures: dict[str, int] = {}
    for result in results:
        for check in result.checks:
            evaluated[check.name] = evaluated.get(check.name, 0) + 1
            if not check.ok:
                failures[check.name] = failures.get(check.name, 0) + 1
    return {'seed': seed, 'runs': len(results), 'faults': dict(sorted(faults.items())),
            'checks': sum(len(r.checks) for r in results), 'evaluated': evaluated, 'failures': failures,
            'failed_runs': [r.plan.index for r in results if r.failed]}
