"""CR and Newmark against closed-form SDOF answers and against each other."""
import numpy as np
import pytest
from rths_numerical.integrators import CRIntegrator, NewmarkIntegrator
from rths_numerical.structure import benchmark_reference, benchmark_three_story, modal_damping

M, K, ZETA = 2.0, 800.0, 0.03  # kg, N/m: f = 3.18 Hz
WN = np.sqrt(K / M)
C = 2 * ZETA * WN * M


def free_vibration(t, x0, v0):
    wd = WN * np.sqrt(1 - ZETA ** 2)
    return np.exp(-ZETA * WN * t) * (x0 * np.cos(wd * t) + (v0 + ZETA * WN * x0) / wd * np.sin(wd * t))


def simulate(cls, dt, n, load, x0=0.0, v0=0.0):
    integ = cls(np.array([[M]]), np.array([[C]]), np.array([[K]]), dt)
    integ.initialize(np.array([x0]), np.array([v0]), np.array([load(0)]))
    xs = [x0]
    for k in range(n):
        xs.append(integ.step(np.array([load(k)]), np.array([load(k + 1)])).x[0])
    return np.array(xs)


def test_newmark_free_vibration_matches_closed_form():
    dt, n = 1e-3, 3000
    x = simulate(NewmarkIntegrator, dt, n, lambda k: 0.0, x0=0.01, v0=0.05)
    exact = free_vibration(np.arange(n + 1) * dt, 0.01, 0.05)
    assert np.max(np.abs(x - exact)) < 1e-3 * np.max(np.abs(exact))


def free_vibration_error(cls, dt):
    n = int(round(3.0 / dt))
    x = simulate(cls, dt, n, lambda k: 0.0, x0=0.01, v0=0.05)
    exact = free_vibration(np.arange(n + 1) * dt, 0.01, 0.05)
    return np.max(np.abs(x - exact)) / np.max(np.abs(exact))


def test_cr_free_vibration_converges_with_its_start_up_error():
    """CR's first step x_1 = x_0 + dt v_0 + dt^2 alpha a_0 differs from the trapezoidal rule's
    by dt^2 a_0 / 2, an O(dt) velocity error: free vibration from a non-rest state converges
    at first order (about omega dt / 2 relative), while the poles equal the trapezoidal
    rule's. An RTHS starts from rest, where CR is second order (next tests)."""
    errors = [free_vibration_error(CRIntegrator, dt) for dt in (2e-3, 1e-3)]
    assert errors[1] < 0.6 * WN * 1e-3
    assert 1.8 < errors[0] / errors[1] < 2.2


@pytest.mark.parametrize('cls', [CRIntegrator, NewmarkIntegrator])
def test_forced_vibration_matches_closed_form(cls):
    """Harmonic force from rest: transient plus steady state, undamped-limit checked exactly
    by the full damped solution."""
    dt, n, f0, w = 5e-4, 8000, 3.0, 9.0
    x = simulate(cls, dt, n, lambda k: f0 * np.sin(w * k * dt))
    t = np.arange(n + 1) * dt
    r = w / WN
    amp = f0 / K / np.sqrt((1 - r ** 2) ** 2 + (2 * ZETA * r) ** 2)
    phase = np.arctan2(2 * ZETA * r, 1 - r ** 2)
    steady = amp * np.sin(w * t - phase)
    # transient fixes x(0) = v(0) = 0
    xp0, vp0 = amp * np.sin(-phase), amp * w * np.cos(-phase)
    exact = steady + free_vibration(t, -xp0, -vp0)
    assert np.max(np.abs(x - exact)) < 2e-3 * np.max(np.abs(exact))


@pytest.mark.parametrize('cls', [CRIntegrator, NewmarkIntegrator])
def test_second_order_from_rest(cls):
    """A smooth load from rest: halving dt divides the error by about 4."""
    def load(dt):
        return lambda k: 3.0 * np.sin(9.0 * k * dt) * (k * dt) ** 2 / (1 + (k * dt) ** 2)
    fine = 1e-3 / 16
    ref = simulate(NewmarkIntegrator, fine, int(round(4.0 / fine)), load(fine))
    errors = []
    for dt in (2e-3, 1e-3):
        n = int(round(4.0 / dt))
        x = simulate(cls, dt, n, load(dt))
        errors.append(np.max(np.abs(x - ref[::int(round(dt / fine))])) / np.max(np.abs(ref)))
    assert 3.5 < errors[0] / errors[1] < 4.5
    assert errors[1] < 1e-4


def test_cr_agrees_with_newmark_on_benchmark_structure():
    ref = benchmark_reference(1)
    dt, n = 1 / 4096, 8192
    rng = np.random.default_rng(3)
    ag = np.convolve(rng.standard_normal(n + 1), np.ones(40) / 40, mode='same')
    p = -ref['M'] @ np.ones(3)
    out = {}
    for cls in (CRIntegrator, NewmarkIntegrator):
        integ = cls(ref['M'], ref['C'], ref['K'], dt)
        integ.initialize(np.zeros(3), np.zeros(3), p * ag[0])
        out[cls] = np.array([integ.step(p * ag[k], p * ag[k + 1]).x for k in range(n)])
    scale = np.max(np.abs(out[NewmarkIntegrator]))
    assert scale > 0
    assert np.max(np.abs(out[CRIntegrator] - out[NewmarkIntegrator])) < 1e-3 * scale


def test_modal_damping_gives_requested_ratios():
    ref = benchmark_reference(1)
    C = modal_damping(ref['M'], ref['K'], [0.05, 0.04, 0.03])
    import scipy.linalg
    w2, phi = scipy.linalg.eigh(ref['K'], ref['M'])
    zetas = np.diag(phi.T @ C @ phi) / (2 * np.sqrt(w2))
    np.testing.assert_allclose(zetas, [0.05, 0.04, 0.03], rtol=1e-9)


def test_benchmark_partition_removes_specimen_from_floor_1():
    ns, ref = benchmark_three_story(1), benchmark_reference(1)
    assert ns.M[0, 0] == pytest.approx(ref['M'][0, 0] - 29.13)
    assert ns.K[0, 0] == pytest.approx(ref['K'][0, 0] - 1.19e6)
    np.testing.assert_array_equal(ns.ground_mass, ref['M'])
    np.testing.assert_array_equal(ns.K[1:, 1:], ref['K'][1:, 1:])


def test_force_delay_uses_the_force_measured_steps_earlier():
    from rths_numerical.structure import two_story_frame
    from rths_numerical.substructure import GroundInput, NumericalSubstructure
    dt, n = 1e-3, 50
    ground = GroundInput.from_acceleration(np.zeros(n + 1), dt)
    forces = [np.array([100.0 * k]) for k in range(n)]
    runs = {}
    for delay in (0, 2):
        ns = NumericalSubstructure(two_story_frame(), 'cr', dt, ground, force_delay_steps=delay)
        ns.start()
        runs[delay] = np.array([ns.advance(f).position[0] for f in forces])
    undelayed = NumericalSubstructure(two_story_frame(), 'cr', dt, ground)
    undelayed.start()
    shifted = [np.zeros(1), np.zeros(1)] + forces[:-2]
    expected = np.array([undelayed.advance(f).position[0] for f in shifted])
    np.testing.assert_array_equal(runs[2], expected)
    assert not np.allclose(runs[0], runs[2])


def _step_with_integrator(structure, integrator, dt, ground, forces):
    """The NS loop written out with the integrator's own step (what the compiled map
    replaces): loads p a_g - T^T r, now and next, both with the force of step n."""
    from rths_numerical.integrators import INTEGRATORS
    integ = INTEGRATORS[integrator](structure.M, structure.C, structure.K, dt)
    p, T = -(structure.ground_mass @ structure.iota), structure.selection
    n = structure.n_dofs
    integ.initialize(np.zeros(n), np.zeros(n), p * ground.acceleration[0])
    xs, ifs = [integ.state.x], []
    for k, r in enumerate(forces):
        s = integ.step(p * ground.acceleration[k] - r @ T, p * ground.acceleration[k + 1] - r @ T)
        xs.append(s.x)
        x_if = s.x @ T.T
        if structure.interface_motion == 'absolute':
            x_if = x_if + ground.displacement[k + 1]
        ifs.append(x_if)
    return np.array(xs), np.array(ifs)


@pytest.mark.parametrize('integrator', ['cr', 'newmark'])
@pytest.mark.parametrize('interface_motion', ['relative', 'absolute'])
def test_compiled_step_equals_the_integrators_own_step(integrator, interface_motion):
    import dataclasses
    from rths_numerical.substructure import GroundInput, NumericalSubstructure
    dt, n = 1 / 1024, 600
    rng = np.random.default_rng(3)
    structure = dataclasses.replace(benchmark_three_story(2), interface_motion=interface_motion)
    ground = GroundInput.from_acceleration(rng.normal(0, 1.0, n + 1), dt)
    forces = rng.normal(0, 50.0, (n, len(structure.interface_dofs)))
    ns = NumericalSubstructure(structure, integrator, dt, ground)
    ns.start()
    motion = [ns.advance(f).position for f in forces]
    xs, ifs = _step_with_integrator(structure, integrator, dt, ground, forces)
    scale = np.abs(xs).max()
    np.testing.assert_allclose(ns.displacement, xs, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(np.array(motion), ifs, rtol=0, atol=1e-11 * np.abs(ifs).max())
