"""prepare_next() moves work off the loop's critical path and must not change a number: a run
that calls it after every step equals, bit for bit, one that never does."""
import numpy as np
import pytest
from conftest import short_config
from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig
from rths_msgs_py.limits import ActuatorLimits
from rths_bringup.config import node_parameters
from rths_compensator.registry import make_compensator
from rths_numerical.factory import substructure_from_parameters

DT = 1 / 1024


def command_sequence(n=600, channels=2):
    t = np.arange(n) * DT
    base = 4e-3 * np.sin(2 * np.pi * 3 * t)[:, None] * np.linspace(1, 2.5, channels)
    base[300] = np.nan  # a diverged command, held by the limiter
    return base


@pytest.mark.parametrize('config', [
    {},
    {'transport_delay': 3 * DT},
    {'valve_supply_force': 3e4},
    {'noise': False, 'limits': ActuatorLimits(stroke=0.006, velocity=0.05, force=900.0)},
])
def test_actuator_bank_is_the_same_with_and_without_prepare(config):
    runs = []
    for prepare in (False, True):
        bank = ActuatorBank([ActuatorConfig(noise_seed=s, **config) for s in (1, 2)], DT)
        out = []
        for k, u in enumerate(command_sequence()):
            r = bank.step(k, u)
            out.append(np.concatenate([r.displacement, r.force, r.applied_command]))
            if prepare:
                bank.prepare_next()
                bank.prepare_next()  # idempotent
        runs.append((np.array(out), bank.limiter.events.counts, bank.state.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    assert {k: v.tolist() for k, v in runs[0][1].items()} == \
        {k: v.tolist() for k, v in runs[1][1].items()}
    assert runs[0][1]['stroke'].sum() >= 2  # the NaN command was caught on both channels


@pytest.mark.parametrize('base', ['two_story_el_centro', 'benchmark_el_centro'])
def test_substructure_and_compensators_are_the_same_with_and_without_prepare(base):
    cfg = short_config(base)
    params = node_parameters(cfg)
    names = list(cfg['actuators'])
    for name in names:  # a stable inverse error model: one biquad
        params['compensator'][f'second_stage.{name}.sos'] = [1.2, -0.9, 0.1, 1.0, -0.6, 0.05]
    algorithms = ['feedforward', 'two_stage'] if base == 'benchmark_el_centro' else \
        ['feedforward']
    for algorithm in algorithms:
        runs = []
        for prepare in (False, True):
            ns = substructure_from_parameters(params['numerical_substructure'], cfg['dt'])
            comp = make_compensator(algorithm, params['compensator'], names, cfg['dt'])
            motion, rows = ns.start(), []
            for k in range(ns.n_steps):
                u = comp.step(motion)
                force = 2e5 * u + 10.0 * np.sin(k)  # any force that depends on the command
                motion = ns.advance(force)
                rows.append(np.concatenate([u, motion.position, motion.velocity,
                                            motion.acceleration]))
                if prepare:
                    ns.prepare_next()
                    comp.prepare_next()
            runs.append((np.array(rows), ns.displacement.copy(), ns.velocity.copy()))
        for a, b in zip(*runs):
            np.testing.assert_array_equal(a, b)
