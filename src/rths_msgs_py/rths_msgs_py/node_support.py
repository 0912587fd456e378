"""What every loop node process shares: its common parameters, reading parameters into a
flat dict, the entry point (:func:`run_node`: signals, spin, shutdown), the stall watchdog
and the end-of-run report hook. How the loop is paced: :mod:`rths_msgs_py.loop_schedule`."""
from __future__ import annotations

import faulthandler
import os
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

from rths_msgs_py.in_process import LoopPublisher, deliver_in_process
from rths_msgs_py.loop_executor import LoopExecutor
from rths_msgs_py.loop_schedule import MODES, DeadlinePacer, realtime_priority
from rths_msgs_py.topics import DEFAULT_NAMESPACE, END_STATES

#: Parameters of every loop node, with defaults.
LOOP_DEFAULTS: dict[str, object] = {
    'dt': 1.0 / 1024.0,                 # s, loop period
    'actuator_names': ['actuator_1'],
    'mode': 'lockstep',                 # lockstep | realtime
    'stall_timeout': 5.0,               # s without progress before a lockstep run is stalled
    'max_missed_steps': 100,            # realtime: ticks without a newer measurement
    'realtime_priority': 50,            # realtime: SCHED_FIFO priority where allowed (0: none)
}


@dataclass(frozen=True)
class LoopSettings:
    dt: float
    names: list[str]
    mode: str
    stall_timeout: float
    max_missed_steps: int
    realtime_priority: int = 0
    cpu: int = -1  # real time: the CPU the spinning thread keeps to (-1: any)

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
        priority = int(p.get('realtime_priority', 0))
        if not 0 <= priority <= 99:
            raise ValueError(f'realtime_priority must be in 0..99, got {priority}')
        cpu = int(p.get('cpu', -1))
        if cpu < -1 or cpu >= (os.cpu_count() or 1):
            raise ValueError(f'cpu must be -1 (any) or one of this machine\'s CPUs 0..'
                             f'{(os.cpu_count() or 1) - 1}, got {cpu}')
        return cls(dt, names, str(p['mode']), float(p['stall_timeout']),
                   int(p['max_missed_steps']), priority, cpu)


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
    ``done`` future completes or a signal arrives, shut down. Returns the exit code."""
    return run_nodes([node_factory], args)


def run_nodes(node_factories, args: list[str] | None = None,
              in_process_topics: Sequence[str] = ()) -> int:
    """:func:`run_node` for several nodes in one process under one executor (the component
    container pattern): built in order, spun together until the last one's ``done``
    completes (with its pacer, if it has one: the real-time NS), closed in reverse order.
    Messages of ``in_process_topics`` (relative names; the nodes must hold both their
    publisher and their subscribers) go from node to node in the process
    (:mod:`rths_msgs_py.in_process`), and through the middleware to other processes.

    SIGINT (what ``ros2 launch`` and ``rths run`` send) and SIGTERM shut the context down
    (:func:`_stop_on_signals`; rclpy's own handlers are not installed, see :func:`stop`): the
    spin ends and the nodes close (a recorder closes its bag); whatever failed because the
    context went away is not an error.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions

    _stop_on_signals()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list = []
    code = 0
    try:
        # first: a signal in its constructor leaves rclpy's Executor.__del__ complaining
        executor = LoopExecutor(in_process=deliver_in_process(in_process_topics)
                                if in_process_topics else None)
        for factory in node_factories:
            nodes.append(factory())
            executor.add_node(nodes[-1])
        loops = [n for n in nodes if getattr(n, 'LOOP_NODE', False)]
        if loops and loops[0].loop.mode == 'realtime' and loops[0].loop.realtime_priority > 0:
            # the spinning thread, and the middleware's that wake it (realtime_priority)
            loop = loops[0].loop
            scheduling = realtime_priority(loop.realtime_priority,
                                           cpu=loop.cpu if loop.cpu >= 0 else None)
            for node in loops:
                node.scheduling = scheduling
            loops[0].get_logger().info(f'real-time scheduling: {scheduling}')
        timed = [n for n in nodes if getattr(n, 'loop', None) is not None]
        if not loops and timed and timed[0].loop.mode == 'realtime' and \
                timed[0].loop.realtime_priority > 0:
            # a recorder of a real-time run: its middleware threads only, at the loop's
            # priority (realtime_priority says why)
            scheduling = realtime_priority(timed[0].loop.realtime_priority,
                                           spinning_thread=False)
            timed[0].get_logger().info(f'real-time scheduling: {scheduling}')
        last = nodes[-1]
        done = getattr(last, 'done', None) or Future()  # a plain node: until stopped
        # nodes that take their messages in batches (a recorder), if they are all there is
        batch = min(getattr(n, 'spin_batch', 0.0) for n in nodes)
        spin_until_done(executor, done, getattr(last, 'pacer', None), batch)
        code = done.result() if done.done() else 0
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
        for node in reversed(nodes):
            if hasattr(node, 'close'):
                node.close()
        # What the node had to do is done; the middleware's teardown must not hang the
        # process: Fast DDS 2.14 can deadlock destroying a participant while a peer's
        # endpoints leave at that moment (seen here: the NS spinning for good in
        # DomainParticipant::set_listener, its UDP thread in onReaderDiscovery). A C-level
        # watchdog, which needs no GIL, ends it after TEARDOWN_TIMEOUT s (exit code 1, its
        # traceback on stderr); the line before says which code it meant
        # (exit_code_of reads it back).
        print(f'{EXITING}{code}', flush=True)
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT, exit=True)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()  # under the context's lock: the signal thread may do it too
        faulthandler.cancel_dump_traceback_later()
    return code


#: s the middleware's teardown may take before the process is ended (see run_nodes)
TEARDOWN_TIMEOUT = 10.0
#: what a node process prints, with its exit code, before the middleware's teardown
EXITING = '[rths] exiting with code '


def exit_code_of(returncode: int | None, log: str) -> int | None:
    """A node process's exit code: its own, or, if its middleware's teardown hung and the
    watchdog ended it (exit code 1 after faulthandler's "Timeout"), the code it meant."""
    if returncode == 1 and 'Timeout (' in log:
        meant = [line for line in log.splitlines() if line.startswith(EXITING)]
        if meant:
            return int(meant[-1][len(EXITING):])
    return returncode


def spin_until_done(executor: Executor, future: Future,
                    pacer: DeadlinePacer | None = None, batch: float = 0.0) -> None:
    """Spin ``executor`` until ``future`` completes, the context shuts down or :data:`STOP`
    is set; with a ``pacer`` (the real-time NS), call its deadlines meanwhile; with a
    ``batch`` (s; a recorder), sleep that long after each spin, so that one spin takes what
    arrived meanwhile (LoopExecutor takes a subscription until it is empty) instead of
    waking once per message.

    What ``Executor.spin_until_future_complete`` does, without its cost in the Jazzy wheels:
    there it adds a done callback to the future on every spin (ros2/rclpy#1374, #1702), so a
    run of N steps ends by scheduling N tasks (seconds, after a long real-time run).
    """
    future.add_done_callback(lambda _: executor.wake())
    while executor.context.ok() and not future.done() and not STOP.is_set():
        if pacer is None:
            executor.spin_once()
        else:
            pacer.spin_once(executor)
        if batch > 0:
            time.sleep(batch)


def flush_publishers(node: Node, publishers: Sequence[LoopPublisher | Publisher | None],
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


def create_side_publisher(node: Node, msg_type: type, topic: str,
                          qos: object) -> LoopPublisher:
    """A publisher off the control loop (diagnostics, the NS state) without rclpy's default
    QoS-event handlers: each is one more entity the executor waits on, rebuilt on every spin
    of the loop; a subscriber with incompatible QoS is still warned on its own side."""
    return LoopPublisher(node, msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(
        use_default_callbacks=False), side=True)


def run_end(msg: object) -> dict[str, str] | None:
    """The values of the NS's end of the run (``state``, ``last_step``, ...) if a
    DiagnosticArray holds it, else None."""
    for status in msg.status:
        if status.name.endswith('numerical_substructure'):
            values = {kv.key: kv.value for kv in status.values}
            if values.get('state') in END_STATES:
                return values
    return None


def report_at_run_end(node: Node, report, then=None) -> None:
    """Call ``report()`` once when the NS ends the run, so a node's last counts (limits,
    timing) reach the recorder, which closes shortly after, instead of its last periodic
    report's, and then ``then(values)`` with the end's values (``run_end``), if given. (The
    NS's end is volatile: a run shorter than DDS takes to match this reader with the NS's
    writer, well under a second here, ends with the periodic report only.)"""
    from diagnostic_msgs.msg import DiagnosticArray

    from rths_msgs_py.qos import diagnostics_qos
    from rths_msgs_py.topics import DIAGNOSTICS

    reported = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        values = None if reported else run_end(msg)
        if values is not None:
            reported.append(True)
            report()
            if then is not None:
                then(values)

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
