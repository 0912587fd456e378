"""The CPU each thread of a running RTHS graph takes per loop step, sampled from /proc.

    source env.sh && python benchmarks/cpu_budget.py [--rate 1024] [--seconds 20]
                                                     [--processes separate|composed|both]

A sampler thread reads every thread's user + system time (``/proc/PID/task/TID/stat``) of
the graph's processes (their command line holds ``lib/rths_``) every 20 ms while the graph
runs; the figures are the differences between the NS's 10 % and 100 % progress lines (so
start-up, discovery and the end are left out), divided by the steps between them. Each
process's threads are named as the kernel names them: the node's own (its spinning thread,
with the pacer's polling in a real-time NS), Fast DDS's ``dds.shm.*`` (shared-memory
reception) and ``dds.ev.*`` (events). ``make bench`` prints it at 1024 Hz in real time with
the recorder (issue 27, part 1).
"""
from __future__ import annotations

import argparse
import os
import re
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

TICKS = os.sysconf('SC_CLK_TCK')
#: s between samples
PERIOD = 0.02


def _graph_threads() -> dict[tuple[str, str, str], float]:
    """(executable, thread name, thread id) -> CPU s so far, of every RTHS process."""
    out = {}
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            command = open(f'/proc/{pid}/cmdline', 'rb').read().split(b'\0')
            exe = [c for c in command if b'lib/rths_' in c]
            if not exe:
                continue
            name = Path(exe[0].decode()).name
            for tid in os.listdir(f'/proc/{pid}/task'):
                stat = open(f'/proc/{pid}/task/{tid}/stat').read()
                thread = stat[stat.index('(') + 1:stat.rindex(')')]
                fields = stat[stat.rindex(')') + 2:].split()
                out[(name, thread, tid)] = (int(fields[11]) + int(fields[12])) / TICKS
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue  # a process or thread that ended between the listing and the read
    return out


class Sampler:
    """Samples ``read()`` every ``period`` s in a thread of its own, as (wall s, value)."""

    def __init__(self, read: Callable[[], object], period: float) -> None:
        self.read = read
        self.period = period
        self.samples: list[tuple[float, object]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time(), self.read()))
            self._stop.wait(self.period)


class ThreadSampler(Sampler):
    """Samples :func:`_graph_threads` every :data:`PERIOD` s."""

    def __init__(self) -> None:
        super().__init__(_graph_threads, PERIOD)

    def at(self, t: float, key: tuple) -> float | None:
        """The key's CPU s at the last sample before ``t`` (wall clock, s)."""
        value = None
        for now, snapshot in self.samples:
            if now > t and value is not None:
                break
            value = snapshot.get(key, value)
        return value


@dataclass
class Budget:
    """CPU us per step per (process, thread name), over ``steps`` steps in ``wall`` s."""

    steps: int
    wall: float
    threads: dict[tuple[str, str], float]

    def process(self, name: str) -> float:
        return sum(v for (p, _), v in self.threads.items() if p == name)

    @property
    def total(self) -> float:
        return sum(self.threads.values())

    def cores(self, us_per_step: float) -> float:
        return us_per_step * self.steps / self.wall / 1e6

    def lines(self) -> list[str]:
        out = []
        for proc in sorted({p for p, _ in self.threads}):
            parts = sorted(((v, t) for (p, t), v in self.threads.items() if p == proc),
                           reverse=True)
            out.append(f'    {proc:24s} {self.process(proc):6.0f} us/step ('
                       + ', '.join(f'{t} {v:.0f}' for v, t in parts if v >= 1) + ')')
        loop = sum(self.process(p) for p in {p for p, _ in self.threads} if p != 'recorder')
        out.append(f'    the loop\'s processes (all but the recorder) {loop:.0f} us/step = '
                   f'{self.cores(loop):.2f} cores (issue 27 asks under 0.5)')
        cores = self.cores(self.total)
        out.append(f'    total {self.total:.0f} us/step, {cores:.2f} cores = '
                   f'{100 * cores / os.cpu_count():.0f} % of this machine\'s {os.cpu_count()}')
        return out


def progress_stamps(log: Path) -> tuple[tuple[float, int], tuple[float, int]]:
    """(wall s, step) of the NS's first progress line at 10 % or more and of its last."""
    stamps = {}
    for line in log.read_text().splitlines():
        m = re.search(r'\[(\d+\.\d+)\].*step (\d+)/(\d+) \((\d+) %\)', line)
        if m:
            stamps[int(m.group(4))] = (float(m.group(1)), int(m.group(2)))
    if not stamps or max(stamps) < 20:
        raise RuntimeError(f'{log}: the NS logged no progress to measure between')
    return stamps[min(p for p in stamps if p >= 10)], stamps[max(stamps)]


def budget(sampler: ThreadSampler, log: Path) -> Budget:
    """Each thread's CPU per step between the NS's 10 % and last progress lines; threads
    of one name in one process (Fast DDS's numbered ones) summed."""
    (t0, s0), (t1, s1) = progress_stamps(log)
    steps = s1 - s0
    keys = set().union(*(snapshot for _, snapshot in sampler.samples))
    threads: dict[tuple[str, str], float] = {}
    for proc, thread, tid in keys:
        a, b = sampler.at(t0, (proc, thread, tid)), sampler.at(t1, (proc, thread, tid))
        if a is not None and b is not None:
            name = re.sub(r'\.\d+$', '', thread)  # dds.shm.30663 -> dds.shm
            threads[(proc, name)] = threads.get((proc, name), 0.0) + (b - a) / steps * 1e6
    return Budget(steps, t1 - t0, threads)


def measure(rate: float, seconds: float, processes: str, domain: int,
            mode: str = 'realtime', record: bool = True) -> Budget:
    """The default graph's budget at ``rate`` Hz for ``seconds``."""
    from rths_bringup import graph
    from rths_bringup.config import load_config, validate

    cfg = load_config('two_story_el_centro')
    cfg = validate(dict(cfg.values, duration=seconds, mode=mode, dt=1.0 / rate,
                        processes=processes), 'cpu budget')
    with tempfile.TemporaryDirectory() as tmp, ThreadSampler() as sampler:
        result = graph.run_graph(cfg, Path(tmp), domain_id=domain, quiet=True, record=record)
        log = result.logs['numerical_substructure']
        return budget(sampler, log)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rate', type=float, default=1024.0)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--processes', default='both', choices=('separate', 'composed', 'both'))
    args = parser.parse_args()
    domain = 80 + os.getpid() % 9
    layouts = ('separate', 'composed') if args.processes == 'both' else (args.processes,)
    for processes in layouts:
        b = measure(args.rate, args.seconds, processes, domain)
        print(f'CPU per step, {processes}, real time at {args.rate:g} Hz with the recorder '
              f'({b.steps} steps in {b.wall:.1f} s):', flush=True)
        print('\n'.join(b.lines()), flush=True)


if __name__ == '__main__':
    main()
