"""Nonlinear specimens (issue 24, part 1, first increment): the Bouc-Wen hysteretic spring
in the simulated plant, integrated by the bank's RK4 sub-steps, against scipy's solve_ivp and
against the elastic-perfectly-plastic limit's closed form."""
import numpy as np
import pytest
from conftest import short_config
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig
from rths_actuator_sim.specimens import bouc_wen
from rths_msgs_py.hysteresis import BoucWen, bouc_wen_rate

DT = 1 / 1024


def loop_area(n: float, amplitude: float, k: float = 1.19e6, x_y: float = 1e-3) -> float:
    """J per cycle of the hysteretic force (1 - alpha) k x_y zeta (alpha = 0) over a sine of
    ``amplitude`` m, the second cycle, by fine RK4 steps of bouc_wen_rate."""
    steps = 4000  # per cycle
    t = np.linspace(0.0, 2.0, 2 * steps + 1)
    h, w = t[1] - t[0], 2 * np.pi
    x, v = amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)
    zeta, zetas = 0.0, [0.0]
    for i in range(len(t) - 1):
        mid = amplitude * w * np.cos(w * (t[i] + h / 2))
        k1 = bouc_wen_rate(zeta, v[i], 1.0, 0.5, 0.5, n, x_y)
        k2 = bouc_wen_rate(zeta + h / 2 * k1, mid, 1.0, 0.5, 0.5, n, x_y)
        k3 = bouc_wen_rate(zeta + h / 2 * k2, mid, 1.0, 0.5, 0.5, n, x_y)
        k4 = bouc_wen_rate(zeta + h * k3, v[i + 1], 1.0, 0.5, 0.5, n, x_y)
        zeta += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        zetas.append(zeta)
    second = slice(steps, 2 * steps + 1)
    return float(np.trapezoid(k * x_y * np.array(zetas)[second], x[second]))


def test_a_sharp_bouc_wen_loop_is_the_elastic_perfectly_plastic_one():
    """Loop area of a slow sine of 4 x_y: 4 F_y (X - x_y) in the EPP limit (F_y = k x_y); n =
    10 within 2 %, while n = 2 rounds the corners off by more."""
    k, x_y, amplitude = 1.19e6, 1e-3, 4e-3
    epp = 4 * k * x_y * (amplitude - x_y)
    assert loop_area(10, amplitude) == pytest.approx(epp, rel=0.02)
    assert loop_area(2, amplitude) < 0.98 * epp
    # within the yield displacement's hundredth, it is an elastic spring: no loop
    assert abs(loop_area(10, 1e-5)) < 1e-4 * k * 1e-5 ** 2


def test_the_plant_with_a_bouc_wen_specimen_follows_solve_ivp():
    """The bank's RK4 sub-steps against solve_ivp (rtol 1e-10) of the same ODE, the command
    held over each loop step: a 2 Hz sine of 3 mm (3 x_y) for 2 s, rod displacement within
    1e-6 of its peak."""
    from scipy.integrate import solve_ivp

    config = ActuatorConfig(specimen='bouc_wen', noise=False)
    bank = ActuatorBank([config], DT)
    plant = bank.plants[0]
    quantum = config.converter.step
    n = 2048
    commands = np.rint(3e-3 * np.sin(2 * np.pi * 2.0 * np.arange(n) * DT) / quantum) * quantum
    x_bank = np.array([bank.step(k, commands[k:k + 1]).true_displacement[0]
                       for k in range(n)])
    h, zeta = plant.specimen.hysteresis, plant.zeta
    A, B, params = plant.A.copy(), plant.B, plant.specimen.hysteresis.parameters()
    A[zeta] = 0.0

    def rate(t, z, u):
        out = A @ z + B * u
        out[zeta] = bouc_wen_rate(z[zeta], z[3 + plant.specimen.n_dofs], *params)
        return out

    z = np.zeros(len(B))
    x_ivp = [0.0]
    for k in range(1, n):
        z = solve_ivp(rate, (0.0, DT), z, args=(commands[k],), rtol=1e-10, atol=1e-14,
                      method='DOP853').y[:, -1]
        x_ivp.append(z[plant.X])
    x_ivp = np.array(x_ivp)
    peak = np.abs(x_ivp).max()
    assert peak > 2.5 * h.yield_displacement  # it yielded
    assert np.abs(x_bank - x_ivp).max() < 1e-6 * peak
    # and it is hysteretic: at rest after the sine the specimen keeps a residual zeta
    assert abs(bank.state[0, zeta]) > 0.1


def test_a_bouc_wen_rig_is_identified_by_its_small_motion_plant():
    """The plant's linear model is its small-motion one (zeta linearized at rest: the
    initial stiffness k), stable, the benchmark specimen's at the same k."""
    from rths_actuator_sim.actuator import build_plant
    from scipy.signal import freqs

    specimen = bouc_wen()
    assert isinstance(specimen.hysteresis, BoucWen)
    assert specimen.K[0, 0] == pytest.approx(0.1 * 1.19e6)
    plant = build_plant(ActuatorConfig(specimen='bouc_wen'), DT)
    linear = build_plant(ActuatorConfig(), DT)
    f = [2 * np.pi * 1.0, 2 * np.pi * 20.0]
    g_bw = freqs(*plant.transfer_function(), worN=f)[1]
    g_lin = freqs(*linear.transfer_function(), worN=f)[1]
    np.testing.assert_allclose(g_bw, g_lin, rtol=1e-6)


def benchmark_with_bouc_wen(duration: float = 10.0, **properties):
    """The benchmark's case 1 at El Centro x0.4 with the Bouc-Wen specimen (its small-motion
    plant is the benchmark's: the built-in feedforward's rig, said as such)."""
    from conftest import yaml_values
    from rths_bringup.config import validate
    values = yaml_values('benchmark_el_centro')
    values.update(duration=duration, dt=1 / 1024, rig='simulated spring_mass_damper',
                  plant={**values['plant'], 'specimen': 'bouc_wen',
                         'specimen_properties': properties})
    values['numerical'] = {**values['numerical'], 'force_delay_steps': 0}
    return validate(values, 'benchmark with a Bouc-Wen specimen')


def test_the_reference_of_a_yielding_specimen_converges_and_yields():
    """The reference structure holds the Bouc-Wen part (RK4 at 16 steps per sample):
    halving the step changes the floor displacements by less than 0.1 % of their peak; it
    yields (its interface goes past x_y) and so differs from the linear specimen's."""
    from rths_bringup.config import node_parameters
    from rths_bringup.evaluation import reference_response
    from rths_numerical import reference as ref_module
    from rths_numerical.factory import ground_acceleration
    from rths_numerical.substructure import GroundInput

    cfg = benchmark_with_bouc_wen(yield_displacement=2e-4)
    ref = reference_response(cfg)
    structure = ref_module.assemble_reference(*_parts(cfg))
    ag = GroundInput.from_acceleration(ground_acceleration(
        node_parameters(cfg)['numerical_substructure'], cfg['dt'], cfg.n_steps),
        cfg['dt']).acceleration
    fine, _ = ref_module.simulate_hysteretic([structure], ag, cfg['dt'], substeps=32)
    peak = np.abs(fine[0]).max(axis=0)
    assert (np.abs(ref.displacement - fine[0]).max(axis=0) < 1e-3 * peak).all()
    assert ref.interface_peak[0] > 2e-4  # past the yield displacement
    linear = reference_response(_linear_twin(cfg))
    assert abs(ref.interface_peak[0] / linear.interface_peak[0] - 1) > 0.01


def _linear_twin(cfg):
    from rths_bringup.config import validate
    values = dict(cfg.values)
    values['plant'] = {k: v for k, v in values['plant'].items() if k != 'specimen_properties'}
    values['plant']['specimen'] = 'spring_mass_damper'
    return validate(values, 'the linear twin')


def _parts(cfg):
    from rths_actuator_sim.actuator import build_plant
    from rths_actuator_sim.factory import actuator_configs
    from rths_bringup.config import node_parameters
    from rths_numerical.reference import PhysicalPart
    from rths_numerical.structure import load_structure
    ns = load_structure(cfg['numerical.structure'])
    config, = actuator_configs(node_parameters(cfg)['actuator'], 1)
    specimen = build_plant(config, cfg['dt']).specimen
    return ns, [PhysicalPart(*specimen.structural, ns.interface_dofs[0],
                             specimen.structural_dof_names, specimen.hysteresis)]


def test_a_hybrid_run_with_a_bouc_wen_specimen_is_scored_against_its_reference(tmp_path):
    """Offline, the benchmark with the yielding specimen runs to its end and its report has
    J1-J9 against the hysteretic reference."""
    from rths_bringup.offline import run_offline
    from rths_bringup.report import write_report
    from rths_bringup.evaluation import reference_response

    cfg = benchmark_with_bouc_wen(yield_displacement=2e-4)
    rec = run_offline(cfg, progress=False)
    assert rec.diagnostics[-1]['values']['state'] == 'finished', rec.diagnostics[-1]
    metrics = write_report(rec, tmp_path, 'bouc_wen', None, reference_response(cfg))
    j = metrics['criteria']['actuator_1']
    assert all(np.isfinite(j[k]) for k in ('J2', 'J4', 'J5')), j
    assert j['J4'] < 20.0, j  # the hybrid test follows the reference it is scored against


def yielding_in_a_second():
    """The benchmark with the Bouc-Wen specimen under 1 s of strong broadband ground motion
    (El Centro's first 5 s are quiet): it yields within the run."""
    from rths_bringup.config import validate
    cfg = benchmark_with_bouc_wen(duration=1.0, yield_displacement=2e-4)
    return validate({**cfg.values, 'ground_motion': {'source': 'blwn', 'rms': 3.0,
                                                     'f_max': 10.0}}, 'yielding in a second')


def test_over_dds_a_bouc_wen_run_equals_offline(tmp_path, domain_id):
    """The same algorithm objects in the ROS graph: lock step equals offline to 1e-9, and
    the specimen yielded."""
    from rths_bringup.graph import run_graph
    from rths_bringup.offline import run_offline
    from rths_msgs_py.bag import read_recording
    from test_graph import assert_same_run
    cfg = yielding_in_a_second()
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    offline = run_offline(cfg, progress=False)
    assert np.abs(offline.true_position).max() > 2e-4  # past x_y
    assert_same_run(read_recording(result.recording), offline)


def test_batch_rows_with_a_bouc_wen_specimen_equal_single_runs():
    """The compiled batch steps the hysteretic plant as a single run does, nominal and
    perturbed (its stiffness drawn like the linear specimen's)."""
    from rths_bringup.batch import batch_grid, run_batch
    from rths_bringup.offline import run_offline
    from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
    from test_compare import assert_row_is_run, single
    cfg = yielding_in_a_second()
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    rows = run_batch(cfg, batch_grid({'feedforward': {**params, 'algorithm': 'feedforward'}},
                                     [None, 4]), keep_signals=True, progress=False)
    for row in rows:
        assert row.stable
        assert_row_is_run(row, run_offline(single(cfg, 'feedforward', row.perturbation_seed),
                                           progress=False))
    assert np.abs(rows[0].measured - rows[1].measured).max() > 1e-6  # another plant
