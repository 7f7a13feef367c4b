"""``python -m ftrc_runner.forkserver --fd N``: the zygote that forks node processes with rclpy loaded.

Starting a node process costs an interpreter, the imports of numpy, rclpy
and the project, and the loading of Fast DDS: on 2 cores with 16 nodes that
start-up, not discovery, dominated the time to a connected network.  The
zygote pays it once.  It imports :data:`PRELOAD` (and the message type
supports the nodes use), never creates a ROS context, stops the only threads
the imports start (LTTng-UST's two listener threads, :func:`quiesce_lttng`;
OpenBLAS's pool is kept from starting by ``OPENBLAS_NUM_THREADS=1`` in the
zygote's environment), freezes the garbage collector's objects
(:func:`gc.freeze`, so that collections in the children do not write to the
shared pages) and then forks one child per request of the runner
(:mod:`ftrc_runner.forkclient`).

Fork safety is checked, not assumed: right before every fork the zygote
counts the entries of ``/proc/self/task`` and refuses (a loud error to the
runner, no child) unless it is exactly 1, and checks that rclpy has no
context.  The child then becomes what ``subprocess.Popen(start_new_session=
True)`` with the supervisor's ``preexec_fn`` made before: its own session
and process group, SIGKILL on the zygote's death (the zygote itself gets
SIGKILL on the runner's death, so a dead runner still takes every node with
it), stdin from ``/dev/null``, stdout and stderr to the log the runner opened
and passed over the socket; the signal dispositions of a fresh interpreter;
then it runs the requested module as ``python -m`` would (:func:`run_job`),
``rclpy.init()`` included, and exits through the interpreter's normal exit.

Protocol (one JSON object per ``SOCK_SEQPACKET`` message): the zygote sends
``{"ready": pid, "preload_s": s}`` once; the runner sends ``{"module", "args",
"cwd", "name"}`` with the log's descriptor attached; the zygote answers
``{"started": pid}`` or ``{"error": text}``, and ``{"exited": pid, "status":
wait status}`` when it reaps a child.  ``{"retire": true}`` (once every node
runs) makes it answer ``{"retired": pid}`` and exec :data:`REAPER`, which
only reaps and reports.  End of file on the socket ends either.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import importlib
import json
import mmap
import os
import platform
import runpy
import select
import signal
import socket
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

#: What every node process imports: loaded once here, shared copy-on-write by every child.
PRELOAD = ('numpy', 'numpy.random', 'yaml', 'rclpy', 'rclpy.node', 'rclpy.qos', 'rclpy.executors',
           'rclpy.serialization', 'rclpy.experimental.events_executor', 'std_msgs.msg', 'rcl_interfaces.msg',
           'rcl_interfaces.srv', 'type_description_interfaces.srv', 'rosbags.rosbag2', 'rosbags.typesys',
           'rosbags.interfaces', 'ftrc_ros.node', 'ftrc_agent.agent_node', 'ftrc_agent.agent_host',
           'ftrc_adversary.adversary_node', 'ftrc_monitor.monitor_node')
#: Message types whose C type support (shared libraries) is loaded here rather than in each child.
TYPE_SUPPORTS = (('std_msgs.msg', ('Float64', 'Header', 'String')),
                 ('rcl_interfaces.msg', ('Log', 'ParameterEvent', 'ParameterDescriptor')),
                 ('rcl_interfaces.srv', ('DescribeParameters', 'GetParameters', 'GetParameterTypes',
                                         'ListParameters', 'SetParameters', 'SetParametersAtomically')),
                 ('type_description_interfaces.srv', ('GetTypeDescription',)))
#: Thread pools of numerical libraries, kept at one thread so that importing numpy starts none.
SINGLE_THREAD_ENV = {'OPENBLAS_NUM_THREADS': '1', 'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1',
                     'NUMEXPR_NUM_THREADS': '1'}
#: ``PR_SET_PDEATHSIG`` of <linux/prctl.h>; ``FUTEX_WAKE``; the futex system call's number by machine.
PR_SET_PDEATHSIG, FUTEX_WAKE, SYS_FUTEX = 1, 1, {'x86_64': 202, 'aarch64': 98}
#: Exit codes: a child whose zygote was gone before its parent-death signal was armed (as the
#: supervisor's); a zygote that could not make itself single-threaded.
ORPHANED_AT_BIRTH, EXIT_NOT_FORK_SAFE = 125, 3
#: How long the LTTng listener threads get to end once woken [s].
QUIESCE_TIMEOUT_S = 2.0
MESSAGE_BYTES = 1 << 16
#: What the zygote becomes when it retires (``python -I -S -c REAPER <fd> --log <path>``): it reaps the
#: children and reports their wait statuses until the runner closes the socket.
REAPER = """
import json, os, select, signal, socket, sys
sock = socket.socket(fileno=int(sys.argv[1]))
wake_r, wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
signal.signal(signal.SIGCHLD, lambda _signum, _frame: None)
while True:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            break
        if pid == 0:
            break
        sock.send(json.dumps({'exited': pid, 'status': status}).encode())
    ready = select.select([sock, wake_r], [], [], 1.0)[0]
    if wake_r in ready:
        os.read(wake_r, 512)
    if sock in ready and not sock.recv(1 << 16):
        break
"""


class NotForkSafe(Exception):
    """The zygote has more than one thread or a ROS context: it must not fork."""


def thread_names() -> list[str]:
    """The name (``comm``) of every thread of this process, from ``/proc/self/task``."""
    names = []
    for task in sorted(os.listdir('/proc/self/task')):
        try:
            names.append(f'{task}:{Path(f"/proc/self/task/{task}/comm").read_text().strip()}')
        except OSError:
            continue  # ended meanwhile
    return names


def check_fork_safe() -> None:
    """Raise :class:`NotForkSafe` unless this process has exactly one thread and rclpy no context."""
    tasks = os.listdir('/proc/self/task')
    if len(tasks) != 1:
        raise NotForkSafe(f'forkserver: {len(tasks)} threads before fork ({", ".join(thread_names())}); '
                          'a child would inherit their locks but not the threads: refusing to fork')
    rclpy = sys.modules.get('rclpy')
    if rclpy is not None and rclpy.ok():
        raise NotForkSafe('forkserver: rclpy has a context before fork: refusing to fork')


def _libc() -> ctypes.CDLL:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    libc.syscall.restype = ctypes.c_long
    libc.mmap.restype = ctypes.c_void_p
    libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                          ctypes.c_long]
    libc.munmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t]
    return libc


def quiesce_lttng(timeout_s: float = QUIESCE_TIMEOUT_S) -> int:
    """End LTTng-UST's listener threads, which loading rcl starts; return how many threads are left.

    The wheels link rcl and rmw against LTTng-UST 2.x, whose constructor starts
    two threads that wait (a futex in ``/dev/shm/lttng-ust-wait-*``) for a
    session daemon.  ``lttng_ust_exit`` (its own destructor, exported) tells them
    to quit; a wake-up on those futexes lets them see it.  The wake-up also
    reaches other processes' waiting listeners, which find no daemon and wait
    again, as they do whenever a daemon starts.  Each thread leaves the socket
    of its last, failed, connection attempt open (LTTng's own destructor closes
    it at exit, so it stays).  Without the threads nothing here is traceable
    by LTTng: runs that need ros2_tracing use ``--start spawn``.
    """
    maps = [line.split()[-1] for line in Path('/proc/self/maps').read_text().splitlines() if '/' in line]
    library = next((p for p in maps if '/liblttng-ust-' in p and 'tracepoint' not in p), None)
    futex = SYS_FUTEX.get(platform.machine())
    if library is None or futex is None:  # nothing to end, or no way to wake it: the count says which
        return len(os.listdir('/proc/self/task'))
    ctypes.CDLL(library).lttng_ust_exit()
    libc = _libc()
    for wait_file in sorted({p for p in maps if p.startswith('/dev/shm/lttng-ust-wait')}):
        fd = os.open(wait_file, os.O_RDONLY)
        try:
            address = libc.mmap(None, mmap.PAGESIZE, mmap.PROT_READ, mmap.MAP_SHARED, fd, 0)
        finally:
            os.close(fd)
        if address in (None, ctypes.c_void_p(-1).value):
            continue
        libc.syscall(futex, ctypes.c_void_p(address), FUTEX_WAKE, 2**31 - 1, None, None, 0)
        libc.munmap(address, mmap.PAGESIZE)
    deadline = time.monotonic() + timeout_s
    while len(os.listdir('/proc/self/task')) > 1 and time.monotonic() < deadline:
        time.sleep(0.005)
    return len(os.listdir('/proc/self/task'))


def preload() -> None:
    """Import :data:`PRELOAD` and load the type supports of :data:`TYPE_SUPPORTS`."""
    for module in PRELOAD:
        importlib.import_module(module)
    for module, names in TYPE_SUPPORTS:
        loaded = importlib.import_module(module)
        for name in names:
            kind = getattr(loaded, name)
            for cls in (kind, getattr(kind, 'Request', None), getattr(kind, 'Response', None)):
                if cls is not None and hasattr(type(cls), '__import_type_support__'):
                    type(cls).__import_type_support__()


@dataclass(frozen=True, slots=True)
class Job:
    """What a forked child runs: ``python -m module *args`` in ``cwd``."""

    module: str
    args: tuple[str, ...]
    cwd: str


def run_job(job: Job) -> int:
    """Run ``job.module`` as ``__main__`` with ``sys.argv`` as ``python -m`` sets it; its exit code."""
    sys.argv = [job.module, *job.args]
    with warnings.catch_warnings():
        # The module was imported here under its own name; running it again as __main__ is what
        # ``python -m`` does too, only without the earlier import: nothing to warn about.
        warnings.filterwarnings('ignore', message=r".*found in sys\.modules after import of package",
                                category=RuntimeWarning)
        runpy.run_module(job.module, run_name='__main__', alter_sys=True)
    return 0


@dataclass
class _Zygote:
    """The serving loop's state: the socket to the runner, the SIGCHLD wake-up pipe, the libc calls."""

    sock: socket.socket
    wake_r: int
    wake_w: int
    unset: tuple[str, ...]
    libc: ctypes.CDLL
    log: str

    def send(self, **message: object) -> None:
        self.sock.send(json.dumps(message).encode())

    def reap(self) -> None:
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            self.send(exited=pid, status=status)

    def become_child(self, zygote: int, log_fd: int, job: Job, name: str) -> None:
        """In the forked child: the session, the parent-death signal, the fds, the environment, signals."""
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        self.sock.close()
        os.close(self.wake_r)
        os.close(self.wake_w)
        os.setsid()
        if self.libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0 or os.getppid() != zygote:
            os._exit(ORPHANED_AT_BIRTH)
        Path('/proc/self/comm').write_text(name[:15])  # what ps and top show: the node, not 'python'
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.close(null)
        os.close(log_fd)
        os.chdir(job.cwd)
        for key in self.unset:
            os.environ.pop(key, None)
        gc.enable()

    def fork(self, request: dict[str, object], log_fd: int) -> Job | None:
        """Fork the child of ``request``; the job in the child, None in the zygote."""
        args = request['args']
        if not isinstance(args, list):
            raise ValueError(f'forkserver: args must be a list, got {args!r}')
        job = Job(str(request['module']), tuple(str(a) for a in args), str(request['cwd']))
        check_fork_safe()
        sys.stdout.flush()
        sys.stderr.flush()
        zygote = os.getpid()
        pid = os.fork()
        if pid == 0:
            try:
                self.become_child(zygote, log_fd, job, str(request.get('name', job.module)))
            except BaseException as err:  # noqa: BLE001 - nothing of the zygote's loop may run in a child
                print(f'forkserver: the child of {job.module} could not be set up: {err!r}', file=sys.stderr,
                      flush=True)
                os._exit(127)
            return job
        os.close(log_fd)
        self.send(started=pid)
        return None

    def retire(self) -> None:
        """Give way to :data:`REAPER` (same pid, so still the children's parent); returns only on failure.

        Once every node runs, the zygote's own pages (those every child has
        written to and so copied) are dead weight: a small interpreter that
        only reaps and reports takes their place.
        """
        self.reap()
        signal.set_wakeup_fd(-1)
        os.set_inheritable(self.sock.fileno(), True)
        sys.stdout.flush()
        sys.stderr.flush()
        self.send(retired=os.getpid())
        os.execv(sys.executable, [sys.executable, '-I', '-S', '-c', REAPER, str(self.sock.fileno()),
                                  '--log', self.log])

    def serve(self) -> Job | None:
        """Answer requests until the runner closes the socket (None), or return the job in a child."""
        while True:
            ready, _, _ = select.select([self.sock.fileno(), self.wake_r], [], [], 1.0)
            if self.wake_r in ready:
                os.read(self.wake_r, 512)
            self.reap()  # also on the timeout: a SIGCHLD that came before the handler counts too
            if self.sock.fileno() not in ready:
                continue
            data, fds, _flags, _addr = socket.recv_fds(self.sock, MESSAGE_BYTES, 1)
            if not data:
                return None
            try:
                request = json.loads(data)
                if request.get('retire'):
                    self.retire()
                if len(fds) != 1:
                    raise ValueError(f'forkserver: a request needs its log descriptor, got {len(fds)}')
                job = self.fork(request, fds[0])
            except (NotForkSafe, OSError, ValueError, KeyError) as err:
                for fd in fds:
                    os.close(fd)
                self.send(error=str(err))
                if isinstance(err, NotForkSafe):
                    raise SystemExit(EXIT_NOT_FORK_SAFE) from None
                continue
            if job is not None:
                return job


def _arguments(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='python -m ftrc_runner.forkserver', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--fd', type=int, required=True, help="the runner's end of the socket pair")
    parser.add_argument('--unset', default='', help='comma-separated variables the children do not inherit')
    parser.add_argument('--log', type=Path, help='where the zygote itself writes (named so that tools see '
                        'which run it belongs to)')
    return parser.parse_args(argv)


def serve(argv: Sequence[str] | None = None) -> Job | None:
    """Preload, make the process single-threaded, say ready, serve; the job in a child, else None."""
    args = _arguments(argv)
    gc.disable()  # no collection while importing: the survivors are frozen below, untouched
    began = time.monotonic()
    sock = socket.socket(fileno=args.fd)
    preload()
    left = quiesce_lttng()
    if left != 1:
        sock.send(json.dumps({'error': f'forkserver: {left} threads after the imports '
                                       f'({", ".join(thread_names())}); not fork-safe'}).encode())
        raise SystemExit(EXIT_NOT_FORK_SAFE)
    gc.freeze()
    wake_r, wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
    signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
    signal.signal(signal.SIGCHLD, lambda _signum, _frame: None)
    unset = tuple(k for k in args.unset.split(',') if k)
    zygote = _Zygote(sock, wake_r, wake_w, unset, _libc(), str(args.log))
    zygote.send(ready=os.getpid(), preload_s=time.monotonic() - began)
    return zygote.serve()


def main(argv: Sequence[str] | None = None) -> int:
    """The zygote's life; in a forked child, the node's (its exit code, or its SystemExit)."""
    job = serve(argv)
    return 0 if job is None else run_job(job)


if __name__ == '__main__':
    raise SystemExit(main())
