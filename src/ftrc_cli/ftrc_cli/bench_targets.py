"""The performance targets of issues 6 and 15 judged on one ``make bench`` run's rows, met or not.

``bench/run_benchmarks.py`` collects each benchmark script's JSON lines into
``results`` (benchmark name -> rows) and renders these tables into
docs/benchmarks.md.  Every row puts the measured figure beside the target and,
for issue 15, the baseline measured in the same run beside that (the previous
layout, the plain-sort kernel, the subset DP, the bare-traffic floor).  A
benchmark that did not run or failed leaves a row saying so, never a guess.
"""

from __future__ import annotations

from typing import Any

#: One JSON line of a benchmark script; its keys are the ones that script prints.
Row = dict[str, Any]


def _f(value: object, fmt: str, missing: str = '-') -> str:
    return missing if value is None else format(value, fmt)


class Targets:
    """The targets table being built from one run's results: a line per target, met or not."""

    def __init__(self, results: dict[str, list[Row]]) -> None:
        self.results = results
        self.net = {str(row['case']): row for row in results.get('network', [])}
        self.lines = ['| target | measured | met |', '|---|---|---|']

    def add(self, target: str, measured: str, met: bool | None) -> None:
        verdict = '-' if met is None else 'met' if met else '**NOT met**'
        self.lines.append(f'| {target} | {measured} | {verdict} |')

    def case(self, name: str) -> Row | None:
        """A network case's row, None if it did not run or failed."""
        row = self.net.get(name)
        return None if row is None or 'error' in row else row


def _paper_targets(t: Targets) -> None:
    paper = t.case('paper-200')
    if paper:
        t.add('paper network, a process per node, 200 Hz: >= 99% of ticks on time',
              f"worst agent {paper['on_time_min']:.1%} "
              f"({paper['rate_min_hz']:.1f}-{paper['rate_median_hz']:.1f} Hz)",
              float(paper['on_time_min']) >= 0.99)
        t.add('... one-hop latency p99 < 2 ms', f"p99 {_f(paper['hop_p99_ms'], '.2f')} ms (p50 "
              f"{_f(paper['hop_p50_ms'], '.2f')} ms, {paper['hop_samples']} samples)",
              paper['hop_p99_ms'] is not None and float(paper['hop_p99_ms']) < 2.0)
        t.add('... whole network <= 1 core', f"{paper['cpu_cores']:.2f} cores",
              float(paper['cpu_cores']) <= 1.0)
        base = t.case('paper-200-callback')
        if base:
            t.add('... against the baseline (timer + callback per message), same run',
                  f"CPU {base['cpu_cores']:.2f} -> {paper['cpu_cores']:.2f} cores "
                  f"({float(paper['cpu_cores']) / float(base['cpu_cores']):.2f}x); worst on-time "
                  f"{base['on_time_min']:.1%} -> {paper['on_time_min']:.1%}; one-hop p99 "
                  f"{_f(base['hop_p99_ms'], '.2f', 'n/a (rclpy callbacks carry no DDS timestamps)')} -> "
                  f"{_f(paper['hop_p99_ms'], '.2f')} ms", None)
    hosts = t.case('paper-200-hosts')
    if hosts:
        t.add('paper network at 200 Hz in 2 agent hosts (same targets)',
              f"on time {hosts['on_time_min']:.1%}, one-hop p99 {_f(hosts['hop_p99_ms'], '.2f')} ms, "
              f"{hosts['cpu_cores']:.2f} cores",
              float(hosts['on_time_min']) >= 0.99 and float(hosts['cpu_cores']) <= 1.0
              and hosts['hop_p99_ms'] is not None and float(hosts['hop_p99_ms']) < 2.0)
    n60 = t.case('n60-200-hosts')
    if n60:
        t.add('60 agents, nodes-per-process mode, 200 Hz: >= 99% on time',
              f"worst agent {n60['on_time_min']:.1%}", float(n60['on_time_min']) >= 0.99)
        t.add('... <= 1 core', f"{n60['cpu_cores']:.2f} cores (no bag)", float(n60['cpu_cores']) <= 1.0)


def _tracks(row: Row) -> bool:
    """Converged, and no later than 25% after the simulator."""
    live, simulated = row['t_consensus_s'], row['simulated_t_consensus_s']
    return bool(row['consensus_reached'] and simulated is not None
                and float(live) <= 1.25 * float(simulated))


def _large_network_targets(t: Targets) -> None:
    n200 = t.case('n200-50-hosts')
    reached = ('NOT reached' if n200 is None or not n200['consensus_reached']
               else f"at {format(n200['t_consensus_s'], '.2f')} s")
    t.add('>= 200 agents converge at 50 Hz',
          'failed' if n200 is None else f"consensus {reached}"
          f" (simulated {_f(n200['simulated_t_consensus_s'], '.2f')} s), {n200['cpu_cores']:.2f} cores",
          bool(n200 and n200['consensus_reached']))
    large = sorted((row for name, row in t.net.items() if name.endswith('-50-hosts') and 'error' not in row),
                   key=lambda r: int(r['n']))
    if not large:
        return
    tracking = [row for row in large if _tracks(row)]
    converging = [row for row in large if row['consensus_reached']]
    simulated = [_f(row['simulated_t_consensus_s'], '.2f', 'not reached') for row in large]
    per_size = '; '.join(
        f"{row['n']}: " + (f"live {row['t_consensus_s']:.2f} s / simulated {sim} s"
                           if row['consensus_reached'] else f"live not reached / simulated {sim}")
        + f", on time {row['on_time_min']:.1%}, wake-up p99 {_f(row['wake_p99_ms'], '.0f')} ms, "
          f"{row['cpu_cores']:.2f} cores" for row, sim in zip(large, simulated, strict=True))
    failed_cases = sorted(int(row['n']) for name, row in t.net.items()
                          if name.endswith('-50-hosts') and 'error' in row)
    t.add('largest network that converges at 50 Hz (of those tried, epsilon 2)',
          f"tracks the simulator up to {tracking[-1]['n'] if tracking else 'none'} agents; "
          f"converges at all up to {converging[-1]['n'] if converging else 'none'} ({per_size})"
          + (f"; runs failed: {failed_cases}" if failed_cases else ''), None)


def _other_targets(t: Targets) -> None:
    discovery_rows = [row for row in (t.case(name) for name in ('paper-200', 'paper-100', 'paper-50')) if row]
    if discovery_rows:
        worst = max(float(row['discovery_s']) for row in discovery_rows)
        t.add('discovery of the paper network (16 processes) < 5 s',
              f"worst of {len(discovery_rows)} runs {worst:.1f} s "
              f"({', '.join(format(row['discovery_s'], '.1f') for row in discovery_rows)})", worst < 5.0)
    n60 = t.case('n60-200-hosts')
    if n60:
        t.add('discovery of 60 agents, nodes-per-process mode < 5 s', f"{n60['discovery_s']:.1f} s",
              float(n60['discovery_s']) < 5.0)
    dp = [row for row in t.results.get('robustness', []) if row['family'] == 'DP baseline']
    if dp:
        slowest = max(float(row['seconds']) for row in dp)
        t.add('exact r-robustness, n = 25, < 60 s', f'{slowest:.2f} s (slowest graph, subset DP)',
              slowest < 60)
    for row in t.results.get('simulator', []):
        rate = float(row['agent_steps_per_s'])
        t.add(f"simulator n = {row['n']}, k = {row['k']}: >= 10 M agent-steps/s", f'{rate / 1e6:.2f} M/s',
              rate >= 1e7)
    memory = t.case('paper-50')
    if memory:
        t.add('memory: resident per agent process; total of the paper network (16 processes)',
              f"{memory['rss_per_agent_process_mib']:.0f} MiB per agent process; "
              f"{memory['rss_total_mib']:.0f} MiB total", None)


def targets_table(results: dict[str, list[Row]]) -> str:
    """Every performance target of issue 6 with the measured figure beside it, met or not."""
    table = Targets(results)
    _paper_targets(table)
    _large_network_targets(table)
    _other_targets(table)
    return '\n'.join(table.lines)




def _startup_target(t: Targets) -> None:
    """Target 1: the paper network discovered in < 2 s (median of runs), < 400 MiB PSS, a process per node."""
    rows = t.results.get('startup', [])
    if not rows:
        t.add('1. start-up: paper network (16 processes) discovered < 2 s, median of 5; PSS < 400 MiB',
              'benchmark did not run', False)
        return
    modes = rows[-1]['modes']
    new, old = modes.get('fork'), modes.get('spawn')
    if new is None:
        t.add('1. start-up: paper network (16 processes) discovered < 2 s, median of 5', 'no fork-server run',
              False)
        return

    def runs(mode: Row) -> str:
        failed = f"; {len(mode['failed'])} runs failed" if mode.get('failed') else ''
        return ', '.join(format(float(s), '.2f') for s in mode['discovery_s']) + failed
    base = '' if old is None else (f"; baseline (a fresh interpreter per node, same run): median "
                                   f"{_f(old['discovery_median_s'], '.2f')} s ({runs(old)})")
    median = new['discovery_median_s']
    t.add(f"1. start-up: paper network (16 processes) discovered < 2 s, median of {new['runs']}",
          f"fork server: median {_f(median, '.2f')} s ({runs(new)}){base}",
          median is not None and not new.get('failed') and float(median) < 2.0)
    pss = new['pss_mib_median']
    base = '' if old is None else (f"; baseline {_f(old['pss_mib_median'], '.0f')} MiB PSS, "
                                   f"{_f(old['rss_mib_median'], '.0f')} MiB RSS")
    t.add('... proportional set size of the whole network < 400 MiB (one OS process per node), median',
          f"fork server: {_f(pss, '.0f')} MiB PSS ({_f(new['rss_mib_median'], '.0f')} MiB RSS), the zygote "
          f"included{base}", pss is not None and float(pss) < 400.0)


def _simulator_target(t: Targets) -> None:
    """Target 2: >= 30 M agent-steps/s at n = 100000, k = 11 and >= 2.1x the plain sort of the same run."""
    if not t.results.get('simulator'):
        t.add('2. simulator >= 30 M agent-steps/s (n = 100000, k = 11, F = 2)', 'did not run', False)
    for row in t.results.get('simulator', []):
        rate, plain = float(row['agent_steps_per_s']), float(row['plain_sort_agent_steps_per_s'])
        kernel = f" ({row['kernel']} kernel)" if row.get('kernel') else ''
        t.add(f"2. simulator >= 30 M agent-steps/s (n = {row['n']}, k = {row['k']}, F = 2), "
              '>= 2.1x a plain numpy gather-sort',
              f'{rate / 1e6:.2f} M/s{kernel}; baseline: plain gather-sort {plain / 1e6:.2f} M/s on 1 thread, '
              f'same run ({rate / plain:.2f}x)', rate >= 3e7 and rate >= 2.1 * plain)


def _robustness_target(t: Targets) -> None:
    """Target 3: exact r with a witness at n = 40 in < 60 s on every family; the DP at n = 25 beside it."""
    robust = [row for row in t.results.get('robustness', []) if row['n'] == 40]
    if not robust:
        t.add('3. exact r-robustness, n = 40, every family, < 60 s', 'benchmark did not run', False)
        return
    slowest = max(robust, key=lambda row: float(row['seconds']))
    dp = [row for row in t.results.get('robustness', []) if row['family'] == 'DP baseline']
    base = (f"; baseline: the subset DP at n = 25 {max(float(r['seconds']) for r in dp):.2f} s "
            '(O(n 2^n), capped at n = 28)' if dp else '')
    t.add(f'3. exact r-robustness, n = 40, each of {len(robust)} families, < 60 s',
          f"SAT: slowest {float(slowest['seconds']):.2f} s ({slowest['graph']}){base}",
          all(float(row['seconds']) < 60.0 for row in robust))


def _floor_target(t: Targets) -> None:
    """Target 4: the process-per-node network at 200 Hz within 1.25x of a floor with exactly its traffic."""
    rows = [row for row in t.results.get('floor', []) if row.get('traffic') == 'network']
    if not rows:
        t.add('4. paper network, a process per node, 200 Hz: CPU <= 1.25x the floor of its exact traffic',
              'benchmark did not run', False)
        return
    row = rows[-1]
    ratio = float(row['ratio'])
    # Saturated (an agent of either side below 95% of its rate), cores are capped by the machine and
    # a heavier network shows as fewer ticks, not more cores: the CPU per agent tick must hold too.
    per_tick = float(row['ratio_per_tick'])
    saturated = (f'; saturated (an agent below 95% of 200 Hz in a run): per agent tick {per_tick:.2f}x'
                 if row.get('saturated') else '')
    t.add('4. paper network, a process per node, 200 Hz: CPU <= 1.25x the floor of its exact traffic',
          f"network {float(row['network_cores']):.2f} cores against the floor's "
          f"{float(row['floor_cores']):.2f} (medians of {len(row['runs'])} interleaved pairs): "
          f"{ratio:.2f}x{saturated}", ratio <= 1.25 and (not row.get('saturated') or per_tick <= 1.25))


def _largest_target(t: Targets) -> None:
    """Target 5: 1000 agents at 50 Hz in hosts converge within 15% of the simulator's consensus time."""
    row = t.case('n1000-50-hosts')
    target = '5. 1000 agents at 50 Hz in agent hosts: live consensus time within 15% of the simulator'
    if row is None:
        t.add(target, 'the 1000-agent case did not run or failed', False)
        return
    live, simulated = row['t_consensus_s'], row['simulated_t_consensus_s']
    met = bool(row['consensus_reached'] and simulated is not None
               and abs(float(live) - float(simulated)) <= 0.15 * float(simulated))
    sizes = sorted((r for name, r in t.net.items() if name.endswith('-50-hosts') and 'error' not in r),
                   key=lambda r: int(r['n']))
    others = '; '.join(f"{r['n']}: {_f(r['t_consensus_s'], '.2f', 'not reached')} / "
                       f"{_f(r['simulated_t_consensus_s'], '.2f', 'not reached')} s" for r in sizes)
    t.add(target, f"live {_f(live, '.2f', 'not reached')} s, "
          f"simulated {_f(simulated, '.2f', 'not reached')} s, "
          f"{float(row['cpu_cores']):.2f} cores; live / simulated per size, same run: {others}", met)


def second_round_table(results: dict[str, list[Row]]) -> str:
    """Every performance target of issue 15, met or not, with the baseline of the same run beside it."""
    table = Targets(results)
    for judge in (_startup_target, _simulator_target, _robustness_target, _floor_target, _largest_target):
        judge(table)
    return '\n'.join(table.lines)
