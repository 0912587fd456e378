"""The kernels (rths_msgs_py.compiled): each step written once, compiled where numba is
installed (it is, from requirements.txt), the same Python functions uncompiled with
RTHS_COMPILED=0; held against independent oracles (scipy, LAPACK, numpy forms of the same
equations, kept here and only here)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from rths_actuator_sim import actuator as actuator_module
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig
from rths_compensator import base, two_stage, windowed_fit
from rths_compensator.feedforward import PolynomialFeedforward
from rths_compensator.two_stage import SosFilter
from rths_compensator.windowed_fit import WindowedInverseFit
from rths_msgs_py import compiled
from rths_msgs_py import limits as limits_module
from rths_msgs_py.limits import LIMIT_KINDS, ActuatorLimits, CommandLimiter
from rths_msgs_py.signals import InterfaceMotion, Measurement


def test_the_kernels_are_compiled_here():
    pytest.importorskip('numba')
    assert compiled.ENABLED, 'numba imports but RTHS_COMPILED=0 turned the kernels off'
    WindowedInverseFit(2, 1 / 1024, 16, 20.0)   # compiles its kernels when it is built
    assert two_stage.sos_step.signatures and windowed_fit.window_add.signatures
    assert 'kernels-' in str(compiled.numba.config.CACHE_DIR)   # named by the sources


def test_the_kernel_cache_is_named_by_every_kernel_source(tmp_path, monkeypatch):
    """numba checks only the cached function's own file: a loop compiled over another
    module's kernel must not outlive a change to that module."""
    package = tmp_path / 'pkg'
    package.mkdir()
    (package / '__init__.py').write_text('')
    (package / 'kernels.py').write_text('A = 1\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    before = compiled.source_digest(('pkg',))
    (package / 'kernels.py').write_text('A = 2\n')
    assert compiled.source_digest(('pkg',)) != before


def test_setup_removes_the_caches_of_other_versions_only():
    old = compiled.CACHE.parent / 'kernels-0123456789abcdef0123'
    (old / 'sub').mkdir(parents=True, exist_ok=True)
    compiled.CACHE.mkdir(parents=True, exist_ok=True)
    assert old in compiled.remove_other_caches()
    assert not old.exists() and compiled.CACHE.is_dir()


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


@pytest.mark.parametrize('sections, shape, per_signal', [
    (1, (), False), (2, (5,), False), (3, (2, 3), False), (3, (4,), True)])
def test_a_filter_filters_like_scipy(sections, shape, per_signal):
    rng = np.random.default_rng(sections)
    sos = random_cascade(rng, sections, shape if per_signal else ())
    flt = SosFilter(sos, shape)
    inputs = rng.standard_normal((300,) + shape) * 10.0 ** rng.integers(-6, 3, (300,) + shape)
    y = np.array([flt.step(x) for x in inputs])
    assert y.shape == inputs.shape
    signals = inputs.reshape(300, -1)
    for j in range(signals.shape[1]):
        expected = scipy.signal.sosfilt(sos[j] if per_signal else sos, signals[:, j])
        np.testing.assert_allclose(y.reshape(300, -1)[:, j], expected, rtol=1e-10,
                                   atol=1e-12 * np.abs(expected).max())


def test_the_windowed_fit_sums_what_numpy_sums_over_its_window():
    dt, m, window = 1 / 1024, 3, 50
    fit = WindowedInverseFit(m, dt, window, 20.0)
    rng = np.random.default_rng(3)
    n = 3 * window + 17
    t = np.arange(n) * dt
    x = np.sin(2 * np.pi * np.outer(t, [1.0, 3.0, 7.0])) * [1e-3, 2e-3, 5e-4]
    u = 1.02 * x + 1e-6 * rng.standard_normal(x.shape)
    for pair in zip(u, x):
        fit.add(*pair)
    sos = scipy.signal.butter(2, 20.0, fs=1 / dt, output='sos')
    uf, xf = scipy.signal.sosfilt(sos, u, axis=0), scipy.signal.sosfilt(sos, x, axis=0)
    # the row of step j is complete at step j + 1: the window holds rows n - window - 1 ..
    # n - 2, central differences about them
    j = np.arange(n - window - 1, n - 1)
    rows = np.stack([xf[j], (xf[j + 1] - xf[j - 1]) / (2 * dt),
                     (xf[j + 1] - 2 * xf[j] + xf[j - 1]) / dt ** 2], axis=2)   # (w, m, 3)
    state = fit.state
    scale = np.sqrt(np.einsum('mii->mi', state.xtx))
    np.testing.assert_allclose(state.xtx / (scale[:, :, None] * scale[:, None, :]),
                               np.einsum('wmi,wmj->mij', rows, rows) /
                               (scale[:, :, None] * scale[:, None, :]), atol=1e-9)
    np.testing.assert_allclose(state.xty, np.einsum('wmi,wm->mi', rows, uf[j]), rtol=1e-8,
                               atol=1e-9 * np.abs(state.xty).max())
    np.testing.assert_allclose(state.yty, np.einsum('wm,wm->m', uf[j], uf[j]), rtol=1e-9)
    assert fit.ready
    np.testing.assert_allclose(fit.solve(), np.linalg.solve(state.xtx, state.xty[:, :, None])
                               [:, :, 0], rtol=1e-6)


def limiter_oracle(limits, dt, last, command, force):
    """The safety stage's equations in numpy: the interval, then which limit acted."""
    inc = limits.velocity * dt
    lower = np.maximum(last - inc, -limits.stroke)
    upper = np.minimum(last + inc, limits.stroke)
    near = np.abs(force) >= limits.force
    upper = np.where(near & (force > 0), last, upper)
    lower = np.where(near & (force < 0), last, lower)
    u = np.minimum(np.maximum(command, lower), upper)
    nan = np.isnan(command)
    in_stroke = np.minimum(np.maximum(command, -limits.stroke), limits.stroke)
    du = in_stroke - last
    velocity = (np.abs(du) > inc) & ~nan
    du = np.minimum(np.maximum(du, -inc), inc)
    held = near & (du * force > 0)
    acted = np.stack([(in_stroke != command) | nan, velocity, held], axis=1)
    return np.where(nan, last, u), acted


def test_the_limiter_clips_and_counts_as_its_equations_say():
    limits = ActuatorLimits(stroke=5e-3, velocity=0.2, force=1000.0)
    dt, n = 1 / 1024, 6
    limiter = CommandLimiter(limits, dt, n)
    rng = np.random.default_rng(5)
    commands = np.cumsum(rng.standard_normal((400, n)) * 4e-4, axis=0)   # past the stroke
    commands[rng.random(commands.shape) < 0.03] = np.nan
    forces = rng.uniform(-1300.0, 1300.0, commands.shape)                 # past the force
    last, counts = np.zeros(n), np.zeros((3, n), dtype=int)
    first = np.full((3, n), -1)
    for k, (command, force) in enumerate(zip(commands, forces)):
        u, acted = limiter.apply(k, command, force)
        expected_u, expected_acted = limiter_oracle(limits, dt, last, command, force)
        np.testing.assert_array_equal(u, expected_u)
        if expected_acted.any() or (u != command).any():
            np.testing.assert_array_equal(acted, expected_acted)
        counts += expected_acted.T
        first[(first < 0) & expected_acted.T] = k
        last = expected_u
    np.testing.assert_array_equal(limiter.last, last)
    for i, kind in enumerate(LIMIT_KINDS):
        assert limiter.events.counts[kind].sum() > 0, kind   # every limit had its turn
        np.testing.assert_array_equal(limiter.events.counts[kind], counts[i])
        np.testing.assert_array_equal(limiter.events.first_step[kind], first[i])


class BankOracle:
    """The plant bank's step in numpy, vectorized over channels (the oracle): the loop
    commands in a deque, the linear plant's loop step Phi z + G u (G's three rows over
    u_{n-q}, u_{n-q-1}, u_{n-q-2}), or the valve law by RK4 at each controller sub-step;
    the converters as the benchmark's: saturation, then rounding half to even."""

    def __init__(self, bank):
        from collections import deque
        self.bank, self.z = bank, np.zeros_like(bank.state)
        self.applied = deque([np.zeros(bank.channels)] * (bank.delay_steps + 3),
                             maxlen=bank.delay_steps + 3)
        self.limiter = CommandLimiter(bank.configs[0].limits, bank.dt, bank.channels)
        self.force = np.zeros(bank.channels)

    def derivative(self, z, u):
        b = self.bank
        dz = np.einsum('bij,bj->bi', b.A, z) + b.B * u[:, None]
        q, force = z[:, 0], z[:, 2]
        phi = np.sqrt(np.maximum(0.0, 1.0 - np.sign(q) * force / b.supply))
        dz[:, 2] += (phi - 1.0) * q
        return dz

    def step(self, k, command, noise):
        b = self.bank
        step, full_scale = b.converter.step, b.converter.full_scale
        applied, _ = self.limiter.apply(k, command, self.force)
        u = np.rint(applied / step) * step
        q = b.delay_steps
        if k > 0:
            self.applied.append(u)
            loop = np.stack([self.applied[-1 - i - q] for i in range(3)])   # (3, channels)
            if b.supply is None:
                gammas = b.bank_state.gammas
                self.z = np.einsum('bij,bj->bi', b.Ad, self.z) + \
                    np.einsum('bki,kb->bi', gammas, loop)
            else:
                h = b.sub_dt / b.plants[0].substeps
                for w in b.bank_state.weights:
                    uw = w @ loop
                    for _ in range(b.plants[0].substeps):
                        k1 = self.derivative(self.z, uw)
                        k2 = self.derivative(self.z + 0.5 * h * k1, uw)
                        k3 = self.derivative(self.z + 0.5 * h * k2, uw)
                        k4 = self.derivative(self.z + h * k3, uw)
                        self.z = self.z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        truth = np.einsum('bri,bi->br', b.bank_state.outputs, self.z)
        y = truth + noise
        self.force = y[:, 1]
        return np.rint(np.clip(y[:, 0], -full_scale, full_scale) / step) * step, y[:, 1], truth


@pytest.mark.parametrize('rig', [
    {},                                                           # the benchmark's
    {'transport_delay': 3 / 1024},                                # whole loop steps
    {'controller_rate': 4096.0, 'transport_delay': 0.0017},      # sub-steps, ramped
    {'controller_rate': 2048.0, 'command_interpolation': 'hold'},
    {'valve_supply_force': 2.0e4, 'transport_delay': 1 / 1024},  # the valve law
    {'valve_supply_force': 2.0e4, 'controller_rate': 4096.0},
], ids=['linear', 'delay', 'substeps', 'hold', 'valve', 'valve-substeps'])
def test_the_plant_bank_steps_as_its_numpy_oracle(rig):
    configs = [ActuatorConfig(perturbation_seed=s, noise=False, **rig)
               for s in (None, 1, 2, 3)]   # (the noise adds to the truth: the next test)
    dt = 1 / 1024
    bank = ActuatorBank(configs, dt)
    oracle = BankOracle(bank)
    t = np.arange(600) * dt
    commands = 2e-3 * np.sin(2 * np.pi * np.outer(t, [1.0, 2.0, 5.0, 11.0]))
    for k, command in enumerate(commands):
        got = bank.step(k, command)
        x, f, truth = oracle.step(k, command, 0.0)
        # sums in another order (einsum's, BLAS's): equal to rounding; the displacement's
        # A/D quantum (1.5e-7 m here) hides that, but for a value on a rounding boundary
        np.testing.assert_allclose(got.true_displacement, truth[:, 0], rtol=1e-11, atol=1e-17)
        np.testing.assert_allclose(got.force, f, rtol=1e-10, atol=1e-9)
        assert np.mean(got.displacement == x) > 0.99
    assert np.abs(bank.state).max() > 0
    np.testing.assert_allclose(bank.state, oracle.z, rtol=1e-9, atol=1e-15)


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


def test_a_batch_substructures_rows_are_its_single_runs_bit_for_bit():
    """One kernel for a single run (the nodes', one row) and a batch: each row of a batch is
    its own single run to the last bit, relative and absolute interface motion, a delayed
    force, velocities kept or not, prepared or not. (The step's own oracle, the integrator
    stepped directly, is in test_integrators.py.)"""
    from rths_numerical.factory import substructure_from_parameters
    for structure, delay in (('benchmark_case_1', 1), ('two_story_frame', 0)):
        params = {'structure': structure, 'duration': 0.5, 'force_delay_steps': delay,
                  'ground_motion.source': 'blwn', 'ground_motion.rms': 2.0}
        dt, rows = 1 / 1024, 3
        batch = substructure_from_parameters(params, dt, batch=rows, store_velocity=False)
        singles = [substructure_from_parameters(params, dt) for _ in range(rows)]
        stiffness = np.linspace(1e5, 4e5, rows)
        a, bs = batch.start(), [ns.start() for ns in singles]
        while not batch.finished:
            for r, b in enumerate(bs):
                for x, y in ((a.position, b.position), (a.velocity, b.velocity),
                             (a.acceleration, b.acceleration)):
                    np.testing.assert_array_equal(x[r], y)
                assert a.step == b.step
            if a.step % 2:
                for ns in singles:   # the node's order: prepared after publishing
                    ns.prepare_next()
            a = batch.advance(stiffness[:, None] * a.position)
            bs = [ns.advance(k * b.position) for ns, k, b in zip(singles, stiffness, bs)]
        for r, ns in enumerate(singles):
            np.testing.assert_array_equal(batch.displacement[:, r], ns.displacement)
            np.testing.assert_array_equal(batch.state.x[r], ns.state.x)
        assert batch.velocity is None and singles[0].velocity.shape == ns.displacement.shape
        assert np.abs(batch.displacement).max() > 1e-4


@pytest.mark.parametrize('order', [1, 2, 3])
def test_the_polynomial_extrapolation_is_lagrange_through_its_nodes(order):
    from rths_compensator.polynomial_extrapolation import PolynomialExtrapolation
    dt = 1 / 4096
    delays = [0.025, 0.012, 0.0, 0.004]
    pe = PolynomialExtrapolation(delays, dt, order)
    x = np.cumsum(np.random.default_rng(order).standard_normal((700, 4)), axis=0) * 1e-5
    history = np.zeros((max(pe.spacing) * order + 1, 4))
    for row in x:
        u = pe.step(InterfaceMotion(0, row, np.zeros(4), np.zeros(4)))
        history = np.vstack([row, history[:-1]])
        for c, (delay, h) in enumerate(zip(delays, pe.spacing)):
            nodes = -h * dt * np.arange(order + 1)
            values = history[h * np.arange(order + 1), c]
            expected = np.polyval(np.polyfit(nodes, values, order), delay)
            assert abs(u[c] - expected) <= 1e-7 * max(np.abs(values).max(), 1e-12)
    assert np.abs(u).max() > 0


@pytest.mark.parametrize('order', [1, 2, 3, 5])
def test_the_polynomial_feedforward_is_its_weighted_sum(order):
    """u = w_x x + w_v v + sum_j w_a[j] a_{n-j}, the accelerations' history newest first,
    whether or not the node prepares the next step."""
    rng = np.random.default_rng(order)
    c = rng.uniform(0.5, 2.0, (order + 1, 4)) * 10.0 ** rng.integers(-2, 6, (order + 1, 4))
    dt = 1 / 4096
    ff = PolynomialFeedforward(c, dt)
    w_x, w_v, w_a = ff.state.w_x.copy(), ff.state.w_v.copy(), ff.state.w_a.copy()
    np.testing.assert_array_equal(w_x, c[0])
    motion = rng.standard_normal((200, 3, 4)) * [[1e-3], [1e-2], [1.0]]
    past = np.zeros_like(w_a)
    for k in range(200):
        if k % 2:
            ff.prepare_next()
        x, v, a = motion[k]
        past = np.vstack([a, past[:-1]])
        expected = w_x * x + w_v * v + (w_a * past).sum(axis=0)
        np.testing.assert_allclose(ff.step(InterfaceMotion(k, x, v, a)), expected,
                                   rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_no_kernel_compiles_again_for_a_view_a_read_only_buffer_or_a_list():
    """Each kernel has one argument type (compiled when its object is built): a strided
    view, a read-only buffer or a list given to an object is converted, not compiled for in
    the loop (in a real-time thread that compile took a core for a second)."""
    pytest.importorskip('numba')
    from rths_compensator.registry import BUILDERS
    from rths_numerical import substructure as ns_module
    from rths_numerical.factory import substructure_from_parameters
    from test_batch_loop import all_compensators
    dt = 1 / 1024
    sos = SosFilter(scipy.signal.butter(2, 20.0, fs=1 / dt, output='sos'), (3,))
    limiter = CommandLimiter(ActuatorLimits(), dt, 3)
    bank = ActuatorBank([ActuatorConfig(noise_seed=i) for i in range(3)], dt)
    fit = WindowedInverseFit(3, dt, 16, 20.0)
    comps = all_compensators(3, dt)
    assert {type(c.state) for c in comps} == set(base.compensate.kernels)
    assert len(comps) == len(BUILDERS) + 1   # and a feedback loop
    wide = np.arange(18.0).reshape(3, 6) * 1e-4
    read_only = np.array([1e-4, 2e-4, 3e-4])
    read_only.flags.writeable = False
    ns = substructure_from_parameters({'structure': 'two_story_frame', 'duration': 0.1}, dt,
                                      batch=3, store_velocity=False)
    ns.start()
    for k, x in enumerate((wide[0, ::2], wide[:, 1], read_only, [1e-4, 0.0, -1e-4])):
        sos.step(x)
        limiter.apply(k, x, x)
        bank.step(k, x)
        bank.prepare_next()
        bank.step(k + 1, x)
        fit.add(x, x)
        ns.advance(np.reshape(x, (3, 1)))
        for comp in comps:
            comp.step(InterfaceMotion(k, x, x, x))
            comp.limited(np.asarray(x) > 0)
            comp.observe(Measurement(k, x, x))
    # the kernels called from Python (those called only by other kernels compile into them)
    kernels = [two_stage.sos_step, limits_module.limit, actuator_module.bank_step,
               actuator_module.bank_prepare, actuator_module.bank_apply,
               windowed_fit.window_add, ns_module.advance_rows, ns_module.prepare_rows,
               ns_module.start_rows, ns_module.settle_rows]
    for stage in (base.compensate, base.on_limited, base.on_measurement):
        kernels += stage.kernels.values()
    for kernel in kernels:   # one per state type (a feedback loop's, per feedforward inside)
        assert len(kernel.signatures) == len({sig[0] for sig in kernel.signatures}), \
            (kernel, kernel.signatures)


def solve_normal_equations(xtx, xty):
    """The elimination of windowed_fit.solve_channel in numpy (the oracle): scaled to a
    unit diagonal, Gaussian elimination with partial pivoting; NaN where singular."""
    m = len(xtx)
    rows = np.arange(m)
    singular = np.zeros(m, dtype=bool)
    with np.errstate(all='ignore'):
        scale = np.sqrt(np.einsum('mii->mi', xtx)) + 1e-300
        a = xtx / (scale[:, :, None] * scale[:, None, :])
        b = xty / scale
        for k in range(3):
            p = k + np.argmax(np.abs(a[:, k:, k]), axis=1)
            singular |= a[rows, p, k] == 0.0
            a[rows, k], a[rows, p] = a[rows, p], a[rows, k].copy()
            b[rows, k], b[rows, p] = b[rows, p], b[rows, k].copy()
            a[:, k + 1:, k] = a[:, k + 1:, k] / a[:, k:k + 1, k]
            a[:, k + 1:, k + 1:] -= a[:, k + 1:, k:k + 1] * a[:, k:k + 1, k + 1:]
            b[:, k + 1:] -= a[:, k + 1:, k] * b[:, k:k + 1]
        for j in range(2, -1, -1):
            b[:, j] = b[:, j] / a[:, j, j]
            b[:, :j] -= b[:, j:j + 1] * a[:, :j, j]
        out = b / scale
    out[singular] = np.nan
    return out


def test_the_normal_equations_are_solved_as_lapack_would():
    """The solution of well-posed systems to LAPACK's rounding (the elimination's own
    numbers, not LAPACK's, which change with its BLAS kernels: these systems are
    ill-conditioned enough that they do), singular ones refused."""
    rng = np.random.default_rng(11)
    a = rng.standard_normal((40, 3, 3))
    xtx = a @ a.transpose(0, 2, 1) * np.array([1.0, 1e6, 1e12])[:, None] ** 0.5 \
        * np.array([1.0, 1e6, 1e12])[None, :] ** 0.5
    xty = rng.standard_normal((40, 3))
    xtx[3] = 0.0                                        # no data at all
    xtx[4, 2, :] = xtx[4, 1, :]                         # two equal rows
    xtx[4, :, 2] = xtx[4, :, 1]
    reference = solve_normal_equations(xtx, xty)
    good = np.setdiff1d(np.arange(40), [3, 4])
    np.testing.assert_allclose(reference[good],
                               np.linalg.solve(xtx[good], xty[good, :, None])[:, :, 0],
                               rtol=1e-8)
    out = np.empty(3)
    for c in range(40):
        solved = windowed_fit.solve_channel(xtx, xty, c, out, np.empty((5, 3)))
        if c in good:
            assert solved
            np.testing.assert_array_equal(out, reference[c])
        else:
            assert not solved or not np.isfinite(out).all()


ADAPTIVE_SCENARIO = Path(__file__).with_name('adaptive_scenario.py')


def adaptive_scenario(compiled_kernels: bool) -> dict:
    """test/adaptive_scenario.py in a child process, kernels on or off."""
    env = {**os.environ, 'RTHS_COMPILED': '1' if compiled_kernels else '0'}
    done = subprocess.run([sys.executable, str(ADAPTIVE_SCENARIO)], env=env, check=True,
                          capture_output=True, text=True, timeout=600)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_adaptive_compensators_adapt_hold_and_freeze_the_same_compiled_and_not():
    """One implementation: the adaptive two-stage and ATS on channels that adapt, hold
    under the safety stage, freeze at their bounds, freeze on their residual and stay below
    the excitation floor, their kernels compiled and the same functions run as Python:
    every command, coefficient, count and reason equal, bit for bit."""
    pytest.importorskip('numba')
    fast, python = adaptive_scenario(True), adaptive_scenario(False)
    assert fast == python
    ats2 = fast['adaptive_two_stage']
    assert ats2['frozen'] == [False, True, True, False, False]
    assert 'bounds' in ats2['frozen_reason'][1] and 'residual' in ats2['frozen_reason'][2]
    assert ats2['held_steps'][4] > 0 and ats2['updates'][0] > 0 and ats2['updates'][3] == 0
    assert fast['ats']['updates'] > 0
