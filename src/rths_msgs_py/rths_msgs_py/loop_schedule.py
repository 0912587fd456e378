"""How the loop nodes are scheduled, in one place (lock step and real time).

The compensator and the actuator act on arrival in both modes: each input of the next step
is answered at once (:class:`StepGate` says which inputs count). What differs is the NS's
pacing. In lock step it advances when the measurement of its current step arrives, as fast
as the chain answers: exact, not real time. In real time it advances at absolute deadlines
t0 + k dt of the monotonic clock (:class:`DeadlinePacer`), with the newest measurement: when
the chain answers within the period, that is the measurement of the step it published at
the deadline before, exactly as in lock step. An answer still on its way at the deadline is
waited for up to a grace (a fraction of the period, the NS's ``measurement_grace``): three
processes' wake-ups on a busy machine make the chain's answer scatter around the period,
and a step taken a little late with the right measurement is closer to lock step than one
taken on time with the measurement a whole step old. The deadlines stay absolute (the next
step's is not moved), so the loop keeps the wall clock's rate; latency appears only when the
chain takes longer than the period and the grace, and is counted per step
(:class:`RealtimeStats`).

rclpy timers are not used for the pace: an rcl timer fires from the executor's wait with
0.1-1 ms of jitter and skips periods after an overrun. The pacer sleeps in the executor's
wait (so messages are served meanwhile) until ``margin`` before the deadline, then polls
(a margin as wide as the wake-up's lateness under the thread's policy).
Where the process may (``SCHED_FIFO`` needs root or CAP_SYS_NICE), the spinning thread of
each loop node and its middleware threads run at a real-time priority
(:func:`realtime_priority`, parameter ``realtime_priority``); the NS's diagnostics say
whether they did.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

import numpy as np

MODES = ('lockstep', 'realtime')


class StepGate:
    """Which inputs a node that acts on arrival answers: in lock step only the next step
    (a duplicate or an early one is not it); in real time any newer step (one lost on the
    way is not waited for)."""

    def __init__(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
        self.lockstep = mode == 'lockstep'
        self.next_step = 0

    @property
    def waits_for_measurement(self) -> bool:
        """Whether a compensator that observes the measurement waits for that of the step
        before (lock step: the NS already did; real time: the deadline does not wait)."""
        return self.lockstep

    def admit(self, step: int) -> bool:
        ok = step == self.next_step if self.lockstep else step >= self.next_step
        if ok:
            self.next_step = step + 1
        return ok


class DeadlinePacer:
    """Calls ``on_deadline()`` at t0 + k dt (s, monotonic) while spinning an executor.

    Between deadlines it waits in ``executor.spin_once`` (served messages return early) until
    ``margin`` s before the next one, then polls. At a deadline, while ``ready()`` is false
    (the NS: the answer to its last step has not arrived), it serves the executor up to
    ``grace`` s more before it calls ``on_deadline()`` anyway. A deadline passed by more than
    a period skips the periods missed (counted in ``missed``): the NS's steps stay whole, its
    clock falls behind the wall clock by them.
    """

    #: s before a deadline to stop sleeping and poll: the wake-up's lateness here, p99 58 us
    #: under SCHED_FIFO (no timer slack) and 112 us at the default policy (50 us of slack).
    #: Each poll is a wait of the executor's (10-40 us of CPU): a wider margin buys no
    #: punctuality, it takes CPU from the chain.
    REALTIME_MARGIN = 6e-5
    DEFAULT_MARGIN = 2e-4

    def __init__(self, dt: float, on_deadline: Callable[[], None], margin: float | None = None,
                 ready: Callable[[], bool] | None = None, grace: float = 0.0) -> None:
        if not dt > 0:
            raise ValueError(f'dt must be positive, got {dt}')
        if not 0.0 <= grace < 0.5 * dt:
            # the chain needs the rest of the period to answer the step taken late
            raise ValueError(f'grace must be in [0, dt/2) = [0, {0.5 * dt:g}) s, got {grace}')
        self.dt = dt
        self.on_deadline = on_deadline
        self._margin = margin  # None: by the spinning thread's policy, at start()
        self.margin = min(margin if margin is not None else self.DEFAULT_MARGIN, 0.5 * dt)
        self.ready = ready
        self.grace = grace
        self.t0: float | None = None
        self.k = 0
        self.missed = 0
        self.last_deadline = 0.0  # s: the deadline of the current call

    @property
    def running(self) -> bool:
        return self.t0 is not None

    def start(self, t0: float | None = None) -> None:
        """The first deadline is one period after ``t0`` (default: now). Called from the
        spinning thread: without a given margin, its scheduling policy sets the margin."""
        if self._margin is None:
            self.margin = min(self.REALTIME_MARGIN if _realtime_policy() else
                              self.DEFAULT_MARGIN, 0.5 * self.dt)
        self.t0 = time.monotonic() if t0 is None else t0
        self.k = 1

    def deadline(self) -> float:
        return self.t0 + self.k * self.dt

    def spin_once(self, executor) -> None:
        """Serve the executor until the next deadline, or call it if it has come."""
        if self.t0 is None:
            executor.spin_once(0.05)
            return
        remaining = self.deadline() - time.monotonic()
        if remaining > self.margin:
            executor.spin_once(remaining - self.margin)
        elif remaining > 0:
            executor.spin_once(0.0)
        elif -remaining < self.grace and self.ready is not None and not self.ready():
            executor.spin_once(self.grace + remaining)  # returns when a message is served
        else:
            late = int(-remaining // self.dt)
            self.missed += late
            self.last_deadline = self.deadline() + late * self.dt
            self.k += late + 1
            self.on_deadline()


def _realtime_policy() -> bool:
    """Whether the calling thread runs under SCHED_FIFO or SCHED_RR."""
    try:
        return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (AttributeError, OSError):
        return False


def realtime_priority(priority: int = 50, cpu: int | None = None,
                      spinning_thread: bool = True) -> dict[str, str]:
    """Put the calling thread (the one that spins the executor) under SCHED_FIFO at
    ``priority``, and the process's other threads under SCHED_RR at the same priority, where
    the process may; and, if given, the calling thread on ``cpu``. Returns what was done,
    for the run's diagnostics. ``spinning_thread`` False leaves the calling thread as it is
    (the recorder: its writing must not take a core from the loop, but its middleware
    threads must take the loop's messages as they come, or its queues overflow). The
    recorder's middleware threads run at the loop's priority, not below it: 10 below, a
    recorder whose reader fell behind while the loop was busy made the loop's writers repair
    what it missed at the loop's priority, which kept it further behind, until the writers'
    histories dropped its messages (in 1 of 6 runs of the two-story frame at 1024 Hz here
    3650 steps, with 770 missed periods; the NS missed 0-770 periods in those 6 runs and
    1-73 in 6 runs alternating with them at equal priority, with no step lost).

    A message reaches the spinning thread through the middleware's threads (Fast DDS: a
    receive thread per transport, an event thread): left at the default priority they
    waited behind the recorder before they woke the loop (a third of a step of lag at
    1024 Hz here, and 0.1 % missed periods; at a nice of -10 still as much, since a waiting
    real-time thread keeps its core from them). They are round-robin, not FIFO: Fast DDS's
    asynchronous writer thread retries a reader that is behind (the recorder) in a loop, and
    under SCHED_FIFO two of them took both cores of this machine for good, from the reader
    that was to catch up and from the NS's watchdog; round-robin, each yields its core after
    its time slice. (Synchronous publishing, RMW_FASTRTPS_PUBLICATION_MODE=SYNCHRONOUS, has
    no such thread, but there the recorder lost messages in 2 of 6 runs here: a sample its
    queue could not take waited for the reliable protocol's repair, by when the writer's
    history had dropped it.)
    """
    used = {'scheduling': 'default'}
    me = threading.get_native_id()
    try:
        if spinning_thread:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            used['scheduling'] = f'SCHED_FIFO priority {priority}'
        others = [int(t) for t in os.listdir('/proc/self/task') if int(t) != me]
        raised = 0
        for tid in others:
            try:
                os.sched_setscheduler(tid, os.SCHED_RR, os.sched_param(priority))
                raised += 1
            except ProcessLookupError:  # ended meanwhile
                pass
        used['scheduling'] += f'; {raised} middleware thread(s) SCHED_RR priority {priority}'
    except (AttributeError, OSError) as exc:
        used['scheduling'] = f'default (real-time scheduling refused: {exc.__class__.__name__})'
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            used['cpu_affinity'] = str(cpu)
        except (AttributeError, OSError) as exc:
            used['cpu_affinity'] = f'any (refused: {exc.__class__.__name__})'
    return used


class RealtimeStats:
    """Timing of a loop of period ``dt`` (s).

    A period in which the loop did not tick is a missed deadline. Lateness is how far the
    loop's own clock (ticks x dt) runs behind the wall clock since the first tick: each
    missed deadline adds dt. The NS also records, per step, how many steps older than in
    lock step the measurement it used was (0 while the chain answers within the period): its
    distribution (mean, 99th percentile, maximum) is the loop's own latency, on top of the
    actuator's, which a lab's compensator covers.
    """

    MAX_LAG = 1024  # steps: the histogram's last bin holds everything beyond

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.start: float | None = None
        self.last = 0.0
        self.ticks = 0
        self.misses = 0
        self.max_lateness = 0.0
        self.sum_lateness = 0.0
        self.lag_counts = np.zeros(self.MAX_LAG + 1, dtype=np.int64)

    def tick(self, deadline: float | None = None) -> None:
        """One tick, now; for a paced loop, at ``deadline`` (s, monotonic) of its grid: the
        periods missed are then the deadlines skipped, whatever the tick's own lateness
        (a step taken in the grace after its deadline is not a missed one)."""
        now = time.monotonic()
        at = now if deadline is None else deadline
        if self.start is None:
            self.start = now
        else:
            self.misses += max(round((at - self.last) / self.dt) - 1, 0)
        self.last = at
        lateness = max(now - (self.start + self.ticks * self.dt), 0.0)
        self.ticks += 1
        self.max_lateness = max(self.max_lateness, lateness)
        self.sum_lateness += lateness

    def lag(self, steps: int) -> None:
        """The input used at this tick is ``steps`` steps older than in lock step."""
        self.lag_counts[min(max(int(steps), 0), self.MAX_LAG)] += 1

    def as_dict(self) -> dict[str, object]:
        mean = self.sum_lateness / self.ticks if self.ticks else 0.0
        values: dict[str, object] = {
            'ticks': self.ticks, 'deadline_misses': self.misses,
            'mean_lateness_s': f'{mean:.6f}', 'max_lateness_s': f'{self.max_lateness:.6f}'}
        n = int(self.lag_counts.sum())
        if n:
            bins = np.arange(self.MAX_LAG + 1)
            cumulative = np.cumsum(self.lag_counts)
            values.update({
                'mean_measurement_lag_steps': f'{float(bins @ self.lag_counts) / n:.2f}',
                'p99_measurement_lag_steps': int(np.searchsorted(cumulative, 0.99 * n)),
                'max_measurement_lag_steps': int(bins[self.lag_counts > 0][-1]),
                'steps_with_lag': int(n - self.lag_counts[0])})
        return values


class MachineLoad:
    """What the machine gave a real-time loop, second by second (:meth:`sample`, from the
    NS's once-a-second report): the CPU time the hypervisor gave other guests on this
    machine's CPUs (steal, ``/proc/stat``), how busy the machine's CPUs were otherwise, and
    the process's own CPU; and how many of the loop's missed periods fell in seconds with
    steal or with the CPUs saturated.

    A virtual machine's CPU is taken from it for milliseconds at a time when the host is
    busy: measured here, seconds of 30-50 % steal with 40-90 missed periods at 1024 Hz
    each, in runs whose other seconds missed none. No scheduling inside the guest helps;
    what the report can do is say so, instead of leaving the misses to the loop. A machine
    whose CPUs are all busy is the other cause: real-time threads that take more than the
    kernel's real-time budget of a CPU (``sched_rt_runtime_us`` of ``sched_rt_period_us``,
    95 % by default) are throttled for the rest of the period, and others wait behind them.
    """

    #: s of steal in a one-second interval from which its misses count as the hypervisor's
    #: (``/proc/stat`` counts in 10 ms ticks: one tick)
    STEAL_FLOOR = 0.01
    #: share of the machine's CPUs busy (steal left out) from which an interval is saturated
    SATURATED = 0.9
    #: s: the shortest interval whose shares count (the last one, at the run's end, may be
    #: a few ms)
    MIN_INTERVAL = 0.5

    def __init__(self) -> None:
        self.cpus = os.cpu_count() or 1
        self.rt_budget = _rt_budget()
        self.steal_s = 0.0
        self.max_steal_share = 0.0
        self.max_busy_share = 0.0
        self.max_process_cores = 0.0
        self.misses_with_steal = 0
        self.misses_when_saturated = 0
        self._last = self._read()
        self._misses = 0

    @staticmethod
    def _read() -> tuple[float, float, float, float] | None:
        """(monotonic s, machine busy s, steal s, this process's CPU s), or None where
        ``/proc/stat`` cannot be read."""
        try:
            with open('/proc/stat') as f:
                fields = f.readline().split()
        except OSError:
            return None
        ticks = [int(v) / _CLOCK_TICKS for v in fields[1:9]]
        user, nice, system, _idle, _iowait, irq, softirq, steal = ticks
        times = os.times()
        return (time.monotonic(), user + nice + system + irq + softirq, steal,
                times.user + times.system)

    def sample(self, misses: int) -> None:
        """Account the interval since the last sample; ``misses``: the loop's missed periods
        so far."""
        now = self._read()
        if now is None or self._last is None:
            return
        interval = now[0] - self._last[0]
        if interval <= 0:
            return
        busy, steal, own = (now[i] - self._last[i] for i in (1, 2, 3))
        new_misses, self._misses = misses - self._misses, misses
        self._last = now
        capacity = interval * self.cpus
        self.steal_s += steal
        if interval >= self.MIN_INTERVAL:  # the counters' 10 ms ticks make shorter ones noise
            self.max_steal_share = max(self.max_steal_share, steal / capacity)
            self.max_busy_share = max(self.max_busy_share, busy / capacity)
            self.max_process_cores = max(self.max_process_cores, own / interval)
        if steal >= self.STEAL_FLOOR:
            self.misses_with_steal += new_misses
        elif busy >= self.SATURATED * capacity:
            self.misses_when_saturated += new_misses

    def as_dict(self) -> dict[str, str]:
        if self._last is None:
            return {'machine_load': 'unknown (no /proc/stat)'}
        return {'steal_s': f'{self.steal_s:.2f}',
                'max_steal_share': f'{self.max_steal_share:.3f}',
                'misses_with_steal': str(self.misses_with_steal),
                'max_busy_share': f'{self.max_busy_share:.3f}',
                'misses_when_saturated': str(self.misses_when_saturated),
                'max_process_cores': f'{self.max_process_cores:.2f}',
                'rt_budget': self.rt_budget}


_CLOCK_TICKS = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100


def _rt_budget() -> str:
    """The kernel's real-time budget per CPU, as a share of its period ('none': no limit)."""
    try:
        with open('/proc/sys/kernel/sched_rt_runtime_us') as f:
            runtime = int(f.read())
        with open('/proc/sys/kernel/sched_rt_period_us') as f:
            period = int(f.read())
    except (OSError, ValueError):
        return 'unknown'
    return 'none' if runtime < 0 else f'{runtime / period:.2f}'
