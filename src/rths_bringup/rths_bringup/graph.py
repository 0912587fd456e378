"""Start the RTHS nodes as separate processes, the way a launch file would, and stop them.

Each executable is found through the ament index exactly as ``ros2 run PACKAGE EXECUTABLE``
finds it: ``<prefix of PACKAGE>/lib/PACKAGE/EXECUTABLE``.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ament_index_python.packages import get_package_prefix

from rths_bringup.config import RunConfig, node_parameters, write_parameter_file
from rths_bringup.container import EXTERNAL_ACTUATOR
from rths_bringup.domains import DomainInUse, asked_domain, lease_domain
from rths_bringup.evaluation import ReferenceResponse, divergence_parameters
from rths_msgs_py.node_support import EXITING, LOOP_DEFAULTS, exit_code_of

#: node name -> (package, executable), in start order (the recorder first, the NS last).
NODES = {
    'recorder': ('rths_bringup', 'recorder'),
    'actuator': ('rths_actuator_sim', 'actuator'),
    'compensator': ('rths_compensator', 'compensator'),
    'numerical_substructure': ('rths_numerical', 'numerical_substructure'),
}


#: The loop nodes in one process (``processes: composed``): rths_bringup.container.
CONTAINER = ('rths_bringup', 'loop_container')
LOOP = ('actuator', 'compensator', 'numerical_substructure')

#: What the recorder logs once it records (an error about the output names "recording" too).
RECORDER_READY = ']: recording ['
#: What the NS logs once every peer has matched and the loop starts.
LOOP_STARTED = 'every peer matched: the loop starts'


class GraphError(RuntimeError):
    """A node could not be started or failed; the message says which and shows its log."""


def executable(package: str, name: str) -> Path:
    """Path of ``ros2 run package name``."""
    path = Path(get_package_prefix(package)) / 'lib' / package / name
    if not os.access(path, os.X_OK):
        raise GraphError(f'{package} has no executable {name} at {path}')
    return path


@dataclass
class GraphResult:
    exit_codes: dict[str, int | None]
    recording: Path
    logs: dict[str, Path] = field(default_factory=dict)
    wall_time: float = 0.0
    interrupted: bool = False  # by Ctrl-C (SIGINT): the nodes were stopped, the recording kept
    domain_id: int = 0  # the ROS domain the graph ran in
    #: the node whose exit (non-zero) ended the graph, and its last words
    failed: str | None = None
    failure: str = ''
    #: why the graph ended a real-time run the NS did not end (watchdog.realtime_overrun)
    overrun: str = ''


def external_actuator_line(run_dir: Path) -> str:
    """What the lab starts in place of the simulated actuator (``actuator_node: external``),
    as a comment of ``ros2_run.txt``."""
    return ('# actuator_node: external: no simulated actuator; start the lab\'s driver in its '
            f'place: DRIVER --ros-args -r __ns:=/rths --params-file '
            f'{run_dir / "params" / "actuator.yaml"} (the loop\'s dt, actuator names, mode and '
            'real-time priority, which rths_msgs_py.driver reads; README: the hardware path)')


def started_nodes(cfg: RunConfig) -> list[str]:
    """The nodes a run of ``cfg`` starts, in start order: all of :data:`NODES` but the
    simulated actuator where the lab's node replaces it."""
    return [n for n in NODES if not (n == 'actuator' and cfg['actuator_node'] == 'external')]


def container_arguments(cfg: RunConfig, run_dir: Path) -> list[str]:
    """The loop container's arguments (``processes: composed``)."""
    external = [EXTERNAL_ACTUATOR] if 'actuator' not in started_nodes(cfg) else []
    return [str(run_dir / 'params'), *external]


def ros_run_lines(cfg: RunConfig, run_dir: Path, domain_id: int | None = None) -> list[str]:
    """The equivalent ``ros2 run`` commands of a run, for the README and the run folder."""
    env = '' if domain_id is None else f'ROS_DOMAIN_ID={domain_id} '
    composed = cfg['processes'] == 'composed'
    lines = [f'{env}ros2 run {NODES[node][0]} {NODES[node][1]} --ros-args -r __ns:=/rths '
             f'--params-file {run_dir / "params" / (node + ".yaml")}'
             for node in started_nodes(cfg) if not (composed and node in LOOP)]
    if composed:
        lines.append(f'{env}ros2 run {CONTAINER[0]} {CONTAINER[1]} '
                     + ' '.join(container_arguments(cfg, run_dir)))
    return lines + ([external_actuator_line(run_dir)] if 'actuator' not in started_nodes(cfg)
                    else [])


def launch_line(cfg: RunConfig, run_dir: Path) -> str:
    """The ``ros2 launch`` command of a run (its simulated actuator left out if external)."""
    external = '' if 'actuator' in started_nodes(cfg) else ' simulated_actuator:=false'
    return (f'ros2 launch rths_bringup rths.launch.xml params_dir:={run_dir / "params"}'
            f'{external}')


def write_run_parameters(cfg: RunConfig, run_dir: Path, record: bool = True,
                         domain_id: int | None = None,
                         reference: ReferenceResponse | None = None) -> dict[str, Path]:
    """The ROS 2 parameter file of each node of ``cfg`` in ``run_dir/params`` (the recorder
    writing to ``run_dir/recording``, the NS stopping a diverged loop by ``cfg``'s reference
    response, given or simulated here), and ``run_dir/ros2_run.txt``; what ``rths run``
    starts and what ``ros2 launch rths_bringup rths.launch.xml params_dir:=run_dir/params``
    reads."""
    params = node_parameters(cfg)
    params['numerical_substructure'].update(divergence_parameters(cfg, reference))
    if 'actuator' not in started_nodes(cfg):
        # the lab's driver (rths_msgs_py.driver) reads the loop's parameters, not the plant's
        params['actuator'] = {k: params['actuator'][k] for k in LOOP_DEFAULTS}
    params['recorder']['output'] = str(run_dir / 'recording')
    params['numerical_substructure']['recorders'] = 1 if record else 0
    (run_dir / 'params').mkdir(parents=True, exist_ok=True)
    files = {}
    for node in NODES:
        if node == 'recorder' and not record:
            continue
        files[node] = run_dir / 'params' / f'{node}.yaml'
        write_parameter_file(files[node], node, params[node])
    (run_dir / 'ros2_run.txt').write_text('\n'.join(ros_run_lines(cfg, run_dir, domain_id))
                                         + '\n')
    return files


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return ''


def last_words(path: Path) -> str:
    """The line a failing node's log ends on: its last error, else its last line."""
    lines = [line.strip() for line in _tail(path, 40).splitlines()
             if line.strip() and not line.startswith(EXITING)]
    errors = [line for line in lines if 'ERROR' in line or 'Error' in line]
    return (errors or lines or ['(no output)'])[-1]


def _follow(proc: subprocess.Popen, log: Path, echo_prefix: str | None) -> threading.Thread:
    def pump() -> None:
        with log.open('w') as fh:
            for line in proc.stdout:  # type: ignore[union-attr]
                fh.write(line)
                fh.flush()
                if echo_prefix is not None and ('%' in line or 'ERROR' in line):
                    print(f'{echo_prefix}{line.rstrip()}', file=sys.stderr, flush=True)
    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    return thread


def run_graph(cfg: RunConfig, run_dir: Path, domain_id: int | None = None,
              quiet: bool = False, record: bool = True,
              reference: ReferenceResponse | None = None) -> GraphResult:
    """Run ``cfg`` as four processes (three with ``record=False``, for benchmarks), or with
    ``processes: composed`` the recorder and one container of the loop nodes; returns exit
    codes (per node: a container's is each of its nodes') and where the recording is.

    The graph runs in a ROS domain of its own on this machine (:mod:`rths_bringup.domains`):
    ``domain_id``, else ROS_DOMAIN_ID, else the lowest free one (with an external actuator,
    whose bridge was started on a domain of its own choosing: 0). A node that exits with an
    error at start-up ends the graph at once, later the NS's watchdog ends it; the result
    names that node."""
    external = cfg['actuator_node'] == 'external'
    asked = asked_domain(domain_id, dict(os.environ))
    try:
        lease = lease_domain(0 if asked is None and external else asked, str(run_dir))
    except DomainInUse as exc:
        raise GraphError(str(exc)) from None
    with lease:
        return _run_graph(cfg, run_dir, lease.domain_id, lease.fd, quiet, record, reference)


def _run_graph(cfg: RunConfig, run_dir: Path, domain_id: int, lease_fd: int, quiet: bool,
               record: bool, reference: ReferenceResponse | None) -> GraphResult:
    files = write_run_parameters(cfg, run_dir, record, domain_id, reference)
    recording = run_dir / 'recording'
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0',
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                            'LOCALHOST'),
               ROS_DOMAIN_ID=str(domain_id))
    procs: dict[str, subprocess.Popen] = {}
    threads: dict[str, threading.Thread] = {}
    logs: dict[str, Path] = {}
    t0 = time.monotonic()
    interrupted = False
    failed: str | None = None
    overrun = ''
    composed = cfg['processes'] == 'composed'

    def start(node: str) -> None:
        if node == 'loop_container':
            cmd = [str(executable(*CONTAINER)), *container_arguments(cfg, run_dir)]
        else:
            pkg, exe = NODES[node]
            cmd = [str(executable(pkg, exe)), '--ros-args', '-r', '__ns:=/rths',
                   '--params-file', str(files[node])]
        # the nodes hold the domain's lease too: it lasts while any of them runs
        procs[node] = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True,
                                       pass_fds=(lease_fd,))
        logs[node] = run_dir / 'logs' / f'{node}.log'
        echo = None if quiet or node != 'numerical_substructure' else '  '
        threads[node] = _follow(procs[node], logs[node], echo)

    def stop(nodes: list[str], timeout: float = 5.0) -> None:
        for node in nodes:
            if procs[node].poll() is None:
                procs[node].send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for node in nodes:
            try:
                procs[node].wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                procs[node].kill()
                procs[node].wait()

    try:
        try:
            if record:
                start('recorder')
                log = logs['recorder']
                while not (log.exists() and RECORDER_READY in log.read_text()):
                    if procs['recorder'].poll() is not None or time.monotonic() - t0 > 30:
                        threads['recorder'].join(timeout=2.0)  # the whole of its last words
                        raise GraphError('the recorder did not start:\n' + _tail(log))
                    time.sleep(0.05)
            loop = [n for n in LOOP if n in started_nodes(cfg)]
            for node in ('loop_container',) if composed else loop:
                start(node)
            # The NS ends the run (finished, stalled or failed). A node that exits with an
            # error before the loop starts (a configuration it refuses) ends it at once: the
            # NS would wait for it until its start-up timeout. Once the loop runs, the NS's
            # watchdog ends the run on the missing messages and says at which step.
            # In real time the NS's watchdog runs on the NS's own thread: if the machine
            # starves that (real-time threads that spin), the graph ends the run itself.
            ns = 'loop_container' if composed else 'numerical_substructure'
            started_at: float | None = None
            limit = cfg['duration'] + cfg['watchdog.realtime_overrun']
            while procs[ns].poll() is None:
                if failed is None:
                    failed = next((node for node in procs.keys() - {ns}
                                   if procs[node].poll() not in (None, 0)), None)
                if started_at is None and logs[ns].exists() and \
                        LOOP_STARTED in logs[ns].read_text(errors='replace'):
                    started_at = time.monotonic()
                if failed is not None and started_at is None:
                    break
                if cfg['mode'] == 'realtime' and started_at is not None and \
                        time.monotonic() - started_at > limit:
                    overrun = (f'the real-time run of {cfg["duration"]:g} s had not ended '
                               f'{limit:g} s after the loop started (watchdog.realtime_overrun '
                               f'{cfg["watchdog.realtime_overrun"]:g} s): the NS, whose watchdog '
                               'ends a stalled loop, got no CPU to end it; stopped')
                    break
                time.sleep(0.05)
        except KeyboardInterrupt:  # Ctrl-C: a terminal signals every node too; stop them all
            interrupted = True
        with _sigint_ignored():  # stopping the nodes is not to be interrupted
            if (failed is not None or overrun) and procs[ns].poll() is None:  # the loop first
                stop([n for n in procs if n != 'recorder'], timeout=2.0)  # then the recorder
            elif record and not interrupted:
                try:
                    procs['recorder'].wait(timeout=20.0)  # > the recorder's end_timeout
                except subprocess.TimeoutExpired:
                    pass
            stop(list(procs) if interrupted else
                 [n for n in ('recorder', 'compensator', 'actuator') if n in procs])
    finally:
        stop(list(procs))
        for thread in threads.values():
            thread.join(timeout=2.0)
    codes = {n: exit_code_of(p.returncode, logs[n].read_text(errors='replace'))
             for n, p in procs.items()}
    if 'loop_container' in procs:
        for node in (n for n in LOOP if n in started_nodes(cfg)):
            codes[node] = codes['loop_container']
            logs[node] = logs['loop_container']
    return GraphResult(codes, recording, logs, time.monotonic() - t0, interrupted, domain_id,
                       failed, last_words(logs[failed]) if failed else '', overrun)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored in the block, when this is the main thread (where Python handles it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
