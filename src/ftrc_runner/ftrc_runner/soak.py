"""The soak: one long run of a scenario, sampled every few seconds, judged for leaks and drift.

:func:`soak` starts ``scripts/run_network.py`` once (bag recording on) and,
every ``sample_period_s`` from the start to the experiment's end (the
summary and the report after it are another phase), reads each node process's RSS and CPU from
``/proc`` (pids from ``processes.json``, the runner's from ``run.json``), the
bag's size, and the latest progress event of ``events.jsonl`` (``t``, ``v``
and the normal agents' summed ``ticks`` and ``late_ticks``, so the late
fraction is seen per window, not only cumulated).  :func:`judge` applies the
pass criteria (pure):

- RSS: each process grows less than :data:`RSS_GROWTH_LIMIT` from its first
  sample after :data:`WARMUP_S` to its last;
- bag: its size is linear in time: the largest deviation of a sample after
  the warm-up from the least-squares line is within :data:`BAG_LINEARITY_LIMIT`
  of the fitted final size (full scale);
- late ticks: the windowed late fraction drifts (slope of its fit times the
  span) by at most :data:`LATE_DRIFT_LIMIT` (absolute);
- consensus: reached, and V <= epsilon at every progress event from the
  first one inside the band on (Theorem 5's finite-time consensus, held).
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .events import EventReader

#: Warm-up excluded from the RSS and bag criteria [s].
WARMUP_S = 60.0
RSS_GROWTH_LIMIT, BAG_LINEARITY_LIMIT, LATE_DRIFT_LIMIT = 0.05, 0.05, 0.02
#: The runner is given this long past the run's duration to end (discovery, collect, report) [s].
END_ALLOWANCE_S = 300.0
_CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
#: A progress event: t [s since the start], V (None before the monitor publishes).
Progress = tuple[float, float | None]


@dataclass(frozen=True, slots=True)
class SoakSample:
    """One sample, ``t_s`` [s since the run's start]; per process label RSS [MiB] and CPU [cores]."""

    t_s: float
    rss_mib: Mapping[str, float]
    cpu_cores: Mapping[str, float]
    bag_mib: float
    ticks: int
    late_ticks: float
    v: float | None


@dataclass(frozen=True, slots=True)
class Criterion:
    """One pass criterion: held or not, the measured value against its limit, in words."""

    name: str
    held: bool
    value: float | None
    limit: float
    detail: str


@dataclass(frozen=True, slots=True)
class SoakVerdict:
    """Every criterion; passed when all held."""

    criteria: tuple[Criterion, ...]

    @property
    def passed(self) -> bool:
        return all(c.held for c in self.criteria)


def read_proc(pid: int) -> tuple[float, float] | None:
    """RSS [MiB] and CPU time used so far (user + system) [s] of ``pid``; None when it is gone."""
    try:
        status = Path(f'/proc/{pid}/status').read_text(encoding='utf-8')
        stat = Path(f'/proc/{pid}/stat').read_text(encoding='utf-8')
    except OSError:
        return None
    rss_kib = next((float(x.split()[1]) for x in status.splitlines() if x.startswith('VmRSS:')), None)
    if rss_kib is None:
        return None  # a zombie: exited, not reaped yet
    fields = stat.rsplit(')', 1)[1].split()  # the name in parentheses may hold spaces
    return rss_kib / 1024, (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS


def folder_mib(folder: Path) -> float:
    """The size of the files under ``folder`` [MiB] (0 while it does not exist)."""
    total = 0
    for path in folder.rglob('*') if folder.is_dir() else ():
        try:
            total += path.stat().st_size if path.is_file() else 0
        except OSError:
            continue  # a file replaced meanwhile
    return total / 2**20


@dataclass
class EventTail:
    """``events.jsonl`` read as it grows: the start, the progress events, whether the experiment is over."""

    path: Path
    start_ns: int | None = None
    finished: bool = False
    progress: list[dict[str, object]] = field(default_factory=list)
    reader: EventReader = field(init=False)

    def __post_init__(self) -> None:
        self.reader = EventReader(self.path)

    def read(self) -> None:
        """Take the complete lines written since the last call."""
        for event in self.reader.new_events():
            if event['event'] == 'start':
                self.start_ns = int(event['start_ns'])
            elif event['event'] == 'progress':
                self.progress.append(event)
            elif event['event'] == 'finished':
                self.finished = True


@dataclass
class Sampler:
    """Samples a run whose output folder is ``run_out``; CPU as the change since the previous sample."""

    run_out: Path
    tail: EventTail = field(init=False)
    pids: dict[str, int] = field(default_factory=dict)
    _cpu: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.tail = EventTail(self.run_out / 'events.jsonl')

    def _load_pids(self) -> None:
        if self.pids:
            return
        try:
            processes = json.loads((self.run_out / 'processes.json').read_text(encoding='utf-8'))
            runner = json.loads((self.run_out / 'run.json').read_text(encoding='utf-8'))['pid']
        except (OSError, ValueError, KeyError):
            return  # not written yet
        self.pids = {'runner': int(runner), **{str(p['label']): int(p['pid']) for p in processes}}

    def sample(self) -> SoakSample | None:
        """One sample; None before the run's start and after the experiment (summary and report differ)."""
        self.tail.read()
        self._load_pids()
        if self.tail.start_ns is None or not self.pids or self.tail.finished:
            return None
        now = time.monotonic()
        rss, cpu = {}, {}
        for label, pid in self.pids.items():
            if (proc := read_proc(pid)) is None:
                continue
            rss[label] = proc[0]
            if label in self._cpu:
                before_s, at = self._cpu[label]
                cpu[label] = (proc[1] - before_s) / max(now - at, 1e-9)
            self._cpu[label] = (proc[1], now)
        last = self.tail.progress[-1] if self.tail.progress else {}
        v = last.get('v')
        return SoakSample(
            t_s=(time.time_ns() - self.tail.start_ns) / 1e9, rss_mib=rss, cpu_cores=cpu,
            bag_mib=folder_mib(self.run_out / 'bag'), ticks=int(str(last.get('ticks', 0))),
            late_ticks=float(str(last.get('late_ticks', 0.0))), v=None if v is None else float(str(v)))


def _rss_criteria(samples: Sequence[SoakSample]) -> list[Criterion]:
    after = [s for s in samples if s.t_s >= WARMUP_S]
    labels = sorted({label for s in after for label in s.rss_mib})
    criteria = []
    for label in labels:
        series = [s.rss_mib[label] for s in after if label in s.rss_mib]
        growth = (series[-1] - series[0]) / series[0] if len(series) >= 2 and series[0] > 0 else None
        criteria.append(Criterion(
            f'rss {label}', growth is not None and growth < RSS_GROWTH_LIMIT, growth, RSS_GROWTH_LIMIT,
            'too few samples after the warm-up' if growth is None else
            f'{series[0]:.1f} -> {series[-1]:.1f} MiB from t = {WARMUP_S:g} s ({growth:+.2%})'))
    return criteria or [Criterion('rss', False, None, RSS_GROWTH_LIMIT, 'no process sampled after warm-up')]


def _bag_criterion(samples: Sequence[SoakSample]) -> Criterion:
    after = [s for s in samples if s.t_s >= WARMUP_S]
    if len(after) < 3:
        return Criterion('bag linear', False, None, BAG_LINEARITY_LIMIT, 'fewer than 3 samples after warm-up')
    t = np.array([s.t_s for s in after])
    size = np.array([s.bag_mib for s in after])
    slope, intercept = np.polyfit(t, size, 1)
    fit = slope * t + intercept
    worst = float(np.max(np.abs(size - fit)))
    deviation = worst / max(float(fit[-1]), 1e-9)  # of full scale: early samples are small
    local = float(np.max(np.abs(size - fit) / np.maximum(fit, 1e-9)))
    return Criterion('bag linear', bool(deviation <= BAG_LINEARITY_LIMIT and slope > 0), deviation,
                     BAG_LINEARITY_LIMIT, f'{slope * 60:.3f} MiB/min; largest deviation from the fit '
                     f'{worst:.2f} MiB = {deviation:.2%} of the fitted final size ({local:.2%} of the '
                     'fitted size at that sample, at most)')


def windowed_late_fraction(samples: Sequence[SoakSample]) -> list[tuple[float, float]]:
    """(t [s] at the window's end, late ticks / ticks in the window) between consecutive samples."""
    windows = []
    for before, after in itertools.pairwise(samples):
        ticks = after.ticks - before.ticks
        if ticks > 0:
            windows.append((after.t_s, (after.late_ticks - before.late_ticks) / ticks))
    return windows


def _late_criterion(samples: Sequence[SoakSample]) -> Criterion:
    windows = [w for w in windowed_late_fraction(samples) if w[0] >= WARMUP_S]
    if len(windows) < 3:
        return Criterion('late ticks no drift', False, None, LATE_DRIFT_LIMIT, 'fewer than 3 windows')
    t = np.array([w[0] for w in windows])
    late = np.array([w[1] for w in windows])
    drift = float(np.polyfit(t, late, 1)[0] * (t[-1] - t[0]))
    return Criterion('late ticks no drift', bool(drift <= LATE_DRIFT_LIMIT), drift, LATE_DRIFT_LIMIT,
                     f'windowed late fraction mean {late.mean():.4f}, max {late.max():.4f}; fitted drift '
                     f'{drift:+.4f} over {t[-1] - t[0]:.0f} s')


def consensus_criterion(progress: Sequence[Progress], epsilon: float) -> Criterion:
    """V <= epsilon at every progress event (t [s], V) from the first one inside the band on."""
    inside = [i for i, (_t, v) in enumerate(progress) if v is not None and v <= epsilon]
    if not inside:
        return Criterion('consensus held', False, None, epsilon, f'V never reached epsilon = {epsilon:g}')
    after = progress[inside[0]:]
    worst = max((v for _t, v in after if v is not None), default=0.0)
    broken = [t for t, v in after if v is None or v > epsilon]
    return Criterion('consensus held', not broken, worst, epsilon,
                     f'V <= {epsilon:g} from t = {progress[inside[0]][0]:.1f} s over {len(after)} events'
                     if not broken else f'V left the band {len(broken)} times, first at t = {broken[0]:.1f} s'
                     )


def judge(samples: Sequence[SoakSample], progress: Sequence[Progress],
          epsilon: float) -> SoakVerdict:
    """Every pass criterion over the samples and the progress events (module docstring)."""
    return SoakVerdict((*_rss_criteria(samples), _bag_criterion(samples), _late_criterion(samples),
                        consensus_criterion(progress, epsilon)))


@dataclass(frozen=True, slots=True)
class SoakRequest:
    """A soak: the scenario, how long [min], where (``out``: created), how often to sample [s]."""

    scenario: Path
    minutes: float
    out: Path
    rate_hz: float = 50.0
    sample_period_s: float = 10.0
    python: str = sys.executable
    extra_args: tuple[str, ...] = ()


def _command(request: SoakRequest, run_out: Path) -> list[str]:
    script = Path(__file__).resolve().parents[3] / 'scripts' / 'run_network.py'
    return [request.python, str(script), str(request.scenario), '--duration', f'{request.minutes * 60:g}',
            '--rate', f'{request.rate_hz:g}', '--out', str(run_out), '--quiet', *request.extra_args]


def soak(request: SoakRequest) -> tuple[int, list[SoakSample], list[Progress]]:
    """Run and sample; return the runner's exit code, the samples and every progress event (t, V)."""
    run_out = request.out / 'run'
    request.out.mkdir(parents=True, exist_ok=True)
    sampler = Sampler(run_out)
    samples: list[SoakSample] = []
    deadline = time.monotonic() + request.minutes * 60 + END_ALLOWANCE_S
    with (request.out / 'runner.log').open('w', encoding='utf-8') as log:
        runner = subprocess.Popen(_command(request, run_out), stdout=log, stderr=subprocess.STDOUT)
        try:
            next_sample = time.monotonic()
            while runner.poll() is None:
                if time.monotonic() > deadline:
                    runner.terminate()  # SIGTERM: the runner stops its nodes and says so in run.json
                    runner.wait(60)
                    break
                if time.monotonic() >= next_sample:
                    next_sample += request.sample_period_s
                    if (sample := sampler.sample()) is not None:
                        samples.append(sample)
                time.sleep(0.2)
        finally:
            if runner.poll() is None:
                runner.kill()
                runner.wait()
    sampler.tail.read()
    progress = [(float(str(e['t'])), None if e.get('v') is None else float(str(e['v'])))
                for e in sampler.tail.progress]
    return runner.returncode, samples, progress


def load_report(path: Path) -> tuple[int, list[SoakSample], list[Progress]]:
    """The runner's exit code, the samples and the progress events of a ``soak.json`` (to judge again).

    Samples taken after the experiment's end (by a soak that did not stop there) are left out.
    """
    document = json.loads(path.read_text(encoding='utf-8'))
    end_s = float(document['minutes']) * 60
    samples = [SoakSample(**{**s, 'rss_mib': dict(s['rss_mib']), 'cpu_cores': dict(s['cpu_cores'])})
               for s in document['samples'] if s['t_s'] <= end_s]
    return int(document['runner_exit_code']), samples, [(float(t), v) for t, v in document['progress']]


def report(out: Path, code: int, samples: Sequence[SoakSample], progress: Sequence[Progress],
           verdict: SoakVerdict, meta: Mapping[str, object]) -> Path:
    """Write ``soak.json`` into ``out``; return its path."""
    document = {**meta, 'runner_exit_code': code, 'passed': code == 0 and verdict.passed,
                'limits': {'warmup_s': WARMUP_S, 'rss_growth': RSS_GROWTH_LIMIT,
                           'bag_linearity': BAG_LINEARITY_LIMIT, 'late_drift': LATE_DRIFT_LIMIT},
                'criteria': [asdict(c) for c in verdict.criteria],
                'late_windows': windowed_late_fraction(samples),
                'samples': [asdict(s) | {'rss_mib': dict(s.rss_mib), 'cpu_cores': dict(s.cpu_cores)}
                            for s in samples],
                'progress': [list(p) for p in progress]}
    path = out / 'soak.json'
    path.write_text(json.dumps(document, indent=1), encoding='utf-8')
    return path


def plot(path: Path, samples: Sequence[SoakSample], progress: Sequence[Progress],
         epsilon: float, title: str) -> None:
    """RSS per process, the bag's size, the windowed late fraction and V against time, in one PNG."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    t = [s.t_s / 60 for s in samples]
    for label in sorted({label for s in samples for label in s.rss_mib}):
        axes[0].plot([s.t_s / 60 for s in samples if label in s.rss_mib],
                     [s.rss_mib[label] for s in samples if label in s.rss_mib], lw=0.8, label=label)
    axes[0].set_ylabel('RSS [MiB]')
    axes[0].legend(fontsize=6, ncol=6, loc='upper left')
    axes[1].plot(t, [s.bag_mib for s in samples], '.-')
    axes[1].set_ylabel('bag size [MiB]')
    windows = windowed_late_fraction(samples)
    axes[2].plot([w[0] / 60 for w in windows], [100 * w[1] for w in windows], '.-')
    axes[2].set_ylabel('late ticks [% of window]')
    shown = [(tt / 60, v) for tt, v in progress if v is not None]
    axes[3].semilogy([p[0] for p in shown], [max(p[1], 1e-6) for p in shown], lw=0.8)
    axes[3].axhline(epsilon, color='r', ls='--', lw=0.8, label=f'epsilon = {epsilon:g}')
    axes[3].set_ylabel('V')
    axes[3].legend(fontsize=8)
    axes[3].set_xlabel('t [min since the start]')
    for ax in axes:
        ax.axvline(WARMUP_S / 60, color='grey', ls=':', lw=0.8)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
