"""The hardware path (issues 11 and 23): the loop runs, in lock step and in real time,
against a lab's actuator driver in another process, on the driver kit
(docs/examples/hardware_bridge/bridge.py, rths_msgs_py.driver) and written only from the
README's contract (plain_rclpy_bridge.py, plain rclpy); a lab's classic mistakes each end
the run with a message naming the cause."""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import short_config
from rths_bringup.graph import run_graph, write_run_parameters
from rths_msgs_py.bag import RecordingError, read_recording

EXAMPLES = Path(__file__).resolve().parents[1] / 'docs' / 'examples' / 'hardware_bridge'
KIT_BRIDGE, PLAIN_BRIDGE = EXAMPLES / 'bridge.py', EXAMPLES / 'plain_rclpy_bridge.py'
ALPHA = 1.0 - np.exp(-(1 / 1024) / 0.002)


def run_with_bridge(tmp_path, domain_id, *flags, bridge=PLAIN_BRIDGE, **overrides):
    """A run of the two-story frame with ``bridge`` as its actuator (the kit's started as
    ros2_run.txt says, on the run's actuator.yaml, ``flags`` its -p overrides)."""
    # the bridge is a first-order lag, not the rig the built-in compensator was identified
    # on (which an external rig refuses): the loop uncompensated
    cfg = short_config(actuator_node='external', **{'compensator__algorithm': 'none',
                                                      **overrides})
    if bridge == KIT_BRIDGE:
        params = write_run_parameters(cfg, tmp_path)['actuator']
        flags = ('--ros-args', '-r', '__ns:=/rths', '--params-file', str(params),
                 *(a for flag in flags for a in ('-p', flag)))
    bridge = subprocess.Popen([sys.executable, str(bridge), *flags],
                              env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    finally:
        if bridge.poll() is None:
            bridge.terminate()
        out = bridge.communicate(timeout=10)[0]
    return cfg, result, out


@pytest.mark.parametrize('bridge, mode, processes', [
    (KIT_BRIDGE, 'lockstep', 'separate'), (KIT_BRIDGE, 'realtime', 'separate'),
    (PLAIN_BRIDGE, 'lockstep', 'separate'), (KIT_BRIDGE, 'lockstep', 'composed'),
    (KIT_BRIDGE, 'realtime', 'composed')],
    ids=['kit-lockstep', 'kit-realtime', 'plain-lockstep', 'kit-lockstep-composed',
         'kit-realtime-composed'])
def test_the_loop_runs_against_a_lab_driver(tmp_path, domain_id, bridge, mode, processes):
    """The lab's driver in the simulated actuator's place, with the compensator and the NS
    in processes of their own or composed in one (the desired motion in process, the
    command and the measurement over DDS)."""
    cfg, result, out = run_with_bridge(tmp_path, domain_id, bridge=bridge, mode=mode,
                                       duration=0.5, processes=processes)
    if processes == 'composed':
        assert set(result.exit_codes) == {'recorder', 'loop_container', 'compensator',
                                          'numerical_substructure'}
        assert (tmp_path / 'ros2_run.txt').read_text().count('loop_container') == 1
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 0, log + out
    if bridge == KIT_BRIDGE:  # it ended with the run, by itself, holding the actuator
        assert 'run finished: holding the actuator at' in out, out
        assert out.rstrip().endswith('[rths] exiting with code 0'), out  # before teardown
    assert 'actuator' not in result.exit_codes  # the lab's node, not started by rths
    rec = read_recording(result.recording)
    assert len(rec.steps) == cfg.n_steps + 1
    whole = rec.complete_rows()
    if mode == 'lockstep':
        assert whole.all()
    else:  # the run ends on the wall clock: the bridge stops with what it has not answered
        last = int(np.flatnonzero(whole)[-1])
        assert whole[:last + 1].all() and last > 0.8 * cfg.n_steps
    # the recorder's receive times: each answer after what it answers (issue 23, part 2)
    hops = [rec.received[b] - rec.received[a] for a, b in (('desired', 'command'),
                                                         ('command', 'measurement'))]
    assert all(np.nanmedian(hop) > 0 for hop in hops), hops
    u, x = rec.command[whole, 0], rec.measured_position[whole, 0]
    # the bridge's own first-order lag, step by step: it answered each command it got
    np.testing.assert_allclose(x[1:], x[:-1] + ALPHA * (u[1:] - x[:-1]), rtol=1e-9,
                               atol=1e-15)
    assert np.abs(x).max() > 1e-6  # it moved (El Centro is quiet in its first 0.5 s)


def test_a_volatile_publisher_is_named_at_once(tmp_path, domain_id):
    """A publisher no loop reader can match is the cause, said first, a second after it is
    discovered, not at the 30 s start-up timeout (issue 23, part 4)."""
    _, result, _ = run_with_bridge(tmp_path, domain_id, '--volatile', duration=0.5)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 3, log
    assert 'refusing to start: the publisher of /rths/measurement in node /rths/actuator ' \
        'offers durability volatile' in log, log
    # within 5 s of the NS's first line, by its own log's clock
    stamps = [float(m.group(1)) for m in re.finditer(r'^\[\w+\] \[(\d+\.\d+)\]', log, re.M)]
    refused = next(float(m.group(1)) for m in re.finditer(
        r'^\[ERROR\] \[(\d+\.\d+)\].*refusing to start', log, re.M))
    assert refused - min(stamps) < 5.0, log


def test_stamps_from_the_hardware_clock_end_the_run_in_a_second(tmp_path, domain_id):
    """A driver stamping with its own clock: the run ends a second after its first answer,
    not at the 30 s start-up timeout, with the cause (exit code 5), and what it recorded is
    refused naming the stamps, --partial too, without a traceback (issue 23, part 3)."""
    t0 = time.monotonic()
    _, result, _ = run_with_bridge(tmp_path, domain_id, '--own-clock', duration=0.5)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 5, log
    assert 'refusing the measurements: for 1 s none answered a step the NS published' in log
    assert 'answers no step the NS published' in log and "not the hardware's clock" in log, log
    assert time.monotonic() - t0 < 20
    for partial in (False, True):
        with pytest.raises(RecordingError, match='stamped outside the run'):
            read_recording(result.recording, partial=partial)


def test_a_wrong_joint_name_ends_the_run_with_its_message(tmp_path, domain_id):
    _, result, _ = run_with_bridge(tmp_path, domain_id, '--name', 'ram_1', duration=0.5)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 5, log
    assert "refusing a measurement: measurement: actuator names ['ram_1'] do not match the " \
           "configured ['actuator_1']" in log, log
    # the end-of-run message reached the recorder, which closed its bag at once
    assert result.exit_codes['recorder'] == 0 and result.wall_time < 30
    assert 'closed' in result.logs['recorder'].read_text()


def test_commands_beyond_the_limits_never_reach_a_lab_actuator(tmp_path, domain_id):
    """The limits do not depend on the simulator: the compensator's safety stage clips every
    command before it leaves, counts it and the report says so (issue 11, part 7)."""
    from rths_bringup.health import run_warnings
    _, result, _ = run_with_bridge(tmp_path, domain_id, duration=0.5, limits__stroke=2e-6)
    assert result.exit_codes['numerical_substructure'] == 0
    rec = read_recording(result.recording)
    assert np.abs(rec.command).max() <= 2e-6 < np.abs(rec.desired_position).max()
    stroke, = [w for w in run_warnings(rec) if 'stroke limit clipped' in w]
    assert stroke.startswith('actuator_1: the stroke limit clipped the command on ')


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_a_diverging_live_test_is_stopped(tmp_path, domain_id, mode):
    """A load cell wired the wrong way round (the kit bridge's force_sign -1, on a spring
    stiffer than the frame's story): the hybrid loop diverges, and the NS stops it with the
    batch's rule within a step of crossing the bound, exit code 6, the reason in the report
    (issue 23, part 6)."""
    from rths_bringup.health import run_warnings
    from rths_numerical.divergence import EXIT_DIVERGED
    cfg, result, out = run_with_bridge(tmp_path, domain_id, 'force_sign:=-1.0',
                                       'stiffness:=1e6', bridge=KIT_BRIDGE, mode=mode,
                                       duration=3.0)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == EXIT_DIVERGED, log + out
    assert 'run failed: holding the actuator' in out, out  # the driver heard the end
    rec = read_recording(result.recording)  # complete up to the stop
    stopped, = [w for w in run_warnings(rec) if w.startswith('the run was stopped: ')]
    assert re.match(r'the run was stopped: diverged at step \d+ \(\d\.\d{3} s\): actuator_1: '
                    r'tracking error [\d.]+ mm, beyond the bound [\d.]+ mm', stopped), stopped
    last = int(re.search(r'diverged at step (\d+)', stopped).group(1))
    assert 0 < last < cfg.n_steps // 2 and rec.steps[-1] >= last
    bound = float(re.search(r'beyond the bound ([\d.]+) mm', stopped).group(1)) * 1e-3
    error = np.abs(rec.measured_position - rec.desired_position)[:last + 1, 0]
    assert error[last] > bound >= np.nanmax(error[:last]) - 1e-5  # the first beyond it


def test_a_controller_clock_from_zero_is_refused_however_near_the_steps(tmp_path, domain_id):
    """A controller's clock started with the test stamps its answers among the run's own
    steps, never exactly on one: each is refused (not taken as the step it rounds to), and
    the run ends a second later with the cause (issue 23, part 3)."""
    _, result, _ = run_with_bridge(tmp_path, domain_id, '--clock-from-zero', duration=0.5)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 5, log
    assert re.search(r"a measurement whose measurement: stamp \d+\.\d{9} s is no step's: "
                     r"-?\d+ ns from step \d+'s answers no step the NS published", log), log
    assert 'refusing the measurements: for 1 s none answered a step the NS published' in log
    # what it recorded is refused naming those stamps, not read as the steps they round to
    with pytest.raises(RecordingError, match=r'measurement: \d+ of \d+ messages stamped between '
                                             r'the steps, the first at \d+\.\d{9} s'):
        read_recording(result.recording)


def test_a_driver_never_started_is_named_first_when_the_start_up_times_out(tmp_path,
                                                                          domain_id):
    """The start-up's timeout names the node it never saw, the cause, before the counts
    (issue 23, part 4)."""
    cfg = short_config(actuator_node='external', compensator__algorithm='none',
                       watchdog__startup_timeout=4.0)
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 3, log
    # (a compensator still starting on a loaded machine is not seen either, and said so)
    assert re.search(r'startup timed out after 4 s in ROS domain \d+: not seen: (the '
                     r'compensator \(no publisher of /rths/command\); )?the actuator \(no '
                     r'publisher of /rths/measurement: the simulated one, or the lab\'s '
                     r'driver, started in this ROS domain\?\); missing: ', log), log
