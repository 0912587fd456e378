"""The simulated plant against the benchmark's block transfer function (method.md section 4)."""
import numpy as np
import pytest
import scipy.signal
from rths_actuator_sim.actuator import ActuatorConfig, SimulatedActuator
from rths_actuator_sim.limits import ActuatorLimits, CommandLimiter
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.specimens import base_excited_story, spring_mass_damper

P = ServoHydraulicParameters()
ME, KE, ZE = 29.13, 1.19e6, 0.0097
CE = 2 * ZE * np.sqrt(KE * ME)


def block_response(f):
    """G = gain Gs G0 / (1 + Gs G0), G0 = Ga Gx / (1 + Ga Gx a2 s), straight from the blocks."""
    s = 2j * np.pi * np.asarray(f)
    ga = 1 / (s + P.a3)
    gs = P.a1_beta0 / (s ** 2 + P.beta1 * s + P.beta2)
    gx = 1 / (ME * s ** 2 + CE * s + KE)
    g0 = ga * gx / (1 + ga * gx * P.a2 * s)
    return P.gain * gs * g0 / (1 + gs * g0)


def test_state_space_equals_block_transfer_function():
    plant = ServoHydraulicPlant(P, spring_mass_damper(), 1 / 4096)
    num, den = plant.transfer_function()
    assert len(den) == 6  # fifth order
    f = np.linspace(0.1, 200, 400)
    _, h = scipy.signal.freqs(num, den, 2 * np.pi * f)
    np.testing.assert_allclose(h, block_response(f), rtol=1e-6)


@pytest.mark.parametrize('freq', [2.0, 10.0, 30.0, 67.0])
def test_discrete_plant_follows_frequency_response(freq):
    """Sine through the discretized plant: steady-state gain and phase match G(j w), with the
    half-sample delay of the zero-order hold."""
    dt = 1 / 4096
    plant = ServoHydraulicPlant(P, spring_mass_damper(), dt)
    n = int(3.0 / dt)
    t = np.arange(n) * dt
    u = 1e-3 * np.sin(2 * np.pi * freq * t)
    x = np.empty(n)
    for k in range(n):
        plant.step(u[k])
        x[k] = plant.displacement  # x at t_{k+1}
    tail = slice(n // 2, n)
    t1 = t[tail] + dt
    basis = np.stack([np.sin(2 * np.pi * freq * t1), np.cos(2 * np.pi * freq * t1)], 1)
    c, *_ = np.linalg.lstsq(basis, x[tail], rcond=None)
    measured = (c[0] + 1j * c[1]) / 1e-3
    expected = block_response(freq) * np.exp(-1j * np.pi * freq * dt)
    assert abs(measured) == pytest.approx(abs(expected), rel=2e-3)
    assert np.angle(measured / expected) == pytest.approx(0.0, abs=2e-3)


def test_plant_is_richer_than_a_third_order_model():
    """The 67 Hz mode a third-order G_m cannot capture is there."""
    f = np.linspace(40, 100, 600)
    mag = np.abs(block_response(f))
    assert 60 < f[np.argmax(mag)] < 75
    assert mag.max() > 1.2


def test_base_excited_story_is_seventh_order_and_stable():
    plant = ServoHydraulicPlant(P, base_excited_story(), 1 / 1024)
    assert plant.A.shape == (7, 7)
    assert np.max(np.linalg.eigvals(plant.A).real) < 0


def test_valve_nonlinearity_reduces_to_linear_plant_for_small_forces():
    dt = 1 / 1024
    lin = ServoHydraulicPlant(P, spring_mass_damper(), dt)
    nonlin = ServoHydraulicPlant(P, spring_mass_damper(), dt, valve_supply_force=1e9)
    for k in range(500):
        u = 1e-3 * np.sin(2 * np.pi * 5 * k * dt)
        lin.step(u)
        nonlin.step(u)
    assert nonlin.displacement == pytest.approx(lin.displacement, rel=1e-4, abs=1e-9)


def test_perturbed_plants_are_seeded_and_differ():
    a = SimulatedActuator(ActuatorConfig(perturbation_seed=5), 1 / 4096)
    b = SimulatedActuator(ActuatorConfig(perturbation_seed=5), 1 / 4096)
    c = SimulatedActuator(ActuatorConfig(perturbation_seed=6), 1 / 4096)
    assert a.plant.params == b.plant.params
    assert a.plant.params != c.plant.params
    assert a.plant.params != ServoHydraulicParameters()


def test_transport_delay_shifts_the_response():
    dt = 1 / 1024
    plain = SimulatedActuator(ActuatorConfig(noise=False), dt)
    delayed = SimulatedActuator(ActuatorConfig(noise=False, transport_delay=5 * dt), dt)
    xs = [[a.step(k, 1e-3).displacement for k in range(40)] for a in (plain, delayed)]
    np.testing.assert_allclose(xs[1][6:], xs[0][1:-5], atol=1e-12)


def test_limits_clip_every_command_before_the_plant():
    dt = 1 / 1024
    limits = ActuatorLimits(stroke=0.005, velocity=0.1, force=8900.0)
    limiter = CommandLimiter(limits, dt)
    rng = np.random.default_rng(0)
    last = 0.0
    for k, u in enumerate(rng.normal(0, 0.02, 2000)):
        applied, acted = limiter.apply(k, float(u), 0.0)
        assert abs(applied) <= limits.stroke + 1e-15
        assert abs(applied - last) <= limits.velocity * dt + 1e-15
        last = applied
    assert limiter.events.counts['stroke'] > 0 and limiter.events.counts['velocity'] > 0


def test_force_interlock_holds_commands_that_push_further():
    limiter = CommandLimiter(ActuatorLimits(force=100.0), 1 / 1024)
    limiter.apply(0, 1e-4, 0.0)
    held, acted = limiter.apply(1, 2e-4, 150.0)
    assert held == pytest.approx(1e-4) and acted == ['force']
    relieved, acted = limiter.apply(2, 0.5e-4, 150.0)
    assert relieved == pytest.approx(0.5e-4) and acted == []
