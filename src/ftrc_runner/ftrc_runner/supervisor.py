"""Node processes of a run: spawned in their own process groups, tied to the runner's life, stopped, reaped.

Each child gets the kernel's parent-death signal (``prctl(PR_SET_PDEATHSIG,
SIGKILL)``) before it execs, so that however the runner ends (SIGKILL, an
OOM kill, a closed terminal) its nodes end with it.  The kernel sends the
signal when the *thread* that forked the child exits: spawn from the
runner's main thread.  If the runner died between the fork and the
``prctl`` call, the child is already an orphan and the signal will never
come; it sees that its parent is not the runner any more and exits at once.

Two ways to start a node (:class:`StartMethod`): ``spawn`` execs a fresh
interpreter per node; ``fork`` asks a zygote that imported rclpy and the
project once (:mod:`ftrc_runner.forkserver`, :mod:`ftrc_runner.forkclient`)
to fork it.  Either way a node is its own process in its own session and
process group, with its log as stdout and stderr, SIGKILLed when the runner
dies (through the zygote: SIGKILL on the runner's death, its children on
its death), and its exit code or signal seen here (the zygote reports the
wait status).  Commands that are not ``<the runner's python> -m <module>``
are spawned in both.
"""

from __future__ import annotations

import ctypes
import enum
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ftrc_core.summary import ProcessDeath, ProcessUsage

from .forkclient import ForkedProcess, ForkServer

#: ``PR_SET_PDEATHSIG`` of <linux/prctl.h>.
PR_SET_PDEATHSIG = 1
#: Exit code of a child whose runner was gone before its parent-death signal was armed.
ORPHANED_AT_BIRTH = 125


def parent_death_preexec(parent_pid: int) -> Callable[[], None]:
    """A ``preexec_fn`` that arms SIGKILL on the parent's death, and exits if the parent is already gone.

    The libc function is looked up here, before the fork, so that the child
    only makes the call.

    Raises
    ------
    OSError
        No ``prctl`` in this C library (not Linux).
    """
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int

    def arm() -> None:
        if prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0 or os.getppid() != parent_pid:
            os._exit(ORPHANED_AT_BIRTH)

    return arm


def cpu_and_memory(pid: int) -> ProcessUsage | None:
    """CPU seconds used and resident MiB of a live process, from /proc; None if it is gone."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return None
    ticks = os.sysconf('SC_CLK_TCK')
    cpu = (int(fields[11]) + int(fields[12])) / ticks  # utime + stime
    rss_kib = next((int(line.split()[1]) for line in status.splitlines() if line.startswith('VmRSS:')), 0)
    return ProcessUsage(cpu, rss_kib / 1024.0)


class StartMethod(enum.Enum):
    """How node processes are started."""

    #: Forked from a zygote that imported rclpy, numpy and the node modules once.
    FORK = 'fork'
    #: A fresh interpreter per node (``python -m <module>``).
    SPAWN = 'spawn'


def forkable(command: Sequence[str], python: str) -> str | None:
    """The module of ``command`` if it is ``python -m <module> ...`` with ``python``, else None."""
    if len(command) >= 3 and command[1] == '-m' and os.path.realpath(command[0]) == os.path.realpath(python):
        return command[2]
    return None


@dataclass(slots=True)
class Child:
    """One OS process of the network (one or several ROS nodes) and what the supervisor knows of it."""

    label: str
    process: subprocess.Popen[bytes] | ForkedProcess
    log_path: Path
    stopping: bool = False
    reported: bool = False

    @property
    def pid(self) -> int:
        return self.process.pid

    def alive(self) -> bool:
        return self.process.poll() is None

    def tail(self, lines: int = 12) -> str:
        """The last lines of the child's log."""
        try:
            text = self.log_path.read_text(encoding='utf-8', errors='replace')
        except OSError:
            return '(no log)'
        return '\n'.join(text.rstrip('\n').splitlines()[-lines:])


class Supervisor:
    """Every child of one run; :meth:`stop` (always call it, in a ``finally``) stops and reaps them.

    Parameters
    ----------
    env, cwd
        The children's environment and working folder.
    start
        :class:`StartMethod`; ``FORK`` starts the zygote at once (its imports overlap what the
        runner does before the first spawn), its output to ``zygote_log``.
    """

    def __init__(self, *, env: Mapping[str, str], cwd: Path, start: StartMethod = StartMethod.SPAWN,
                 zygote_log: Path | None = None) -> None:
        self._env = dict(env)
        self._cwd = cwd
        self._preexec = parent_death_preexec(os.getpid())
        self.children: list[Child] = []
        self.zygote: ForkServer | None = None
        if start is StartMethod.FORK:
            self.zygote = ForkServer.start(env=self._env, cwd=cwd, preexec=self._preexec,
                                           log_path=zygote_log or cwd / 'forkserver.log')

    def spawn(self, label: str, command: Sequence[str], log_path: Path) -> Child:
        """Start ``command`` in its own session and process group, output to ``log_path``.

        Raises
        ------
        ForkServerError
            The zygote refused (not fork-safe) or is gone.
        """
        return self.spawn_all([(label, command, log_path)])[0]

    def spawn_all(self, items: Sequence[tuple[str, Sequence[str], Path]]) -> list[Child]:
        """:meth:`spawn` each ``(label, command, log_path)``; forks are all asked for, then collected."""
        zygote = None if self.zygote is None or self.zygote.retired else self.zygote
        forked = []
        for label, command, log_path in items:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            module = forkable(command, sys.executable)
            forked.append(zygote is not None and module is not None)
            if zygote is not None and module is not None:
                with log_path.open('wb') as log:  # the zygote holds its own copy once it is sent
                    zygote.request(module, command[3:], log, cwd=self._cwd, name=label.replace(' ', '_'))
        children = []
        for (label, command, log_path), fork in zip(items, forked, strict=True):
            process: subprocess.Popen[bytes] | ForkedProcess
            if zygote is not None and fork:
                process = zygote.collect(command)
            else:
                with log_path.open('wb') as log:
                    process = subprocess.Popen(
                        list(command), stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                        env=self._env, cwd=self._cwd, start_new_session=True,
                        preexec_fn=self._preexec)  # noqa: PLW1509 - it only calls prctl and getppid
            children.append(Child(label, process, log_path))
        self.children.extend(children)
        return children

    def all_started(self) -> None:
        """Every process of the run is started: the zygote (if any) retires; later spawns exec."""
        if self.zygote is not None:
            self.zygote.retire()

    def newly_dead(self) -> list[tuple[Child, ProcessDeath]]:
        """Children that exited on their own since the last call, each with its record."""
        out = []
        for child in self.children:
            if not child.stopping and not child.reported and not child.alive():
                child.reported = True
                out.append((child, ProcessDeath(child.label, child.pid, child.process.returncode,
                                                str(child.log_path))))
        return out

    def usage(self) -> dict[str, ProcessUsage]:
        """CPU seconds and resident MiB of every live child, by label."""
        samples = {child.label: cpu_and_memory(child.pid) for child in self.children if child.alive()}
        return {label: sample for label, sample in samples.items() if sample is not None}

    def stop(self, *, grace_s: float = 6.0) -> list[Child]:
        """SIGINT every child's process group, wait up to ``grace_s`` [s], SIGKILL the rest; return those."""
        for child in self.children:
            child.stopping = True
            _signal_group(child.pid, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and any(c.alive() for c in self.children):
            time.sleep(0.05)
        killed = [c for c in self.children if c.alive()]
        for child in self.children:
            # Always: a child's own children (or a hung Fast DDS thread) must not outlive the run.
            _signal_group(child.pid, signal.SIGKILL)
        for child in self.children:
            try:
                child.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        if self.zygote is not None:
            self.zygote.close()
        return killed


def _signal_group(pgid: int, signum: int) -> None:
    try:
        os.killpg(pgid, signum)
    except (ProcessLookupError, PermissionError):
        pass
