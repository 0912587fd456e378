"""How the loop nodes are scheduled (issue 11, parts 1-2): which inputs a node acting on
arrival answers, and the NS's absolute-deadline pacing."""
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
