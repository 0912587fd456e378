"""A plant faster than the loop: the benchmark's 4096 Hz servo-controller under a 1024 Hz loop
equals the same plant stepped at 4096 Hz with the controller's sub-step commands (held or
ramped, delayed by sub-steps), for the linear plant and the valve law; the loop, the
recording and the compensator stay at the loop rate."""
import numpy as np
import pytest
from conftest import short_config
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig, loop_step_weights
from rths_actuator_sim.sensors import Converter
from rths_bringup.config import ConfigError, config_notes
from rths_msgs_py.limits import ActuatorLimits
from rths_bringup.offline import run_offline

LOOP_DT, N = 1 / 1024, 4


def commands(steps=600, seed=3):
    """A smooth random loop command (m), well inside the limits."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * LOOP_DT
    return sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in
               zip(3e-4 * rng.uniform(0.2, 1.0, 4), (1.3, 4.1, 9.7, 17.0),
                   rng.uniform(0, 6, 4)))


def sub_commands(u, interpolation):
    """What the controller applies at each 4096 Hz sub-step of the loop commands u."""
    out = []
    previous = 0.0
    for k, value in enumerate(u):
        for i in range(1, N + 1):
            if k == 0:
                continue  # step 0 only samples the specimen at rest
            out.append(value if interpolation == 'hold' else
                       (i / N) * value + (1 - i / N) * previous)
        previous = value if k else previous
    return np.array(out)


def run_bank(bank, u):
    out = []
    for k, value in enumerate(u):
        out.append(bank.step(k, np.array([value])).true_displacement[0])
    return np.array(out)


@pytest.mark.parametrize('interpolation', ['hold', 'linear'])
@pytest.mark.parametrize('delay_substeps', [0, 6])
@pytest.mark.parametrize('valve', [None, 2.0e4])
def test_the_loop_step_equals_the_sub_steps(interpolation, delay_substeps, valve):
    sub_dt = LOOP_DT / N
    u = commands()
    # the velocity limit and the D/A act on what each bank is given: loop commands, or
    # sub-step ones (a held command jumps in one sub-step; a ramp's points are not on the
    # D/A's grid), so both are lifted here
    rig = dict(noise=False, transport_delay=delay_substeps * sub_dt, valve_supply_force=valve,
               limits=ActuatorLimits(velocity=10.0), converter=Converter(3.8, 2.0 ** -40))
    coarse = ActuatorBank([ActuatorConfig(controller_rate=1 / sub_dt,
                                          command_interpolation=interpolation, **rig)], LOOP_DT)
    fine = ActuatorBank([ActuatorConfig(**rig)], sub_dt)
    x_coarse = run_bank(coarse, u)
    x_fine = run_bank(fine, np.concatenate([[0.0], sub_commands(u, interpolation)]))
    np.testing.assert_allclose(x_coarse[1:], x_fine[N::N], rtol=1e-9,
                               atol=1e-9 * np.abs(x_fine).max())
    assert np.abs(x_coarse).max() > 1e-4  # the plant moved


def test_at_the_loop_rate_it_is_the_loop_rate_plant_bit_for_bit():
    u = commands()
    plain = ActuatorBank([ActuatorConfig(noise=True, transport_delay=3 * LOOP_DT)], LOOP_DT)
    same = ActuatorBank([ActuatorConfig(noise=True, transport_delay=3 * LOOP_DT,
                                        controller_rate=1024.0)], LOOP_DT)
    for k, value in enumerate(u):
        a, b = plain.step(k, np.array([value])), same.step(k, np.array([value]))
        assert a.displacement[0] == b.displacement[0] and a.force[0] == b.force[0]


def test_a_ramp_is_what_it_says():
    w = loop_step_weights(4, 0, 'linear')
    np.testing.assert_allclose(w, [[0.25, 0.75, 0], [0.5, 0.5, 0], [0.75, 0.25, 0], [1, 0, 0]])
    shifted = loop_step_weights(4, 1, 'hold')  # one sub-step late: the first on the old one
    np.testing.assert_array_equal(shifted, [[0, 1, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]])


def test_the_benchmark_plant_under_a_1024_hz_loop():
    """Case 1 at 1024 Hz around the 4096 Hz plant: the loop and the recording at 1024 Hz, the
    tracking what the faster controller gives (the record moves from 5 s; a ramp adds lag
    over holding, so the uncompensated error grows)."""
    base = dict(dt=1 / 1024, duration=8.0, ground_motion={'source': 'el_centro', 'scale': 0.4},
                plant={'controller_rate': 4096.0, 'noise': False})
    held = run_offline(short_config('benchmark_el_centro', **{
        **base, 'plant': {**base['plant'], 'command_interpolation': 'hold'}}), progress=False)
    ramped_cfg = short_config('benchmark_el_centro', **base)
    ramped = run_offline(ramped_cfg, progress=False)
    loop_rate = run_offline(short_config('benchmark_el_centro', dt=1 / 1024, duration=8.0,
                                         ground_motion=base['ground_motion'],
                                         plant={'noise': False}), progress=False)
    assert held.dt == ramped.dt == 1 / 1024 and len(ramped.steps) == 8193
    # a held command through the 4096 Hz plant is the 1024 Hz ZOH plant (linear, exact)
    np.testing.assert_allclose(held.measured_position, loop_rate.measured_position,
                               atol=1e-12)
    rms = lambda r: np.sqrt(np.mean((r.measured_position - r.desired_position) ** 2))  # noqa: E731
    assert rms(ramped) > 1.05 * rms(held)
    assert any('4096 Hz, 4 sub-steps per loop step' in n for n in config_notes(ramped_cfg))


def test_a_controller_rate_that_is_not_a_multiple_of_the_loop_rate_is_refused():
    with pytest.raises(ConfigError, match='plant.controller_rate 4000 Hz must be a whole '
                                          'multiple of the loop rate 1024 Hz'):
        short_config(plant__controller_rate=4000.0)
    with pytest.raises(ConfigError, match='command_interpolation'):
        short_config(plant__command_interpolation='cubic')
