"""A live run in small steps: plan, output folder, spawn, discovery, start, experiment, collect, summary.

:func:`execute` is the whole run for ``scripts/run_network.py``.  Everything
that can be refused is refused by :func:`plan_run` before a file is written
or a process started (exit code 2).  Then ``run.json`` is written first and
updated last (:mod:`ftrc_runner.events`), a detached cleaner is started
(:mod:`ftrc_runner.cleaner`), the run YAML is written once and every node
gets a params file of :func:`ftrc_core.views.node_parameters` pointing at it.
Exit codes: 0 the run completed (whatever the verdict), 1 it could not
(discovery timed out, a node died before the start, no verdict), 130
interrupted (SIGINT, SIGTERM).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

from ftrc_core.run_options import NodeIdentity, Role, RunOptions
from ftrc_core.scenario import Scenario
from ftrc_core.simulator import simulate
from ftrc_core.summary import MonitorVerdict, ProcessDeath, Resources, RunFacts, SummaryError, build_summary
from ftrc_core.views import node_name, node_parameters, parse_only

from . import output
from .cleaner import start_cleaner
from .coordinator import Coordinator
from .environment import REPO, DdsSettings
from .events import Event, EventLog, RunMarker
from .forkclient import ForkServerError
from .progress import DiscoveryLine, discovery_view
from .shm import clean_stale_fastdds_segments
from .statuses import DiscoveryBook, DiscoveryProgress, bag_failure, status_sources, tick_counts
from .supervisor import StartMethod, Supervisor
from .viewer import check_port, spawn_viewer, viewer_died

#: Margins [s]: the start is announced this far ahead; the experiment is watched this long past its end;
#: the final statuses and the verdict are awaited at most this long.
START_LEAD_S, END_MARGIN_S, COLLECT_TIMEOUT_S = 0.5, 0.3, 15.0
#: Disk space held in the output folder from the start and freed when the bag fills the disk, so that
#: the runner's last words (events, run.json) still fit [bytes].
RESERVE_FILE, RESERVE_BYTES = 'reserve.bin', 2**20


@dataclass(frozen=True, slots=True)
class RunRequest:
    """What to run: the scenario (overrides applied), the options, the DDS settings, the runner's own options.

    ``only`` selects part of the network (:func:`ftrc_core.views.parse_only`);
    ``out`` None means :func:`ftrc_runner.output.default_out`; times in [s];
    ``foxglove_port`` starts the Foxglove viewer on it (:mod:`ftrc_runner.viewer`);
    ``start`` how node processes start (:class:`ftrc_runner.supervisor.StartMethod`).
    """

    scenario: Scenario
    options: RunOptions
    dds: DdsSettings
    only: str | None = None
    out: Path | None = None
    discovery_timeout_s: float = 60.0
    min_free_bytes: float = 64 * 2**20
    quiet: bool = False
    python: str = sys.executable
    foxglove_port: int | None = None
    start: StartMethod = StartMethod.FORK


@dataclass(frozen=True, slots=True)
class RunPlan:
    """What the request derives to, before anything is written: the nodes started here, whether it leads.

    The leader is the runner that starts the monitor: it announces the start
    and writes the summary; it waits for every node of the scenario.
    """

    request: RunRequest
    out: Path
    nodes: tuple[NodeIdentity, ...]
    leader: bool
    expected: tuple[str, ...]


class Interrupted(Exception):
    """SIGINT or SIGTERM reached the runner."""


class RunFailed(Exception):
    """The run cannot go on (the message says why); exit code 1."""


def plan_run(request: RunRequest) -> RunPlan:
    """Derive the plan; raises the core's or the runner's error (named) for what cannot run."""
    scenario = request.scenario
    check_port(request.foxglove_port)
    nodes = parse_only(request.only, scenario, request.options)
    leader = any(node.role is Role.MONITOR for node in nodes)
    mine = {a for node in nodes for a in node.agents}
    # The leader waits for the whole scenario; a follower's book follows its own nodes.
    expected = tuple(s.label for s in status_sources(scenario) if leader or s.agent in mine)
    return RunPlan(request, request.out or output.default_out(scenario), nodes, leader, expected)


@dataclass
class _Run:
    """The state of a run in progress (one per :func:`execute`)."""

    plan: RunPlan
    out: Path
    options: RunOptions
    events: EventLog
    supervisor: Supervisor
    coordinator: Coordinator
    book: DiscoveryBook = field(init=False)
    line: DiscoveryLine = field(init=False)
    died: list[ProcessDeath] = field(default_factory=list)
    #: Past the experiment's end a node that exits with code 0 has ended by itself (``end_grace_s``).
    over: bool = False

    def say(self, text: str) -> None:
        if not self.plan.request.quiet:
            print(text, flush=True)

    def listen(self, seconds: float) -> None:
        """Hear the network for ``seconds`` [s]; note deaths."""
        for status in self.coordinator.poll(seconds):
            self.book.observe(status, time.monotonic())
        if (error := self.coordinator.monitor_error) is not None:  # a full disk: the run cannot go on
            failure = bag_failure(self.out, self.out / 'bag', error)  # the free space before the reserve's
            (self.out / RESERVE_FILE).unlink(missing_ok=True)
            raise RunFailed(failure)
        for child, death in self.supervisor.newly_dead():
            if (self.over and death.returncode == 0) or viewer_died(child, death, self.events):
                continue  # a node's own end after the experiment; the viewer's death is only a warning
            self.died.append(death)
            self.events.emit(Event.DIED, label=death.label, pid=death.pid, returncode=death.returncode,
                             log=death.log)
            tail = '\n'.join(f'  | {line}' for line in child.tail().splitlines())
            print(f'error: {death.label} (pid {death.pid}) exited with code {death.returncode}; last log '
                  f'lines:\n{tail}', file=sys.stderr, flush=True)


def _spawn(run: _Run, scenario_file: Path) -> None:
    """Write each node's params and start it (the monitor first: slowest to start, must hear everyone)."""
    plan = run.plan
    run.line = DiscoveryLine.for_stdout(quiet=plan.request.quiet)
    zygote = run.supervisor.zygote
    waited_s = 0.0
    if zygote is not None:  # the pre-started parent: the first fork is the first spawn
        run.line.spawning(0, len(plan.nodes), 0.0)
        waited_s = zygote.wait_ready()
    starts = []
    for identity in plan.nodes:
        params = output.write_params(run.out, identity, node_parameters(identity, run.options,
                                                                        scenario_file=str(scenario_file)))
        command = output.node_command(plan.request.python, identity, params)
        log = run.out / 'logs' / f'{node_name(identity)}.log'
        starts.append((output.process_label(identity), command, log))
    run.book = DiscoveryBook(plan.expected, time.monotonic())  # discovery is timed from the first spawn
    processes: list[dict[str, object]] = []
    for identity, child in zip(plan.nodes, run.supervisor.spawn_all(starts), strict=True):
        processes.append({'label': child.label, 'node': node_name(identity), 'pid': child.pid,
                          'log': str(child.log_path)})
        run.line.spawning(len(processes), len(plan.nodes), time.monotonic() - run.book.began_s)
    run.line.close()  # what follows on lines of its own
    if (port := plan.request.foxglove_port) is not None:  # last: it must not delay the network's start-up
        processes.append(spawn_viewer(run.supervisor, run.out, python=plan.request.python,
                                      options=run.options, scenario_file=scenario_file, port=port))
    run.supervisor.all_started()
    output.write_processes(run.out, processes)
    forkserver = None if zygote is None else {
        'pid': zygote.process.pid, 'preload_s': zygote.preload_s, 'waited_s': waited_s,
        'ready_s': None if zygote.ready_s is None else zygote.ready_s - zygote.began_s}
    run.events.emit(Event.SPAWNED, processes=processes, start=plan.request.start.value, forkserver=forkserver)
    run.say(f'run: started {len(processes)} processes (pids {", ".join(str(p["pid"]) for p in processes)})')


def _discover(run: _Run) -> float:
    """Wait until every expected node is ready (a follower: until the start is heard); return the time [s]."""
    deadline = time.monotonic() + run.plan.request.discovery_timeout_s
    last: DiscoveryProgress | None = None
    with run.line as line:  # shown from the first spawn on
        while True:
            view = discovery_view(run.book, time.monotonic())
            if view.progress != last:
                run.events.emit(Event.DISCOVERY, **view.as_event())
                last = view.progress
            line.show(view)
            if run.book.connected if run.plan.leader else run.coordinator.start_ns is not None:
                break
            if time.monotonic() > deadline:
                raise RunFailed(f'discovery did not finish within {run.plan.request.discovery_timeout_s:g} '
                                f's; {run.book.failure()}')
            run.listen(0.05)  # a status is stamped when its window ends: keep the window short
            if run.died:
                first = run.died[0]
                raise RunFailed(f'{first.label} died before the network was connected; see {first.log}')
    discovery_s = time.monotonic() - run.book.began_s
    run.events.emit(Event.CONNECTED, discovery_s=discovery_s)
    run.say(f'run: network connected in {discovery_s:.2f} s')
    return discovery_s


def _start(run: _Run) -> int:
    """The common start [ns since the epoch]: announced by the leader, heard by a follower."""
    start_ns = run.coordinator.announce_start(START_LEAD_S) if run.plan.leader else run.coordinator.start_ns
    if start_ns is None:
        raise RunFailed('no start time was announced')
    run.events.emit(Event.START, start_ns=start_ns, announced=run.plan.leader)
    return start_ns


def _experiment(run: _Run, start_ns: int) -> Resources:
    """Watch the experiment (V once a second) to its end; the CPU and memory it took."""
    end_ns = start_ns + int((run.plan.request.scenario.duration_s + END_MARGIN_S) * 1e9)
    while time.time_ns() < start_ns:
        run.listen(0.02)
    usage, began = run.supervisor.usage(), time.monotonic()
    next_report = start_ns
    while (now := time.time_ns()) < end_ns:
        if now >= next_report:
            t, v = (now - start_ns) / 1e9, run.coordinator.v
            run.say(f'  t = {t:6.2f} s   V = {"n/a" if v is None else f"{v:9.4f}"}')
            ticks, late = tick_counts(run.book.latest.values())  # the soak's late fraction over a window
            run.events.emit(Event.PROGRESS, t=t, v=v, ticks=ticks, late_ticks=late)
            next_report += 1_000_000_000
        run.listen(0.1)
    resources = Resources.between(usage, run.supervisor.usage(), time.monotonic() - began)
    run.over = True
    run.events.emit(Event.FINISHED, t=(time.time_ns() - start_ns) / 1e9)
    return resources


def _collect(run: _Run) -> MonitorVerdict | None:
    """Wait for the agents' final statuses and the monitor's verdict (the leader); return the verdict."""
    verdict_file = run.out / 'monitor_summary.json'
    agents = sum(len(n.agents) for n in run.plan.nodes if n.role in (Role.AGENT, Role.HOST))
    wait_until = time.monotonic() + COLLECT_TIMEOUT_S
    while time.monotonic() < wait_until:
        run.listen(0.1)
        finals = sum(1 for s in run.book.latest.values() if s.figures is not None and s.finished)
        monitor_gone = any(d.label == 'monitor' for d in run.died)
        verdict_over = not run.plan.leader or verdict_file.exists() or monitor_gone
        if verdict_over and finals >= agents:
            break
    if not run.plan.leader:
        return None
    try:
        return MonitorVerdict.from_json(json.loads(verdict_file.read_text(encoding='utf-8')))
    except (OSError, ValueError, SummaryError) as err:
        print(f'error: the monitor wrote no verdict ({verdict_file}: {err}); see '
              f'{run.out / "logs" / "monitor.log"}', file=sys.stderr)
        return None


def _summarize(run: _Run, verdict: MonitorVerdict | None, discovery_s: float, resources: Resources) -> None:
    """Write summary.json and print the summary."""
    scenario = run.plan.request.scenario
    simulated = simulate(scenario, record_states=False).verdict
    facts = RunFacts(run.plan.request.dds.domain, discovery_s, len(run.supervisor.children), run.options,
                     run.out)
    agents = [s.figures for s in run.book.latest.values() if s.figures is not None]
    summary = build_summary(
        scenario, verdict=verdict, agents=agents,
        simulated={'t_consensus_s': simulated.t_consensus_s, 'v_final': simulated.v_final,
                   'invariant_held': simulated.invariant_held},
        facts=facts, discovery=run.book.profile(), resources=resources, died=run.died)
    summary.summary_path.write_text(json.dumps(summary.as_json(), indent=2), encoding='utf-8')
    run.events.emit(Event.SUMMARY, path=summary.summary_path)
    print(summary.text(), flush=True)


def _network(run: _Run, scenario_file: Path) -> tuple[int, str]:
    _spawn(run, scenario_file)
    discovery_s = _discover(run)
    start_ns = _start(run)
    resources = _experiment(run, start_ns)
    verdict = _collect(run)
    if not run.plan.leader:
        return 0, 'completed (the runner with the monitor writes the summary)'
    _summarize(run, verdict, discovery_s, resources)
    return (0, 'completed') if verdict is not None else (1, 'the monitor wrote no verdict')


@contextmanager
def _signals_interrupt() -> Iterator[list[str]]:
    """SIGINT and SIGTERM raise :class:`Interrupted` inside; the list gets the signal's name."""
    caught: list[str] = []

    def on_signal(signum: int, _frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        raise Interrupted

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield caught
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _teardown(run_events: EventLog, supervisor: Supervisor, quiet: bool) -> None:
    """Stop and reap every node (signals ignored meanwhile), then remove dead Fast DDS segments."""
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        killed = supervisor.stop()
        # The runner's own participant is not torn down (Fast DDS can hang destroying it after many
        # processes): the verb leaves with os._exit and the cleaner removes its segments afterwards.
        removed = clean_stale_fastdds_segments()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if killed:
        print(f'run: {len(killed)} process(es) needed SIGKILL: {", ".join(c.label for c in killed)}',
              file=sys.stderr)
    if removed and not quiet:
        print(f'run: removed {len(removed)} stale Fast DDS shared-memory files')
    run_events.emit(Event.STOPPED, sigkilled=[c.label for c in killed], shm_removed=len(removed))


def _supervised(plan: RunPlan, out: Path, events: EventLog) -> tuple[int, str]:
    """Everything that runs node processes, with the guarantee that they are all stopped at the end."""
    request = plan.request
    start_cleaner(os.getpid(), out / 'processes.json', out / 'cleaner.log')
    scenario_file = output.write_run_yaml(out, request.scenario)
    options = replace(request.options, bag_path=out / 'bag', summary_path=out / 'monitor_summary.json')
    events.emit(Event.RUN, pid=os.getpid(), out=out, domain_id=request.dds.domain, leader=plan.leader,
                nodes=[node_name(n) for n in plan.nodes])
    print(f'run: {request.scenario.source} ({request.scenario.name}): {len(plan.nodes)} nodes, '
          f'ROS_DOMAIN_ID={request.dds.domain}, discovery {request.dds.discovery.value}, '
          f'{request.scenario.rate_hz:g} Hz, {request.scenario.duration_s:g} s, start {request.start.value} '
          f'-> {out}', flush=True)
    request.dds.apply(os.environ)  # the runner's own node discovers as the children do
    # Before the runner's own node: the zygote's imports overlap its start-up.
    supervisor = Supervisor(env=request.dds.environment(os.environ), cwd=REPO, start=request.start,
                            zygote_log=out / 'forkserver.log')
    with _signals_interrupt() as caught:
        try:
            run = _Run(plan, out, options, events, supervisor, Coordinator(status_sources(request.scenario),
                                                                             run_id=out.name))
            return _network(run, scenario_file)
        except (RunFailed, ForkServerError) as err:
            print(f'error: {err}', file=sys.stderr, flush=True)
            return 1, str(err)
        except Interrupted:
            reason = caught[-1] if caught else 'interrupted'
            print(f'\nrun: {reason}: stopping every node', file=sys.stderr, flush=True)
            return 130, f'interrupted by {reason}'
        finally:
            _teardown(events, supervisor, request.quiet)


def execute(request: RunRequest, *, report: Callable[[Path], None] | None = None) -> int:
    """Carry out the run; ``report(out)`` after a completed run of the leader that recorded a bag.

    Returns the exit code.  ``run.json`` says how the run ended, also when
    an unexpected exception ends it (re-raised).
    """
    plan = plan_run(request)
    out = output.prepare_output(plan.out, request.min_free_bytes)
    marker = RunMarker.begin(out)
    with contextlib.suppress(OSError):  # best effort: a disk this full is refused by --min-free-mib
        (out / RESERVE_FILE).write_bytes(bytes(RESERVE_BYTES))
    code, reason = 1, 'the runner failed'
    with EventLog(out / 'events.jsonl') as events:
        try:
            code, reason = _supervised(plan, out, events)
            if code == 0 and plan.leader and report is not None and request.scenario.bag.get('record', True):
                report(out)
        except BaseException as err:
            code, reason = (130, 'interrupted') if isinstance(err, KeyboardInterrupt) else (1, repr(err))
            raise
        finally:
            (out / RESERVE_FILE).unlink(missing_ok=True)
            ended = marker.end(code, reason)
            events.emit(Event.ENDED, state=ended.state.value, exit_code=code, reason=reason)
    if events.error is not None:
        print(f'warning: {events.error}; the events after it are missing', file=sys.stderr)
    return code
