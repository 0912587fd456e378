"""The hardware path (issue 11, part 6): the loop runs, in lock step and in real time,
against an actuator node written only from the README's contract
(docs/examples/hardware_bridge/bridge.py, plain rclpy, another process); a lab's three
classic mistakes each end the run with a message naming the cause."""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import short_config
from rths_bringup.graph import run_graph
from rths_msgs_py.bag import RecordingError, read_recording

BRIDGE = Path(__file__).resolve().parents[1] / 'docs' / 'examples' / 'hardware_bridge' / \
    'bridge.py'
ALPHA = 1.0 - np.exp(-(1 / 1024) / 0.002)


def run_with_bridge(tmp_path, domain_id, *flags, **overrides):
    bridge = subprocess.Popen([sys.executable, str(BRIDGE), *flags],
                              env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # the bridge is a first-order lag, not the rig the built-in compensator was
        # identified on (which an external rig refuses): the loop uncompensated
        cfg = short_config(actuator_node='external', **{'compensator__algorithm': 'none',
                                                          **overrides})
        result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    finally:
        if bridge.poll() is None:
            bridge.terminate()
        out = bridge.communicate(timeout=10)[0]
    return cfg, result, out


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_loop_runs_against_a_node_written_from_the_contract(tmp_path, domain_id, mode):
    cfg, result, out = run_with_bridge(tmp_path, domain_id, mode=mode, duration=0.5)
    log = result.logs['numerical_substructure'].read_text()
    assert result.exit_codes['numerical_substructure'] == 0, log + out
    assert 'actuator' not in result.exit_codes  # the lab's node, not started by rths
    rec = read_recording(result.recording)
    assert len(rec.steps) == cfg.n_steps + 1
    whole = rec.complete_rows()
    if mode == 'lockstep':
        assert whole.all()
    else:  # the run ends on the wall clock: the bridge stops with what it has not answered
        last = int(np.flatnonzero(whole)[-1])
        assert whole[:last + 1].all() and last > 0.8 * cfg.n_steps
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
