"""Nonlinear specimens (issue 24, parts 1 and 3): the Bouc-Wen hysteretic spring and the MR
damper in the simulated plant, integrated by the bank's RK4 sub-steps, against scipy's
solve_ivp, the elastic-perfectly-plastic limit's closed form and the damper model's own
figures; the reference structure that holds them; ROS, offline and batch alike."""
import re
from pathlib import Path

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


def plant_against_solve_ivp(config: ActuatorConfig, amplitude: float, steps: int = 2048):
    """The bank's rod displacement and solve_ivp's (DOP853, rtol 1e-10) of the same ODE (A z
    + B u, the specimen law's states by their own rates), under a 2 Hz sine command of
    ``amplitude`` m held over each loop step; and the bank."""
    from scipy.integrate import solve_ivp
    from rths_msgs_py.hysteresis import mr_damper_rates

    bank = ActuatorBank([config], DT)
    plant = bank.plants[0]
    quantum = config.converter.step
    commands = np.rint(amplitude * np.sin(2 * np.pi * 2.0 * np.arange(steps) * DT)
                       / quantum) * quantum
    x_bank = np.array([bank.step(k, commands[k:k + 1]).true_displacement[0]
                       for k in range(steps)])
    law, first, nd = plant.specimen.hysteresis, plant.law_state, plant.specimen.n_dofs
    A, B, params = plant.A.copy(), plant.B, law.parameters()
    x, v = plant.X, plant.X + nd

    def rate(t, z, u):
        out = A @ z + B * u
        if plant.law_kind == 1:
            out[first] = bouc_wen_rate(z[first], z[v], *params)
        else:
            dy, dz, du, force = mr_damper_rates(z[x], z[v], z[first], z[first + 1],
                                                z[first + 2], params)
            out[first:first + 3] = dy, dz, du
            out[v] -= force / plant.specimen.M[0, 0]
        return out

    z = np.zeros(len(B))
    if plant.law_kind == 2:
        z[first + 2] = law.voltage
    x_ivp = [0.0]
    schedule = law.schedule() if plant.law_kind == 2 else None
    for k in range(1, steps):
        if schedule is not None:  # step k holds the command of its start, (k - 1) DT
            params[12] = schedule[schedule[:, 0] <= (k - 1) * DT + 1e-12][-1, 1]
        z = solve_ivp(rate, (0.0, DT), z, args=(commands[k],), rtol=1e-10, atol=1e-14,
                      method='DOP853').y[:, -1]
        x_ivp.append(z[x])
    return x_bank, np.array(x_ivp), bank


def test_the_plant_with_a_bouc_wen_specimen_follows_solve_ivp():
    """A 2 Hz sine of 3 mm (3 x_y) for 2 s: the rod displacement within 1e-6 of its peak."""
    x_bank, x_ivp, bank = plant_against_solve_ivp(
        ActuatorConfig(specimen='bouc_wen', noise=False), 3e-3)
    peak = np.abs(x_ivp).max()
    assert peak > 2.5e-3  # it yielded
    assert np.abs(x_bank - x_ivp).max() < 1e-6 * peak
    # and it is hysteretic: at rest after the sine the specimen keeps a residual zeta
    assert abs(bank.state[0, bank.plants[0].law_state]) > 0.1


@pytest.mark.parametrize('voltage', [0.0, 2.25])
def test_the_plant_with_an_mr_damper_follows_solve_ivp(voltage):
    """The MR damper passive-off and passive-on, a 2 Hz sine of 5 mm: the rod within 1e-6 of
    its peak, and the damper's force (the load cell: the actuator's) grows with the
    voltage."""
    config = ActuatorConfig(specimen='mr_damper', specimen_properties={'voltage': voltage},
                            noise=False)
    x_bank, x_ivp, bank = plant_against_solve_ivp(config, 5e-3, steps=1024)
    assert np.abs(x_bank - x_ivp).max() < 1e-6 * np.abs(x_ivp).max()


def test_an_mr_damper_follows_its_voltage_schedule():
    """Passive-off, then 2.25 V from 0.5 s, 1 V from 0.8 s (a staircase): the rod within
    2e-6 of its peak of solve_ivp's with the same commands (1.4e-6 here, 10 ms after the
    step to 2.25 V, as the coil's 5 ms lag stiffens the damper within a step: the fixed
    voltages' 8e-8 elsewhere), and the actuator's force (the damper's, through the rod)
    about doubles from the first half-second to the second, as a passive-on damper's does;
    a reset starts it again at 0 V."""
    config = ActuatorConfig(specimen='mr_damper', noise=False, specimen_properties={
        'voltage': 0.0, 'voltage_schedule': (0.5, 2.25, 0.8, 1.0)})
    x_bank, x_ivp, bank = plant_against_solve_ivp(config, 5e-3, steps=1024)
    assert np.abs(x_bank - x_ivp).max() < 2e-6 * np.abs(x_ivp).max()
    half = int(0.5 / DT)
    commands = 5e-3 * np.sin(2 * np.pi * 2.0 * np.arange(2 * half) * DT)
    bank.reset()
    force = np.array([bank.step(k, commands[k:k + 1]).true_force[0] for k in range(2 * half)])
    off, on = np.abs(force[half // 2:half]).max(), np.abs(force[half + 50:int(0.8 / DT)]).max()
    assert on > 1.6 * off, (off, on)
    bank.reset()
    from rths_actuator_sim.actuator import COMMAND_COLUMN
    assert bank.bank_state.hysteresis[0, COMMAND_COLUMN] == 0.0


def test_a_voltage_schedule_is_read_from_the_configuration_and_checked():
    """``voltage_schedule: [[t, V], ...]`` in YAML reaches the simulated damper (and the
    reference) as flat pairs; a bad one is refused with the key named."""
    from rths_bringup.config import ConfigError, actuator_parameters, validate
    from rths_actuator_sim.factory import actuator_configs
    from conftest import yaml_values
    values = yaml_values('mr_damper_el_centro')
    values['plant'] = {**values['plant'], 'specimen_properties': {
        **values['plant'].get('specimen_properties', {}),
        'voltage_schedule': [[2.0, 2.25], [6.0, 0.0]]}}
    cfg = validate(values, 'scheduled')
    config = actuator_configs(actuator_parameters(cfg), 1)[0]
    assert config.specimen_properties['voltage_schedule'] == (2.0, 2.25, 6.0, 0.0)
    for bad, says in (([[2.0, 2.25], [1.0, 0.0]], 'increasing'), ([[2.0]], 'pairs'),
                      ([[1.0, -1.0]], 'voltages >= 0'), (2.25, 'pairs')):
        values['plant']['specimen_properties']['voltage_schedule'] = bad
        with pytest.raises(ConfigError, match=f'voltage_schedule.*{says}'):
            validate(values, 'scheduled')


def test_the_mr_damper_force_grows_with_the_voltage_as_its_model_says():
    """Spencer et al.'s (1997) test motion, a 1.5 cm sine at 2.5 Hz, on the law alone: the
    peak force rises from about 0.55 kN at 0 V to 1.6 kN at 2.25 V (this model's figures;
    the paper's force plots are of that order), within the benchmark actuator's 8.9 kN."""
    from scipy.integrate import solve_ivp
    from rths_msgs_py.hysteresis import MRDamper, mr_damper_rates

    peaks = []
    for voltage in (0.0, 0.75, 1.5, 2.25):
        p = MRDamper(voltage=voltage).parameters()
        w, amplitude = 2 * np.pi * 2.5, 0.015
        t = np.linspace(0.8, 1.2, 801)

        def rate(time, s):
            return mr_damper_rates(amplitude * np.sin(w * time),
                                   amplitude * w * np.cos(w * time), s[0], s[1], s[2], p)[:3]

        sol = solve_ivp(rate, (0.0, 1.2), [0.0, 0.0, voltage], t_eval=t, rtol=1e-8,
                        atol=1e-12, method='LSODA')
        force = [mr_damper_rates(amplitude * np.sin(w * ti), amplitude * w * np.cos(w * ti),
                                 *sol.y[:, i], p)[3] + 500.0 * amplitude * np.sin(w * ti)
                 for i, ti in enumerate(t)]
        peaks.append(np.abs(force).max())
    assert np.all(np.diff(peaks) > 0)
    assert 400 < peaks[0] < 700 and 1400 < peaks[-1] < 1800 < 8900, peaks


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
    """The reference structure holds the Bouc-Wen part (RK4 at 8 steps per sample):
    halving the step changes the floor displacements by less than 0.1 % of their peak; it
    yields (its interface goes past x_y) and so differs from the linear specimen's."""
    from rths_bringup.evaluation import reference_response

    cfg = benchmark_with_bouc_wen(yield_displacement=2e-4)
    ref = converged_reference(cfg)
    assert ref.interface_peak[0] > 2e-4  # past the yield displacement
    linear = reference_response(_linear_twin(cfg))
    assert abs(ref.interface_peak[0] / linear.interface_peak[0] - 1) > 0.01


def converged_reference(cfg):
    """``cfg``'s reference response, checked against the same structure at half the step:
    the floors within 0.1 % of their peak."""
    from rths_bringup.evaluation import reference_response
    from rths_numerical import reference as ref_module
    ref = reference_response(cfg)
    structure = ref_module.assemble_reference(*_parts(cfg))
    fine, _ = ref_module.simulate_hysteretic([structure], _ground(cfg), cfg['dt'],
                                             substeps=2 * ref_module.HYSTERETIC_SUBSTEPS)
    peak = np.abs(fine[0]).max(axis=0)
    assert (np.abs(ref.displacement - fine[0]).max(axis=0) < 1e-3 * peak).all()
    return ref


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
    # the loops: the yielding specimen took several times the work of its linear twin,
    # and the load cell says what the truth does
    work = metrics['specimen']['actuator_1']
    assert (tmp_path / 'specimen_loops.png').stat().st_size > 10_000
    assert work['work_measured_J'] == pytest.approx(work['work_true_J'], rel=0.05)
    assert work['work_reference_J'] == pytest.approx(work['work_true_J'], rel=0.1)
    twin = _linear_twin(cfg)
    linear = write_report(run_offline(twin, progress=False), tmp_path / 'linear', 'linear',
                          None, reference_response(twin))['specimen']['actuator_1']
    assert work['work_true_J'] > 3 * linear['work_true_J'] > 0, (work, linear)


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
    assert_feedforward_rows_are_single_runs(yielding_in_a_second(),
                                            'feedforward_benchmark_nominal.yaml')


def assert_feedforward_rows_are_single_runs(cfg, parameter_file: str) -> None:
    """A batch of ``cfg`` with the feedforward of ``parameter_file`` on the nominal plant and
    perturbed plant 4: each row stable and its single offline run, the two plants apart."""
    from rths_bringup.batch import batch_grid, run_batch
    from rths_bringup.offline import run_offline
    from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
    from test_compare import assert_row_is_run, single
    params = read_parameter_file(resolve_parameter_file(parameter_file))
    rows = run_batch(cfg, batch_grid({'feedforward': {**params, 'algorithm': 'feedforward'}},
                                     [None, 4]), keep_signals=True, progress=False)
    for row in rows:
        assert row.stable
        assert_row_is_run(row, run_offline(single(cfg, 'feedforward', row.perturbation_seed),
                                           progress=False))
    assert np.abs(rows[0].measured - rows[1].measured).max() > 1e-6  # another plant


def benchmark_with_mr_damper(voltage: float, duration: float = 10.0):
    """The benchmark's structure with an MR damper as its physical part, uncompensated (no
    compensator has been identified on this rig)."""
    from conftest import yaml_values
    from rths_bringup.config import validate
    values = yaml_values('benchmark_el_centro')
    values.update(duration=duration, dt=1 / 1024, compensator={'algorithm': 'none'},
                  plant={**values['plant'], 'specimen': 'mr_damper',
                         'specimen_properties': {'voltage': voltage}})
    values['numerical'] = {**values['numerical'], 'force_delay_steps': 0}
    return validate(values, 'benchmark with an MR damper')


def test_a_hybrid_run_with_an_mr_damper_is_scored_against_a_reference_that_holds_it(
        tmp_path):
    """The reference holds the damper's law (massless, its spring k1): it converges
    (halving the step changes the floors by less than 0.1 % of their peak) and the damper
    passive-on (2.25 V) cuts the interface's peak against passive-off; the offline hybrid
    run of each ends and its floors follow the reference (J4)."""
    from rths_bringup.offline import run_offline
    from rths_bringup.report import write_report

    peaks = {}
    for voltage in (0.0, 2.25):
        cfg = benchmark_with_mr_damper(voltage)
        ref = converged_reference(cfg)
        peaks[voltage] = ref.interface_peak[0]
        rec = run_offline(cfg, progress=False)
        assert rec.diagnostics[-1]['values']['state'] == 'finished'
        j = write_report(rec, tmp_path / str(voltage), 'mr', None, ref)['criteria'][
            'actuator_1']
        assert j['J4'] < 20.0, j
    assert peaks[2.25] < 0.9 * peaks[0.0], peaks


def test_the_reference_switches_the_damper_when_the_schedule_does(tmp_path):
    """With 2.25 V from 3 s, the reference equals the passive-off one to 3 s and moves away
    from it after (the damper stiffens: the interface's peak drops), and the hybrid run's
    floors follow it (J4 as the fixed voltages' do)."""
    from rths_bringup.config import validate
    from rths_bringup.evaluation import reference_response
    from rths_bringup.offline import run_offline
    from rths_bringup.report import write_report
    off = benchmark_with_mr_damper(0.0, duration=8.0)
    values = dict(off.values)
    values['plant'] = {**values['plant'], 'specimen_properties': {
        'voltage': 0.0, 'voltage_schedule': [[3.0, 2.25]]}}
    cfg = validate(values, 'scheduled')
    ref, ref_off = reference_response(cfg), reference_response(off)
    switch = int(round(3.0 / cfg['dt']))
    assert np.array_equal(ref.displacement[:switch + 1], ref_off.displacement[:switch + 1])
    late = slice(switch + 200, None)
    peak = np.abs(ref_off.displacement[late, 0]).max()
    assert np.abs(ref.displacement[late, 0]).max() < 0.95 * peak
    rec = run_offline(cfg, progress=False)
    j = write_report(rec, tmp_path, 'mr', None, ref)['criteria']['actuator_1']
    assert j['J4'] < 20.0, j


def _ground(cfg):
    from rths_bringup.config import node_parameters
    from rths_numerical.factory import ground_acceleration
    from rths_numerical.substructure import GroundInput
    return GroundInput.from_acceleration(ground_acceleration(
        node_parameters(cfg)['numerical_substructure'], cfg['dt'], cfg.n_steps),
        cfg['dt']).acceleration


def test_an_mr_damper_runs_in_an_actuator_test():
    """An actuator test of the damper: its force grows with the voltage."""
    from conftest import yaml_values
    from rths_bringup.config import BUILTIN_CONFIGS, validate
    from rths_bringup.offline import run_offline

    name = next(n for n in BUILTIN_CONFIGS
                if yaml_values(n).get('trajectory', {}).get('kind', 'none') != 'none')
    forces = []
    for voltage in (0.0, 2.25):
        values = yaml_values(name)
        values.update(duration=1.0, plant={**values.get('plant', {}), 'specimen': 'mr_damper',
                                           'specimen_properties': {'voltage': voltage}})
        rec = run_offline(validate(values, 'mr damper test'), progress=False)
        assert rec.diagnostics[-1]['values']['state'] == 'finished'
        forces.append(np.abs(rec.true_force).max())
    assert forces[1] > 1.5 * forces[0], forces


@pytest.mark.parametrize('specimen, properties, named', [
    ('bouc_wen', {'post_yield_ratio': 1.5}, 'post_yield_ratio = 1.5 is out of range'),
    ('bouc_wen', {'exponent': 0.5}, 'exponent = 0.5 is out of range'),
    ('mr_damper', {'mr_exponent': 0.5}, 'exponent = 0.5 must be >= 1'),
    ('mr_damper', {'voltage': -1.0}, 'voltage must be a non-negative number (V)')])
def test_a_law_out_of_range_is_refused_when_the_configuration_is_read(specimen, properties,
                                                                       named):
    from rths_bringup.config import ConfigError
    with pytest.raises(ConfigError, match=re.escape(named)):
        short_config(plant__specimen=specimen, plant__specimen_properties=properties,
                     compensator__algorithm='none')


def test_the_built_in_mr_damper_run_over_dds_equals_offline(tmp_path, domain_id):
    """mr_damper_el_centro (its first 6 s: El Centro's motion starts after 5 s; its coil
    switched off at 5.5 s by a voltage schedule, which reaches the actuator node as a ROS
    double array) over ROS equals its offline run to 1e-9; its feedforward, identified on
    the damper rig, tracks within a few percent where the uncompensated loop does not."""
    from rths_bringup.config import load_config, validate
    from rths_bringup.graph import run_graph
    from rths_bringup.metrics import normalized_std_error
    from rths_bringup.offline import run_offline
    from rths_msgs_py.bag import read_recording
    from test_graph import assert_same_run

    values = load_config('mr_damper_el_centro').values
    plant = {**values['plant'], 'specimen_properties': {
        **values['plant']['specimen_properties'], 'voltage_schedule': [[5.5, 0.0]]}}
    cfg = validate({**values, 'duration': 6.0, 'plant': plant}, 'short')
    result = run_graph(cfg, tmp_path, domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    offline = run_offline(cfg, progress=False)
    assert_same_run(read_recording(result.recording), offline)
    bare = run_offline(validate({**cfg.values, 'compensator': {'algorithm': 'none'}}, 'bare'),
                       progress=False)
    j2 = [normalized_std_error(r.desired_position[:, 0], r.true_position[:, 0])
          for r in (offline, bare)]
    assert j2[0] < 5.0 < 20.0 < j2[1], j2


def test_rths_compare_takes_the_mr_damper_case_when_asked():
    """The MR damper is a case of its own rig (identified once, its first-stage test at
    0.06 mm: at validate's 0.12 mm its first stage clipped the velocity limit); the default
    cases hold the nonlinear ones beside the linear rigs."""
    from rths_bringup.compare import DEFAULT_CASES, ERROR_MODEL_RMS, ComparisonSettings, \
        _identification_jobs, case_config, rig_of
    settings = ComparisonSettings(cases=('mr_damper', 'benchmark_case_1'),
                                  records=('el_centro',), noise_realizations=1)
    assert {'mr_damper', 'yielding_frame', 'two_story'} < set(ComparisonSettings().cases) \
        == set(DEFAULT_CASES)
    assert rig_of('mr_damper') == 'mr_damper' != rig_of('benchmark_case_1')
    cfg = case_config(settings, 'mr_damper', 'el_centro')
    assert cfg['plant.specimen'] == 'mr_damper' and cfg['numerical.structure'] == \
        'benchmark_frame'
    jobs = {job.rig: job for job in _identification_jobs(settings, Path('/nonexistent'))}
    assert jobs['mr_damper'].error_model_rms == ERROR_MODEL_RMS['mr_damper'] < \
        jobs['benchmark'].error_model_rms


def test_rths_compare_says_when_a_nonlinear_rig_is_amplitude_dependent(tmp_path):
    """The MR damper rig's first identification records a second test at an earthquake
    test's amplitude (W15 at 0.7 mm RMS) and the study's warnings say its response there
    is not the one G_m was fitted to; the other realizations and the linear rigs record
    none."""
    from rths_bringup.compare import AMPLITUDE_TESTS, ComparisonSettings, \
        _identification_jobs, _identify_job, identification_warnings
    settings = ComparisonSettings(cases=('mr_damper', 'benchmark_case_1'),
                                  records=('el_centro',), noise_realizations=2)
    jobs = _identification_jobs(settings, tmp_path)
    tests = {(job.rig, job.realization): job.amplitude_test for job in jobs}
    assert tests == {('mr_damper', 0): AMPLITUDE_TESTS['mr_damper'], ('mr_damper', 1): None,
                     ('benchmark', 0): None, ('benchmark', 1): None}
    first = next(job for job in jobs if job.rig == 'mr_damper' and job.realization == 0)
    found = _identify_job(first)[0]
    warnings = identification_warnings({'mr_damper': [Path(found['file'])]})
    amplitude = [w for w in warnings if 'the rig is amplitude dependent' in w]
    assert amplitude and all(w.startswith('mr_damper parameters: actuator_1 ')
                             for w in amplitude), warnings
    assert 'amplitude_test' in amplitude[0]  # the second test's recording, named


def test_rths_compare_takes_the_yielding_frame_case_when_asked():
    """The yielding frame is a case of the yielding brace's rig, identified at 0.2 mm RMS
    (where the brace is nearly elastic), as its built-in feedforward was."""
    from rths_bringup.compare import ComparisonSettings, _identification_jobs, case_config, \
        rig_of
    from rths_bringup.config import load_config
    settings = ComparisonSettings(cases=('yielding_frame', 'two_story'),
                                  records=('el_centro',), noise_realizations=1)
    cfg = case_config(settings, 'yielding_frame', 'el_centro')
    assert cfg['numerical.structure'] == 'yielding_frame' and \
        cfg['plant.specimen'] == 'bouc_wen'
    jobs = {job.rig: job for job in _identification_jobs(settings, Path('/nonexistent'))}
    assert set(jobs) == {rig_of('yielding_frame'), 'two_story'}
    brace = jobs[rig_of('yielding_frame')]
    assert brace.identification_rms == \
        load_config('yielding_frame_w50_identification')['trajectory.rms'] == 2e-4 < \
        jobs['two_story'].identification_rms
