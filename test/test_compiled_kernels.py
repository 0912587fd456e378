"""The compiled kernels (rths_msgs_py.compiled) give the numpy code's numbers, bit for bit,
and are what runs where numba is installed (it is, from requirements.txt)."""
import numpy as np
import pytest
import scipy.signal
from rths_actuator_sim import actuator as actuator_module
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig
from rths_compensator import feedforward, two_stage, windowed_fit
from rths_compensator.feedforward import PolynomialFeedforward
from rths_compensator.two_stage import SosFilter
from rths_compensator.windowed_fit import WindowedInverseFit
from rths_msgs_py import compiled
from rths_msgs_py import limits as limits_module
from rths_msgs_py.limits import LIMIT_KINDS, ActuatorLimits, CommandLimiter
from rths_msgs_py.signals import InterfaceMotion


def test_the_kernels_are_compiled_here():
    pytest.importorskip('numba')
    assert compiled.ENABLED, 'numba imports but RTHS_COMPILED=0 turned the kernels off'
    assert two_stage._SOS_STEP is not None and windowed_fit._WINDOW_ADD is not None
    WindowedInverseFit(2, 1 / 1024, 16, 20.0)   # compiles both kernels when it is built
    assert two_stage._SOS_STEP.signatures and windowed_fit._WINDOW_ADD.signatures


def random_cascade(rng, sections, leading=()):
    """Stable normalized sections: poles and zeros inside the unit circle."""
    out = np.empty(leading + (sections, 6))
    for index in np.ndindex(*leading, sections):
        zr, pr = rng.uniform(0.1, 0.95, 2)
        zt, pt = rng.uniform(0, np.pi, 2)
        b = rng.uniform(0.5, 2.0) * np.poly([zr * np.exp(1j * zt), zr * np.exp(-1j * zt)]).real
        a = np.poly([pr * np.exp(1j * pt), pr * np.exp(-1j * pt)]).real
        out[index] = np.concatenate([b, a])
    return out


def run_both(monkeypatch, module, name, fast_step, reference_step, inputs):
    """Each input through the object built with the kernel and the one built without, the
    module's kernel set accordingly for each call."""
    kernel = getattr(module, name)
    assert kernel is not None or not compiled.ENABLED
    out = []
    for x in inputs:
        monkeypatch.setattr(module, name, kernel)
        a = fast_step(x)
        monkeypatch.setattr(module, name, None)
        out.append((a, reference_step(x)))
    return out


@pytest.mark.parametrize('sections, shape, per_signal', [
    (1, (), False), (2, (5,), False), (3, (2, 3), False), (3, (4,), True)])
def test_a_filter_steps_the_same_compiled_and_in_numpy(monkeypatch, sections, shape,
                                                       per_signal):
    rng = np.random.default_rng(sections)
    sos = random_cascade(rng, sections, shape if per_signal else ())
    fast, reference = SosFilter(sos, shape), SosFilter(sos, shape)
    inputs = rng.standard_normal((300,) + shape) * 10.0 ** rng.integers(-6, 3, (300,) + shape)
    for y_fast, y_ref in run_both(monkeypatch, two_stage, '_SOS_STEP', fast.step,
                                  reference.step, inputs):
        assert np.shape(y_fast) == np.shape(y_ref)
        np.testing.assert_array_equal(y_fast, y_ref)
    np.testing.assert_array_equal(fast._z, reference._z)
    assert np.abs(fast._z).max() > 0


def test_the_windowed_fit_sums_the_same_compiled_and_in_numpy(monkeypatch):
    dt, m, window = 1 / 1024, 3, 50
    fast, reference = (WindowedInverseFit(m, dt, window, 20.0) for _ in range(2))
    rng = np.random.default_rng(3)
    t = np.arange(3 * window + 17) * dt
    x = np.sin(2 * np.pi * np.outer(t, [1.0, 3.0, 7.0])) * [1e-3, 2e-3, 5e-4]
    u = 1.02 * x + 1e-6 * rng.standard_normal(x.shape)
    # the numpy path of add also filters in numpy: its filter's kernel off with it
    sos_kernel = two_stage._SOS_STEP

    def fast_add(pair):
        monkeypatch.setattr(two_stage, '_SOS_STEP', sos_kernel)
        fast.add(*pair)

    def reference_add(pair):
        monkeypatch.setattr(two_stage, '_SOS_STEP', None)
        reference.add(*pair)

    run_both(monkeypatch, windowed_fit, '_WINDOW_ADD', fast_add, reference_add, zip(u, x))
    for name in ('_xtx', '_xty', '_yty', '_rows', '_targets', '_uf', '_xf'):
        np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name),
                                      err_msg=name)
    assert fast.ready and np.all(np.isfinite(fast.solve()))
    np.testing.assert_array_equal(fast.solve(), reference.solve())


def test_a_butterworth_filters_like_scipy():
    """The kernel is a filter at all: scipy's sosfilt on the same samples."""
    sos = scipy.signal.butter(4, 30.0, fs=1024.0, output='sos')
    x = np.random.default_rng(0).standard_normal((400, 2))
    f = SosFilter(sos, (2,))
    y = np.array([f.step(row) for row in x])
    np.testing.assert_allclose(y, scipy.signal.sosfilt(sos, x, axis=0), rtol=1e-12, atol=1e-15)


def test_the_limiter_clips_and_counts_the_same_compiled_and_in_numpy(monkeypatch):
    limits = ActuatorLimits(stroke=5e-3, velocity=0.2, force=1000.0)
    dt, n = 1 / 1024, 6
    fast, reference = CommandLimiter(limits, dt, n), CommandLimiter(limits, dt, n)
    rng = np.random.default_rng(5)
    commands = np.cumsum(rng.standard_normal((400, n)) * 4e-4, axis=0)   # past the stroke
    commands[rng.random(commands.shape) < 0.03] = np.nan
    forces = rng.uniform(-1300.0, 1300.0, commands.shape)                 # past the force

    def step(limiter):
        return lambda k: limiter.apply(int(k), commands[k], forces[k])

    acted_steps = 0
    for (u_fast, acted_fast), (u_ref, acted_ref) in run_both(
            monkeypatch, limits_module, '_CLIP', step(fast), step(reference),
            range(len(commands))):
        np.testing.assert_array_equal(u_fast, u_ref)
        np.testing.assert_array_equal(acted_fast, acted_ref)
        acted_steps += bool(acted_ref.any())
    assert acted_steps > 50  # every limit had its turn
    for kind in fast.events.counts:
        assert fast.events.counts[kind].sum() > 0
        np.testing.assert_array_equal(fast.events.counts[kind], reference.events.counts[kind])
        np.testing.assert_array_equal(fast.events.first_step[kind],
                                      reference.events.first_step[kind])


def test_the_plant_bank_steps_the_same_compiled_and_in_numpy(monkeypatch):
    configs = [ActuatorConfig(perturbation_seed=s, noise_seed=i)
               for i, s in enumerate((None, 1, 2, 3))]
    dt = 1 / 1024
    fast, one_call = ActuatorBank(configs, dt), actuator_module._LINEAR_STEP
    assert fast._one_call == compiled.ENABLED   # the one-call kernel against numpy
    monkeypatch.setattr(actuator_module, '_LINEAR_STEP', None)
    reference = ActuatorBank(configs, dt)
    monkeypatch.setattr(actuator_module, '_LINEAR_STEP', one_call)
    t = np.arange(600) * dt
    commands = 2e-3 * np.sin(2 * np.pi * np.outer(t, [1.0, 2.0, 5.0, 11.0]))

    def step(bank):
        return lambda k: bank.step(int(k), commands[k])

    for a, b in run_both(monkeypatch, actuator_module, '_FREE_RESPONSE', step(fast),
                         step(reference), range(len(t))):
        # one matrix product in a different summation order: equal to rounding, and the
        # quantized displacement equal
        np.testing.assert_array_equal(a.displacement, b.displacement)
        np.testing.assert_allclose(a.true_displacement, b.true_displacement, rtol=1e-12,
                                   atol=1e-18)
        np.testing.assert_allclose(a.force, b.force, rtol=1e-12, atol=1e-9)
    assert np.abs(fast.state).max() > 0


def test_the_plant_bank_in_one_call_is_its_prepared_path_bit_for_bit():
    """The one-call step (offline, batches) and the prepared one (the node prepares the
    next step after publishing) give the same numbers, limits acting and noise on."""
    configs = [ActuatorConfig(perturbation_seed=s, noise_seed=i,
                              limits=ActuatorLimits(stroke=2e-3, velocity=0.05, force=900.0))
               for i, s in enumerate((None, 1, 2, 3, 4))]
    dt = 1 / 1024
    one_call, prepared = ActuatorBank(configs, dt), ActuatorBank(configs, dt)
    rng = np.random.default_rng(4)
    commands = np.cumsum(rng.standard_normal((900, 5)) * 2e-4, axis=0)
    commands[rng.random(commands.shape) < 0.02] = np.nan
    acted = 0
    for k, command in enumerate(commands):
        prepared.prepare_next()
        a, b = one_call.step(k, command), prepared.step(k, command)
        for name in ('displacement', 'force', 'applied_command', 'limited',
                     'true_displacement', 'true_force'):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        acted += bool(a.limited.any())
    np.testing.assert_array_equal(one_call.state, prepared.state)
    assert acted > 100
    for kind in LIMIT_KINDS:
        assert one_call.limiter.events.counts[kind].sum() > 0, kind
        np.testing.assert_array_equal(one_call.limiter.events.counts[kind],
                                      prepared.limiter.events.counts[kind])
        np.testing.assert_array_equal(one_call.limiter.events.first_step[kind],
                                      prepared.limiter.events.first_step[kind])


def test_a_batch_substructure_advances_in_one_call_as_in_numpy(monkeypatch):
    """The batch NS's one-call advance against its numpy code (products summed in another
    order: to rounding, which a closed loop carries on; the batch's 1e-9), relative and
    absolute interface motion, a delayed force."""

    def close(x, y):
        assert np.max(np.abs(x - y)) <= 1e-9 * max(np.max(np.abs(y)), 1e-12)

    from rths_numerical import substructure as ns_module
    from rths_numerical.factory import substructure_from_parameters
    for structure, delay in (('benchmark_case_1', 1), ('two_story_frame', 0)):
        params = {'structure': structure, 'duration': 0.5, 'force_delay_steps': delay,
                  'ground_motion.source': 'blwn', 'ground_motion.rms': 2.0}
        dt, rows = 1 / 1024, 4
        fast = substructure_from_parameters(params, dt, batch=rows, store_velocity=False)
        assert fast._compiled == compiled.ENABLED
        monkeypatch.setattr(ns_module, '_ADVANCE_ROWS', None)
        reference = substructure_from_parameters(params, dt, batch=rows, store_velocity=False)
        monkeypatch.undo()
        a, b = fast.start(), reference.start()
        stiffness = np.linspace(1e5, 4e5, rows)[:, None]
        while not fast.finished:
            assert a.step == b.step
            for x, y in ((a.position, b.position), (a.velocity, b.velocity),
                         (a.acceleration, b.acceleration)):
                close(x, y)
            a, b = fast.advance(stiffness * a.position), reference.advance(stiffness * b.position)
        close(fast.displacement, reference.displacement)
        assert np.abs(fast.displacement).max() > 1e-4


@pytest.mark.parametrize('order', [1, 2, 3])
def test_the_polynomial_extrapolation_steps_the_same_compiled_and_in_numpy(monkeypatch, order):
    from rths_compensator import polynomial_extrapolation as pe_module
    from rths_compensator.polynomial_extrapolation import PolynomialExtrapolation
    dt = 1 / 4096
    fast, reference = (PolynomialExtrapolation([0.025, 0.012, 0.0, 0.004], dt, order)
                       for _ in range(2))
    x = np.cumsum(np.random.default_rng(order).standard_normal((700, 4)), axis=0) * 1e-5
    for a, b in run_both(monkeypatch, pe_module, '_EXTRAPOLATE',
                         lambda row: fast.step(InterfaceMotion(0, row, None, None)),
                         lambda row: reference.step(InterfaceMotion(0, row, None, None)), x):
        np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() > 0


@pytest.mark.parametrize('order', [1, 2, 3, 5])
def test_the_polynomial_feedforward_steps_the_same_compiled_and_in_numpy(monkeypatch, order):
    rng = np.random.default_rng(order)
    c = rng.uniform(0.5, 2.0, (order + 1, 4)) * 10.0 ** rng.integers(-2, 6, (order + 1, 4))
    dt = 1 / 4096
    fast, reference = PolynomialFeedforward(c, dt), PolynomialFeedforward(c, dt)
    motion = rng.standard_normal((200, 3, 4)) * [[1e-3], [1e-2], [1.0]]

    def step(ff, prepare):
        def go(k):
            if prepare:        # a node prepares the next step ahead; the same numbers
                ff.prepare_next()
            return ff.step(InterfaceMotion(int(k), *motion[k]))
        return go

    for y_fast, y_ref in run_both(monkeypatch, feedforward, '_POLYNOMIAL_STEP',
                                  step(fast, False), step(reference, True), range(200)):
        np.testing.assert_array_equal(y_fast, y_ref)
    assert np.abs(motion[:, 2]).max() > 0


def test_no_kernel_compiles_again_for_a_view_a_read_only_buffer_or_a_list():
    """Each kernel has one argument type (compiled when its object is built): a strided
    view, a read-only buffer or a list given to an object is converted, not compiled for in
    the loop (in a real-time thread that compile took a core for a second)."""
    pytest.importorskip('numba')
    dt = 1 / 1024
    sos = SosFilter(scipy.signal.butter(2, 20.0, fs=1 / dt, output='sos'), (3,))
    ff = PolynomialFeedforward(np.ones((4, 3)), dt)
    limiter = CommandLimiter(ActuatorLimits(), dt, 3)
    bank = ActuatorBank([ActuatorConfig(noise_seed=i) for i in range(3)], dt)
    fit = WindowedInverseFit(3, dt, 16, 20.0)
    wide = np.arange(18.0).reshape(3, 6) * 1e-4
    read_only = np.array([1e-4, 2e-4, 3e-4])
    read_only.flags.writeable = False
    from rths_numerical import substructure as ns_module
    from rths_numerical.factory import substructure_from_parameters
    ns = substructure_from_parameters({'structure': 'two_story_frame', 'duration': 0.1}, dt,
                                      batch=3, store_velocity=False)
    ns.start()
    from rths_compensator import polynomial_extrapolation as pe_module
    pe = pe_module.PolynomialExtrapolation([0.01, 0.0, 0.02], dt)
    for k, x in enumerate((wide[0, ::2], wide[:, 1], read_only, [1e-4, 0.0, -1e-4])):
        sos.step(x)
        ff.step(InterfaceMotion(k, x, x, x))
        limiter.apply(k, x, x)
        bank.step(k, x)
        bank.prepare_next()
        bank.step(k + 1, x)
        fit.add(x, x)
        ns.advance(np.reshape(x, (3, 1)))
        pe.step(InterfaceMotion(k, x, x, x))
    for kernel in (two_stage._SOS_STEP, feedforward._POLYNOMIAL_STEP, limits_module._CLIP,
                   actuator_module._FREE_RESPONSE, actuator_module._LINEAR_STEP,
                   windowed_fit._WINDOW_ADD, ns_module._ADVANCE_ROWS,
                   pe_module._EXTRAPOLATE):
        assert len(kernel.signatures) == 1, (kernel, kernel.signatures)


def test_the_normal_equations_are_solved_as_lapack_would_and_the_same_compiled():
    """One elimination in both paths (LAPACK's numbers change with its BLAS kernels, and
    these systems are ill-conditioned enough that they do): the solution of well-posed
    systems to LAPACK's rounding, singular ones NaN, and the kernel bit for bit."""
    rng = np.random.default_rng(11)
    a = rng.standard_normal((40, 3, 3))
    xtx = a @ a.transpose(0, 2, 1) * np.array([1.0, 1e6, 1e12])[:, None] ** 0.5 \
        * np.array([1.0, 1e6, 1e12])[None, :] ** 0.5
    xty = rng.standard_normal((40, 3))
    xtx[3] = 0.0                                        # no data at all
    xtx[4, 2, :] = xtx[4, 1, :]                         # two equal rows
    xtx[4, :, 2] = xtx[4, :, 1]
    reference = windowed_fit.solve_normal_equations(xtx, xty)
    good = np.setdiff1d(np.arange(40), [3, 4])
    np.testing.assert_allclose(reference[good],
                               np.linalg.solve(xtx[good], xty[good, :, None])[:, :, 0],
                               rtol=1e-8)
    assert not np.isfinite(reference[3]).any() and not np.isfinite(reference[4]).all()
    if windowed_fit._SOLVE_CHANNEL is not None:
        out = np.empty(3)
        for c in range(40):
            solved = windowed_fit._SOLVE_CHANNEL(xtx, xty, c, out)
            if c in good:
                assert solved
                np.testing.assert_array_equal(out, reference[c])
            else:
                assert not solved or not np.isfinite(out).all()


def test_the_adaptive_refits_are_the_same_compiled_and_in_numpy(monkeypatch):
    """The adaptive two-stage (its step and refit) and ATS refits, kernels against numpy, on
    channels that adapt, hold under the safety stage, freeze at their bounds, freeze on
    their residual and stay below the excitation floor: every coefficient, count and
    reason equal."""
    from rths_compensator import adaptive_time_series, adaptive_two_stage
    from rths_compensator.adaptive_time_series import (AdaptiveTimeSeriesCompensator,
                                                       AtsSettings)
    from rths_compensator.adaptive_two_stage import (AdaptationSettings,
                                                     AdaptiveTwoStageCompensator)
    from rths_compensator.feedforward import AllPoleModel, ModelFeedforward
    from rths_compensator.two_stage import TwoStageCompensator
    from rths_msgs_py.signals import Measurement
    dt, m, n = 1 / 4096, 5, 4 * 4096
    p = 2 * np.pi * 2000.0
    model = AllPoleModel(p ** 3, (p ** 3, 3 * p ** 2, 3 * p))
    identity = np.array([[1.0, 0, 0, 1.0, 0, 0]])

    def ats2():
        return AdaptiveTwoStageCompensator(TwoStageCompensator(
            ModelFeedforward([model] * m, dt), [SosFilter(identity)] * m),
            AdaptationSettings(window=0.5), dt)

    def ats():
        return AdaptiveTimeSeriesCompensator(
            [AtsSettings((1.0, 0.0, 0.0), (0.5, 0.0, 0.0), (1.2, 0.004, 1e-4), window=0.5)] * m,
            dt)

    t = np.arange(n) * dt
    x = 2e-3 * np.sin(2 * np.pi * np.outer(t, [0.7, 1.3, 1.9, 0.9, 2.3]))
    x[:, 3] *= 1e-3                                           # below the excitation floor
    v, acc = np.gradient(x, dt, axis=0), np.gradient(np.gradient(x, dt, axis=0), dt, axis=0)
    gains, delays = np.array([0.95, 0.5, 1.0, 0.95, 0.9]), np.array([8, 4, 0, 8, 6])
    hum = 1e-3 * np.sin(2 * np.pi * 2.3 * t)
    noise = 1.6e-5 * np.random.default_rng(2).standard_normal((n, m))
    for make, module in ((ats2, adaptive_two_stage), (ats, adaptive_time_series)):
        fast, reference = make(), make()
        commands = {id(fast): np.zeros((n, m)), id(reference): np.zeros((n, m))}

        def step(comp):
            def one(k):
                u = commands[id(comp)]
                u[k] = comp.step(InterfaceMotion(k, x[k], v[k], acc[k]))
                late = np.maximum(k - delays, 0)
                xm = gains * u[late, np.arange(m)] * (k >= delays)
                xm[2] = hum[k]                                # a response unrelated to u
                if k % 1500 < 40 and hasattr(comp, 'limited'):
                    comp.limited(np.arange(m) == 4)           # the safety stage clips ch. 4
                comp.observe(Measurement(k, xm + noise[k], np.zeros(m)))
            return one

        def both(k):   # the adaptive two-stage's step in one kernel call, too
            monkeypatch.setattr(windowed_fit, '_SOLVE_CHANNEL', solve_kernel)
            monkeypatch.setattr(adaptive_two_stage, '_CORRECTION_STEP', correction_kernel)
            step(fast)(k)
            monkeypatch.setattr(windowed_fit, '_SOLVE_CHANNEL', None)
            monkeypatch.setattr(adaptive_two_stage, '_CORRECTION_STEP', None)
            step(reference)(k)

        solve_kernel = windowed_fit._SOLVE_CHANNEL
        correction_kernel = adaptive_two_stage._CORRECTION_STEP
        run_both(monkeypatch, module, '_REFIT', both, lambda k: None, range(n))
        np.testing.assert_array_equal(fast.coefficients, reference.coefficients)
        np.testing.assert_array_equal(commands[id(fast)], commands[id(reference)])
        np.testing.assert_array_equal(fast.updates, reference.updates)
        if module is adaptive_two_stage:
            assert list(fast.frozen) == [False, True, True, False, False]
            assert 'bounds' in fast.frozen_reason[1] and 'residual' in fast.frozen_reason[2]
            assert fast.frozen_reason == reference.frozen_reason
            np.testing.assert_array_equal(fast.held_steps, reference.held_steps)
            assert fast.held_steps[4] > 0 and fast.updates[0] > 0 and fast.updates[3] == 0
        else:
            assert fast.updates > 0
