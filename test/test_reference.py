"""The reference structure, the benchmark's J1-J9, and `rths evaluate`."""
import json
import subprocess

import numpy as np
import pytest
from conftest import short_config
from rths_bringup.evaluation import reference_response, run_criteria
from rths_bringup.metrics import benchmark_criteria, show_delay, tracking_delay
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import write_recording
from rths_numerical.reference import PhysicalPart, assemble_reference, simulate_reference
from rths_numerical.structure import (BENCHMARK_SPECIMEN, TWO_STORY_LOWER, benchmark_reference,
                                      benchmark_three_story, two_story_frame)
from rths_numerical.substructure import GroundInput, NumericalSubstructure

DT = 1.0 / 4096


def specimen_part(props, dof=0):
    m, k, z = props['mass'], props['stiffness'], props['damping_ratio']
    one = np.ones((1, 1))
    return PhysicalPart(m * one, 2 * z * np.sqrt(k * m) * one, k * one, dof)


@pytest.mark.parametrize('case', [1, 2, 3, 4])
def test_benchmark_ns_plus_specimen_is_the_benchmark_reference(case):
    ref = assemble_reference(benchmark_three_story(case), [specimen_part(BENCHMARK_SPECIMEN)])
    given = benchmark_reference(case)
    for key in ('M', 'C', 'K'):
        np.testing.assert_allclose(getattr(ref, key), given[key], rtol=1e-12, atol=1e-9)
    assert ref.dof_names == ('floor_1', 'floor_2', 'floor_3')


def test_two_story_reference_stacks_the_upper_story_on_floor_1():
    m2, k2, c2 = 150.0, 9.47e4, 20.0
    story = np.array([[1.0, -1.0], [-1.0, 1.0]])
    part = PhysicalPart(np.diag([0.0, m2]), c2 * story, k2 * story, 0, ('floor_2',))
    ref = assemble_reference(two_story_frame(), [part])
    k1 = TWO_STORY_LOWER['stiffness']
    np.testing.assert_allclose(ref.M, np.diag([TWO_STORY_LOWER['mass'], m2]))
    np.testing.assert_allclose(ref.K, [[k1 + k2, -k2], [-k2, k2]])
    assert ref.dof_names == ('floor_1', 'floor_2')


def sdof(m=10.0, k=4.0e4, c=0.0):
    from rths_numerical.structure import Substructure
    one = np.ones((1, 1))
    return assemble_reference(Substructure('sdof', m * one, c * one, k * one, np.ones(1),
                                           m * one, (0,)), [])


def test_reference_is_exact_for_a_constant_ground_acceleration():
    ref, a0 = sdof(), 2.0
    w = np.sqrt(4.0e4 / 10.0)
    t = np.arange(4000) * DT
    x, v = simulate_reference(ref, np.full(t.size, a0), DT)
    np.testing.assert_allclose(x[:, 0], -a0 / w ** 2 * (1 - np.cos(w * t)), rtol=1e-9,
                               atol=1e-15)
    np.testing.assert_allclose(v[:, 0], -a0 / w * np.sin(w * t), rtol=1e-9, atol=1e-13)


def test_reference_steady_state_amplitude_of_a_damped_oscillator():
    m, k, zeta = 10.0, 4.0e4, 0.05
    ref = sdof(m, k, 2 * zeta * np.sqrt(k * m))
    w, wg = np.sqrt(k / m), 0.8 * np.sqrt(k / m)
    t = np.arange(int(6.0 / DT)) * DT
    x, _ = simulate_reference(ref, np.sin(wg * t), DT)
    expected = 1 / abs(w ** 2 - wg ** 2 + 2j * zeta * w * wg)
    assert abs(np.max(np.abs(x[-2000:, 0])) - expected) < 1e-4 * expected


def test_rths_with_a_perfect_actuator_reproduces_the_reference():
    """The specimen's exact force of the NS motion fed back at once: only CR's error is left."""
    rng = np.random.default_rng(0)
    n = int(8.0 / DT)
    ag = np.convolve(rng.standard_normal(n), np.hanning(200), 'same')
    ag *= 2.0 / np.std(ag)
    ns = NumericalSubstructure(benchmark_three_story(1), 'cr', DT,
                               GroundInput.from_acceleration(ag, DT))
    m, k, z = (BENCHMARK_SPECIMEN[key] for key in ('mass', 'stiffness', 'damping_ratio'))
    c = 2 * z * np.sqrt(k * m)
    motion = ns.start()
    for _ in range(n - 1):
        force = k * motion.position + c * motion.velocity + m * motion.acceleration
        motion = ns.advance(force)
    hybrid = ns.displacement
    ref = assemble_reference(benchmark_three_story(1), [specimen_part(BENCHMARK_SPECIMEN)])
    x, _ = simulate_reference(ref, ag, DT)
    j = benchmark_criteria(hybrid[:, 0], hybrid[:, 0], DT,
                           {f'floor_{i + 1}': hybrid[:, i] for i in range(3)},
                           {f'floor_{i + 1}': x[:, i] for i in range(3)})
    assert j['J2'] == 0.0
    for key in ('J4', 'J5', 'J6', 'J7', 'J8', 'J9'):
        assert j[key] < 0.5, (key, j[key])
    # and a wrong specimen in the loop is caught
    wrong = benchmark_criteria(hybrid[:, 0], hybrid[:, 0], DT, {'floor_1': 0.9 * hybrid[:, 0]},
                               {'floor_1': x[:, 0]})
    assert wrong['J4'] > 5


def test_criteria_definitions_on_known_signals():
    t = np.arange(8192) * DT
    xd = 1e-3 * np.sin(2 * np.pi * 2 * t) + 5e-4 * np.sin(2 * np.pi * 5.3 * t)
    lag = 7
    delayed = np.concatenate([np.zeros(lag), xd[:-lag]])
    assert benchmark_criteria(xd, delayed, DT)['J1'] == pytest.approx(lag * DT)
    j = benchmark_criteria(xd, 1.1 * xd, DT, {'floor_1': 0.95 * xd, 'floor_2': xd},
                           {'floor_1': xd, 'floor_3': xd})
    assert j['J2'] == pytest.approx(10.0) and j['J3'] == pytest.approx(10.0)
    assert j['J4'] == pytest.approx(5.0) and j['J5'] == pytest.approx(5.0)
    assert all(j[k] is None for k in ('J6', 'J7', 'J8', 'J9'))  # floor 2 or 3 not in both


def test_the_tracking_delay_resolves_a_fraction_of_a_step_and_zero():
    """J1 (the benchmark's) never goes below one step; the reported delay is the
    correlation peak to a fraction of a step: 0 for perfect tracking, negative for a lead."""
    t = np.arange(8192) * DT
    motion = lambda t: 1e-3 * np.sin(2 * np.pi * 2 * t) + 5e-4 * np.sin(2 * np.pi * 5.3 * t)  # noqa: E731
    xd = motion(t)
    assert benchmark_criteria(xd, xd, DT)['J1'] == pytest.approx(DT)
    assert abs(tracking_delay(xd, xd, DT)) < 1e-3 * DT
    assert tracking_delay(xd, motion(t - 2.4 * DT), DT) == pytest.approx(2.4 * DT, abs=0.05 * DT)
    assert tracking_delay(xd, motion(t + 0.6 * DT), DT) == pytest.approx(-0.6 * DT, abs=0.05 * DT)
    assert tracking_delay(xd, np.zeros_like(xd), DT) is None
    # and said as people say it: a lead is x_m ahead, not "behind by -0.6"
    assert show_delay(tracking_delay(xd, motion(t + 0.6 * DT), DT)).startswith(
        'x_m ahead of x_d by 0.1')
    assert show_delay(2.4 * DT) == f'x_m behind x_d by {2.4e3 * DT:.3f} ms'
    assert show_delay(None) == 'x_m against x_d: delay n/a'


def test_evaluate_a_recording_from_its_own_configuration(tmp_path):
    cfg = short_config('benchmark_el_centro', duration=7.0)  # the record starts after 5 s
    rec = run_offline(cfg, progress=False)
    bag = write_recording(rec, tmp_path / 'recording')
    out = tmp_path / 'report'
    proc = subprocess.run(['rths', 'evaluate', str(bag), '--output', str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / 'metrics.json').read_text())
    expected = run_criteria(rec, reference_response(cfg))['actuator_1']
    for key, value in metrics['criteria']['actuator_1'].items():
        assert value == pytest.approx(expected[key], rel=1e-9, abs=1e-12), key
    assert metrics['criteria']['actuator_1']['J7'] is not None  # three floors in the NS
    assert (out / 'floors.png').stat().st_size > 10_000
    assert 'J4' in proc.stderr


def test_evaluate_against_another_configuration_is_refused(tmp_path):
    """A recording longer than the configuration given for it (or at another dt) is named,
    not compared with a reference that ends too soon."""
    bag = write_recording(run_offline(short_config(duration=0.3), progress=False),
                          tmp_path / 'recording')
    other = tmp_path / 'other.yaml'
    other.write_text('duration: 0.2\n')
    proc = subprocess.run(['rths', 'evaluate', str(bag), '--config', str(other)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert f'{other}: 205 steps of 0.000976562 s, but the recording has 307 steps' in \
        proc.stderr, proc.stderr


def test_evaluate_without_a_configuration_reports_tracking_only(tmp_path):
    rec = run_offline(short_config(duration=0.3), progress=False)
    rec.metadata = {}
    bag = write_recording(rec, tmp_path / 'recording')
    proc = subprocess.run(['rths', 'evaluate', str(bag), '--output', str(tmp_path / 'r')],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert 'does not carry its run configuration' in proc.stderr
    criteria = json.loads((tmp_path / 'r' / 'metrics.json').read_text())['criteria']
    assert criteria['actuator_1']['J2'] is not None and criteria['actuator_1']['J4'] is None
