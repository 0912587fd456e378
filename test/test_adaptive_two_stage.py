"""The adaptive two-stage compensator: it recovers a known gain and delay error of the loop
the fixed stages leave, holds below its excitation floor, stays within its bounds and
freezes when its fit goes wrong; a batch row and a ROS lock-step run equal the offline run."""
import numpy as np
import pytest
import yaml
from conftest import short_config
from rths_bringup.batch import batch_grid, run_batch
from rths_bringup.config import ConfigError, validate
from rths_bringup.graph import run_graph
from rths_bringup.health import run_warnings
from rths_bringup.offline import run_offline
from rths_compensator.adaptive_two_stage import AdaptationSettings, \
    AdaptiveTwoStageCompensator
from rths_compensator.error_model import ErrorModel, SecondOrderSection
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.parameters import nest, read_parameter_file, resolve_parameter_file
from rths_compensator.registry import CompensatorConfigError, make_compensator
from rths_compensator.two_stage import SosFilter, TwoStageCompensator
from rths_msgs_py.bag import read_recording
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter
from rths_msgs_py.signals import InterfaceMotion, Measurement
from test_graph import assert_same_run

DT = 1 / 4096
P = 2 * np.pi * 2000.0  # G_m = P^3 / (s + P)^3: a first stage close to identity


def near_identity(settings=AdaptationSettings()):
    model = AllPoleModel(P ** 3, (P ** 3, 3 * P ** 2, 3 * P))
    identity = SosFilter(np.array([[1.0, 0, 0, 1.0, 0, 0]]))
    return AdaptiveTwoStageCompensator(
        TwoStageCompensator(ModelFeedforward([model], DT), [identity]), settings, DT)


def drive(comp, plant, duration=20.0, amplitude=2e-3, noise=1.6e-5, seed=0,
          frequencies=(0.7, 1.9, 3.7), weights=(1.0, 0.5, 0.25)):
    """x_d a sum of sines (default 0.7, 1.9, 3.7 Hz); ``plant(k, commands)`` gives x_m; the
    sensor adds white noise. Returns x_d and the true x_m."""
    rng = np.random.default_rng(seed)
    n = int(duration / DT)
    t = np.arange(n) * DT
    w = 2 * np.pi * np.array(frequencies)
    amp = amplitude * np.array(weights)
    x = (amp * np.sin(np.outer(t, w))).sum(axis=1)
    v = (amp * w * np.cos(np.outer(t, w))).sum(axis=1)
    a = -(amp * w ** 2 * np.sin(np.outer(t, w))).sum(axis=1)
    u, xm = np.zeros(n), np.zeros(n)
    for k in range(n):
        u[k] = comp.step(InterfaceMotion(k, x[k:k + 1], v[k:k + 1], a[k:k + 1]))[0]
        xm[k] = plant(k, u)
        comp.observe(Measurement(k, np.array([xm[k] + noise * rng.standard_normal()]),
                                 np.zeros(1)))
    return x, xm


def delayed(gain, steps):
    return lambda k, u: gain * u[k - steps] if k >= steps else 0.0


def test_a_known_gain_and_delay_error_is_recovered():
    """The loop 5 % weak and 8 steps (1.95 ms) late: the fixed stages track 8 % off; the
    correction finds 1/0.95 and the delay and brings the true error under 0.5 %."""
    comp = near_identity()
    xd, xm = drive(comp, delayed(0.95, 8))
    g, tau, _ = comp.coefficients[0]
    assert g == pytest.approx(1 / 0.95, rel=0.01)
    assert 1.5e-3 < tau < 2.1e-3  # 1.95 ms less what the near-identity first stage leads
    late = slice(len(xd) // 2, None)
    rms = lambda e: np.sqrt(np.mean(e ** 2))  # noqa: E731
    assert rms(xm[late] - xd[late]) / rms(xd[late]) < 0.005
    fixed_xd, fixed_xm = drive(near_identity(AdaptationSettings(min_rms=1.0)),
                               delayed(0.95, 8))  # never excited enough: the fixed stages
    assert rms(fixed_xm[late] - fixed_xd[late]) / rms(fixed_xd[late]) > 0.05
    assert not comp.frozen[0] and comp.updates[0] > 0


def test_below_the_excitation_floor_it_holds():
    comp = near_identity()
    drive(comp, delayed(0.95, 8), duration=5.0, amplitude=2e-5)  # RMS far below 0.1 mm
    assert comp.updates[0] == 0
    np.testing.assert_array_equal(comp.coefficients[0], [1.0, 0.0, 0.0])


def fixed_stages():
    """The two fixed stages of :func:`near_identity`, on their own."""
    model = AllPoleModel(P ** 3, (P ** 3, 3 * P ** 2, 3 * P))
    return TwoStageCompensator(ModelFeedforward([model], DT),
                               [SosFilter(np.array([[1.0, 0, 0, 1.0, 0, 0]]))])


def test_a_correction_beyond_its_bounds_is_clipped_frozen_and_falls_back():
    """Half the gain needs g = 2: it is held at 1.1 and, after a window there, frozen; then
    it returns to what is known to be good, the fixed stages' own command (issue 22, 6)."""
    comp, fixed = near_identity(AdaptationSettings(window=1.0)), fixed_stages()
    t = np.arange(int(8.0 / DT)) * DT
    x = 2e-3 * np.sin(2 * np.pi * 1.9 * t) + 1e-3 * np.sin(2 * np.pi * 0.7 * t)
    v, a = np.gradient(x, DT), np.gradient(np.gradient(x, DT), DT)
    u, u_fixed, gain = (np.zeros(len(t)) for _ in range(3))
    frozen_at = None
    for k in range(len(t)):
        motion = InterfaceMotion(k, x[k:k + 1], v[k:k + 1], a[k:k + 1])
        u[k], u_fixed[k] = comp.step(motion)[0], fixed.step(motion)[0]
        comp.observe(Measurement(k, np.array([0.5 * u[k - 4] if k >= 4 else 0.0]),
                                 np.zeros(1)))
        gain[k] = comp.coefficients[0, 0]
        if frozen_at is None and comp.frozen[0]:
            frozen_at = k
    assert frozen_at is not None and 'bounds' in comp.frozen_reason[0]
    assert gain[frozen_at - 1] == pytest.approx(1.1)   # held at its bound until then
    state = comp.diagnostics(['actuator_1'])
    assert 'bounds' in state['actuator_1.adaptive_frozen']
    # 0.25 s later a third of the way back, 2 s later the fixed stages' command
    quarter = frozen_at + int(0.25 / DT)
    assert gain[quarter] - 1 == pytest.approx(0.1 * np.exp(-1), rel=0.05)
    late = slice(frozen_at + int(2.0 / DT), None)
    assert np.max(np.abs(u[late] - u_fixed[late])) < 1e-3 * np.max(np.abs(u_fixed))
    np.testing.assert_allclose(comp.coefficients[0], [1.0, 0.0, 0.0], atol=1e-3)


def test_outside_its_band_the_correction_leaves_the_fixed_stages_alone():
    """The loop 5 % weak and 8 steps late: with motion inside the band the correction finds
    it; with a fifth of x_d's power at 25 Hz (a broadband test) it stays at identity, the
    fixed stages' command, and says how long (issue 22, part 6)."""
    inside = near_identity()
    drive(inside, delayed(0.95, 8), duration=6.0)
    assert inside.updates[0] > 0 and inside.outside_steps[0] == 0
    comp = near_identity()
    drive(comp, delayed(0.95, 8), duration=6.0, frequencies=(0.7, 1.9, 3.7, 25.0),
          weights=(1.0, 0.5, 0.25, 0.6))
    assert comp.updates[0] == 0 and not comp.frozen[0]
    np.testing.assert_array_equal(comp.coefficients[0], [1.0, 0.0, 0.0])
    outside = comp.diagnostics(['a'])['a.adaptive_outside_band_steps']
    assert outside == comp.outside_steps[0] > 0.8 * int(6.0 / DT)


def test_a_fit_that_explains_nothing_freezes():
    """A response unrelated to the command (a broken sensor cable picking up a 2.3 Hz hum):
    the fit's residual is near 100 %, the correction freezes at identity."""
    comp = near_identity()
    drive(comp, lambda k, u: 1e-3 * np.sin(2 * np.pi * 2.3 * k * DT), duration=5.0)
    assert comp.frozen[0] and 'residual' in comp.frozen_reason[0]
    assert abs(comp.coefficients[0, 0] - 1) < 0.1


def drive_through_the_stroke_limit(comp, notify, duration=16.0, seed=0):
    """The loop 5 % weak and 8 steps late, x_d swelling to 2.5x its size around 8 s (a
    record's strong-motion pulse) through a 4 mm stroke limit; the safety stage tells the
    compensator what it clipped when ``notify``. Returns the gain of every step."""
    limiter = CommandLimiter(ActuatorLimits(stroke=4e-3), DT)
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration / DT)) * DT
    w = 2 * np.pi * np.array((0.7, 1.9, 3.7))
    x = (1 + 1.5 * np.exp(-((t - 8) / 0.5) ** 2)) * \
        (2e-3 * np.array((1, 0.5, 0.25)) * np.sin(np.outer(t, w))).sum(axis=1)
    v = np.gradient(x, DT)
    a = np.gradient(v, DT)
    u, gain = np.zeros(len(t)), np.zeros(len(t))
    for k in range(len(t)):
        u[k:k + 1], acted = limiter.apply(
            k, comp.step(InterfaceMotion(k, x[k:k + 1], v[k:k + 1], a[k:k + 1])), np.zeros(1))
        if notify and acted.any():
            comp.limited(acted.any(axis=1))
        xm = 0.95 * u[k - 8] if k >= 8 else 0.0
        comp.observe(Measurement(k, np.array([xm + 1.6e-5 * rng.standard_normal()]),
                                 np.zeros(1)))
        gain[k] = comp.coefficients[0, 0]
    assert limiter.events.counts['stroke'][0] > 1000  # the pulse was clipped for 0.25 s+
    return gain


def test_it_holds_while_the_safety_stage_clips():
    """A clipped stretch answers commands the correction did not ask for: told of it, the
    correction holds through it and stays at the loop's inverse; not told, it is driven to
    its bound and frozen there for the rest of the run."""
    comp = near_identity()
    gain = drive_through_the_stroke_limit(comp, notify=True)
    assert np.abs(gain[int(6 / DT):] - 1 / 0.95).max() < 0.002
    assert not comp.frozen[0] and comp.held_steps[0] > comp.window_steps
    assert comp.diagnostics(['a'])['a.adaptive_held_steps'] == comp.held_steps[0]
    blind = near_identity()
    drive_through_the_stroke_limit(blind, notify=False)
    assert blind.frozen[0] and abs(blind.coefficients[0, 0] - 1 / 0.95) > 0.02


def two_stage_parameters(tmp_path, **adaptation):
    """The nominal benchmark first stage with a known second stage and lead, as a file."""
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    model = ErrorModel((SecondOrderSection(500.0, 0.6, 420.0, 0.45),), DT)
    params.update({'algorithm': 'adaptive_two_stage',
                   'second_stage.actuator_1.sos': [float(v) for v in
                                                   model.inverse_sos().ravel()],
                   'second_stage.actuator_1.lead': 1.0e-3,
                   **{f'adaptation.{k}': v for k, v in adaptation.items()}})
    path = tmp_path / 'adaptive.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(params)}}))
    return params, path


def test_parameters_are_checked(tmp_path):
    params, _ = two_stage_parameters(tmp_path)
    for key, value, words in (('adaptation.window', 0.0, 'window'),
                              ('adaptation.gain_range', 1.5, 'gain_range'),
                              ('adaptation.max_lead', 'soon', 'max_lead'),
                              ('adaptation.band', 0.0, 'band'),
                              ('adaptation.band', 3000.0, 'Nyquist'),
                              ('adaptation.max_power_above', 1.5, 'share of the power'),
                              ('adaptation.fallback', -1.0, 'fallback'),
                              ('second_stage.actuator_1.lead', 1.0, 'lead'),
                              # a negative delay would make the command lag (issue 22, 7)
                              ('second_stage.actuator_1.lead', -1e-3, r'lead must be a delay '
                               r'in 0\.\.0\.05 s')):
        for algorithm in ('two_stage', 'adaptive_two_stage')[key.startswith('adapt'):]:
            with pytest.raises(CompensatorConfigError, match=words):
                make_compensator(algorithm, {**params, key: value}, ['actuator_1'], DT)


@pytest.mark.parametrize('algorithm', ['two_stage', 'adaptive_two_stage'])
def test_a_second_stage_designed_at_another_rate_is_refused_naming_both(tmp_path, algorithm):
    """The sections are digital (Tustin at the identification's dt): at another loop rate
    their frequencies move (a 4096 Hz file at 1024 Hz ran with J4 51 % against 8.4 %)."""
    params, _ = two_stage_parameters(tmp_path)
    params = {**params, 'algorithm': algorithm, 'second_stage.actuator_1.dt': DT}
    make_compensator(algorithm, params, ['actuator_1'], DT)   # at its own rate
    with pytest.raises(CompensatorConfigError) as err:
        make_compensator(algorithm, params, ['actuator_1'], 1 / 1024)
    for words in ('second_stage.actuator_1', f'{1 / DT:g} Hz', '1024 Hz', 'identify'):
        assert words in str(err.value)
    with pytest.raises(CompensatorConfigError, match='dt must be a number'):
        make_compensator(algorithm, {**params, 'second_stage.actuator_1.dt': 'fast'},
                         ['actuator_1'], DT)


def test_a_run_configuration_at_another_rate_than_its_file_is_refused_when_read(tmp_path):
    params, path = two_stage_parameters(tmp_path)
    params['second_stage.actuator_1.dt'] = DT
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nest(params)}}))
    values = dict(config_with(path).values)
    values['dt'] = 1 / 1024
    with pytest.raises(ConfigError, match='1024 Hz'):
        validate(values, 'slow loop')


def config_with(path, duration=1.5, **plant):
    """Benchmark case 1 under band-limited ground noise (0.3-10 Hz), which excites the
    adaptation from the start (El Centro's record starts after 5 s)."""
    values = dict(short_config('benchmark_el_centro', duration=duration,
                               ground_motion__source='blwn', ground_motion__f_min=0.3,
                               ground_motion__f_max=10.0, ground_motion__rms=2.0,
                               ground_motion__seed=7).values)
    values['compensator'] = {'algorithm': 'adaptive_two_stage', 'parameters': str(path)}
    values['plant'] = {**values['plant'], **plant}
    return validate(values, 'adaptive test')


def test_batch_rows_equal_single_offline_runs(tmp_path):
    params, path = two_stage_parameters(tmp_path, window=0.25, min_rms=0.0)
    cfg = config_with(path)
    comps = {alg: {**params, 'algorithm': alg} for alg in ('two_stage', 'adaptive_two_stage')}
    rows = run_batch(cfg, batch_grid(comps, [None, 5]), keep_signals=True, progress=False)
    for row in rows:
        values = dict(cfg.values)
        values['compensator'] = {'algorithm': row.algorithm, 'parameters': str(path)}
        values['plant'] = {**values['plant'], 'perturbation_seed': row.perturbation_seed}
        rec = run_offline(validate(values, 'single'), progress=False)
        for mine, theirs in ((row.command, rec.command), (row.measured, rec.measured_position),
                             (row.true_position, rec.true_position)):
            assert np.max(np.abs(mine - theirs)) <= 1e-9 * np.max(np.abs(theirs))
    # the adaptation did act
    assert np.max(np.abs(rows[2].command - rows[0].command)) > 0


def test_ros_lockstep_equals_offline_and_reports_the_adaptation(tmp_path, domain_id):
    _, path = two_stage_parameters(tmp_path, window=0.25, min_rms=0.0)
    cfg = config_with(path)
    result = run_graph(cfg, tmp_path / 'run', domain_id=domain_id, quiet=True)
    assert result.exit_codes['numerical_substructure'] == 0, \
        result.logs['numerical_substructure'].read_text()
    recorded = read_recording(result.recording)
    assert_same_run(recorded, run_offline(cfg, progress=False))
    reports = [d['values'] for d in recorded.diagnostics if d['name'].endswith('compensator')]
    assert reports and int(reports[-1]['actuator_1.adaptive_updates']) > 0


def test_a_frozen_adaptation_is_a_report_warning(tmp_path):
    _, path = two_stage_parameters(tmp_path, window=0.25, min_rms=0.0, max_residual=1e-6)
    rec = run_offline(config_with(path, duration=1.0), progress=False)
    warnings = run_warnings(rec)
    assert any('actuator_1: the adaptive correction froze' in w for w in warnings), warnings
    # a batch row says it too, and rths compare's warnings (issue 22, part 4)
    from rths_bringup.compare import run_warnings_of
    params = {**read_parameter_file(path), 'algorithm': 'adaptive_two_stage'}
    row, = run_batch(config_with(path, duration=1.0),
                     batch_grid({'adaptive_two_stage': params}, [None]), progress=False)
    reason = row.compensator['actuator_1.adaptive_frozen']
    frozen, = [d['values']['actuator_1.adaptive_frozen'] for d in rec.diagnostics
               if 'actuator_1.adaptive_frozen' in d['values']]
    assert reason == frozen
    run = {'case': 'benchmark_case_1', 'record': 'blwn', 'algorithm': 'adaptive_two_stage',
           'perturbation_seed': None, 'realization': 0, 'unstable_step': None,
           'limits': row.limits, 'frozen': {'actuator_1': reason}}
    said, = run_warnings_of([run])
    assert said.startswith('benchmark_case_1/blwn adaptive_two_stage: the adaptive correction '
                           'froze in 1 of 1 runs, the first on the nominal plant') and reason in said


def test_the_curvature_term_does_not_turn_acceleration_noise_into_command_rate():
    """kappa's basis holds the first stage's jerk, the backward difference of a_d, which
    carries the load cell's noise through the NS. At kappa's bound, unfiltered, it moved the
    command by up to 0.2 m/s on the benchmark (the velocity limit is 0.3 m/s)."""
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    params['second_stage.actuator_1.sos'] = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    noise = np.random.default_rng(3).normal(0.0, 2.2e-3, 8192)  # a_d of 2.18 N on ~1 t
    rates = {}
    for kappa in (0.0, 2.5e-5):
        comp = make_compensator('adaptive_two_stage', params, ['actuator_1'], DT)
        comp.coefficients[:] = [1.0, 0.0, kappa]
        u = np.array([comp.step(InterfaceMotion(k, np.zeros(1), np.zeros(1), a[None]))[0]
                      for k, a in enumerate(noise)])
        rates[kappa] = np.std(np.diff(u)) / DT
    assert rates[2.5e-5] < 1.1 * rates[0.0]


def test_a_broadband_motion_does_not_drive_the_adaptation_off():
    """Motion up to 26 Hz, above the curvature term's low-pass (20 Hz), through a loop the
    fixed stages already match: the correction stays at identity. The fit's target is the
    motion the command realizes (curvature low-passed as in the command); with the
    unfiltered a_d as target the filter's phase biased the fit and it ran to its bounds
    (rths validate's W20-C30 cases froze there)."""
    comp = near_identity()
    drive(comp, delayed(1.0, 0), duration=12.0, amplitude=2.5e-4,
          frequencies=(2.0, 9.0, 17.0, 26.0), weights=(1.0, 1.0, 1.0, 1.0))
    assert not comp.frozen[0], comp.frozen_reason
    g, tau, kappa = comp.coefficients[0]
    # the old target left kappa at 1.0e-6 s^2 here (and ran it to its bound in validate)
    assert abs(g - 1) < 0.01 and abs(tau) < 5e-4 and abs(kappa) < 3e-7
