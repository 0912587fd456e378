"""The FF-FB loop (rths_compensator.feedback): LQR and Kalman gains against the scalar closed
forms, the estimate converging, the loop against an independent closed-loop simulation,
the design checks and the anti-windup."""
import dataclasses

import numpy as np
import pytest
import scipy.signal
from rths_compensator.feedback import (FeedbackDesignError, FeedbackLoop, FeedbackSettings,
                                       check_design, design_feedback, discrete_plant,
                                       kalman_gain, lqr_gain)
from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
from rths_compensator.parameters import read_parameter_file, resolve_parameter_file
from rths_compensator.registry import CompensatorConfigError, make_compensator
from rths_msgs_py.signals import InterfaceMotion, Measurement

DT = 1 / 1024
#: the benchmark rig's nominal G_m (feedforward_benchmark_nominal.yaml)
BENCHMARK = AllPoleModel(2953207.83, (2931181.57, 72688.412, 275.53627))


def scalar_riccati(a: float, b: float, q: float, r: float) -> float:
    """The positive root of s = q + a^2 s - (a b s)^2 / (r + b^2 s)."""
    p = r * (1 - a * a) - q * b * b
    return (-p + np.sqrt(p * p + 4 * b * b * q * r)) / (2 * b * b)


@pytest.mark.parametrize('a, b, q, r', [(0.9, 0.5, 2.0, 1.0), (1.2, 1.0, 1.0, 0.1),
                                        (0.99, 0.01, 100.0, 1.0)])
def test_the_lqr_and_kalman_gains_of_a_scalar_plant_are_the_closed_forms(a, b, q, r):
    s = scalar_riccati(a, b, q, r)
    k = lqr_gain(np.array([[a]]), np.array([b]), np.array([[q]]), r)
    np.testing.assert_allclose(k, [a * b * s / (r + b * b * s)], rtol=1e-10)
    # the filter's a priori covariance solves the dual equation: (a, c, b^2 w, v)
    c, w, v = b, q, r
    p = scalar_riccati(a, c, 1.0 * w, v)
    m = kalman_gain(np.array([[a]]), np.array([1.0]), np.array([c]), w, v)
    np.testing.assert_allclose(m, [p * c / (c * c * p + v)], rtol=1e-10)
    assert abs(a - b * k[0]) < 1.0 and abs(a * (1 - m[0] * c)) < 1.0   # both stabilize


def motions(xd: np.ndarray) -> list[InterfaceMotion]:
    v = np.gradient(xd, DT)
    a = np.gradient(v, DT)
    return [InterfaceMotion(k, xd[k:k + 1], v[k:k + 1], a[k:k + 1]) for k in range(len(xd))]


def run_on_model(loop, design, xd: np.ndarray, x0=None, clip: float | None = None):
    """Step ``loop`` against the design's own discrete plant (command k held over
    [t_{k-1}, t_k), measurement k = C x(t_k), step 0 only samples), optionally clipping the
    command at +-``clip`` as a safety stage would (and telling the loop)."""
    x = np.zeros(len(design.B)) if x0 is None else np.array(x0, dtype=float)
    commands, measured, states, estimates = [], [], [], []
    for motion in motions(xd):
        u = loop.step(motion)
        if clip is not None and abs(u[0]) > clip:
            u = np.clip(u, -clip, clip)
            loop.limited(np.array([True]))
        if motion.step > 0:
            x = design.A @ x + design.B * u[0]
        y = design.C @ x
        loop.observe(Measurement(motion.step, np.array([y]), np.zeros(1)))
        commands.append(u[0])
        measured.append(y)
        states.append(x.copy())
        if isinstance(loop, FeedbackLoop):
            estimates.append(loop.state.estimate[0, :len(x)].copy())
    return np.array(commands), np.array(measured), np.array(states), np.array(estimates)


def sine(seconds: float = 2.0, amplitude: float = 2e-3, hz: float = 2.0) -> np.ndarray:
    t = np.arange(int(seconds / DT)) * DT
    return amplitude * np.sin(2 * np.pi * hz * t) * np.minimum(t / 0.5, 1.0)


@pytest.mark.parametrize('kind', ['lqg', 'lqi'])
def test_the_loop_is_an_independent_closed_loop_simulation_of_the_model(kind):
    """The kernels' loop against scipy.signal.dlsim of plant and controller (the design's
    state space) driven by the feedforward's command and the desired displacement."""
    design = design_feedback(BENCHMARK, FeedbackSettings(kind), DT)
    loop = FeedbackLoop(ModelFeedforward([BENCHMARK], DT), [design])
    xd = sine()
    _, measured, _, _ = run_on_model(loop, design, xd)
    feedforward = ModelFeedforward([BENCHMARK], DT)
    u_ff = np.array([feedforward.step(m)[0] for m in motions(xd)])
    # state [x(t_j), controller w_j]; inputs [u_ff of command j + 1, x_d(t_j)]; y = C x
    ac, bc, cc, dc = design.controller()
    a, b, c = design.A, design.B, design.C
    n, m = len(b), len(bc)
    big_a = np.block([[a + dc * np.outer(b, c), np.outer(b, cc)], [np.outer(bc, c), ac]])
    big_b = np.zeros((n + m, 2))
    big_b[:n, 0], big_b[:n, 1], big_b[n:, 1] = b, -dc * b, -bc
    big_c = np.concatenate([c, np.zeros(m)])[None]
    inputs = np.column_stack([np.append(u_ff[1:], 0.0), xd])
    _, y, _ = scipy.signal.dlsim((big_a, big_b, big_c, np.zeros((1, 2)), DT), inputs)
    np.testing.assert_allclose(measured, y[:, 0], rtol=0,
                               atol=1e-9 * np.max(np.abs(xd)))
    # and the feedback did something: the tracking error differs from the feedforward's
    assert np.max(np.abs(measured - xd)) > 0


def test_the_estimate_converges_on_noise_free_data():
    """From an unknown initial state (the model's, no noise), the estimate meets it."""
    design = design_feedback(BENCHMARK, FeedbackSettings('lqg'), DT)
    loop = FeedbackLoop(ModelFeedforward([BENCHMARK], DT), [design])
    x0 = np.linalg.solve(np.eye(3) - design.A, design.B) * 1e-3   # a static 1 mm state
    _, _, states, estimates = run_on_model(loop, design, np.zeros(600), x0=x0)
    error = np.linalg.norm(states - estimates, axis=1) / np.linalg.norm(x0)
    assert error[0] > 0.1                   # it starts far off
    assert error[-1] < 1e-9 and np.all(np.diff(error[-100:]) <= 1e-15)
    assert np.linalg.norm(states[-1]) < 1e-3 * np.linalg.norm(x0)   # and the loop regulated


def test_lqi_removes_a_static_gain_error_that_lqg_and_the_feedforward_leave():
    plant = discrete_plant(AllPoleModel(0.95 * BENCHMARK.b0, BENCHMARK.a), DT)  # 5 % weak
    errors = {}
    for kind in ('none', 'lqg', 'lqi'):
        feedforward = ModelFeedforward([BENCHMARK], DT)
        design = design_feedback(BENCHMARK, FeedbackSettings('lqg' if kind == 'none' else kind),
                                 DT)
        loop = feedforward if kind == 'none' else FeedbackLoop(feedforward, [design])
        as_plant = dataclasses.replace(design, A=plant[0], B=plant[1], C=plant[2])
        xd = np.full(3000, 1e-3) * np.minimum(np.arange(3000) * DT / 0.5, 1.0)
        _, measured, _, _ = run_on_model(loop, as_plant, xd)
        errors[kind] = abs(measured[-1] - xd[-1]) / xd[-1]
    assert 0.04 < errors['none'] < 0.06                 # the plant's 5 %
    assert errors['lqg'] < errors['none']
    assert errors['lqi'] < 1e-3 < errors['lqg']         # the integral takes it out


def test_a_design_that_destabilizes_its_loop_or_leaves_too_little_margin_is_refused():
    settings = FeedbackSettings('lqi')
    design = design_feedback(BENCHMARK, settings, DT)
    assert design.figures['stable'] and design.figures['gain_margin_db'] > 6
    # the sensor noise in the command (its H2 norm) is what white noise through the loop gives
    noise = np.random.default_rng(3).standard_normal(200_000) * settings.sensor_noise
    a_cl, b_n, c_u, d_u = design.closed_loop()
    _, u, _ = scipy.signal.dlsim((a_cl, b_n[:, None], c_u[None], [[d_u]], DT), noise)
    np.testing.assert_allclose(np.std(u), design.figures['command_noise_rms'], rtol=0.02)
    # the same controller on a plant ten times as strong: its loop is unstable
    strong = discrete_plant(AllPoleModel(10 * BENCHMARK.b0, BENCHMARK.a), DT)
    wrong = dataclasses.replace(design, A=strong[0], B=strong[1], C=strong[2], figures={})
    from rths_compensator.feedback import loop_figures
    wrong.figures.update(loop_figures(wrong, settings.sensor_noise))
    assert not wrong.figures['stable']
    with pytest.raises(FeedbackDesignError, match='unstable'):
        check_design(wrong, settings, 'actuator_1')
    with pytest.raises(FeedbackDesignError, match=r'actuator_1: gain margin .* dB .* below '
                                                  r'feedback.min_gain_margin 40 dB'):
        design_feedback(BENCHMARK, dataclasses.replace(settings, min_gain_margin=40.0), DT,
                        'actuator_1')


def test_the_integral_holds_while_the_safety_stage_clips():
    design = design_feedback(BENCHMARK, FeedbackSettings('lqi'), DT)
    xd = np.concatenate([np.full(1500, 2e-3), np.zeros(1500)])   # beyond a 1 mm stroke first
    overshoot = {}
    for told in (True, False):
        loop = FeedbackLoop(ModelFeedforward([BENCHMARK], DT), [design])
        if not told:   # a safety stage that clips without saying so
            loop.limited = lambda changed: None
        integrals, errors = [], []
        x = np.zeros(3)
        for motion in motions(xd):
            u = loop.step(motion)
            if abs(u[0]) > 1e-3 and motion.step < 1500:
                u = np.clip(u, -1e-3, 1e-3)
                loop.limited(np.array([True]))
            if motion.step > 0:
                x = design.A @ x + design.B * u[0]
            loop.observe(Measurement(motion.step, np.array([design.C @ x]), np.zeros(1)))
            integrals.append(loop.state.integral[0])
            errors.append(design.C @ x - motion.position[0])
        if told:
            assert np.ptp(integrals[200:1500]) < 1e-12   # held while clipped
        else:
            # wound up: about the 1 mm it cannot reach, for the 1.3 s
            assert abs(integrals[1499] - integrals[200]) > 0.5 * 1.3 * 1e-3
        overshoot[told] = np.max(np.abs(errors[1750:]))   # 0.25 s after the clipping ended
    assert overshoot[True] < 0.35 * overshoot[False]   # the wound-up integral it avoids


def test_the_registry_builds_and_refuses_feedback():
    params = read_parameter_file(resolve_parameter_file('feedforward_benchmark_nominal.yaml'))
    names = ['actuator_1']
    loop = make_compensator('feedforward_lqi', params, names, DT)
    assert isinstance(loop, FeedbackLoop) and loop.uses_measurement
    same = make_compensator('feedforward', {**params, 'feedback.kind': 'lqi'}, names, DT)
    assert same.designs[0].K.tolist() == loop.designs[0].K.tolist()
    for algorithm, extra, message in [
            ('polynomial', {'feedback.kind': 'lqg', 'delay.actuator_1': 0.02}, 'adds to one of'),
            ('feedforward_lqi', {'feedback.kind': 'lqg'}, 'contradicts'),
            ('feedforward', {'feedback.kind': 'pid'}, 'feedback.kind must be one of'),
            ('feedforward_lqg', {'feedback.error_weight': 0.0}, 'feedback.error_weight'),
            ('feedforward_lqg', {'feedback.min_gain_margin': 60.0}, 'gain margin')]:
        with pytest.raises(CompensatorConfigError, match=message):
            make_compensator(algorithm, {**params, **extra}, names, DT)


def test_a_measurement_after_the_next_command_is_counted_and_not_used():
    """Real time: measurement k arrives after command k + 1 went out. The estimate has
    advanced on the model; correcting it with an older sample would be a step off."""
    design = design_feedback(BENCHMARK, FeedbackSettings('lqi'), DT)
    loop = FeedbackLoop(ModelFeedforward([BENCHMARK], DT), [design])
    steps = motions(sine(0.1))
    loop.step(steps[0])
    loop.observe(Measurement(0, np.zeros(1), np.zeros(1)))
    loop.step(steps[1])
    loop.step(steps[2])                       # measurement 1 has not come
    before = loop.state.estimate.copy(), loop.state.prediction.copy()
    loop.observe(Measurement(1, np.array([1e-3]), np.zeros(1)))   # now it does: late
    assert loop.diagnostics(['actuator_1'])['actuator_1.feedback_late'] == 1
    np.testing.assert_array_equal(loop.state.estimate, before[0])
    np.testing.assert_array_equal(loop.state.prediction, before[1])
    loop.observe(Measurement(2, np.array([1e-3]), np.zeros(1)))   # the newest: used
    assert not np.array_equal(loop.state.estimate, before[0])


def test_the_feedforward_inside_measures_its_own_share_of_the_response():
    """An adaptive feedforward fits the loop it sees: inside the feedback it is given x_m
    less the model's response to the feedback commands, which on the model itself is the
    response to the feedforward's commands alone."""
    design = design_feedback(BENCHMARK, FeedbackSettings('lqi'), DT)
    loop = FeedbackLoop(ModelFeedforward([BENCHMARK], DT), [design])
    xd = sine()
    x, own = np.zeros(3), np.zeros(3)
    feedforward = ModelFeedforward([BENCHMARK], DT)
    shares, alone, measured = [], [], []
    for motion in motions(xd):
        u, u_ff = loop.step(motion), feedforward.step(motion)
        if motion.step > 0:
            x = design.A @ x + design.B * u[0]
            own = design.A @ own + design.B * u_ff[0]
        measured.append(design.C @ x)
        loop.observe(Measurement(motion.step, np.array([measured[-1]]), np.zeros(1)))
        shares.append(loop.state.feedforward_share[0])
        alone.append(design.C @ own)
    np.testing.assert_allclose(shares, alone, rtol=0, atol=1e-12 * np.max(np.abs(xd)))
    # and the feedback did move the measurement (by a few um here)
    assert np.max(np.abs(np.array(measured) - shares)) > 1e-3 * np.max(np.abs(xd))
