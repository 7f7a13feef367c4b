"""What a run leaves for machines: the marker ``run.json`` and the event stream ``events.jsonl``.

``run.json`` is written first, when the output folder exists, with state
``running`` and the runner's pid, and rewritten last with how the run ended
(``completed``, ``failed`` or ``interrupted``, the exit code and a reason).
A run whose ``run.json`` still says ``running`` while its pid is gone was
killed (SIGKILL, OOM, power).  Each write replaces the file atomically.

``events.jsonl`` holds one JSON object a line, written and flushed as it
happens: ``{"event": <Event>, "wall_ns": ..., ...fields}``.  Tests and
tools synchronise on it, never on printed text.
"""

from __future__ import annotations

import datetime
import enum
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any, Self


class Event(enum.Enum):
    """The kinds of line in ``events.jsonl``, in the order a run emits them."""

    #: The run began: pid, out, domain_id, nodes this runner starts.
    RUN = 'run'
    #: Every node process started: processes [{label, node, pid, log}].
    SPAWNED = 'spawned'
    #: Discovery progress (on every change): started, ready, of, waiting {label: [inputs]}, waiting_count.
    DISCOVERY = 'discovery'
    #: Every expected node is ready (or, without the monitor, the start was heard): discovery_s.
    CONNECTED = 'connected'
    #: The common start: start_ns [ns since the epoch], announced (this runner announced it).
    START = 'start'
    #: Once a second in the experiment: t [s since the start], v (None until the monitor publishes).
    PROGRESS = 'progress'
    #: A node process exited on its own: label, pid, returncode, log.
    DIED = 'died'
    #: The experiment is over (its end plus a margin): t.
    FINISHED = 'finished'
    #: summary.json was written: path.
    SUMMARY = 'summary'
    #: Every node process was stopped and reaped: sigkilled [labels], shm_removed.
    STOPPED = 'stopped'
    #: The run ended: state, exit_code, reason (as run.json says).
    ENDED = 'ended'


class EventLog:
    """``events.jsonl`` of one run, line-buffered: each line is in the file when :meth:`emit` returns.

    A write that fails (a full disk) does not end the run: the stream is a
    record of the run, not its engine.  The first failure is kept in
    :attr:`error` and no line is written after it, so the file never holds
    a line cut in the middle after one that is whole.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[str] = path.open('a', encoding='utf-8', buffering=1)
        #: Why the stream stopped (None while every line was written).
        self.error: str | None = None

    def emit(self, event: Event, **fields: object) -> None:
        """Append one line (``default=str`` for paths); nothing after a failed write."""
        if self.error is not None:
            return
        line = json.dumps({'event': event.value, 'wall_ns': time.time_ns(), **fields}, default=str,
                          separators=(',', ':'))
        try:
            self._file.write(line + '\n')
            self._file.flush()
        except OSError as err:
            self.error = f'{self.path}: cannot write the {event.value!r} event ({err.strerror})'

    def close(self) -> None:
        try:
            self._file.close()
        except OSError as err:
            self.error = self.error or f'{self.path}: cannot write ({err.strerror})'

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(slots=True)
class EventReader:
    """``events.jsonl`` read as it grows: each :meth:`new_events` returns the complete lines written
    since the last call, so a poll reads what is new, not the whole file."""

    path: Path
    offset: int = 0

    def new_events(self) -> list[dict[str, Any]]:
        """The events of the complete lines added since the last call ([] while the file is missing)."""
        try:
            with self.path.open('rb') as file:
                file.seek(self.offset)
                chunk = file.read()
        except OSError:
            return []
        complete = chunk[:chunk.rfind(b'\n') + 1]
        self.offset += len(complete)
        return [json.loads(line) for line in complete.splitlines()]


class RunState(enum.Enum):
    """What ``run.json`` says about a run."""

    RUNNING = 'running'
    COMPLETED = 'completed'
    FAILED = 'failed'
    INTERRUPTED = 'interrupted'


#: How each exit code of the runner reads in ``run.json``.
STATE_OF_EXIT = {0: RunState.COMPLETED, 130: RunState.INTERRUPTED}


def _utc_now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec='milliseconds')


@dataclass(frozen=True, slots=True)
class RunMarker:
    """The content of ``run.json``; :meth:`begin` writes the first, :meth:`end` the last."""

    path: Path
    state: RunState
    pid: int
    started_utc: str
    ended_utc: str | None = None
    exit_code: int | None = None
    reason: str = ''

    @classmethod
    def begin(cls, out: Path) -> RunMarker:
        """Write ``out/run.json`` saying the run is on, by this process."""
        marker = cls(out / 'run.json', RunState.RUNNING, os.getpid(), _utc_now())
        marker.write()
        return marker

    def end(self, exit_code: int, reason: str = '') -> RunMarker:
        """Write how the run ended; the state from ``exit_code`` (:data:`STATE_OF_EXIT`, else failed)."""
        ended = replace(self, state=STATE_OF_EXIT.get(exit_code, RunState.FAILED), ended_utc=_utc_now(),
                        exit_code=exit_code, reason=reason)
        ended.write()
        return ended

    def as_dict(self) -> dict[str, object]:
        return {'state': self.state.value, 'pid': self.pid, 'started_utc': self.started_utc,
                'ended_utc': self.ended_utc, 'exit_code': self.exit_code, 'reason': self.reason}

    def write(self) -> None:
        """Replace the file atomically (a reader sees the old or the new content, whole)."""
        partial = self.path.with_name(self.path.name + '.partial')
        partial.write_text(json.dumps(self.as_dict(), indent=2) + '\n', encoding='utf-8')
        os.replace(partial, self.path)
