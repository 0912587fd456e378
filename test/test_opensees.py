"""Numerical substructures in OpenSees (issue 26): the model file, its refusals, the engine
against the built-in one on the same structure, and ROS against offline."""
from pathlib import Path

import numpy as np
import pytest
from conftest import short_config
from rths_bringup.config import ConfigError, load_config, validate
from rths_bringup.graph import run_graph
from rths_bringup.offline import run_offline
from rths_msgs_py.bag import read_recording
from rths_numerical.factory import DEFAULTS as NS_DEFAULTS, ground_acceleration
from rths_numerical.opensees import OpenSeesModelError, OpenSeesSubstructure, build_model, \
    linear_structure, openseespy
from rths_numerical.opensees_integrators import ExplicitIntegrator, integrator_from
from rths_numerical.structure import two_story_frame
from rths_numerical.substructure import GroundInput, NumericalSubstructure

EXAMPLE = Path(__file__).resolve().parents[1] / 'docs' / 'examples' / 'opensees_two_story'
MODEL = EXAMPLE / 'model.py'
FRAME = EXAMPLE.parent / 'opensees_frame'
DT = 1 / 1024

def one_dof_header(mass: float = 600.0) -> str:
    """A model file's first lines: node 2 of ``mass`` (kg) above the fixed node 1."""
    return ("import openseespy.opensees as ops\n"
            "ops.model('basic', '-ndm', 1, '-ndf', 1)\n"
            "ops.node(1, 0.0)\n"
            "ops.node(2, 0.0)\n"
            "ops.fix(1, 1)\n"
            f"ops.mass(2, {mass!r})\n")


def model_file(tmp_path: Path, text: str, name: str = 'model.py') -> Path:
    path = tmp_path / name
    path.write_text(one_dof_header() + text)
    return path


def opensees_config(model: Path = MODEL, **overrides):
    """The two-story frame's short run with its NS in OpenSees."""
    return short_config(numerical__engine='opensees', numerical__model=str(model), **overrides)


def test_the_example_is_the_built_in_two_story_frame():
    """The example's matrices (OpenSees's GimmeMCK) are the built-in frame's, and its
    declarations are read."""
    model = build_model(MODEL, ['actuator_1'])
    assert model.interface == {'actuator_1': (2, 1)} and model.outputs == {'floor_1': (2, 1)}
    assert model.interface_motion == 'absolute'
    assert model.integrator == ExplicitIntegrator('KRAlphaExplicit', (0.9,))
    ours, theirs = linear_structure(model), two_story_frame()
    for key in ('M', 'C', 'K'):
        np.testing.assert_allclose(getattr(ours, key), getattr(theirs, key), rtol=1e-12)
    assert ours.dof_names == ('floor_1',) and ours.interface_dofs == (0,)


@pytest.mark.parametrize('text, message', [
    ('', "must name each actuator's interface"),
    ("interface = {'actuator_1': (3, 1)}", 'names node 3, which the model does not have'),
    ("interface = {'actuator_1': (2, 2)}", 'names DOF 2 of node 2, which has DOFs 1..1'),
    ("interface = {'actuator_2': (2, 1)}", "interface names actuators ['actuator_2'], the run "
                                           "has ['actuator_1']"),
    ("interface = {'actuator_1': (2, 1)}\nintegrator = 'Newmark'",
     "integrator 'Newmark' is not one rths steps (an implicit integrator iterates"),
    ("interface = {'actuator_1': (2, 1)}\nintegrator = 'AlphaOS'",
     "operator splitting corrects the restoring force with the physical part's initial"),
    ("interface = {'actuator_1': (2, 1)}\nintegrator = ('KRAlphaExplicit', 1.0)",
     "rho_inf must be a number in [0, 0.99]; got 1.0 (at 1 (no dissipation"),
    ("interface = {'actuator_1': (2, 1)}\nintegrator = ('HHTExplicit', 0.9)",
     "with alpha 0.9 needs gamma above 3/2 - alpha = 0.6 (got 0.5)"),
    ("interface = {'actuator_1': (2, 1)}\nintegrator = 'ExplicitDifference'",
     'half-step velocity it keeps to itself'),
    # a 600 kg node on 6e9 N/m: 503 Hz, omega dt 3.09 at 1024 Hz
    ("ops.uniaxialMaterial('Elastic', 1, 6.0e9)\n"
     "ops.element('zeroLength', 1, 1, 2, '-mat', 1, '-dir', 1)\n"
     "interface = {'actuator_1': (2, 1)}\nintegrator = 'CentralDifference'",
     "CentralDifference is stable only for omega dt <= 2; the model's highest mode, 503.3 Hz"),
    ("interface = {'actuator_1': (2, 1)}\ninterface_motion = 'total'",
     'interface_motion must be one of'),
    ("ops.element('zeroLength', 1, 1, 2, '-mat', 7, '-dir', 1)\n"
     "interface = {'actuator_1': (2, 1)}", 'building the model failed'),
])
def test_a_model_file_that_cannot_be_the_substructure_is_refused_before_any_node_starts(
        tmp_path, text, message):
    path = model_file(tmp_path, text)
    with pytest.raises(ConfigError, match='numerical.model') as refused:
        opensees_config(path)
    assert message in str(refused.value) and str(path) in str(refused.value)


YIELDING_STORY = one_dof_header(1000.0) + """ops.uniaxialMaterial('Steel01', 1, 2.0e6 * 2.0e-3, 2.0e6, 0.05)  # fy = k x_y, E0 = k, b
ops.uniaxialMaterial('Elastic', 2, 0.0, 2 * 0.02 * (2.0e6 * 1000.0) ** 0.5)   # the dashpot
ops.uniaxialMaterial('Parallel', 3, 1, 2)
ops.element('zeroLength', 1, 1, 2, '-mat', 3, '-dir', 1)
interface = {'actuator_1': (2, 1)}
outputs = {'floor_1': (2, 1)}
"""

YIELDING_STORY_FILE = """M: [1000.0]
K: [[2.0e6]]
damping_ratios: [0.02]
dof_names: [floor_1]
interface_dofs: [floor_1]
yielding_stories:
  - {between: [floor_1, ground], law: bilinear, stiffness: 2.0e6, yield_drift: 2.0e-3,
     post_yield_ratio: 0.05}
"""


def reference_against_built_in(tmp_path: Path, specimen) -> tuple[np.ndarray, np.ndarray]:
    """The OpenSees story's coupled reference and the built-in reference of the same story
    (a bilinear yielding story: Steel01 is that law) with ``specimen`` under floor 1, El
    Centro for 10 s: floor_1's displacement (m) from each."""
    from rths_numerical.opensees import coupled_reference
    from rths_numerical.reference import PhysicalPart, assemble_reference, simulate_history
    from rths_numerical.structure import structure_from_file
    (tmp_path / 'story.py').write_text(YIELDING_STORY)
    (tmp_path / 'story.yaml').write_text(YIELDING_STORY_FILE)
    model = build_model(tmp_path / 'story.py', ['actuator_1'])
    dt = DT   # (at 512 Hz the built-in reference of the MR damper is the one off)
    ag = ground_acceleration({**NS_DEFAULTS, 'ground_motion.source': 'el_centro',
                              'ground_motion.scale': 1.0}, dt, 10240)   # 5 s quiet first
    part = PhysicalPart(*specimen.structural, 0, specimen.structural_dof_names,
                        specimen.hysteresis)
    ours = coupled_reference(model, [part], ag, dt)
    theirs = simulate_history([assemble_reference(structure_from_file(tmp_path / 'story.yaml'),
                                                  [part])], ag, dt)
    return ours.displacement[:, 0], theirs.displacement[0][:, 0]


@pytest.mark.parametrize('specimen', ['bouc_wen', 'mr_damper'])
def test_a_nonlinear_model_has_the_reference_of_its_whole_structure(tmp_path, specimen):
    """Part 4: a model with nonlinear parts is scored against itself with the specimen
    inside (two OpenSees analyses at a fine step, extrapolated). A Steel01 story is the built-in
    bilinear story, so the two references of the same yielding story with the same yielding
    brace (its interface mass added to the model's) or MR damper (2.25 V: its three states
    carried by the coupling) agree; the story yields."""
    from rths_actuator_sim.specimens import make_specimen
    properties = {'voltage': 2.25} if specimen == 'mr_damper' else {}
    ours, theirs = reference_against_built_in(tmp_path, make_specimen(specimen, **properties))
    peak = np.max(np.abs(theirs))
    assert peak > 2.0e-3   # beyond the story's yield drift
    assert np.max(np.abs(ours - theirs)) < 1e-3 * peak   # 4.3e-4 and 6.5e-5 measured


def test_the_coupled_reference_of_a_linear_model_is_its_exact_one():
    """The example's coupled reference (the two-story frame's upper story coupled) against
    its exact one from the matrices: within 1e-4 of the peak."""
    from rths_actuator_sim.specimens import base_excited_story
    from rths_numerical.opensees import coupled_reference
    from rths_numerical.reference import PhysicalPart, assemble_reference, simulate_history
    model = build_model(MODEL, ['actuator_1'])
    ag = ground_acceleration({**NS_DEFAULTS, 'ground_motion.source': 'el_centro',
                              'ground_motion.scale': 0.2, 'ground_motion.highpass': 0.3},
                             DT, 4096)
    story = base_excited_story()
    part = PhysicalPart(*story.structural, 0, story.structural_dof_names, None)
    ours = coupled_reference(model, [part], ag, DT)
    ref = assemble_reference(linear_structure(model), [part])
    exact = simulate_history([ref], ag, DT)
    assert ours.dof_names == ('floor_1', 'floor_2') == ref.dof_names
    peak = np.max(np.abs(exact.displacement[0]), axis=0)
    assert np.all(np.max(np.abs(ours.displacement - exact.displacement[0]), axis=0)
                  < 1e-4 * peak)
    force = ref.part_forces(exact.displacement[0], exact.velocity[0], exact.acceleration[0],
                            exact.law_forces[0])
    assert np.max(np.abs(ours.force - force)) < 1e-4 * np.max(np.abs(force))


def test_the_engine_steps_as_the_built_in_one_with_the_force_in_the_same_step():
    """The model runs a step behind the loop, so the force measured at x_n enters the
    equilibrium of the step that computed x_n, as in the built-in CR: a force first felt at
    step 1 moves the interface at step 2, as the built-in's does, not at step 3 as with
    force_delay_steps 1, by KRAlphaExplicit's first step to 1e-12 (with the force held
    over the step instead of taken at its alpha point, the open loop was 0.78 % off CR's,
    not 9e-6)."""
    quiet = GroundInput.from_acceleration(np.zeros(5), DT)
    step = {'opensees': OpenSeesSubstructure(MODEL, ['actuator_1'], DT, quiet),
            **{d: NumericalSubstructure(two_story_frame(), 'cr', DT, quiet, force_delay_steps=d)
               for d in (0, 1)}}
    moved = {}
    for key, ns in step.items():
        ns.start()
        moved[key] = [ns.advance(np.array([0.0 if k == 0 else 400.0])).position[0]
                      for k in range(3)]
    assert moved['opensees'][0] == moved[0][0] == moved[1][0] == 0.0
    assert moved['opensees'][1] < 0 and moved[0][1] < 0 and moved[1][1] == 0.0
    # KRAlphaExplicit's first step from rest under the force (OpenSees's alpha_M, alpha_F):
    # equilibrium at t_0 + alpha_F dt, where the force is alpha_F r_1 + (1 - alpha_F) r_0,
    # M_hat a_1 = -alpha_F r_1 with M_hat = M (1 - alpha_3), x_2 = (1/2 + gamma) dt^2
    # alpha_1 a_1 (0.96 times CR's x_2)
    mass, stiffness = 600.0, 2.13e5
    damping = 2 * 0.02 * np.sqrt(stiffness * mass)
    rho, = build_model(MODEL, ['actuator_1']).integrator.arguments
    alpha_m, alpha_f = (2 - rho) / (1 + rho), 1 / (1 + rho)
    gamma, beta = 0.5 * (3 - rho) / (1 + rho), 1 / (1 + rho) ** 2
    a = mass + gamma * DT * damping + beta * DT ** 2 * stiffness
    alpha_3 = ((1 - alpha_m) * mass + (1 - alpha_f) * (gamma * DT * damping
                                                       + beta * DT ** 2 * stiffness)) / a
    a_1 = -alpha_f * 400.0 / (mass * (1 - alpha_3))
    assert moved['opensees'][1] == pytest.approx((0.5 + gamma) * DT ** 2 * mass / a * a_1,
                                                 rel=1e-12)


def model_with(integrator: object, tmp_path: Path, model: Path = MODEL) -> Path:
    """``model`` with a line naming ``integrator``."""
    path = tmp_path / f'{model.stem}_{abs(hash(repr(integrator)))}.py'
    path.write_text(f'{model.read_text()}\nintegrator = {integrator!r}\n')
    return path


@pytest.mark.parametrize('integrator, tolerance', [
    # measured off CR: 9e-6, 1.1e-4, 5.2e-4, 5.4e-3 (alpha's dissipation), 5.2e-4, 5.2e-4
    ('KRAlphaExplicit', 1e-4), (('KRAlphaExplicit', 0.6), 5e-4),
    (('NewmarkExplicit', 0.5), 2e-3), (('HHTExplicit', 0.9, 0.65), 1e-2),
    (('HHTExplicit', 1.0), 2e-3), ('CentralDifference', 2e-3)])
def test_each_integrator_commits_the_displacement_commanded(tmp_path, integrator, tolerance):
    """Under El Centro and a 2.5 Hz force, open loop, the displacement OpenSees commits is
    the one rths predicted and commanded (to 1e-15: the predictor is the integrator's own
    newStep; central difference's step is the equilibrium at t_n, committed as sent), and
    the floor is within ``tolerance`` of its peak of the built-in CR's."""
    n = 6144
    ag = ground_acceleration({**NS_DEFAULTS, 'ground_motion.source': 'el_centro',
                              'ground_motion.scale': 0.2, 'ground_motion.highpass': 0.3}, DT, n)
    ground = GroundInput.from_acceleration(ag, DT)
    ours = OpenSeesSubstructure(model_with(integrator, tmp_path), ['actuator_1'], DT, ground)
    theirs = NumericalSubstructure(two_story_frame(), 'cr', DT, ground)
    ours.start()
    theirs.start()
    ops = openseespy()
    behind = ours.model.integrator.steps_behind
    assert behind == (0 if integrator == 'CentralDifference' else 1)
    for k in range(n):
        force = np.array([300.0 * np.sin(2 * np.pi * 2.5 * k * DT)])
        commanded = ours.advance(force).position[0] - ground.displacement[k + 1]
        theirs.advance(force)
        committed = k + 1 - behind   # the step OpenSees has taken: its x was commanded before
        if committed:
            assert ops.nodeDisp(2, 1) == pytest.approx(ours.displacement[committed, 0],
                                                       abs=1e-15)
        assert commanded == pytest.approx(ours.displacement[k + 1, 0], abs=1e-15)
    floor, twin = ours.displacement[:, 0], theirs.displacement[:, 0]
    assert np.max(np.abs(floor - twin)) < tolerance * np.max(np.abs(twin))


@pytest.mark.parametrize('integrator', [('NewmarkExplicit', 0.6), ('HHTExplicit', 0.9, 0.65),
                                        'CentralDifference'])
def test_the_stability_limit_is_opensees_s(integrator):
    """The limit rths checks a conditionally stable integrator against is where OpenSees's
    own analysis of one undamped mode starts to grow: from a displaced start, 2 % below it
    the last 1000 of 2000 steps do not swing wider than the first 1000 (central
    difference, undamped, to 1e-3), 2 % above it they swing 10 times wider (sqrt(2 /
    gamma) for NewmarkExplicit)."""
    spec = integrator_from(integrator, 'test')
    limit = spec.stability_limit()
    if spec.name == 'NewmarkExplicit':
        assert limit == pytest.approx(np.sqrt(2 / 0.6), rel=1e-8)
    ops = openseespy()
    peaks = []
    for factor in (0.98, 1.02):
        ops.wipe()
        ops.model('basic', '-ndm', 1, '-ndf', 1)
        ops.node(1, 0.0)
        ops.node(2, 0.0)
        ops.fix(1, 1)
        ops.mass(2, 1.0)
        ops.uniaxialMaterial('Elastic', 1, (factor * limit / DT) ** 2)
        ops.element('zeroLength', 1, 1, 2, '-mat', 1, '-dir', 1)
        ops.setNodeDisp(2, 1, 1e-3, '-commit')
        ops.constraints('Plain')
        ops.numberer('Plain')
        ops.system('FullGeneral')
        ops.algorithm('Linear')
        ops.integrator(*spec.command)
        ops.analysis('Transient')
        swing = np.zeros(2000)
        for k in range(2000):
            assert ops.analyze(1, DT) == 0
            swing[k] = abs(ops.nodeDisp(2, 1))
        swing = np.nan_to_num(swing, nan=np.inf)   # overflowed
        peaks.append(swing[1000:].max() / swing[:1000].max())
    ops.wipe()
    assert peaks[0] <= 1.001 and peaks[1] > 10, peaks


def test_one_model_per_process():
    """openseespy holds one domain: a substructure whose model another one replaced refuses
    to step, saying why."""
    ground = GroundInput.from_acceleration(np.zeros(11), DT)
    first = OpenSeesSubstructure(MODEL, ['actuator_1'], DT, ground)
    first.start()
    first.advance(np.zeros(1))
    second = OpenSeesSubstructure(MODEL, ['actuator_1'], DT, ground)
    second.start()
    with pytest.raises(RuntimeError, match='another OpenSees model was built in this process'):
        first.advance(np.zeros(1))
    second.advance(np.zeros(1))


def test_the_example_runs_as_the_built_in_frame_offline():
    """The README's example against ``rths run two_story_el_centro`` (same compensator,
    plant, noise and record), 8 s of El Centro: the floor within 0.5 % of the built-in's
    peak (0.05 % measured), recorded under the model's output name."""
    values = load_config(EXAMPLE / 'run.yaml').values
    values.update({'duration': 8.0, 'name': 'opensees_short'})
    ours = run_offline(validate(dict(values), 'opensees example'), progress=False)
    values['numerical'] = {'structure': 'two_story_frame', 'integrator': 'cr'}
    theirs = run_offline(validate(values, 'built-in twin'), progress=False)
    floor_ours, floor_theirs = ours.structure_position[:, 0], theirs.structure_position[:, 0]
    assert np.max(np.abs(floor_theirs)) > 5e-3   # the frame does respond
    assert np.max(np.abs(floor_ours - floor_theirs)) < 5e-3 * np.max(np.abs(floor_theirs))
    assert ours.structure_names == ['floor_1']


def test_the_nonlinear_frame_runs_against_its_reference():
    """docs/examples/opensees_frame (Steel01 fiber columns, an MR damper on the rig), the
    8 s of El Centro that hold its peak: its first story yields (the reference's drift
    beyond the columns' first yield, 2.6 mm), and every floor of the hybrid test is within
    a few per cent of the reference's (J4 1.31 % over the whole record)."""
    from rths_bringup.evaluation import reference_response, structure_errors
    values = load_config(FRAME / 'run.yaml').values
    values.update({'duration': 8.0, 'name': 'opensees_frame_short'})
    cfg = validate(values, 'opensees frame')
    reference = reference_response(cfg)
    assert reference.dof_names == ('floor_1', 'floor_2', 'floor_3')
    assert np.max(np.abs(reference.floor('floor_1'))) > 2.6e-3
    rec = run_offline(cfg, progress=False, reference=reference)
    assert rec.steps[-1] == cfg.n_steps   # not stopped as diverging
    errors = structure_errors(rec, reference)
    assert sorted(errors) == ['floor_1', 'floor_2', 'floor_3']
    assert all(0 < e['std_error_percent'] < 5 for e in errors.values()), errors


def test_over_dds_an_opensees_run_equals_offline(tmp_path, domain_id):
    cfg = opensees_config()
    offline = run_offline(cfg, progress=False)
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0
    rec = read_recording(result.recording)
    np.testing.assert_allclose(rec.desired_position, offline.desired_position,
                               atol=1e-9 * np.abs(offline.desired_position).max())
    np.testing.assert_allclose(rec.structure_position, offline.structure_position,
                               atol=1e-9 * np.abs(offline.structure_position).max())


def test_a_model_file_that_does_not_exist_is_named():
    with pytest.raises(OpenSeesModelError, match="numerical.model '/nonexistent/model.py' is "
                                                 'not a file'):
        build_model(Path('/nonexistent/model.py'), ['actuator_1'])


def test_a_prescribed_mr_damper_is_stepped_stably_at_any_rate():
    """The MR damper's internal dynamics (about 1650 1/s at 2.25 V) would make one RK4 step
    of a 256 Hz loop diverge; the prescribed part sub-steps to PRESCRIBED_RK4_STEP, so its
    force under a 2.5 Hz, 2 mm sine at 256 Hz matches that at 4096 Hz."""
    from rths_actuator_sim.specimens import make_specimen
    from rths_numerical.reference import PhysicalPart, PrescribedPart
    damper = make_specimen('mr_damper', voltage=2.25)
    part = PhysicalPart(*damper.structural, 0, (), damper.hysteresis)

    def forces(rate: float) -> np.ndarray:
        stepper, h = PrescribedPart(part), 1.0 / rate
        t = np.arange(int(2 * rate) + 1) * h
        x, v = 2e-3 * np.sin(5 * np.pi * t), 2e-3 * 5 * np.pi * np.cos(5 * np.pi * t)
        out = []
        for k in range(len(t) - 1):
            out.append(stepper.force(x[k], v[k], t[k]))
            stepper.advance(t[k], h, (x[k], v[k], 0.0), (x[k + 1], v[k + 1], 0.0))
        return np.array(out)

    slow, fast = forces(256.0), forces(4096.0)[::16]
    assert np.all(np.isfinite(slow)) and np.max(np.abs(fast)) > 500.0
    assert np.max(np.abs(slow - fast)) < 0.02 * np.max(np.abs(fast))


def test_compare_accepts_an_opensees_case(tmp_path):
    """``rths compare`` with the example as a case of one's own (``case_files``, on the
    two-story rig) beside the built-in two-story case, the same compensator file: its runs
    (one at a time, each its own model) score as the built-in's, nominal and perturbed."""
    from rths_bringup.compare import ComparisonSettings, run_comparison
    from rths_compensator.parameters import resolve_parameter_file
    settings = ComparisonSettings(
        cases=('two_story', 'opensees_two_story'), records=('el_centro',),
        algorithms=('feedforward',), perturbed_plants=1, duration=8.0, processes=1,
        noise_realizations=1,
        parameters={'two_story': str(resolve_parameter_file(
            'feedforward_two_story_nominal.yaml'))},
        case_files={'opensees_two_story': {'config': str(EXAMPLE / 'run.yaml'),
                                           'rig': 'two_story', 'scale': 0.5}})
    results = run_comparison(settings, tmp_path / 'study')
    runs = {(r['case'], r['perturbation_seed']): r['criteria'] for r in results['runs']}
    assert len(runs) == 4
    for seed in (None, 1):
        ours, theirs = runs[('opensees_two_story', seed)], runs[('two_story', seed)]
        for key in ('J2', 'J4', 'J2true'):
            assert ours[key] == pytest.approx(theirs[key], rel=0.01), (seed, key)   # 0.3 %
    assert '| compensator | two_story | opensees_two_story |' in \
        (tmp_path / 'study' / 'results.md').read_text()


@pytest.mark.parametrize('integrator', ['KRAlphaExplicit', ('NewmarkExplicit', 0.6),
                                        ('HHTExplicit', 0.9, 0.65), 'CentralDifference'])
def test_the_acceleration_sent_takes_the_ground_s_increment(integrator):
    """The predictor's acceleration of the next step, on two floors (600 and 400 kg, the
    ground driving both) at rest: a ground increment da_g gives da = -(M + gamma dt
    C)^-1 M iota da_g (-iota da_g where the velocity is explicit), the force held; central
    difference predicts nothing (its committed state is the one sent)."""
    spec = integrator_from(integrator, 'test')
    m, c = np.diag([600.0, 400.0]), np.array([[900.0, -300.0], [-300.0, 300.0]])
    k = np.array([[4.0e5, -1.5e5], [-1.5e5, 1.5e5]])
    iota = np.ones(2)
    x, v, a = spec.predictor(DT, m, c, k, iota)
    if spec.steps_behind == 0:
        assert not (x.any() or v.any() or a.any())
        return
    expected = -np.linalg.solve(m + spec.velocity_gamma * DT * c, m @ iota)
    np.testing.assert_allclose(a[:, -1], expected, rtol=1e-12)
    np.testing.assert_allclose(v[:, -1], spec.velocity_gamma * DT * expected, rtol=1e-12)
    if spec.velocity_gamma == 0.0:
        np.testing.assert_allclose(a[:, -1], -iota, rtol=1e-12)
