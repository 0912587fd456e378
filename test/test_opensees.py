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
from rths_numerical.opensees import INTEGRATORS, OpenSeesModelError, OpenSeesSubstructure, \
    build_model, linear_structure, openseespy
from rths_numerical.structure import two_story_frame
from rths_numerical.substructure import GroundInput, NumericalSubstructure

EXAMPLE = Path(__file__).resolve().parents[1] / 'docs' / 'examples' / 'opensees_two_story'
MODEL = EXAMPLE / 'model.py'
DT = 1 / 1024

HEADER = """import openseespy.opensees as ops
ops.model('basic', '-ndm', 1, '-ndf', 1)
ops.node(1, 0.0)
ops.node(2, 0.0)
ops.fix(1, 1)
ops.mass(2, 600.0)
"""


def model_file(tmp_path: Path, text: str, name: str = 'model.py') -> Path:
    path = tmp_path / name
    path.write_text(HEADER + text)
    return path


def opensees_config(model: Path = MODEL, **overrides):
    """The two-story frame's short run with its NS in OpenSees."""
    return short_config(numerical__engine='opensees', numerical__model=str(model), **overrides)


def test_the_example_is_the_built_in_two_story_frame():
    """The example's matrices (OpenSees's GimmeMCK) are the built-in frame's, and its
    declarations are read."""
    model = build_model(MODEL, ['actuator_1'])
    assert model.interface == {'actuator_1': (2, 1)} and model.outputs == {'floor_1': (2, 1)}
    assert model.interface_motion == 'absolute' and model.integrator == 'KRAlphaExplicit'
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
     "integrator 'Newmark' is not one rths steps"),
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


def test_a_nonlinear_model_is_refused_until_its_reference_exists(tmp_path):
    """Scoring and the divergence stop need the reference structure; that of a nonlinear
    model (one OpenSees analysis with the specimen inside, part 4) is not built yet: such a
    model is refused naming what is not linear, not run against a wrong reference."""
    path = model_file(tmp_path, "ops.uniaxialMaterial('Steel01', 1, 5e3, 2.13e5, 0.05)\n"
                                "ops.element('zeroLength', 1, 1, 2, '-mat', 1, '-dir', 1)\n"
                                "interface = {'actuator_1': (2, 1)}")
    with pytest.raises(ConfigError, match=r'uniaxialMaterial 1 \(Steel01\) is not linear'):
        opensees_config(path)


def test_the_engine_steps_as_the_built_in_one_with_the_force_in_the_same_step():
    """The model runs a step behind the loop, so the force measured at x_n enters the
    equilibrium of the step that computed x_n, as in the built-in CR: a force first felt at
    step 1 moves the interface at step 2, as the built-in's does, not at step 3 as with
    force_delay_steps 1, by KRAlphaExplicit's first step to 1e-12. The displacement OpenSees commits is the one rths predicted and
    commanded, and under El Centro and a 2.5 Hz force the floor is within 1 % of its peak of
    the built-in CR's (0.78 % measured: KRAlphaExplicit at rho_inf 0.9 is of CR's family,
    not CR; the built-in Newmark is 1.45 % from CR on the same test)."""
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
    # M_hat a_1 = -r with M_hat = M (1 - alpha_3), x_2 = (1/2 + gamma) dt^2 alpha_1 a_1;
    # 1.8 times CR's x_2, whose acceleration is not weighted (alpha_3 = 0)
    mass, stiffness = 600.0, 2.13e5
    damping = 2 * 0.02 * np.sqrt(stiffness * mass)
    rho = INTEGRATORS['KRAlphaExplicit'][0]
    alpha_m, alpha_f = (2 - rho) / (1 + rho), 1 / (1 + rho)
    gamma, beta = 0.5 * (3 - rho) / (1 + rho), 1 / (1 + rho) ** 2
    a = mass + gamma * DT * damping + beta * DT ** 2 * stiffness
    alpha_3 = ((1 - alpha_m) * mass + (1 - alpha_f) * (gamma * DT * damping
                                                       + beta * DT ** 2 * stiffness)) / a
    a_1 = -400.0 / (mass * (1 - alpha_3))
    assert moved['opensees'][1] == pytest.approx((0.5 + gamma) * DT ** 2 * mass / a * a_1,
                                                 rel=1e-12)
    n = 6144
    ag = ground_acceleration({**NS_DEFAULTS, 'ground_motion.source': 'el_centro',
                              'ground_motion.scale': 0.2, 'ground_motion.highpass': 0.3}, DT, n)
    ground = GroundInput.from_acceleration(ag, DT)
    ours = OpenSeesSubstructure(MODEL, ['actuator_1'], DT, ground)
    theirs = NumericalSubstructure(two_story_frame(), 'cr', DT, ground)
    ours.start()
    theirs.start()
    ops = openseespy()
    for k in range(n):
        force = np.array([300.0 * np.sin(2 * np.pi * 2.5 * k * DT)])
        commanded = ours.advance(force).position[0] - ground.displacement[k + 1]
        theirs.advance(force)
        if k:   # OpenSees has taken step k: its committed x_k is the one commanded before
            assert ops.nodeDisp(2, 1) == pytest.approx(ours.displacement[k, 0], abs=1e-15)
        assert commanded == pytest.approx(ours.displacement[k + 1, 0], abs=1e-15)
    floor, twin = ours.displacement[:, 0], theirs.displacement[:, 0]
    assert np.max(np.abs(floor - twin)) < 1e-2 * np.max(np.abs(twin))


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
    plant, noise and record), 8 s of El Centro: the floor within 1.5 % of the built-in's
    peak, recorded under the model's output name. (The two engines' integrators differ as
    CR and KRAlphaExplicit do; this frame's floor error against the reference, J4, is far
    more sensitive to that than its tracking: README, "A structure modelled in OpenSees".)"""
    values = load_config(EXAMPLE / 'run.yaml').values
    values.update({'duration': 8.0, 'name': 'opensees_short'})
    ours = run_offline(validate(dict(values), 'opensees example'), progress=False)
    values['numerical'] = {'structure': 'two_story_frame', 'integrator': 'cr'}
    theirs = run_offline(validate(values, 'built-in twin'), progress=False)
    floor_ours, floor_theirs = ours.structure_position[:, 0], theirs.structure_position[:, 0]
    assert np.max(np.abs(floor_theirs)) > 5e-3   # the frame does respond
    assert np.max(np.abs(floor_ours - floor_theirs)) < 1.5e-2 * np.max(np.abs(floor_theirs))
    assert ours.structure_names == ['floor_1']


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


def test_every_integrator_offered_runs(tmp_path):
    """Each of the explicit integrators a model may name steps the example's story (pushed
    by the measured force's -r), and a model file that does not exist is named."""
    text = MODEL.read_text()
    ground = GroundInput.from_acceleration(np.zeros(21), DT)
    for name in INTEGRATORS:
        path = tmp_path / f'{name}.py'
        path.write_text(f'{text}\nintegrator = {name!r}\n')
        ns = OpenSeesSubstructure(path, ['actuator_1'], DT, ground)
        assert ns.model.integrator == name
        ns.start()
        for _ in range(20):
            motion = ns.advance(np.array([100.0]))
        assert motion.position[0] < 0, name
    with pytest.raises(OpenSeesModelError, match="numerical.model '/nonexistent/model.py' is "
                                                 'not a file'):
        build_model(Path('/nonexistent/model.py'), ['actuator_1'])
