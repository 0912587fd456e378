"""What every loop node process shares: its common parameters, reading parameters into a
flat dict, the entry point (:func:`run_node`: signals, spin, shutdown), the stall watchdog,
real-time loop statistics and the end-of-run report hook."""
from __future__ import annotations

import signal
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.task import Future

from rths_msgs_py.loop_executor import LoopExecutor
from rths_msgs_py.topics import DEFAULT_NAMESPACE

MODES = ('lockstep', 'realtime')

#: Parameters of every loop node, with defaults.
LOOP_DEFAULTS: dict[str, object] = {
    'dt': 1.0 / 1024.0,                 # s, loop period
    'actuator_names': ['actuator_1'],
    'mode': 'lockstep',                 # lockstep | realtime
    'stall_timeout': 5.0,               # s without progress before a lockstep run is stalled
    'max_missed_steps': 100,            # realtime: ticks without a newer measurement
}


@dataclass(frozen=True)
class LoopSettings:
    dt: float
    names: list[str]
    mode: str
    stall_timeout: float
    max_missed_steps: int

    @classmethod
    def from_parameters(cls, p: Mapping[str, object]) -> LoopSettings:
        dt = float(p['dt'])
        if not 0 < dt <= 0.1:
            raise ValueError(f'dt must be in (0, 0.1] s, got {dt}')
        names = [str(n) for n in p['actuator_names']]
        if not names or len(set(names)) != len(names):
            raise ValueError(f'actuator_names must be non-empty and unique, got {names}')
        if p['mode'] not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {p["mode"]!r}')
        if not float(p['stall_timeout']) > 0:
            raise ValueError(f'stall_timeout must be positive, got {p["stall_timeout"]}')
        if not int(p['max_missed_steps']) >= 1:
            raise ValueError(f'max_missed_steps must be >= 1, got {p["max_missed_steps"]}')
        return cls(dt, names, str(p['mode']), float(p['stall_timeout']),
                   int(p['max_missed_steps']))


#: Node options of every RTHS node: it accepts every parameter its params file sets.
NODE_OPTIONS: dict[str, object] = {
    'namespace': DEFAULT_NAMESPACE,
    'allow_undeclared_parameters': True,
    'automatically_declare_parameters_from_overrides': True,
}


#: Set when the process is asked to stop (SIGINT or SIGTERM, see :func:`run_node`).
STOP = threading.Event()
_SIGNAL_SOCKETS: list[socket.socket] = []


def stop(context: Context | None = None) -> None:
    """Stop the process's spin: set :data:`STOP` and shut ``context`` (the default one) down.

    From Python, so the context's on-shutdown callbacks run: the executor's wakes a spin
    waiting for work. Shutting a context down at the C level (what rclpy's own signal thread
    does, ros2/rclpy#532) wakes nothing, and rclpy's thread triggers its wake-up before the
    shutdown: a spin that went back to waiting in between waits forever.
    """
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation

    STOP.set()
    try:
        (context or rclpy.get_default_context()).try_shutdown()
    except (RuntimeError, rclpy_implementation.RCLError):
        pass  # not initialized yet (STOP ends the spin before it starts) or already gone


def _stop_on_signals() -> None:
    """SIGINT and SIGTERM call :func:`stop` from a thread, whatever the main thread is doing.

    Python runs a signal handler in the main thread only between bytecodes, never while it
    waits in rcl_wait; the signal's number reaches a thread through Python's wake-up fd
    instead. The Python-level handlers only arm that; a second SIGINT raises
    KeyboardInterrupt, so a node stuck in Python code still stops (but not while it closes:
    see :func:`run_node`).
    """
    if _SIGNAL_SOCKETS:
        return
    receiver, sender = socket.socketpair()
    sender.setblocking(False)
    _SIGNAL_SOCKETS.extend((receiver, sender))  # open as long as the process

    def wait_for_signal() -> None:
        while receiver.recv(1):
            stop()

    def on_sigint(signum: int, frame: object) -> None:
        signal.signal(signal.SIGINT, signal.default_int_handler)

    signal.signal(signal.SIGINT, on_sigint)
    signal.signal(signal.SIGTERM, lambda signum, frame: None)
    signal.set_wakeup_fd(sender.fileno(), warn_on_full_buffer=False)
    threading.Thread(target=wait_for_signal, name='rths-stop-on-signal', daemon=True).start()


def run_node(node_factory, args: list[str] | None = None) -> int:
    """Entry point body shared by the node executables: init, build, spin until the node's
    ``done`` future completes or a signal arrives, shut down. Returns the exit code.

    SIGINT (what ``ros2 launch`` and ``rths run`` send) and SIGTERM shut the context down
    (:func:`_stop_on_signals`; rclpy's own handlers are not installed, see :func:`stop`): the
    spin ends and the node closes (a recorder closes its bag); whatever failed because the
    context went away is not an error.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions

    _stop_on_signals()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        executor = LoopExecutor()  # first: a signal in its constructor leaves
        node = node_factory()      # rclpy's Executor.__del__ complaining
        executor.add_node(node)
        spin_until_done(executor, node.done)
        code = node.done.result() if node.done.done() else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except rclpy_implementation.RCLError:
        if rclpy.ok():
            raise
        code = 0  # a signal shut the context down under the node (being built, or mid-callback)
    except ValueError as exc:  # configuration errors: say what is wrong, no traceback
        print(f'[ERROR] {exc}', flush=True)
        code = 2
    finally:
        # Closing (a recorder finishing its bag) is not to be cut short by a second SIGINT,
        # which Ctrl-C in a terminal and then rths stopping its nodes amount to.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()  # under the context's lock: the signal thread may do it too
    return code


def spin_until_done(executor: Executor, future: Future) -> None:
    """Spin ``executor`` until ``future`` completes, the context shuts down or :data:`STOP`
    is set.

    What ``Executor.spin_until_future_complete`` does, without its cost in the Jazzy wheels:
    there it adds a done callback to the future on every spin (ros2/rclpy#1374, #1702), so a
    run of N steps ends by scheduling N tasks (seconds, after a long real-time run).
    """
    future.add_done_callback(lambda _: executor.wake())
    while executor.context.ok() and not future.done() and not STOP.is_set():
        executor.spin_once()


def flush_publishers(node: Node, publishers: Sequence[Publisher | None],
                     timeout_s: float = 2.0) -> None:
    """Wait until every reliable subscriber has acknowledged what was published, so the
    recorder gets the last messages; nothing to wait for once a signal shut the context."""
    from rclpy.duration import Duration
    from rclpy.impl.implementation_singleton import rclpy_implementation

    for pub in publishers:
        if pub is None or not node.context.ok():
            continue
        try:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))
        except rclpy_implementation.RCLError:  # the context went down meanwhile
            return


def create_side_publisher(node: Node, msg_type: type, topic: str, qos: object) -> Publisher:
    """A publisher off the control loop (diagnostics, the NS state) without rclpy's default
    QoS-event handlers: each is one more entity the executor waits on, rebuilt on every spin
    of the loop; a subscriber with incompatible QoS is still warned on its own side."""
    return node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
        use_default_callbacks=False))


#: The states with which the numerical substructure ends a run on diagnostics.
END_STATES = ('finished', 'failed')


def run_end(msg: object) -> dict[str, str] | None:
    """The values of the NS's end of the run (``state``, ``last_step``, ...) if a
    DiagnosticArray holds it, else None."""
    for status in msg.status:
        if status.name.endswith('numerical_substructure'):
            values = {kv.key: kv.value for kv in status.values}
            if values.get('state') in END_STATES:
                return values
    return None


def report_at_run_end(node: Node, report) -> None:
    """Call ``report()`` once when the NS ends the run, so a node's last counts (limits,
    timing) reach the recorder, which closes shortly after, instead of its last periodic
    report's. (The NS's end is volatile: a run shorter than DDS takes to match this reader
    with the NS's writer, well under a second here, ends with the periodic report only.)"""
    from diagnostic_msgs.msg import DiagnosticArray

    from rths_msgs_py.qos import diagnostics_qos
    from rths_msgs_py.topics import DIAGNOSTICS

    reported = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        if not reported and run_end(msg) is not None:
            reported.append(True)
            report()

    node.create_subscription(DiagnosticArray, DIAGNOSTICS.relative_name, on_diagnostics,
                             diagnostics_qos())


def read_parameters(node: Node, defaults: Mapping[str, object]) -> dict[str, object]:
    """Declare ``defaults`` not given as overrides, and return every parameter as a flat dict
    (``a.b.c`` names)."""
    for key, value in defaults.items():
        if not node.has_parameter(key):
            node.declare_parameter(key, value)
    return {name: node.get_parameter(name).value for name in node._parameters  # noqa: SLF001
            if name != 'use_sim_time'}


class Watchdog:
    """Wall-clock time since the loop last made progress."""

    def __init__(self) -> None:
        self.last_progress = time.monotonic()

    def progress(self) -> None:
        self.last_progress = time.monotonic()

    def idle_for(self) -> float:
        return time.monotonic() - self.last_progress


class RealtimeStats:
    """Timing of a timer-driven loop of period ``dt`` (s).

    A period in which the timer did not fire is a missed deadline (after an overrun rcl skips
    the periods it missed instead of firing late). Lateness is how far the loop's own clock
    (ticks x dt) runs behind the wall clock since the first tick: each missed deadline adds
    dt. The NS also records how many steps older than in lock step the measurement it used
    was: the loop's own latency, on top of the actuator's, which a lab's compensator covers.
    """

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.start: float | None = None
        self.last = 0.0
        self.ticks = 0
        self.misses = 0
        self.max_lateness = 0.0
        self.sum_lateness = 0.0
        self.lags = 0
        self.sum_lag = 0
        self.max_lag = 0

    def tick(self) -> None:
        now = time.monotonic()
        if self.start is None:
            self.start = now
        else:
            self.misses += max(round((now - self.last) / self.dt) - 1, 0)
        self.last = now
        lateness = max(now - (self.start + self.ticks * self.dt), 0.0)
        self.ticks += 1
        self.max_lateness = max(self.max_lateness, lateness)
        self.sum_lateness += lateness

    def lag(self, steps: int) -> None:
        """The input used at this tick is ``steps`` steps older than in lock step."""
        self.lags += 1
        self.sum_lag += steps
        self.max_lag = max(self.max_lag, steps)

    def as_dict(self) -> dict[str, object]:
        mean = self.sum_lateness / self.ticks if self.ticks else 0.0
        values: dict[str, object] = {
            'ticks': self.ticks, 'deadline_misses': self.misses,
            'mean_lateness_s': f'{mean:.6f}', 'max_lateness_s': f'{self.max_lateness:.6f}'}
        if self.lags:
            values.update({'mean_measurement_lag_steps': f'{self.sum_lag / self.lags:.2f}',
                           'max_measurement_lag_steps': self.max_lag})
        return values
