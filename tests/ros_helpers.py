"""Helpers for the multi-process ROS tests: isolated domains, deadlines, cleanup in finally."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_DOMAINS = itertools.count((os.getpid() * 7) % 40)


def fresh_domain() -> int:
    """A ROS_DOMAIN_ID no other test of this session uses (41..100)."""
    return 41 + next(_DOMAINS) % 60


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    paths = sorted(str(p) for p in (REPO / 'ros2_ws' / 'install').glob('*/lib/python3*/site-packages'))
    env['PYTHONPATH'] = os.pathsep.join([*paths, *filter(None, [env.get('PYTHONPATH')])])
    env['PYTHONUNBUFFERED'] = '1'
    return env


@dataclass
class RunResult:
    returncode: int | None
    stdout: str
    stderr: str
    out: Path

    @property
    def summary(self) -> dict:
        return json.loads((self.out / 'summary.json').read_text())


def kill_group(process: subprocess.Popen) -> None:
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


class LiveRun:
    """A running scripts/run_network.py whose output lines are collected as they come."""

    def __init__(self, process: subprocess.Popen, out: Path) -> None:
        self.process = process
        self.out = out
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(process.stdout, self.stdout), daemon=True),
                         threading.Thread(target=self._read, args=(process.stderr, self.stderr), daemon=True)]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(stream, lines: list[str]) -> None:
        for line in stream:
            lines.append(line)

    def saw(self, text: str) -> bool:
        return any(text in line for line in list(self.stdout))

    def finish(self, timeout_s: float) -> int | None:
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None
        finally:
            for reader in self._readers:
                reader.join(timeout=5)


def run_network(out: Path, *args: str, timeout_s: float = 150.0,
                during: Callable[[LiveRun], None] | None = None) -> RunResult:
    """Run scripts/run_network.py to completion (or kill it at the deadline) and return what it left."""
    domain = fresh_domain()
    command = [sys.executable, str(REPO / 'scripts' / 'run_network.py'), *args, '--out', str(out),
               '--domain-id', str(domain)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=ros_env(domain), cwd=REPO, start_new_session=True)
    live = LiveRun(process, out)
    try:
        if during is not None:
            during(live)
        code = live.finish(timeout_s)
        return RunResult(code, ''.join(live.stdout), ''.join(live.stderr), out)
    finally:
        kill_group(process)
        for pid in child_pids(out):
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass


def child_pids(out: Path) -> list[int]:
    try:
        return [int(entry['pid']) for entry in json.loads((out / 'processes.json').read_text())]
    except (OSError, ValueError, KeyError):
        return []


def wait_for(predicate: Callable[[], bool], timeout_s: float, interval_s: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return predicate()


def alive(pids: Sequence[int]) -> list[int]:
    out = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        # a zombie is not alive
        try:
            state = Path(f'/proc/{pid}/stat').read_text().split()[2]
        except OSError:
            continue
        if state != 'Z':
            out.append(pid)
    return out


def bag_topics(bag: Path) -> dict[str, int]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {topic: info.msgcount for topic, info in reader.topics.items()}
