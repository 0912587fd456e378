"""One simulated actuator channel: limits -> D/A -> transport delay -> plant -> sensors -> A/D.

This is the object both the actuator node and the offline backend step, so a ROS run and
an offline run of the same configuration produce the same numbers.
"""
from __future__ import annotations

import inspect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rths_actuator_sim.limits import ActuatorLimits, CommandLimiter
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.sensors import Converter, SensorNoise
from rths_actuator_sim.specimens import SPECIMENS, make_specimen, perturbed_stiffness


@dataclass(frozen=True)
class ActuatorConfig:
    """Everything that defines one simulated actuator channel (SI units)."""

    specimen: str = 'spring_mass_damper'
    specimen_properties: dict[str, float] = field(default_factory=dict)
    servo: ServoHydraulicParameters = field(default_factory=ServoHydraulicParameters)
    #: Seed of a perturbed plant (a3, beta1, beta2 and the specimen stiffness drawn from the
    #: benchmark's standard deviations), or None for the nominal plant.
    perturbation_seed: int | None = None
    noise: bool = True
    noise_seed: int = 0
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    converter: Converter = field(default_factory=Converter)
    transport_delay: float = 0.0  # s, rounded to whole loop steps
    #: Supply-pressure force of the servo-valve orifice law, N; None: linear valve.
    valve_supply_force: float | None = None
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)


@dataclass(frozen=True)
class ActuatorStep:
    """What one step produced: measured displacement m and force N, the command applied (m)
    and the limits that acted."""

    displacement: float
    force: float
    applied_command: float
    limited: tuple[str, ...]


class SimulatedActuator:
    def __init__(self, config: ActuatorConfig, dt: float) -> None:
        self.config = config
        self.dt = dt
        servo = config.servo
        props = dict(config.specimen_properties)
        if config.perturbation_seed is not None:
            rng = np.random.default_rng(config.perturbation_seed)
            servo = servo.perturbed(rng)
            props['stiffness'] = perturbed_stiffness(
                props.get('stiffness', _default_stiffness(config.specimen)), rng)
        self.plant = ServoHydraulicPlant(servo, make_specimen(config.specimen, **props), dt,
                                         valve_supply_force=config.valve_supply_force)
        poles = np.linalg.eigvals(self.plant.A)
        if np.max(poles.real) >= 0:
            raise ValueError(f'the configured plant (specimen {config.specimen}) is unstable: '
                             f'pole at {poles[np.argmax(poles.real)]:.3g} rad/s')
        self.limiter = CommandLimiter(config.limits, dt)
        self.delay_steps = int(round(config.transport_delay / dt))
        self._delay = deque([0.0] * self.delay_steps)
        self._rng = np.random.default_rng(config.noise_seed)
        self._last_force = 0.0
        self.step_count = 0

    def _sample(self) -> tuple[float, float]:
        x, f = self.plant.displacement, self.plant.specimen_force
        if self.config.noise:
            nx, nf = self._rng.standard_normal(2)
            x += self.config.sensor_noise.displacement * nx
            f += self.config.sensor_noise.force * nf
        return self.config.converter(x), f

    def step(self, step: int, command: float) -> ActuatorStep:
        """Apply the command of ``step`` (held over [t_{step-1}, t_step)) and return the
        measurement sampled at t_step. Step 0 only samples the specimen at rest."""
        applied, limited = self.limiter.apply(step, command, self._last_force)
        u = self.config.converter(applied)
        if step > 0:
            if self.delay_steps:
                self._delay.append(u)
                u = self._delay.popleft()
            self.plant.step(u)
        x, f = self._sample()
        self._last_force = f
        self.step_count += 1
        return ActuatorStep(x, f, applied, tuple(limited))


def _default_stiffness(specimen: str) -> float:
    """The specimen factory's default stiffness, the centre of the perturbed draws."""
    return float(inspect.signature(SPECIMENS[specimen]).parameters['stiffness'].default)
