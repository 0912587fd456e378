"""The node graph: in one process under a SingleThreadedExecutor, and as separate processes
over DDS; both must equal the offline run of the same algorithm objects."""
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from conftest import short_config
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.task import Future
from rths_actuator_sim.node import ActuatorNode
from rths_bringup.config import node_parameters, write_parameter_file
from rths_bringup.graph import GraphError, executable, run_graph
from rths_bringup.offline import run_offline
from rths_bringup.recorder_node import RecorderNode
from rths_compensator.node import CompensatorNode
from rths_msgs_py.bag import RecordingError, read_recording
from rths_msgs_py.loop_executor import LoopExecutor
from rths_msgs_py.node_support import STOP, spin_until_done, stop
from rths_numerical.node import NumericalSubstructureNode
from sensor_msgs.msg import JointState

SIGNALS = ('desired_position', 'desired_velocity', 'desired_acceleration', 'command',
           'measured_position', 'measured_force', 'true_position', 'true_force')


def assert_same_run(recorded, offline, tol=1e-9):
    assert recorded.complete_rows().all()
    np.testing.assert_array_equal(recorded.steps, offline.steps)
    for name in SIGNALS:
        a, b = getattr(recorded, name), getattr(offline, name)
        scale = max(np.max(np.abs(b)), 1e-12)
        assert np.max(np.abs(a - b)) <= tol * scale, name
    assert recorded.structure_names == offline.structure_names
    if offline.structure_position is not None:  # the NS state per DOF, for J4-J9
        for name in ('structure_position', 'structure_velocity'):
            a, b = getattr(recorded, name), getattr(offline, name)
            assert np.max(np.abs(a - b)) <= tol * max(np.max(np.abs(b)), 1e-12), name
    assert recorded.metadata.get('rths.run_config') == offline.metadata['rths.run_config']


def overrides(flat):
    return [Parameter(k, value=v) for k, v in flat.items()]


@pytest.mark.parametrize('executor_class', [SingleThreadedExecutor, LoopExecutor])
def test_nodes_in_one_process_equal_offline(tmp_path, domain_id, executor_class):
    cfg = short_config()
    params = node_parameters(cfg)
    params['recorder']['output'] = str(tmp_path / 'recording')
    params['numerical_substructure']['recorders'] = 1
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        nodes = [RecorderNode(context=ctx, parameter_overrides=overrides(params['recorder'])),
                 ActuatorNode(context=ctx, parameter_overrides=overrides(params['actuator'])),
                 CompensatorNode(context=ctx,
                                 parameter_overrides=overrides(params['compensator'])),
                 NumericalSubstructureNode(
                     context=ctx, parameter_overrides=overrides(params['numerical_substructure']))]
        recorder, ns = nodes[0], nodes[-1]
        executor = executor_class(context=ctx)
        for node in nodes:
            executor.add_node(node)
        executor.spin_until_future_complete(ns.done, timeout_sec=120)
        assert ns.done.done() and ns.done.result() == 0
        executor.spin_until_future_complete(recorder.done, timeout_sec=10)
        assert recorder.done.done()
        for node in nodes:
            node.close()
            node.destroy_node()
        executor.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    assert_same_run(read_recording(tmp_path / 'recording'), run_offline(cfg, progress=False))


def test_processes_over_dds_equal_offline(tmp_path, domain_id):
    # with an LQI loop: its command waits for each measurement, over DDS as offline
    cfg = short_config(compensator__feedback='lqi')
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    assert_same_run(read_recording(result.recording), run_offline(cfg, progress=False))
    assert 'ros2 run rths_numerical numerical_substructure' in \
        (tmp_path / 'ros2_run.txt').read_text()


def test_a_recorder_that_cannot_record_stops_the_run(tmp_path, domain_id):
    """The recorder refuses an output that holds a recording: the run does not start (its
    error, which names the recording, is not mistaken for the recorder being ready)."""
    (tmp_path / 'recording').mkdir()
    (tmp_path / 'recording' / 'earlier.db3').write_text('an earlier run')
    with pytest.raises(GraphError, match='(?s)the recorder did not start:.*a recording never '
                                         'overwrites another'):
        run_graph(short_config(), tmp_path, domain_id=domain_id, quiet=True)
    assert 'numerical_substructure' not in (p.stem for p in (tmp_path / 'logs').iterdir())
    assert (tmp_path / 'recording' / 'earlier.db3').read_text() == 'an earlier run'


def test_mcap_recording_reads_the_same(tmp_path, domain_id):
    cfg = short_config(duration=0.2, recording__storage='mcap')
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0
    assert list(result.recording.glob('*/*.mcap'))
    assert_same_run(read_recording(result.recording), run_offline(cfg, progress=False))


def signal_once_running(run_dir, node: str, pkill_signal: str) -> threading.Thread:
    """A thread that sends ``pkill_signal`` (-STOP, -KILL) to ``node``'s process once the NS
    logs its first progress line in ``run_dir`` (within 60 s); join it after the run."""
    log = run_dir / 'logs' / 'numerical_substructure.log'
    params = str(run_dir / 'params' / f'{node}.yaml')   # on the node's command line

    def send():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and ' %)' in log.read_text():  # the first progress line
                subprocess.run(['pkill', pkill_signal, '-f', params], check=False)
                return
            time.sleep(0.05)

    thread = threading.Thread(target=send)
    thread.start()
    return thread


def test_a_real_time_run_whose_ns_gets_no_cpu_is_ended_by_the_graph(tmp_path, domain_id):
    """The NS's watchdog runs on the NS's own thread: an NS that gets no CPU (here: stopped
    by SIGSTOP once the loop runs, as real-time threads that spin did once) cannot end the
    run, so the graph does, watchdog.realtime_overrun after the run's duration, and keeps
    the recording."""
    cfg = short_config(mode='realtime', duration=2.0, watchdog__realtime_overrun=2.0)
    stopper = signal_once_running(tmp_path, 'numerical_substructure', '-STOP')
    t0 = time.monotonic()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    stopper.join()
    assert 'had not ended 4 s after the loop started' in result.overrun
    assert 'watchdog.realtime_overrun' in result.overrun
    assert time.monotonic() - t0 < 40
    rec = read_recording(result.recording, partial=True)  # the NS never reported its end
    assert 0 < rec.complete_rows().sum() < cfg.n_steps
    assert any('no end-of-run report' in gap for gap in rec.gaps)


@pytest.mark.parametrize('mode, message', [('lockstep', 'stalled: no measurement of step'),
                                           ('realtime', 'no new measurement for 101 steps')])
def test_stalled_measurement_ends_the_run_and_keeps_the_recording(tmp_path, domain_id, mode,
                                                                  message):
    """The actuator dies mid-run: the NS detects the missing measurement (lock-step: within
    the stall timeout; real-time: after max_missed_steps ticks without a newer one), ends
    with exit code 3 and a message, and the recording up to then survives."""
    cfg = short_config(mode=mode, duration=20.0 if mode == 'lockstep' else 4.0,
                       watchdog__stall_timeout=1.0, watchdog__max_missed_steps=100)
    log = tmp_path / 'logs' / 'numerical_substructure.log'
    killer = signal_once_running(tmp_path, 'actuator', '-KILL')
    t0 = time.monotonic()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    killer.join()
    assert result.exit_codes['numerical_substructure'] == 3
    assert message in log.read_text()
    assert time.monotonic() - t0 < 60
    rec = read_recording(result.recording)
    last = rec.steps[rec.complete_rows()][-1]
    assert cfg.n_steps // 20 <= last < cfg.n_steps  # the kill came after the first 10 %
    ends = [d for d in rec.diagnostics if d['values'].get('state') == 'failed']
    assert ends and message in ends[0]['message']


@pytest.mark.parametrize('sig', ['INT', 'TERM'])
def test_a_recorder_stopped_mid_run_keeps_every_message_it_took(tmp_path, domain_id, sig):
    """SIGINT or SIGTERM to the recorder alone, mid-run: it closes its bag cleanly (exit 0),
    every message it took is in the bag, and the bag reads as steps 0..k of the run."""
    from rosbags.highlevel import AnyReader
    cfg = short_config(duration=5.0)
    log = tmp_path / 'logs' / 'numerical_substructure.log'

    def stop_recorder_once_running():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and ' %)' in log.read_text():  # the first progress line
                subprocess.run(['pkill', f'-{sig}', '-f', str(tmp_path / 'params' /
                                                            'recorder.yaml')], check=False)
                return
            time.sleep(0.05)

    stopper = threading.Thread(target=stop_recorder_once_running)
    stopper.start()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    stopper.join()
    ns_log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 0, ns_log  # goes on without it
    assert result.exit_codes['recorder'] == 0, result.logs['recorder'].read_text()
    closed = re.search(r'closed .*: (\d+) messages', result.logs['recorder'].read_text())
    segments = sorted(result.recording.glob('segment_*'))
    with AnyReader(segments) as reader:
        in_bag = sum(1 for _ in reader.messages())
    assert closed and int(closed.group(1)) == in_bag
    # the run's end is not in the recording: refused, naming the steps, unless partial
    with pytest.raises(RecordingError, match=f'-{cfg.n_steps} missing'):
        read_recording(result.recording)
    rec = read_recording(result.recording, partial=True)
    complete = rec.steps[rec.complete_rows()]
    assert complete[0] == 0 and cfg.n_steps // 20 <= complete[-1] < cfg.n_steps
    assert np.array_equal(complete, np.arange(complete[-1] + 1))  # no step lost before the end
    assert rec.steps[-1] == cfg.n_steps and any('no end-of-run report' in g for g in rec.gaps)


def test_realtime_mode_runs_on_timers_and_reports_deadlines(tmp_path, domain_id):
    """The NS at absolute deadlines with the newest measurement, the rest on arrival; loop
    statistics on diagnostics, the measurement's lag among them (0.1 s without a newer
    measurement would be a stall, here)."""
    cfg = short_config(mode='realtime', duration=1.0, watchdog__max_missed_steps=100)
    t0 = time.monotonic()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    rec = read_recording(result.recording)
    assert not np.isnan(rec.desired_position).any() and len(rec.steps) == cfg.n_steps + 1
    # every node acts on arrival: every step the NS took is whole in the recording
    assert rec.complete_rows().all(), result.logs['recorder'].read_text()
    end = [d for d in rec.diagnostics if d['values'].get('state') == 'finished']
    assert end and int(end[0]['values']['ticks']) >= cfg.n_steps
    assert 'deadline_misses' in end[0]['values']
    assert time.monotonic() - t0 < 60


def start_compensator(cfg, folder, domain_id, node='compensator'):
    """A compensator process of ``cfg``'s, named ``node``, in ``domain_id`` (its output piped)."""
    params = folder / f'{node}.yaml'
    write_parameter_file(params, node, node_parameters(cfg)['compensator'])
    return subprocess.Popen([str(executable('rths_compensator', 'compensator')), '--ros-args',
                             '-r', '__ns:=/rths', '-r', f'__node:={node}',
                             '--params-file', str(params)],
                            env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_a_second_graph_in_the_domain_is_refused(tmp_path, domain_id):
    """A compensator left over from another run would command the same actuator: the NS
    refuses to start or, discovered later, stops the run (exit code 4), naming the topic and
    the domain."""
    cfg = short_config(duration=10.0)  # long enough for DDS to discover the stray
    stray = start_compensator(cfg, tmp_path, domain_id, 'stray_compensator')
    try:
        time.sleep(3.0)  # up and discoverable
        result = run_graph(cfg, tmp_path / 'run', domain_id=domain_id, quiet=True)
    finally:
        stray.terminate()
        stray.communicate(timeout=10)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 4, log
    assert 'finished' not in log
    assert f'2 publishers on /rths/command (expected 1 each): another RTHS graph runs in ROS ' \
           f'domain {domain_id}' in log


@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_node_cleanly(tmp_path, domain_id, sig, mode):
    """A compensator stopped by SIGINT or SIGTERM at random moments exits 0 without a
    traceback, busy (real time: a 1 kHz timer) or idle (lock step, no NS: waiting for work,
    the case CI once saw hang under rclpy's own signal handling)."""
    for _ in range(3):
        proc = start_compensator(short_config(mode=mode), tmp_path, domain_id)
        first = proc.stdout.readline()  # the node is built and spinning
        time.sleep(random.uniform(0.0, 0.3))
        proc.send_signal(sig)
        out = first + proc.communicate(timeout=15)[0]
        assert proc.returncode == 0 and 'Traceback' not in out and 'Exception' not in out, out


def test_stop_wakes_a_spin_waiting_for_work(domain_id):
    """stop() from another thread (what a signal does) ends a spin that waits for work with
    nothing to come. A context shut down at the C level, as rclpy's signal thread does,
    would leave it waiting forever."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('idle', context=ctx)
    node.create_subscription(JointState, 'nothing_comes', lambda msg: None, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    ended = []

    def spin():
        try:
            spin_until_done(executor, Future())
        except ExternalShutdownException:  # run_node's clean stop
            ended.append('shut down')

    spinning = threading.Thread(target=spin, daemon=True)
    try:
        spinning.start()
        time.sleep(0.3)  # waiting in rcl_wait by now
        assert spinning.is_alive()
        stop(ctx)
        spinning.join(timeout=5)
        assert not spinning.is_alive(), 'the spin did not end after stop()'
        assert ended == ['shut down'] and STOP.is_set() and not ctx.ok()
    finally:
        STOP.clear()  # the flag is per process: later tests spin here too
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_node_is_built_is_a_clean_exit(sig):
    """The signal shuts the context down under the half-built node: the next rclpy call
    fails, and that is a stop, not an error (exit 0, no traceback)."""
    script = f'''
import os, sys
from rclpy.node import Node
from sensor_msgs.msg import JointState
from rths_msgs_py.node_support import run_node

def factory():
    node = Node('built_while_signalled')
    os.kill(os.getpid(), {int(sig)})
    node.create_publisher(JointState, 'after_the_signal', 10)
    node.create_publisher(JointState, 'and_another', 10)
    return node

sys.exit(run_node(factory))
'''
    proc = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and 'Traceback' not in proc.stderr + proc.stdout, \
        proc.stderr + proc.stdout


@pytest.mark.parametrize('whole_group', [True, False])
def test_ctrl_c_stops_the_run_and_keeps_the_recording(tmp_path, domain_id, whole_group):
    """Ctrl-C in the terminal (SIGINT to rths and every node) or SIGINT to rths alone: the
    nodes are stopped, the recording up to then is kept and reported, exit code 130, no
    traceback and no node left running."""
    run = tmp_path / 'run'
    proc = subprocess.Popen(['rths', 'run', 'two_story_el_centro', '--output', str(run),
                             '--domain-id', str(domain_id)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen = []
    for line in proc.stderr:  # the NS's progress is echoed: interrupt at 10 %
        seen.append(line)
        if '(10 %)' in line:
            break
    if whole_group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    err = ''.join(seen) + err
    assert proc.returncode == 130, err
    assert 'interrupted: the nodes are stopped and the recording is kept' in err
    assert 'Traceback' not in err
    with pytest.raises(RecordingError, match='the run was stopped before its end'):
        read_recording(run / 'recording')  # it lacks its end: scored only when asked
    rec = read_recording(run / 'recording', partial=True)
    assert rec.complete_rows().sum() >= 1024  # the run reached 2048 steps; the recorder lags
    assert (run / 'report' / 'metrics.json').exists()
    left = subprocess.run(['pgrep', '-f', str(run / 'params')], capture_output=True, text=True)
    assert left.stdout == '', left.stdout


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_composed_loop_records_the_same_run(tmp_path, domain_id, mode):
    """processes: composed runs the three loop nodes in one process under one executor (the
    same classes, topics and parameter files): lock step gives the offline run's numbers;
    real time completes every step, paced by the NS's deadlines."""
    cfg = short_config(mode=mode, processes='composed', duration=1.0)
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    log = result.logs['numerical_substructure'].read_text()
    assert set(result.exit_codes) == {'recorder', 'loop_container', 'actuator', 'compensator',
                                      'numerical_substructure'}
    assert result.exit_codes['numerical_substructure'] == 0, log
    rec = read_recording(result.recording)
    if mode == 'lockstep':
        assert_same_run(rec, run_offline(cfg, progress=False))
    else:
        assert rec.complete_rows().all() and len(rec.steps) == cfg.n_steps + 1
        end, = [d for d in rec.diagnostics if d['values'].get('state') == 'finished']
        assert int(end['values']['ticks']) == cfg.n_steps + 1
        assert 'p99_measurement_lag_steps' in end['values'] and 'scheduling' in end['values']
