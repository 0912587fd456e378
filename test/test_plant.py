"""The simulated plant against the benchmark's block transfer function (method.md section 4)."""
import numpy as np
import pytest
import scipy.signal
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig, build_plant
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.sensors import Converter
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


def exact_bank(dt, **config):
    """One noise-free channel without quantization or limits that act: the plant alone."""
    return ActuatorBank([ActuatorConfig(noise=False, converter=Converter(3.8, 1e-15),
                                        limits=ActuatorLimits(1.0, 100.0, 1e9), **config)], dt)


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
    bank = exact_bank(dt)
    n = int(3.0 / dt)
    t = np.arange(n) * dt
    u = 1e-3 * np.sin(2 * np.pi * freq * t)
    x = np.empty(n)
    for k in range(n):
        x[k] = bank.step(k + 1, u[k:k + 1]).displacement[0]  # u[k] held, x at t_{k+1}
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
    lin, nonlin = exact_bank(dt), exact_bank(dt, valve_supply_force=1e9)
    strong = exact_bank(dt, valve_supply_force=2e3)
    for k in range(500):
        u = np.array([1e-3 * np.sin(2 * np.pi * 5 * k * dt)])
        x_lin, x_nonlin = lin.step(k, u).displacement[0], nonlin.step(k, u).displacement[0]
        x_strong = strong.step(k, u).displacement[0]
    assert x_nonlin == pytest.approx(x_lin, rel=1e-4, abs=1e-9)
    assert abs(x_strong - x_lin) > 1e-3 * abs(x_lin)  # a low supply force does bite


def test_perturbed_plants_are_seeded_and_differ():
    a = build_plant(ActuatorConfig(perturbation_seed=5), 1 / 4096)
    b = build_plant(ActuatorConfig(perturbation_seed=5), 1 / 4096)
    c = build_plant(ActuatorConfig(perturbation_seed=6), 1 / 4096)
    assert a.params == b.params
    assert a.params != c.params
    assert a.params != ServoHydraulicParameters()
    # the stiffness spread is relative (4.2 %), so a soft specimen stays positive
    story = build_plant(ActuatorConfig('base_excited_story', perturbation_seed=6), 1 / 4096)
    nominal = build_plant(ActuatorConfig('base_excited_story'), 1 / 4096)
    ratio = story.specimen.K[1, 1] / nominal.specimen.K[1, 1]
    assert ratio != 1.0 and abs(ratio - 1) < 0.2


def test_a_channel_does_not_depend_on_its_bank():
    """Channel i of a bank of perturbed noisy plants equals that plant alone, step by step:
    what lets the batch runner sweep plants in one bank."""
    dt = 1 / 4096
    configs = [ActuatorConfig(perturbation_seed=s, noise_seed=10 + s) for s in range(5)]
    bank = ActuatorBank(configs, dt)
    alone = ActuatorBank(configs[3:4], dt)
    rng = np.random.default_rng(1)
    for k, u in enumerate(1e-3 * np.cumsum(rng.normal(0, 0.01, 3 * 4096 + 7))):
        together = bank.step(k, np.full(5, u))
        single = alone.step(k, np.array([u]))
        assert together.displacement[3] == single.displacement[0]
        assert together.force[3] == single.force[0]
    assert len(set(together.displacement)) == 5  # the plants do differ


def test_transport_delay_shifts_the_response():
    dt = 1 / 1024
    plain = ActuatorBank([ActuatorConfig(noise=False)], dt)
    delayed = ActuatorBank([ActuatorConfig(noise=False, transport_delay=5 * dt)], dt)
    xs = [[a.step(k, np.array([1e-3])).displacement[0] for k in range(40)]
          for a in (plain, delayed)]
    np.testing.assert_allclose(xs[1][6:], xs[0][1:-5], atol=1e-12)


def test_limits_clip_every_command_before_the_plant():
    dt = 1 / 1024
    limits = ActuatorLimits(stroke=0.005, velocity=0.1, force=8900.0)
    limiter = CommandLimiter(limits, dt, channels=3)
    rng = np.random.default_rng(0)
    last = np.zeros(3)
    for k, u in enumerate(rng.normal(0, 0.02, (2000, 3))):
        applied, acted = limiter.apply(k, u, np.zeros(3))
        assert np.all(np.abs(applied) <= limits.stroke + 1e-15)
        assert np.all(np.abs(applied - last) <= limits.velocity * dt + 1e-15)
        last = applied
    assert np.all(limiter.events.counts['stroke'] > 0)
    assert np.all(limiter.events.counts['velocity'] > 0)
    assert np.all(limiter.events.first_step['velocity'] >= 0)


def test_force_interlock_holds_commands_that_push_further():
    limiter = CommandLimiter(ActuatorLimits(force=100.0), 1 / 1024)
    limiter.apply(0, np.array([1e-4]), np.zeros(1))
    held, acted = limiter.apply(1, np.array([2e-4]), np.array([150.0]))
    assert held[0] == pytest.approx(1e-4) and acted.tolist() == [[False, False, True]]
    relieved, acted = limiter.apply(2, np.array([0.5e-4]), np.array([150.0]))
    assert relieved[0] == pytest.approx(0.5e-4) and not acted.any()


def test_a_nan_command_is_held_and_counted_as_a_stroke_event():
    limiter = CommandLimiter(ActuatorLimits(), 1 / 1024, channels=2)
    limiter.apply(0, np.array([1e-4, 2e-4]), np.zeros(2))
    held, acted = limiter.apply(1, np.array([np.nan, 3e-4]), np.zeros(2))
    assert held.tolist() == [1e-4, 3e-4]
    assert acted.tolist() == [[True, False, False], [False, False, False]]
    assert limiter.events.counts['stroke'].tolist() == [1, 0]
    assert limiter.events.first_step['stroke'].tolist() == [1, -1]


def test_a_stroke_beyond_the_converter_full_scale_is_refused():
    config = ActuatorConfig(converter=Converter(full_scale=0.005))
    with pytest.raises(ValueError, match='limits.stroke .* exceeds plant.converter_full_scale'):
        ActuatorBank([config], 1 / 1024)


def test_the_limiter_refuses_to_clip_without_the_measured_force():
    limiter = CommandLimiter(ActuatorLimits(), 1 / 1024)
    with pytest.raises(ValueError, match='needs the measured force'):
        limiter.apply(0, np.zeros(1))
    limiter.prepare(np.zeros(1))
    assert limiter.apply(0, np.array([1e-4]))[0].tolist() == [1e-4]
