"""Consecutive real-time runs of the default two-story frame at 1024 Hz with the recorder,
each checked against the real-time figures of issue 27 against one lock-step run of the
same configuration; with ``--seconds 600 --runs 1``, the soak (memory too).

    source env.sh && python benchmarks/realtime_runs.py [--runs 10] [--seconds 20]
                                                        [--processes composed|separate]

Per run: missed periods (< 0.1 %), steps missing from the recording (none), measurement lag
mean (<= 0.1 step) and p99 (<= 1), J2 and J4 within 10 % of lock step's, and what the
machine took meanwhile (``MachineLoad``: the hypervisor's steal, and the missed periods in
seconds with steal). The loop processes' resident memory is sampled every second; from the
NS's 10 % progress line to its last each process's must stay within 5 % of its first sample
(a soak's memory is flat).
Run it with nothing else running.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

#: a soak's memory is flat within this share
MEMORY_TOLERANCE = 0.05


def loop_memory() -> dict[int, int]:
    """Bytes resident in each RTHS process but the recorder (its bag is on disk), by pid."""
    resident = {}
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            command = open(f'/proc/{pid}/cmdline', 'rb').read()
            if b'lib/rths_' not in command or b'/recorder\0' in command:
                continue
            for line in open(f'/proc/{pid}/status'):
                if line.startswith('VmRSS:'):
                    resident[int(pid)] = int(line.split()[1]) * 1024
        except (FileNotFoundError, ProcessLookupError):
            continue
    return resident


def memory_growth(samples: list[dict[int, int]]) -> tuple[float, int, int]:
    """The largest change of one process's resident memory from its first sample to its
    last (a share), and the total at the first and the last sample (bytes). Per process:
    a loop node that ends before the others (separate processes) leaves the total, which
    is not its growth (the first version compared totals: 738 -> 242 MiB read as a leak)."""
    first, last = {}, {}
    for sample in samples:
        for pid, size in sample.items():
            first.setdefault(pid, size)
            last[pid] = size
    change = max(abs(last[pid] - first[pid]) / first[pid] for pid in first)
    return change, sum(samples[0].values()), sum(samples[-1].values())


def criteria(rec, reference) -> tuple[float, float]:
    """(J2, J4) in % of the first actuator of a recording."""
    from rths_bringup.evaluation import run_criteria

    j = run_criteria(rec, reference)[rec.names[0]]
    return float(j['J2']), float(j['J4'])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--seconds', type=float, default=20.0,
                        help='s of each run (past the record, the ground is at rest and the '
                             'frame vibrates freely)')
    parser.add_argument('--processes', default='composed', choices=('composed', 'separate'))
    parser.add_argument('--rate', type=float, default=1024.0)
    args = parser.parse_args()

    from rths_bringup import graph
    from rths_bringup.config import load_config, validate
    from rths_bringup.evaluation import reference_response
    from rths_bringup.health import real_time
    from rths_msgs_py.bag import read_recording

    from cpu_budget import Sampler, progress_stamps  # beside this script
    from driver_rate import HELD  # the same real-time figures (issues 23 and 27)

    base = load_config('two_story_el_centro')
    values = dict(base.values, duration=args.seconds, dt=1.0 / args.rate,
                  processes=args.processes)
    domain = 80 + os.getpid() % 9
    with tempfile.TemporaryDirectory() as tmp:
        lock = validate(dict(values, mode='lockstep'), 'lock step')
        result = graph.run_graph(lock, Path(tmp) / 'lockstep', domain_id=domain, quiet=True)
        reference = reference_response(lock)  # the same structure in every run
        j2_lock, j4_lock = criteria(read_recording(result.recording), reference)
        print(f'lock step: J2 {j2_lock:.3f} %, J4 {j4_lock:.3f} %', flush=True)
        cfg = validate(dict(values, mode='realtime'), 'real time')
        passed = 0
        for i in range(args.runs):
            with Sampler(loop_memory, 1.0) as memory:
                result = graph.run_graph(cfg, Path(tmp) / f'run_{i}', domain_id=domain,
                                         quiet=True)
            rec = read_recording(result.recording, partial=True)
            ns = real_time(rec).get('numerical_substructure', {})
            missing = int((~rec.complete_rows()).sum())
            if 'ticks' not in ns:
                print(f'run {i + 1}: no timing (exit codes {result.exit_codes})', flush=True)
                continue
            ticks, misses = int(ns['ticks']), int(ns['deadline_misses'])
            share = misses / (ticks + misses)
            j2, j4 = criteria(rec, reference)
            checks = {
                'misses': share < HELD['missed'], 'missing': missing == 0,
                'lag mean': float(ns['mean_measurement_lag_steps']) <= HELD['lag_mean'],
                'lag p99': int(ns['p99_measurement_lag_steps']) <= HELD['lag_p99'],
                'J2': abs(j2 - j2_lock) <= HELD['criteria'] * j2_lock,
                'J4': abs(j4 - j4_lock) <= HELD['criteria'] * j4_lock}
            # from the NS's 10 % progress line to its last: start-up (imports, compiled
            # kernels loaded) is not the run's growth
            (t0, _), (t1, _) = progress_stamps(result.logs['numerical_substructure'])
            during = [v for t, v in memory.samples if t0 <= t <= t1 + 1.0 and v]
            mem = ''
            if len(during) >= 2:
                change, start, end = memory_growth(during)
                checks['memory'] = change <= MEMORY_TOLERANCE
                mem = (f', loop memory {start / 2**20:.0f} -> {end / 2**20:.0f} MiB (a process '
                       f'at most {100 * change:.1f} % off its first)')
            ok = all(checks.values())
            passed += ok
            print(f'run {i + 1}/{args.runs}: missed {misses} of {ticks + misses} '
                  f'({100 * share:.3f} %), {missing} steps missing, lag mean '
                  f'{ns["mean_measurement_lag_steps"]} p99 {ns["p99_measurement_lag_steps"]} '
                  f'max {ns["max_measurement_lag_steps"]}, J2 {j2:.3f} % J4 {j4:.3f} %{mem}; '
                  f'steal {ns.get("steal_s", "?")} s (up to '
                  f'{100 * float(ns.get("max_steal_share", 0)):.0f} % in a second), '
                  f'{ns.get("misses_with_steal", "?")} misses in seconds with steal, NS '
                  f'process up to {ns.get("max_process_cores", "?")} cores: '
                  + ('PASS' if ok else 'FAIL ' + ', '.join(k for k, v in checks.items()
                                                          if not v)), flush=True)
        print(f'{passed} of {args.runs} runs met every figure ({args.processes}, '
              f'{args.rate:.0f} Hz, {args.seconds:g} s each, recorder on)')


if __name__ == '__main__':
    main()
