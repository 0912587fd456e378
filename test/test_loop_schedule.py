"""How the loop nodes are scheduled (issue 11, parts 1-2): which inputs a node acting on
arrival answers, and the NS's absolute-deadline pacing."""
import re
import time

import pytest
from rths_msgs_py.loop_schedule import DeadlinePacer, StepGate


def test_lock_step_answers_the_next_step_only():
    gate = StepGate('lockstep')
    assert [gate.admit(s) for s in (0, 0, 2, 1, 2)] == [True, False, False, True, True]
    assert gate.waits_for_measurement and gate.next_step == 3


def test_real_time_answers_any_newer_step():
    gate = StepGate('realtime')
    assert [gate.admit(s) for s in (0, 2, 1, 2, 3)] == [True, True, False, False, True]
    assert not gate.waits_for_measurement and gate.next_step == 4
    with pytest.raises(ValueError, match='mode must be one of'):
        StepGate('sometimes')


class FakeExecutor:
    """Sleeps for the timeout asked (a spin with nothing to serve) and counts the spins."""

    def __init__(self):
        self.spins = []

    def spin_once(self, timeout):
        self.spins.append(timeout)
        time.sleep(timeout)


def test_the_pacer_keeps_absolute_deadlines():
    """100 deadlines of 2 ms, each call taking 0.5 ms: every call comes at or after a
    deadline t0 + k dt of the absolute grid (a relative timer would drift by the call's time
    each period), most within half a millisecond (a sleep to just before it, then polls)."""
    calls = []

    def on_deadline():
        calls.append((time.monotonic(), pacer.last_deadline))
        t = time.monotonic()
        while time.monotonic() - t < 5e-4:
            pass

    executor = FakeExecutor()
    pacer = DeadlinePacer(0.002, on_deadline)
    t0 = time.monotonic()
    pacer.start(t0)
    while len(calls) < 100:
        pacer.spin_once(executor)
    periods = [(deadline - t0) / 0.002 for _, deadline in calls]
    assert all(abs(p - round(p)) < 1e-6 for p in periods)  # on the grid
    assert round(periods[-1]) == 100 + pacer.missed
    late = sorted(call - deadline for call, deadline in calls)
    assert late[0] >= 0 and late[50] < 5e-4, late  # a shared machine: some wake late
    assert any(t == 0.0 for t in executor.spins) and max(executor.spins) <= 0.002


def test_a_deadline_passed_by_periods_skips_and_counts_them():
    calls = []
    pacer = DeadlinePacer(0.001, lambda: calls.append(time.monotonic()))
    pacer.start(time.monotonic() - 0.0105)  # 10.5 periods ago
    pacer.spin_once(FakeExecutor())
    assert len(calls) == 1 and pacer.missed == 9 and pacer.deadline() > time.monotonic()


class ArrivingExecutor:
    """A spin that serves a message ``arrives_after`` s after the deadline (it returns then,
    as a wait set woken by a message does), or sleeps its whole timeout before that."""

    def __init__(self, pacer, arrives_after):
        self.pacer, self.arrives_after, self.arrived = pacer, arrives_after, False

    def spin_once(self, timeout):
        arrival = self.pacer.deadline() + self.arrives_after
        now = time.monotonic()
        if not self.arrived and now + timeout >= arrival:
            time.sleep(max(arrival - now, 0.0))
            self.arrived = True
        else:
            time.sleep(timeout)


@pytest.mark.parametrize('arrives_after, waits', [(0.0012, True), (0.004, False)])
def test_the_pacer_waits_a_grace_for_the_answer_then_goes_on(arrives_after, waits):
    """dt 10 ms, grace 3 ms: an answer 1.2 ms after the deadline is waited for (the call comes
    once it is there, still on the deadline's grid); one 4 ms late is not (the call comes at
    the end of the grace, and the deadline after is not moved)."""
    calls = []
    pacer = DeadlinePacer(0.010, lambda: calls.append((time.monotonic(), executor.arrived)),
                          ready=lambda: executor.arrived, grace=0.003)
    executor = ArrivingExecutor(pacer, arrives_after)
    pacer.start()
    first = pacer.deadline()
    while not calls:
        pacer.spin_once(executor)
    called, answered = calls[0]
    assert answered is waits
    late = called - first
    assert (0.0012 if waits else 0.003) <= late < 0.010, late  # before the next deadline
    assert pacer.deadline() == pytest.approx(first + 0.010, abs=1e-9) and pacer.missed == 0


def test_a_grace_of_half_a_period_is_refused():
    with pytest.raises(ValueError, match='grace must be in'):
        DeadlinePacer(0.001, lambda: None, ready=lambda: True, grace=0.0005)


def test_real_time_priority_raises_the_spinning_thread_and_the_middlewares():
    """In a child process (SCHED_FIFO is not for pytest's own): the calling thread gets
    SCHED_FIFO, a thread started before (as the middleware's receive threads are) SCHED_RR at
    the same priority: one that spins yields its core after its time slice."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent('''
        import os, threading
        from rths_msgs_py.loop_schedule import realtime_priority
        stop = threading.Event()
        helper = threading.Thread(target=stop.wait, daemon=True)
        helper.start()
        used = realtime_priority(10)
        tid = helper.native_id
        print(used['scheduling'])
        print(os.sched_getscheduler(0) == os.SCHED_FIFO,
              os.sched_getscheduler(tid) == os.SCHED_RR,
              os.sched_getparam(tid).sched_priority)
        stop.set()
    ''')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split('\n')
    if out[0].startswith('default'):
        pytest.skip(f'this process may not use SCHED_FIFO: {out[0]}')
    assert re.fullmatch(r'SCHED_FIFO priority 10; \d+ middleware thread\(s\) SCHED_RR '
                        r'priority 10', out[0])
    assert out[1] == 'True True 10'


def test_the_polling_margin_follows_the_spinning_threads_policy():
    """Under SCHED_FIFO a wake-up is late by tens of microseconds: the pacer polls only the
    last REALTIME_MARGIN before a deadline; at the default policy DEFAULT_MARGIN. A margin
    given is kept."""
    import os
    import threading

    margins = {}

    def start_under(policy):
        pacer = DeadlinePacer(0.001, lambda: None)
        try:
            if policy == 'fifo':
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            margins[policy] = None
            return
        pacer.start()
        margins[policy] = pacer.margin

    for policy in ('default', 'fifo'):
        thread = threading.Thread(target=start_under, args=(policy,))
        thread.start()
        thread.join()
    assert margins['default'] == DeadlinePacer.DEFAULT_MARGIN
    if margins['fifo'] is None:
        pytest.skip('SCHED_FIFO not permitted here')
    assert margins['fifo'] == DeadlinePacer.REALTIME_MARGIN < DeadlinePacer.DEFAULT_MARGIN
    given = DeadlinePacer(0.001, lambda: None, margin=1e-4)
    given.start()
    assert given.margin == 1e-4
    assert DeadlinePacer(1e-4, lambda: None, margin=1e-4).margin == 5e-5  # half a period
