"""Yielding numerical stories (issue 24, parts 2 and 4): a story's restoring force Bouc-Wen or
bilinear, stepped explicitly by CR inside the NS's compiled step, against the closed forms
of the laws, the reference structure (RK4 on the same laws) and scipy's solve_ivp; structure
files that give them, integrators that cannot step them refused; the built-in yielding frame
over ROS, offline and in the batch alike."""
import re
from dataclasses import replace

import numpy as np
import pytest
from rths_msgs_py.hysteresis import BILINEAR, BOUC_WEN, Bilinear, BoucWen, bouc_wen_rate, \
    hysteretic_step
from rths_numerical.ground_motion import builtin_record
from rths_numerical.reference import assemble_reference, simulate_history, \
    simulate_hysteretic, simulate_reference
from rths_numerical.structure import GROUND, StructureFileError, YieldingStory, \
    load_structure, structure_from_file
from rths_numerical.substructure import GroundInput, NumericalSubstructure

DT = 1 / 1024


def el_centro(seconds: float, scale: float = 0.4, dt: float = DT) -> np.ndarray:
    n = int(round(seconds / dt))
    return builtin_record('el_centro').scaled(scale).sample(dt, n)


def ns_alone(structure, ag: np.ndarray, dt: float = DT) -> np.ndarray:
    """The NS stepped with no physical part (a zero measured force): its displacement."""
    ns = NumericalSubstructure(structure, 'cr', dt, GroundInput.from_acceleration(ag, dt))
    ns.start()
    while not ns.finished:
        ns.prepare_next()
        ns.advance(np.zeros(len(structure.interface_dofs)))
    return ns.displacement


def test_a_bilinear_step_is_exact_and_its_loop_is_the_closed_form():
    """Over a slow cycle of +-X in increments the bilinear law's hysteretic force loops with
    the area 4 (1 - alpha) k x_y (X - x_y) (kinematic hardening), to rounding."""
    k, x_y, alpha, amplitude = 2.0e6, 2e-3, 0.05, 5e-3
    law = Bilinear(k, x_y, alpha)
    p = law.parameters()
    drift = amplitude * np.sin(np.linspace(0.0, 4 * np.pi, 8001))
    zeta = [0.0]
    for a, b in zip(drift[:-1], drift[1:]):
        zeta.append(hysteretic_step(BILINEAR, zeta[-1], b - a, p))
    zeta = np.array(zeta)
    assert np.abs(zeta).max() == 1.0
    second = slice(4000, 8001)
    area = np.trapezoid(law.hysteretic_force * zeta[second], drift[second])
    assert area == pytest.approx(4 * (1 - alpha) * k * x_y * (amplitude - x_y), rel=1e-4)
    # elastic within the yield drift: a step up and back returns exactly
    assert hysteretic_step(BILINEAR, hysteretic_step(BILINEAR, 0.2, 1e-4, p), -1e-4, p) == \
        pytest.approx(0.2, abs=1e-15)


def test_a_bouc_wen_step_follows_solve_ivp_in_the_drift():
    """The Bouc-Wen law is rate independent: a step over a drift increment is its ODE in
    the drift, d zeta / d x = (A - (beta sgn(dx zeta) + gamma) |zeta|^n) / x_y, in RK4
    steps of at most 5 % of x_y: to 1e-8 for one step's increment and for a tenth of x_y
    (0.4 m/s at 1024 Hz, the largest under El Centro x1.0 on the yielding frame), to 1e-6
    for half x_y."""
    from scipy.integrate import solve_ivp
    law = BoucWen(2.0e6, 2e-3, 0.05)
    p = law.parameters()
    for zeta0, increment, tolerance in ((0.0, 2e-4, 1e-8), (0.7, 2e-4, 1e-8),
                                        (0.9, -2e-4, 1e-8), (-0.05, 1e-4, 1e-8),
                                        (0.99, 1e-4, 1e-8), (0.0, 9e-5, 1e-8),
                                        (0.7, 9e-5, 1e-8), (0.3, -1e-3, 1e-6)):
        sol = solve_ivp(lambda s, z: [bouc_wen_rate(z[0], increment, *p)], (0.0, 1.0),
                        [zeta0], rtol=1e-12, atol=1e-14)
        assert hysteretic_step(BOUC_WEN, zeta0, increment, p) == \
            pytest.approx(sol.y[0, -1], abs=tolerance)


def test_the_reference_of_a_yielding_frame_follows_solve_ivp():
    """The yielding frame's reference (RK4, 8 steps a sample) over 10 s of El Centro
    against solve_ivp (DOP853, rtol 1e-10) of the same ODE: within 1e-6 of the peak."""
    from scipy.integrate import solve_ivp
    ns = load_structure('yielding_frame')
    ref = assemble_reference(ns, [])
    ag = el_centro(10.0)
    x, _ = simulate_reference(ref, ag, DT)
    n = ref.M.shape[0]
    minv = np.linalg.inv(ref.M)
    laws = [(np.array(d), law) for d, law in ref.hysteretic]
    t = np.arange(len(ag)) * DT

    def rate(time, z):
        a_g = np.interp(time, t, ag)
        zeta = z[2 * n:]
        force = ref.K @ z[:n] + ref.C @ z[n:2 * n] + sum(
            d * law.hysteretic_force * zeta[i] for i, (d, law) in enumerate(laws))
        dzeta = [bouc_wen_rate(zeta[i], d @ z[n:2 * n], *law.parameters())
                 for i, (d, law) in enumerate(laws)]
        return np.concatenate([z[n:2 * n], -minv @ force - ref.iota * a_g, dzeta])

    z = np.zeros(2 * n + len(laws))
    onset = int(np.flatnonzero(ag)[0]) - 1  # at rest until the record starts
    exact = [z[:n]] * (onset + 1)
    for k in range(onset, len(ag) - 1):  # sample by sample: a_g has a kink at each
        z = solve_ivp(rate, (t[k], t[k + 1]), z, method='DOP853', rtol=1e-10,
                      atol=1e-14).y[:, -1]
        exact.append(z[:n])
    exact = np.array(exact)
    peak = np.abs(exact).max(axis=0)
    assert (np.abs(x - exact).max(axis=0) < 1e-6 * peak).all()
    assert np.abs(exact[:, 0]).max() > ns.yielding[0].law.yield_displacement  # it yields


def test_the_ns_steps_its_yielding_stories_as_the_reference_does():
    """CR with the stories' forces explicit: the NS alone follows its reference (the same
    structure, RK4 on the laws) within 0.2 % of the peak at 1024 Hz, its error second order
    (a quarter at half the step); the frame yields: it differs from its linear twin."""
    ns = load_structure('yielding_frame')
    errors = []
    for dt in (DT, DT / 2):
        ag = el_centro(12.0, dt=dt)
        x = ns_alone(ns, ag, dt)
        x_ref, _ = simulate_reference(assemble_reference(ns, []), ag, dt)
        errors.append(np.abs(x - x_ref).max() / np.abs(x_ref).max())
    assert errors[0] < 2e-3
    assert errors[1] < 0.35 * errors[0], errors
    linear = ns_alone(replace(ns, yielding=()), el_centro(12.0))
    assert np.abs(linear - ns_alone(ns, el_centro(12.0))).max() > 0.1 * np.abs(linear).max()


def test_a_bilinear_frame_converges_and_its_stories_hold_their_yield_force():
    """A bilinear story's reference (its force held at the yield surface) converges:
    halving the step changes the floors by less than 0.1 % of their peak; the NS follows
    it within 0.5 %."""
    base = load_structure('yielding_frame')
    stories = tuple(YieldingStory(s.name, s.upper, s.lower,
                                  Bilinear(s.law.stiffness, s.law.yield_displacement, 0.05))
                    for s in base.yielding)
    ns = replace(base, yielding=stories)
    ref = assemble_reference(ns, [])
    ag = el_centro(12.0)
    x, _ = simulate_reference(ref, ag, DT)
    fine, _ = simulate_hysteretic([ref], ag, DT, substeps=32)
    peak = np.abs(x).max(axis=0)
    assert (np.abs(x - fine[0]).max(axis=0) < 1e-3 * peak).all()
    assert np.abs(ns_alone(ns, ag) - x).max() < 5e-3 * peak.max()
    assert peak[0] > stories[0].law.yield_displacement


YIELDING_FILE = """
M: [1000.0, 1000.0, 1000.0]
K: [[4.6e6, -2.6e6, 0.0], [-2.6e6, 4.6e6, -2.0e6], [0.0, -2.0e6, 2.0e6]]
damping_ratios: [0.02, 0.02, 0.02]
dof_names: [floor_1, floor_2, floor_3]
interface_dofs: [floor_1]
yielding_stories:
  - {between: [floor_1, ground], law: bouc_wen, stiffness: 2.0e6, yield_drift: 2.0e-3,
     post_yield_ratio: 0.05}
  - {between: [floor_2, floor_1], law: bouc_wen, stiffness: 2.6e6, yield_drift: 2.0e-3,
     post_yield_ratio: 0.05}
  - {name: roof, between: [2, 1], law: bilinear, stiffness: 2.0e6, yield_drift: 2.0e-3,
     post_yield_ratio: 0.05}
"""


def test_a_structure_file_gives_yielding_stories(tmp_path):
    path = tmp_path / 'frame.yaml'
    path.write_text(YIELDING_FILE)
    ns = structure_from_file(path)
    builtin = load_structure('yielding_frame')
    assert np.allclose(ns.K, builtin.K) and np.allclose(ns.C, builtin.C)
    assert [(s.name, s.upper, s.lower) for s in ns.yielding] == \
        [('story_1', 0, GROUND), ('story_2', 1, 0), ('roof', 2, 1)]
    assert ns.yielding[:2] == builtin.yielding[:2]
    assert isinstance(ns.yielding[2].law, Bilinear)


@pytest.mark.parametrize('change, named', [
    (('law: bilinear, stiffness: 2.0e6', 'law: plastic, stiffness: 2.0e6'),
     "yielding_stories[2]: law must be one of ['bilinear', 'bouc_wen'], got 'plastic'"),
    (('[floor_2, floor_1]', '[floor_2, basement]'),
     "yielding_stories[1]: between: 'basement' is neither a DOF name"),
    (('[floor_1, ground]', '[ground, floor_1]'),
     'yielding_stories[0]: between must name the upper DOF first'),
    (('stiffness: 2.6e6', 'stiffness: 2.6e7'),
     'K does not hold the initial stiffness of its yielding stories'),
    (('law: bilinear, stiffness', 'law: bilinear, exponent: 4, stiffness'),
     'yielding_stories[2]: exponent belong to bouc_wen, not bilinear'),
    (('yield_drift: 2.0e-3,\n     post_yield_ratio: 0.05}\n  - {between: [floor_2',
      'yield_drift: -2.0e-3,\n     post_yield_ratio: 0.05}\n  - {between: [floor_2'),
     'yielding_stories[0]: bouc_wen: yield_drift = -0.002 is out of range'),
    (('stiffness: 2.6e6, yield_drift: 2.0e-3,', 'stiffness: 2.6e6,'),
     'yielding_stories[1]: yield_drift missing (yield_drift: yield drift x_y, m)'),
])
def test_a_bad_yielding_story_is_refused_with_its_key(tmp_path, change, named):
    path = tmp_path / 'frame.yaml'
    assert change[0] in YIELDING_FILE
    path.write_text(YIELDING_FILE.replace(change[0], change[1], 1))
    with pytest.raises(StructureFileError, match=re.escape(named)):
        structure_from_file(path)


def test_an_integrator_that_would_iterate_is_refused_when_the_configuration_is_read():
    from conftest import yaml_values
    from rths_bringup.config import ConfigError, validate
    values = yaml_values('yielding_frame_el_centro')
    values['numerical'] = {**values['numerical'], 'integrator': 'newmark'}
    with pytest.raises(ConfigError, match=re.escape(
            "numerical.integrator: newmark cannot step yielding_frame's yielding stories "
            '(story_1, story_2, story_3)')):
        validate(values, 'yielding_frame_el_centro')
    with pytest.raises(ValueError, match='would need iterations'):
        NumericalSubstructure(load_structure('yielding_frame'), 'newmark', DT,
                              GroundInput.from_acceleration(np.zeros(4), DT))


def short_yielding_frame(seconds: float = 8.0):
    from rths_bringup.config import load_config, validate
    return validate({**load_config('yielding_frame_el_centro').values, 'duration': seconds},
                    'short yielding frame')


def test_the_built_in_yielding_frame_over_dds_equals_offline(tmp_path, domain_id):
    """yielding_frame_el_centro's first 8 s over ROS equal its offline run to 1e-9; the
    frame's first story and the brace yield, and the hybrid floors follow the reference's
    within a few percent."""
    from rths_bringup.evaluation import reference_response
    from rths_bringup.graph import run_graph
    from rths_bringup.offline import run_offline
    from rths_msgs_py.bag import read_recording
    from test_graph import assert_same_run

    cfg = short_yielding_frame()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    offline = run_offline(cfg, progress=False)
    assert_same_run(read_recording(result.recording), offline)
    ref = reference_response(cfg)
    story_1 = load_structure('yielding_frame').yielding[0].law
    assert ref.interface_peak[0] > story_1.yield_displacement
    floors = offline.structure_position
    error = np.abs(floors - ref.displacement[:, :3]).max(axis=0) / np.abs(floors).max(axis=0)
    assert (error < 0.05).all(), error


def test_batch_rows_with_a_yielding_frame_equal_single_runs():
    """The compiled batch steps the yielding stories row by row as a single run does."""
    from test_nonlinear_specimens import assert_feedforward_rows_are_single_runs
    assert_feedforward_rows_are_single_runs(short_yielding_frame(7.0),
                                            'feedforward_yielding_brace_identified.yaml')


def test_the_reference_gives_the_brace_the_force_the_test_measures(tmp_path):
    """The reference's brace force at its interface (its law, its mass and damping, as the
    load cell reads them) follows the plant's true force in a tracking test within 2 % of
    the peak (RMS; the largest differences, 5 %, are where the hybrid run's own motion
    error meets the brace's elastic unloading), and the report draws its loop with the
    work it took: 11.8 J against the test's true 12.5 J over these 8 s (within 10 %: the
    hybrid test, 3 % off in its motion, gave the brace 5 % more work than the structure
    would have)."""
    from rths_bringup.evaluation import reference_response
    from rths_bringup.offline import run_offline
    from rths_bringup.report import write_report
    cfg = short_yielding_frame()
    rec = run_offline(cfg, progress=False)
    ref = reference_response(cfg)
    force = ref.interface_force[rec.steps, 0]
    true = rec.true_force[:, 0]
    assert np.std(force - true) < 0.02 * np.abs(true).max()
    assert np.std(ref.interface_displacement[rec.steps, 0] - rec.true_position[:, 0]) \
        < 0.02 * np.abs(rec.true_position).max()
    work = write_report(rec, tmp_path, 'yielding', None, ref)['specimen']['actuator_1']
    assert work['work_reference_J'] == pytest.approx(work['work_true_J'], rel=0.1)
    assert work['work_true_J'] > 1.0  # J: the brace yielded


def test_the_story_loops_are_the_forces_the_laws_gave_and_the_report_draws_them(tmp_path):
    """story_response over the reference's own floors gives each story the shear its law
    gave in the reference's integration (alpha k drift + (1 - alpha) k x_y zeta, zeta
    stepped over each sample's drift increment against the reference's RK4 within each
    sample): within 0.1 % of the peak; the report draws each story's loop, hybrid and
    reference, with the energy each dissipated within 5 % of the other's (first story:
    it yields in both, past its 2 mm yield drift)."""
    from rths_bringup.evaluation import reference_response
    from rths_bringup.offline import run_offline
    from rths_bringup.report import write_report
    from rths_numerical.structure import story_response
    ns = load_structure('yielding_frame')
    ref = assemble_reference(ns, [])
    ag = el_centro(12.0)
    history = simulate_history([ref], ag, DT)
    drift, shear = story_response(ns, history.displacement[0])
    for j, story in enumerate(ns.yielding):
        law = story.law
        expected = law.post_yield_ratio * law.stiffness * drift[:, j] + \
            history.law_forces[0][:, j]
        assert np.abs(shear[:, j] - expected).max() < 1e-3 * np.abs(expected).max(), story
    assert np.abs(drift[:, 0]).max() > ns.yielding[0].law.yield_displacement

    cfg = short_yielding_frame()
    rec = run_offline(cfg, progress=False)
    stories = write_report(rec, tmp_path, 'yielding', None, reference_response(cfg),
                           structure=ns)['stories']
    assert (tmp_path / 'story_loops.png').stat().st_size > 20_000
    assert list(stories) == [s.name for s in ns.yielding]
    first = stories[ns.yielding[0].name]
    assert first['peak_drift_hybrid_m'] > first['yield_drift_m']
    assert first['work_hybrid_J'] == pytest.approx(first['work_reference_J'], rel=0.05)
    assert first['work_hybrid_J'] > 1.0
