"""The runner's side of the zygote (:mod:`ftrc_runner.forkserver`): start it, ask it for children, hear them.

:class:`ForkServer` starts the zygote as the supervisor started nodes before
(its own session, SIGKILL on the runner's death, the nodes' environment plus
:data:`~ftrc_runner.forkserver.SINGLE_THREAD_ENV`), so its children inherit
that environment, and the kernel ends the zygote, and through their own
parent-death signal every child, when the runner dies however it dies.

A forked node is not the runner's child: the zygote reaps it and reports its
wait status.  :class:`ForkedProcess` answers what the supervisor asks of a
``subprocess.Popen`` (``pid``, ``args``, ``returncode``, ``poll``, ``wait``)
from those reports; the process group, its signals and ``/proc`` are the
node's own, as before.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO

from .cleaner import process_alive
from .forkserver import MESSAGE_BYTES, SINGLE_THREAD_ENV

#: How long the zygote may take to import everything before a run gives up on it [s].
READY_TIMEOUT_S = 120.0


class ForkServerError(Exception):
    """The zygote failed, refused to fork (not fork-safe) or is gone; the message says which."""


class ForkedProcess:
    """A node forked by the zygote, seen through what the zygote reports (a ``Popen`` look-alike)."""

    def __init__(self, server: ForkServer, pid: int, args: Sequence[str]) -> None:
        self.server = server
        self.pid = pid
        self.args = list(args)
        self.returncode: int | None = None

    def poll(self) -> int | None:
        """The exit code (negative: the signal) once the zygote reported it, else None."""
        if self.returncode is None:
            self.server.pump(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the exit code; raises ``subprocess.TimeoutExpired`` after ``timeout`` [s]."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.returncode is None:
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            self.server.pump(0.2 if remaining is None else min(remaining, 0.2))
        return self.returncode


class ForkServer:
    """One zygote and its children; :meth:`close` ends it (its remaining children get SIGKILL).

    Use :meth:`start`.
    """

    def __init__(self, process: subprocess.Popen[bytes], sock: socket.socket) -> None:
        self.process = process
        self._sock = sock
        self._children: dict[int, ForkedProcess] = {}
        self._replies: list[dict[str, object]] = []
        self._early: dict[int, int] = {}
        self.began_s = time.monotonic()
        #: Set by :meth:`wait_ready`: when the zygote was ready [s, monotonic], its import time [s].
        self.ready_s: float | None = None
        self.preload_s: float | None = None
        self.gone = False
        #: The zygote has become the reaper: it forks no more (:meth:`retire`).
        self.retired = False

    @classmethod
    def start(cls, *, env: Mapping[str, str], cwd: Path, log_path: Path, python: str = sys.executable,
              preexec: Callable[[], None] | None = None) -> ForkServer:
        """Start the zygote with ``env`` (what the children get) and its output to ``log_path``."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        added = [key for key in SINGLE_THREAD_ENV if key not in env]
        zygote_env = {**env, **{key: SINGLE_THREAD_ENV[key] for key in added}}
        log_path.parent.mkdir(parents=True, exist_ok=True)
        command = [python, '-m', 'ftrc_runner.forkserver', '--fd', str(theirs.fileno()),
                   '--unset', ','.join(added), '--log', str(log_path)]
        with log_path.open('wb') as log:
            process = subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=zygote_env,
                cwd=cwd, start_new_session=True, pass_fds=(theirs.fileno(),),
                preexec_fn=preexec)  # noqa: PLW1509 - the supervisor's: it only calls prctl and getppid
        theirs.close()
        return cls(process, ours)

    def _message(self, message: dict[str, object]) -> None:
        if 'exited' in message:
            pid, status = int(str(message['exited'])), int(str(message['status']))
            code = os.waitstatus_to_exitcode(status)
            child = self._children.get(pid)
            if child is None:
                self._early[pid] = code  # reaped before the runner read its 'started'
            else:
                child.returncode = code
        else:
            self._replies.append(message)

    def pump(self, timeout_s: float) -> None:
        """Read every report the zygote has sent, waiting up to ``timeout_s`` [s] for the first."""
        if self.gone:
            return
        wait = timeout_s
        while select.select([self._sock], [], [], wait)[0]:
            wait = 0.0
            try:
                data = self._sock.recv(MESSAGE_BYTES)
            except OSError:
                data = b''
            if not data:
                self._zygote_gone()
                return
            self._message(json.loads(data))

    def _zygote_gone(self) -> None:
        """The zygote ended: its children got SIGKILL (their parent-death signal); so say, once gone."""
        self.gone = True
        for child in self._children.values():
            if child.returncode is None:
                _wait_gone(child.pid, 5.0)
                child.returncode = -signal.SIGKILL

    def _reply(self, timeout_s: float) -> dict[str, object]:
        deadline = time.monotonic() + timeout_s
        while not self._replies:
            if self.gone:
                raise ForkServerError(f'the fork server (pid {self.process.pid}) is gone (exit code '
                                      f'{self.process.poll()}); see its log')
            if (remaining := deadline - time.monotonic()) <= 0:
                raise ForkServerError(f'the fork server (pid {self.process.pid}) did not answer within '
                                      f'{timeout_s:g} s')
            self.pump(min(remaining, 0.5))
        reply = self._replies.pop(0)
        if 'error' in reply:
            raise ForkServerError(str(reply['error']))
        return reply

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> float:
        """Block until the zygote has imported everything; return how long this call waited [s]."""
        began = time.monotonic()
        if self.ready_s is None:
            reply = self._reply(timeout_s)
            self.ready_s, self.preload_s = time.monotonic(), float(str(reply.get('preload_s', 'nan')))
        return time.monotonic() - began

    def request(self, module: str, args: Sequence[str], log: IO[bytes], *, cwd: Path, name: str) -> None:
        """Ask for ``python -m module *args`` in ``cwd``, output to ``log``; :meth:`collect` gets the child.

        Requests are answered in order: asking for every node before collecting
        any lets the zygote fork them back to back.
        """
        if self.retired:
            raise ForkServerError('the fork server has retired: it forks no more')
        self.wait_ready()
        request = {'module': module, 'args': list(args), 'cwd': str(cwd), 'name': name}
        try:
            socket.send_fds(self._sock, [json.dumps(request).encode()], [log.fileno()])
        except OSError as err:
            raise ForkServerError(f'the fork server (pid {self.process.pid}) is gone: {err}') from None

    def collect(self, command: Sequence[str]) -> ForkedProcess:
        """The child of the oldest request not collected yet (``command``: how it is shown)."""
        pid = int(str(self._reply(30.0)['started']))
        child = self._children[pid] = ForkedProcess(self, pid, command)
        if pid in self._early:
            child.returncode = self._early.pop(pid)
        return child

    def retire(self) -> None:
        """No more forks: the zygote execs a small reaper in its place (same pid), freeing its memory."""
        if self.retired or self.gone or self.ready_s is None:
            return
        try:
            self._sock.send(json.dumps({'retire': True}).encode())
        except OSError as err:
            raise ForkServerError(f'the fork server (pid {self.process.pid}) is gone: {err}') from None
        self._reply(30.0)
        self.retired = True

    def close(self, timeout_s: float = 5.0) -> None:
        """End the zygote (end of file on its socket), SIGKILL it after ``timeout_s`` [s]; reap it."""
        self.pump(0.0)
        self._sock.close()
        self.gone = True
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=timeout_s)


def _wait_gone(pid: int, timeout_s: float) -> None:
    """Wait until ``pid`` has no live thread (a zombie counts as gone), at most ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process_alive(pid):
        time.sleep(0.02)
