"""The record of a live run: what the monitor judged, what the agents reported, what the run cost.

Pure (no ROS import).  The runner decodes what it collected into the typed
inputs below (:class:`MonitorVerdict` from the monitor's verdict file,
:class:`AgentFigures` from each agent's last status, :class:`Resources`,
:class:`DiscoveryProfile`, :class:`ProcessDeath`), builds one
:class:`RunSummary` and renders it twice: :meth:`RunSummary.text` (what the
runner prints) and :meth:`RunSummary.as_json` (``summary.json``, keys listed
in docs/runner.md).  The verdict is the monitor's: Definition 6 and
Theorem 5 of the paper judged live, in three states (held, violated, not
judged) when the monitor gives them.

>>> usage = Resources.between({'agent 1': ProcessUsage(1.0, 50.0)}, {'agent 1': ProcessUsage(1.5, 52.0)}, 2.0)
>>> usage.cpu_cores_total, usage.rss_mib_total
(0.25, 52.0)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from .analysis import Condition, Judgement
from .errors import FtrcError
from .run_options import RunOptions
from .scenario import Scenario
from .timing import LatencyHistogram

#: The conditions a verdict may carry with a state: (i), (ii) and the bound of Theorem 5.
CONDITIONS = ('invariance', 'consensus', 'bound')


class SummaryError(FtrcError):
    """A verdict or status given to the summary is malformed; the message names the key."""


def _number(data: Mapping[str, object], key: str) -> float | None:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SummaryError(f'{key}: must be a number or null, got {value!r}')
    return float(value)


def _count(data: Mapping[str, object], key: str) -> int | None:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise SummaryError(f'{key}: must be an integer or null, got {value!r}')
    return value


def _flag(data: Mapping[str, object], key: str) -> bool | None:
    value = data.get(key)
    if value is not None and not isinstance(value, bool):
        raise SummaryError(f'{key}: must be true, false or null, got {value!r}')
    return value


def _condition(data: object, key: str) -> Condition:
    if not isinstance(data, Mapping):
        raise SummaryError(f'{key}: must be a mapping with state, from_s, to_s, reason, got {data!r}')
    try:
        state = Judgement(data.get('state'))
    except ValueError:
        raise SummaryError(f'{key}.state: must be one of {", ".join(j.value for j in Judgement)}, '
                           f'got {data.get("state")!r}') from None
    return Condition(state, _number(data, 'from_s'), _number(data, 'to_s'), str(data.get('reason', '')))


@dataclass(frozen=True, slots=True)
class Intruder:
    """A publisher the scenario does not have, seen by the monitor at ``first_seen_s`` [s after the start]."""

    topic: str
    node: str
    first_seen_s: float | None

    def as_dict(self) -> dict[str, object]:
        return {'topic': self.topic, 'node': self.node, 'first_seen_s': self.first_seen_s}


@dataclass(frozen=True, slots=True)
class MonitorVerdict:
    """The monitor's verdict on the run (its ``summary_path`` file), decoded once.

    The figures are those of :class:`ftrc_core.analysis.Verdict` [state
    units, s]; ``conditions`` holds each condition of :data:`CONDITIONS`
    the monitor judged in three states; ``error`` says why it has no figures.
    """

    v0: float | None = None
    bound_s: float | None = None
    lower_bound_s: float | None = None
    t_consensus_s: float | None = None
    v_final: float | None = None
    largest_violation: float | None = None
    decay_slope: float | None = None
    invariant_held: bool | None = None
    consensus_reached: bool | None = None
    within_bound: bool | None = None
    conditions: Mapping[str, Condition] = field(default_factory=lambda: MappingProxyType({}))
    samples: int | None = None
    intruders: tuple[Intruder, ...] = ()
    silent_at_end: tuple[int, ...] = ()
    bag: str | None = None
    error: str | None = None

    @classmethod
    def from_json(cls, data: object) -> MonitorVerdict:
        """Decode the monitor's JSON verdict; absent keys stay None.

        Raises
        ------
        SummaryError
            Not a mapping, or a key of the wrong type (named).
        """
        if not isinstance(data, Mapping):
            raise SummaryError(f'the verdict must be a JSON object, got {type(data).__name__}')
        conditions = {key: _condition(data[key], key) for key in CONDITIONS if data.get(key) is not None}
        intruders, silent = data.get('intruders') or [], data.get('silent_at_end') or []
        if not isinstance(intruders, list) or not all(isinstance(i, Mapping) for i in intruders):
            raise SummaryError(f'intruders: must be a list of mappings, got {intruders!r}')
        if not isinstance(silent, list) or not all(isinstance(a, int) for a in silent):
            raise SummaryError(f'silent_at_end: must be a list of agent ids, got {silent!r}')
        bag, error = data.get('bag'), data.get('error')
        return cls(
            v0=_number(data, 'v0'), bound_s=_number(data, 'bound_s'),
            lower_bound_s=_number(data, 'lower_bound_s'),
            t_consensus_s=_number(data, 't_consensus_s'), v_final=_number(data, 'v_final'),
            largest_violation=_number(data, 'largest_violation'), decay_slope=_number(data, 'decay_slope'),
            invariant_held=_flag(data, 'invariant_held'), consensus_reached=_flag(data, 'consensus_reached'),
            within_bound=_flag(data, 'within_bound'), conditions=MappingProxyType(conditions),
            samples=_count(data, 'samples'),
            intruders=tuple(Intruder(str(i.get('topic')), str(i.get('node')), _number(i, 'first_seen_s'))
                            for i in intruders),
            silent_at_end=tuple(silent), bag=None if bag is None else str(bag),
            error=None if error is None else str(error))


@dataclass(frozen=True, slots=True)
class AgentFigures:
    """What a normal agent's last status says: rate [Hz], late-tick share, counters, latency histograms."""

    agent: int
    achieved_rate_hz: float | None = None
    late_tick_fraction: float | None = None
    dropped_non_finite: int | None = None
    stale_values: int | None = None
    hop_latency: LatencyHistogram | None = None
    tick_lateness: LatencyHistogram | None = None


@dataclass(frozen=True, slots=True)
class ProcessUsage:
    """CPU time [s] used so far and resident memory [MiB] of one process."""

    cpu_s: float
    rss_mib: float


@dataclass(frozen=True, slots=True)
class Resources:
    """CPU use over the experiment [cores: 1.0 is one core busy] and resident memory [MiB], by process."""

    cpu_cores_by_process: Mapping[str, float]
    rss_mib_by_process: Mapping[str, float]
    measured_over_s: float

    @classmethod
    def between(cls, start: Mapping[str, ProcessUsage], end: Mapping[str, ProcessUsage],
                wall_s: float) -> Resources:
        """From two samples ``wall_s`` [s] apart; a process missing from either has no CPU figure."""
        cpu = {label: (end[label].cpu_s - start[label].cpu_s) / wall_s if wall_s > 0 else 0.0
               for label in end if label in start}
        return cls(MappingProxyType(cpu), MappingProxyType({label: u.rss_mib for label, u in end.items()}),
                   wall_s)

    @property
    def cpu_cores_total(self) -> float:
        return sum(self.cpu_cores_by_process.values())

    @property
    def rss_mib_total(self) -> float:
        return sum(self.rss_mib_by_process.values())

    def as_dict(self) -> dict[str, object]:
        return {'cpu_cores_total': self.cpu_cores_total,
                'cpu_cores_by_process': dict(self.cpu_cores_by_process),
                'rss_mib_by_process': dict(self.rss_mib_by_process), 'rss_mib_total': self.rss_mib_total,
                'measured_over_s': self.measured_over_s}


@dataclass(frozen=True, slots=True)
class DiscoveryProfile:
    """When each node was first heard and first ready [s after the first spawn], what the last waited for."""

    first_status_s: Mapping[str, float]
    ready_s: Mapping[str, float]
    last_missing: Mapping[str, tuple[str, ...]]

    def as_dict(self) -> dict[str, object]:
        return {'from': 'the first child process spawned', 'first_status_s': dict(self.first_status_s),
                'ready_s': dict(self.ready_s),
                'last_missing': {k: list(v) for k, v in self.last_missing.items()}}


@dataclass(frozen=True, slots=True)
class ProcessDeath:
    """A node process that exited before the runner stopped it."""

    label: str
    pid: int | None
    returncode: int | None
    log: str

    def as_dict(self) -> dict[str, object]:
        return {'label': self.label, 'returncode': self.returncode, 'log': self.log}


@dataclass(frozen=True, slots=True)
class RunFacts:
    """How the run was carried out: domain, discovery time [s], process count, options, output folder."""

    domain_id: int
    discovery_s: float
    processes: int
    options: RunOptions
    out: Path


def _merged(histograms: Sequence[LatencyHistogram | None]) -> LatencyHistogram:
    total = LatencyHistogram()
    for histogram in histograms:
        if histogram is not None:
            total.merge(histogram)
    return total


@dataclass(frozen=True, slots=True)
class RunSummary:
    """The typed record of one live run (:func:`build_summary`)."""

    scenario: Scenario
    verdict: MonitorVerdict | None
    agents: tuple[AgentFigures, ...]
    simulated: Mapping[str, float | bool | None]
    facts: RunFacts
    discovery: DiscoveryProfile
    resources: Resources
    died: tuple[ProcessDeath, ...]

    @property
    def bag(self) -> str:
        given = self.verdict.bag if self.verdict is not None else None
        return given or str(self.facts.out / 'bag')

    @property
    def summary_path(self) -> Path:
        return self.facts.out / 'summary.json'

    def as_json(self) -> dict[str, object]:
        """``summary.json``: the keys of docs/runner.md, in that order."""
        v, s, facts = self.verdict or MonitorVerdict(), self.scenario, self.facts
        hop, wake = merged_latency(self.agents)

        def by_agent(name: str) -> dict[str, object]:
            return {str(a.agent): getattr(a, name) for a in self.agents}

        return {
            **{key: getattr(v, key) for key in ('v0', 'bound_s', 't_consensus_s', 'v_final', 'invariant_held',
                                                 'consensus_reached', 'within_bound', 'lower_bound_s',
                                                 'largest_violation', 'decay_slope')},
            **{key: v.conditions[key].as_dict() if key in v.conditions else None for key in CONDITIONS},
            'epsilon': s.epsilon, 'sampling_band': s.sampling_band,
            **{key: by_agent(key) for key in ('achieved_rate_hz', 'late_tick_fraction', 'dropped_non_finite',
                                              'stale_values')},
            'agents_reporting': len(self.agents), 'bag': self.bag, 'simulated': dict(self.simulated),
            'scenario': s.source, 'name': s.name, 'rate_hz': s.rate_hz, 'duration_s': s.duration_s,
            'domain_id': facts.domain_id, 'discovery_s': facts.discovery_s,
            'discovery_profile': self.discovery.as_dict(), 'processes': facts.processes,
            'nodes_per_process': facts.options.nodes_per_process, 'executor': facts.options.executor.value,
            'node_io': facts.options.node_io.value, 'stale_after_s': facts.options.stale_after_s,
            'end_grace_s': facts.options.end_grace_s, 'died': [d.as_dict() for d in self.died],
            'monitor_samples': v.samples, 'monitor_error': v.error,
            'intruders': [i.as_dict() for i in v.intruders], 'silent_at_end': list(v.silent_at_end),
            'resources': self.resources.as_dict(), 'hop_latency_ms': hop.summary(),
            'tick_lateness_ms': wake.summary(), 'hop_latency_under_2ms': hop.fraction_within(2_000_000),
        }

    def text(self) -> str:
        """What the runner prints at the end: ``summary`` and one line per figure."""
        lines = ['summary', *self._verdict_lines()]
        rates = [a.achieved_rate_hz for a in self.agents if a.achieved_rate_hz is not None]
        lates = [a.late_tick_fraction for a in self.agents if a.late_tick_fraction is not None]
        if rates:
            low, high, late = min(rates), max(rates), max(lates, default=0.0)
            lines.append(f'agents              {len(rates)} reporting, rate {low:.1f}-{high:.1f} Hz (target '
                         f'{self.scenario.rate_hz:g}), late ticks {late:.2%} at most')
        hop = merged_latency(self.agents)[0]
        p50, p99 = hop.quantile_ms(0.5), hop.quantile_ms(0.99)
        if p50 is not None and p99 is not None:
            lines.append(f'one-hop latency     p50 {p50:.2f} ms, p99 {p99:.2f} ms over {hop.count} samples '
                         'taken (DDS source timestamp to reception)')
        lines.append(f'resources           {self.resources.cpu_cores_total:.2f} cores busy, '
                     f'{self.resources.rss_mib_total:.0f} MiB resident in {self.facts.processes} processes')
        if self.died:
            lines.append(f'died                {", ".join(d.label for d in self.died)}')
        verdict = self.verdict or MonitorVerdict()
        if verdict.silent_at_end:
            lines.append(f'silent at the end   agents {list(verdict.silent_at_end)} (no state for '
                         f'{self.facts.options.stale_after_s:g} s)')
        lines += [f'INTRUDER            {i.node} published on {i.topic} (first seen at t = {i.first_seen_s})'
                  for i in verdict.intruders]
        lines += [f'bag                 {self.bag}', f'summary             {self.summary_path}']
        return '\n'.join([lines[0], *(f'  {line}' for line in lines[1:])])

    def _verdict_lines(self) -> list[str]:
        v, s = self.verdict, self.scenario
        if v is None:
            return []
        if v.v0 is None or v.bound_s is None:
            return [f'monitor             no figures: {v.error or "no V(0)"}']
        sim = self.simulated.get('t_consensus_s')
        bound = _state(v.conditions.get('bound'), v.within_bound, 'within', 'NOT within')
        consensus = (f'V <= {s.epsilon:g} from t = {v.t_consensus_s:.3f} s ({bound} the bound; simulated '
                     + (f'{sim:.3f} s)' if isinstance(sim, float) else 'no consensus)')
                     if v.t_consensus_s is not None else
                     _state(v.conditions.get('consensus'), False, 'reached', 'NOT reached'))
        invariance = _state(v.conditions.get('invariance'), v.invariant_held, 'held', 'VIOLATED')
        settled = _state(v.conditions.get('consensus'), v.consensus_reached, 'held', 'NOT held')
        return [f'V(0)                {v.v0:.4f}', f'bound V(0)/alpha    {v.bound_s:.3f} s',
                f'consensus           {consensus}',
                f'final V             {_fixed(v.v_final)}  (consensus band epsilon = {s.epsilon:g})',
                (f'condition (i)       {invariance} (largest excursion {_fixed(v.largest_violation)}, '
                 f'tolerance alpha dt = {s.tolerance:.3f})'),
                f'condition (ii)      {settled} (V <= epsilon to the end)']


def _fixed(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.4f}'


def _state(condition: Condition | None, held: bool | None, yes: str, no: str) -> str:
    """``yes``/``no`` from a three-state condition (its reason when not judged), else from the flag."""
    if condition is not None and condition.state is Judgement.NOT_JUDGED:
        return f'not judged ({condition.reason})'
    if condition is not None:
        return yes if condition.state is Judgement.HELD else no
    return yes if held else no


def build_summary(scenario: Scenario, *, verdict: MonitorVerdict | None, agents: Sequence[AgentFigures],
                  simulated: Mapping[str, float | bool | None], facts: RunFacts, discovery: DiscoveryProfile,
                  resources: Resources, died: Sequence[ProcessDeath] = ()) -> RunSummary:
    """The summary of a run of ``scenario``: agents in id order, only the normal agents' figures kept."""
    normal = set(scenario.normal_ids)
    kept = tuple(sorted((a for a in agents if a.agent in normal), key=lambda a: a.agent))
    return RunSummary(scenario=scenario, verdict=verdict, agents=kept,
                      simulated=MappingProxyType(dict(simulated)), facts=facts, discovery=discovery,
                      resources=resources, died=tuple(died))


def merged_latency(agents: Sequence[AgentFigures]) -> tuple[LatencyHistogram, LatencyHistogram]:
    """The agents' one-hop latency and tick-lateness histograms, each merged into one."""
    return _merged([a.hop_latency for a in agents]), _merged([a.tick_lateness for a in agents])
