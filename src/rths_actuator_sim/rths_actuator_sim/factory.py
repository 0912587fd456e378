"""Build the simulated actuators from flat parameters (the actuator node's ROS parameters).

The node and the offline backend both call :func:`actuators_from_parameters`. Every
actuator gets the same plant description; actuator i uses noise seed ``noise_seed + i``
and, if perturbed, perturbation seed ``perturbation_seed + i``. :func:`actuator_configs`
gives the per-channel configurations, for banks the batch runner assembles itself.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields

from rths_actuator_sim.actuator import ActuatorBank, ActuatorConfig
from rths_actuator_sim.plant import ServoHydraulicParameters
from rths_msgs_py.limits import ActuatorLimits, limit_values
from rths_actuator_sim.sensors import Converter, SensorNoise
from rths_actuator_sim.specimens import SPECIMENS

DEFAULTS: dict[str, object] = {
    'plant.specimen': 'spring_mass_damper',
    'plant.perturbation_seed': -1,        # < 0: nominal plant
    'plant.noise': True,
    'plant.noise_seed': 0,
    'plant.displacement_noise': 1.6e-5,   # m, sigma
    'plant.force_noise': 2.18,            # N, sigma
    'plant.converter_full_scale': 3.8,
    'plant.converter_step': 2.0 ** -18,
    'plant.transport_delay': 0.0,         # s
    'plant.valve_supply_force': 0.0,      # N; 0: linear servo-valve
    'plant.controller_rate': 0.0,         # Hz, a multiple of the loop rate; 0: the loop's
    'plant.command_interpolation': 'linear',  # between loop commands: linear or hold
    'limits.stroke': 0.007,               # m
    'limits.velocity': 0.3,               # m/s
    'limits.force': 8900.0,               # N
    # the servo-hydraulic actuator's (plant.ServoHydraulicParameters: units there)
    **{f'plant.servo_hydraulic.{f.name}': f.default for f in fields(ServoHydraulicParameters)},
}
SPECIMEN_PREFIX = 'plant.specimen_properties.'


def actuators_from_parameters(params: Mapping[str, object], names: Sequence[str],
                              dt: float) -> ActuatorBank:
    """One bank with a channel per actuator name."""
    return ActuatorBank(actuator_configs(params, len(names)), dt)


def with_perturbation_seed(params: Mapping[str, object], seed: int | None) -> dict[str, object]:
    """``params`` for the plant drawn with ``seed`` (None: the nominal plant)."""
    return {**params, 'plant.perturbation_seed': -1 if seed is None else seed}


def actuator_configs(params: Mapping[str, object], channels: int) -> list[ActuatorConfig]:
    p = {**DEFAULTS, **params}
    specimen = str(p['plant.specimen'])
    if specimen not in SPECIMENS:
        raise ValueError(f'plant.specimen must be one of {sorted(SPECIMENS)}, got {specimen!r}')
    # a schedule arrives flat, as a ROS double array (rclpy gives an array.array): (time,
    # value) pairs
    props = {k[len(SPECIMEN_PREFIX):]: float(v) if isinstance(v, (int, float)) else
             tuple(float(x) for x in v)
             for k, v in p.items() if k.startswith(SPECIMEN_PREFIX)}
    limits = ActuatorLimits.from_parameters(p)
    seed = int(p['plant.perturbation_seed'])
    supply = float(p['plant.valve_supply_force'])
    servo = ServoHydraulicParameters(**{
        f.name: float(p[f'plant.servo_hydraulic.{f.name}']) for f in fields(ServoHydraulicParameters)})
    configs = []
    for i in range(channels):
        configs.append(ActuatorConfig(
            specimen=specimen, specimen_properties=props, servo=servo,
            perturbation_seed=seed + i if seed >= 0 else None,
            noise=bool(p['plant.noise']), noise_seed=int(p['plant.noise_seed']) + i,
            sensor_noise=SensorNoise(float(p['plant.displacement_noise']),
                                     float(p['plant.force_noise'])),
            converter=Converter(float(p['plant.converter_full_scale']),
                                float(p['plant.converter_step'])),
            transport_delay=float(p['plant.transport_delay']),
            controller_rate=float(p['plant.controller_rate']) or None,
            command_interpolation=str(p['plant.command_interpolation']),
            valve_supply_force=supply if supply > 0 else None, limits=limits))
    return configs


def limit_report(bank: ActuatorBank, names: Sequence[str]) -> dict[str, int]:
    """What the actuator reports on diagnostics of its own limits (:func:`limit_values`)."""
    return limit_values(bank.limiter.events, names)
