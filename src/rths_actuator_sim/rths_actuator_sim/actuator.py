"""Simulated actuator channels: limits -> D/A -> transport delay -> plant -> sensors -> A/D.

The plant may run faster than the loop, as a lab's servo-controller does (the benchmark's at
4096 Hz): ``controller_rate`` = N / dt. Between loop commands the controller then applies N
sub-step commands, each held for dt / N (``command_interpolation``: ``linear`` ramps from the
last loop command to the new one, reaching it on the last sub-step; ``hold`` applies the new
one at once), and the transport delay is resolved in sub-steps. For the linear plant that is
still one matrix step per loop step, exactly: with the delay d = q N + r sub-steps, the state
at the end of loop step n is

    z_n = Phi z_{n-1} + G0 u_{n-q} + G1 u_{n-q-1} + G2 u_{n-q-2},   Phi = A_s^N

where A_s, B_s are the plant's ZOH discretization at dt / N and each G sums A_s^(N-j) B_s
over the sub-steps j whose command involves that loop command (with its interpolation
weight). At the loop rate (N = 1) this is the loop-rate ZOH step, G1 = G2 = 0. The sensors
sample at the loop steps.

A step is split like the numerical substructure's: :meth:`ActuatorBank.prepare_next` does
what does not need the command (a node calls it after publishing the measurement), and
:meth:`ActuatorBank.step` the rest, preparing first if that was not done.

:class:`ActuatorBank` steps any number of channels at once, each with its own plant,
noise stream and limit counters: the actuators of one rig (the actuator node), or the same
rig on many perturbed plants (the offline batch runner). Both the node and the offline
backends step this object, so a ROS run and an offline run of the same configuration
produce the same numbers, and a channel's numbers do not depend on which others share its
bank.
"""
from __future__ import annotations

import inspect
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rths_msgs_py.compiled import ENABLED, flags, kernel, kernel_array
from rths_msgs_py.hysteresis import MR_COMMAND, MR_DAMPER, law_rates, padded_schedules, \
    scheduled_voltage
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter, LimiterState, limit
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.sensors import Converter, SensorNoise
from rths_actuator_sim.specimens import SPECIMENS, make_specimen, perturbed_stiffness

NOISE_BLOCK = 4096  # noise samples drawn at a time per channel (the same stream as one by one)
#: numbers per channel of BankState.hysteresis: 4 indices and M^-1, then the longest law's
LAW_WIDTH = 4 + 13
#: the column of BankState.hysteresis an MR damper's command is in
COMMAND_COLUMN = 4 + MR_COMMAND


class BankState(NamedTuple):
    """A bank's arrays as its kernels step them, per channel: the loop step's Phi (states,
    states) and G0, G1, G2 ((3, states): the weights of u_{n-q}, u_{n-q-1}, u_{n-q-2}), the
    sensors' rows of the state (2, states) and of the command (2,), the plant state, the
    limiter's state, the converter's ``[quantum (m), full scale (m)]``, the quantized loop
    commands applied (a ring of q + 3, newest at ``ints[0]``), ``ints`` [newest, q, keeps
    older commands, integrated, RK4 steps per sub-step, hysteretic], the continuous A and B,
    its sub-step weights (N, 3) and ``valve`` [supply force (N), RK4 step (s), loop step
    (s)], a hysteretic
    specimen's ``hysteresis`` per channel (channels, LAW_WIDTH): [its first state's index,
    the rod displacement's, the rod velocity's, M^-1's (0, 0), then its law's parameters]
    (rths_msgs_py.hysteresis), and buffers: the step's noise (channels, 2), the free
    response and what the sensors read of it, clean and with noise, and the RK4 stages (6,
    channels, states). ``ints[3]`` says the plant is integrated (RK4: the valve law or a
    hysteretic specimen), ``ints[5]`` which law the specimen has (ServoHydraulicPlant's
    law_kind: 0 none, else the law's ``kind``, rths_msgs_py.hysteresis). Last, an MR
    damper's command schedule per channel (channels, rows, 2: MRDamper.schedule, padded
    with rows at infinity), which sets its law's command before each step."""

    ad: np.ndarray
    gammas: np.ndarray
    outputs: np.ndarray
    command_outputs: np.ndarray
    state: np.ndarray
    limiter: LimiterState
    converter: np.ndarray
    history: np.ndarray
    ints: np.ndarray
    a: np.ndarray
    b: np.ndarray
    weights: np.ndarray
    valve: np.ndarray
    hysteresis: np.ndarray
    noise: np.ndarray
    free: np.ndarray
    clean: np.ndarray
    reading: np.ndarray
    stages: np.ndarray
    schedules: np.ndarray


# the plant state's layout (ServoHydraulicPlant's): the servo-valve's q, the actuator force
_Q, _F = ServoHydraulicPlant.Q, ServoHydraulicPlant.F


@kernel
def _loop_command(bank: BankState, age: int, c: int) -> float:
    """Channel ``c``'s quantized loop command ``age`` loop steps before the newest."""
    history = bank.history
    return history[(bank.ints[0] - age) % history.shape[0], c]


def _bank_prepare(bank: BankState, noise: np.ndarray) -> None:
    """What of the next step does not need its command: its noise (channels, 2) kept and,
    for the linear plant, the free response free = Phi z + G1 u_{n-q-1} + G2 u_{n-q-2} and
    what the sensors read of it (sums in index order)."""
    state, free, outputs = bank.state, bank.free, bank.outputs
    channels, states = state.shape
    q, older, valve = bank.ints[1], bank.ints[2] != 0, bank.ints[3] != 0
    for c in range(channels):
        bank.noise[c, 0], bank.noise[c, 1] = noise[c, 0], noise[c, 1]
    if valve:
        return
    for c in range(channels):
        for i in range(states):
            total = 0.0
            for j in range(states):
                total += bank.ad[c, i, j] * state[c, j]
            if older:  # the newest command is not yet in the ring: u_{n-q-1} is its age q
                total += bank.gammas[c, 1, i] * _loop_command(bank, q, c) + \
                    bank.gammas[c, 2, i] * _loop_command(bank, q + 1, c)
            free[c, i] = total
        for r in range(2):
            total = 0.0
            for j in range(states):
                total += outputs[c, r, j] * free[c, j]
            bank.clean[c, r] = total
            bank.reading[c, r] = total + noise[c, r]


@kernel
def _valve_derivative(bank: BankState, z: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """dz/dt of every channel: A z + B u, the force's row scaled by the orifice's
    sqrt(1 - sign(q) f / supply) (0 where the force exceeds the supply; 1 with no valve
    law, an infinite supply), and a hysteretic specimen's zeta by its own law."""
    a, b, supply = bank.a, bank.b, bank.valve[0]
    channels, states = z.shape
    for c in range(channels):
        for i in range(states):
            total = 0.0
            for j in range(states):
                total += a[c, i, j] * z[c, j]
            out[c, i] = total + b[c, i] * u[c]
        q, force = z[c, _Q], z[c, _F]
        sign = 1.0 if q > 0 else (-1.0 if q < 0 else 0.0)
        phi = np.sqrt(max(0.0, 1.0 - sign * force / supply))
        out[c, _F] += (phi - 1.0) * q
    law = bank.ints[5]
    if law == 0:
        return
    for c in range(channels):
        h = bank.hysteresis[c]
        first, x, v = int(h[0]), int(h[1]), int(h[2])
        force = law_rates(law, z[c, x], z[c, v], z[c], first, h[4:], out[c])
        if law == MR_DAMPER:  # its force on the rod (a Bouc-Wen's is A's, linear in zeta)
            out[c, v] -= h[3] * force


@kernel
def _advance_valve_law(bank: BankState) -> None:
    """One loop step through the nonlinear valve: each controller sub-step's command (its
    weights of u_{n-q}, u_{n-q-1}, u_{n-q-2}) held for dt / N, RK4 steps in each."""
    z, stages, weights = bank.state, bank.stages, bank.weights
    k1, k2, k3, k4, trial, u = stages[0], stages[1], stages[2], stages[3], stages[4], \
        stages[5, :, 0]
    channels, states = z.shape
    q, steps, h = bank.ints[1], bank.ints[4], bank.valve[1]
    for w in range(weights.shape[0]):
        for c in range(channels):
            u[c] = weights[w, 0] * _loop_command(bank, q, c) + \
                weights[w, 1] * _loop_command(bank, q + 1, c) + \
                weights[w, 2] * _loop_command(bank, q + 2, c)
        for _ in range(steps):
            _valve_derivative(bank, z, u, k1)
            for c in range(channels):
                for i in range(states):
                    trial[c, i] = z[c, i] + 0.5 * h * k1[c, i]
            _valve_derivative(bank, trial, u, k2)
            for c in range(channels):
                for i in range(states):
                    trial[c, i] = z[c, i] + 0.5 * h * k2[c, i]
            _valve_derivative(bank, trial, u, k3)
            for c in range(channels):
                for i in range(states):
                    trial[c, i] = z[c, i] + h * k3[c, i]
            _valve_derivative(bank, trial, u, k4)
            for c in range(channels):
                for i in range(states):
                    z[c, i] = z[c, i] + h / 6.0 * (k1[c, i] + 2 * k2[c, i] + 2 * k3[c, i] +
                                                   k4[c, i])


def _bank_apply(bank: BankState, command: np.ndarray, force: np.ndarray, step: int,
                applied: np.ndarray, acted: np.ndarray, measured: np.ndarray,
                truth: np.ndarray) -> int:
    """The rest of the step, after :func:`bank_prepare`: the limiter (with the force
    measured before), the D/A, the transport delay, the plant (the linear one settled from
    its free response, the valve law integrated) and the sensors and A/D: ``applied`` and
    ``acted`` the limiter's, ``measured`` and ``truth`` (2, channels) displacement and
    force (step 0 only samples). Returns how many commands the limiter changed."""
    state, command_outputs = bank.state, bank.command_outputs
    quantum, full_scale = bank.converter[0], bank.converter[1]
    channels, states = state.shape
    q, older, valve = bank.ints[1], bank.ints[2] != 0, bank.ints[3] != 0
    changed = limit(bank.limiter, step, command, force, applied, acted)
    if step > 0 and older:
        bank.ints[0] = newest = (bank.ints[0] + 1) % bank.history.shape[0]
        for c in range(channels):
            bank.history[newest, c] = np.rint(applied[c] / quantum) * quantum
    if valve and step > 0:
        if bank.ints[5] == MR_DAMPER and bank.schedules.shape[1] > 1:
            t = (step - 1) * bank.valve[2]  # the step's start: its command holds over it
            for c in range(channels):
                bank.hysteresis[c, COMMAND_COLUMN] = scheduled_voltage(bank.schedules[c], t)
        _advance_valve_law(bank)
    for c in range(channels):
        if valve or step == 0:  # the sensors sample the state
            for r in range(2):
                total = 0.0
                for j in range(states):
                    total += bank.outputs[c, r, j] * state[c, j]
                truth[r, c] = total
                measured[r, c] = total + bank.noise[c, r]
        else:
            u = _loop_command(bank, q, c) if older else \
                np.rint(applied[c] / quantum) * quantum
            for r in range(2):
                measured[r, c] = bank.reading[c, r] + command_outputs[c, r] * u
                truth[r, c] = bank.clean[c, r] + command_outputs[c, r] * u
            for i in range(states):
                state[c, i] = bank.free[c, i] + bank.gammas[c, 0, i] * u
        x = min(max(measured[0, c], -full_scale), full_scale)
        measured[0, c] = np.rint(x / quantum) * quantum
    return changed


def _bank_step(bank: BankState, noise: np.ndarray, command: np.ndarray, force: np.ndarray,
               step: int, applied: np.ndarray, acted: np.ndarray, measured: np.ndarray,
               truth: np.ndarray) -> int:
    """:func:`bank_prepare` then :func:`bank_apply`: a whole step in one call."""
    bank_prepare(bank, noise)
    return bank_apply(bank, command, force, step, applied, acted, measured, truth)


#: the bank's kernels: a step in two parts (the node prepares the next after publishing)
#: or in one (its own step, a batch's loop)
bank_prepare = kernel(_bank_prepare)
bank_apply = kernel(_bank_apply)
bank_step = kernel(_bank_step)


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
    transport_delay: float = 0.0  # s, rounded to whole controller sub-steps
    #: Hz, the servo-controller's rate, a whole multiple of the loop rate (None: the loop's)
    controller_rate: float | None = None
    #: how the controller moves between loop commands: 'linear' or 'hold'
    command_interpolation: str = 'linear'
    #: Supply-pressure force of the servo-valve orifice law, N; None: linear valve.
    valve_supply_force: float | None = None
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)


def build_plant(config: ActuatorConfig, dt: float) -> ServoHydraulicPlant:
    """The channel's plant, perturbed if the configuration says so; refuses unstable ones."""
    servo = config.servo
    props = dict(config.specimen_properties)
    if config.perturbation_seed is not None:
        rng = np.random.default_rng(config.perturbation_seed)
        servo = servo.perturbed(rng)
        props['stiffness'] = perturbed_stiffness(
            props.get('stiffness', _default_stiffness(config.specimen)), rng)
    plant = ServoHydraulicPlant(servo, make_specimen(config.specimen, **props), dt,
                                valve_supply_force=config.valve_supply_force)
    law = plant.specimen.hysteresis
    for voltage in (law.voltages if plant.law_kind == MR_DAMPER else (None,)):
        poles = np.linalg.eigvals(plant.small_motion(voltage)[0])
        if np.max(poles.real) >= 0:
            raise ValueError(f'the configured plant (specimen {config.specimen}'
                             + (f', at {voltage:g} V' if voltage is not None else '')
                             + f') is unstable: pole at {poles[np.argmax(poles.real)]:.3g} '
                             'rad/s')
    return plant


@dataclass(slots=True)  # one per step: slotted, not frozen (half the construction cost)
class ActuatorStep:
    """What one step produced, per channel: measured displacement m and force N, the command
    applied (m), which limits acted ((channels, 3), see ``limits.LIMIT_KINDS``), and the
    plant's true rod displacement m and specimen force N (no sensor noise, no A/D: what only
    a simulator knows, for scoring against the truth)."""

    displacement: np.ndarray
    force: np.ndarray
    applied_command: np.ndarray
    limited: np.ndarray
    true_displacement: np.ndarray
    true_force: np.ndarray


class ActuatorBank:
    """Channels sharing the specimen kind, converter, transport delay, valve law and limits
    (one rig description); plants and noise streams are each channel's own."""

    def __init__(self, configs: Sequence[ActuatorConfig], dt: float) -> None:
        if not configs:
            raise ValueError('an actuator bank needs at least one channel')
        self.configs = list(configs)
        self.dt = dt
        first = self.configs[0]
        for label in ('specimen', 'converter', 'transport_delay', 'valve_supply_force',
                      'limits', 'controller_rate', 'command_interpolation'):
            if any(getattr(c, label) != getattr(first, label) for c in self.configs):
                raise ValueError(f'the channels of one actuator bank must share {label}')
        self.substeps = controller_substeps(first.controller_rate, dt)
        if first.command_interpolation not in INTERPOLATIONS:
            raise ValueError(f'command_interpolation must be one of {INTERPOLATIONS}, got '
                             f'{first.command_interpolation!r}')
        self.sub_dt = dt / self.substeps
        self.plants = [build_plant(c, self.sub_dt) for c in self.configs]
        # the transport delay in sub-steps: q whole loop steps and r sub-steps
        delay = int(round(first.transport_delay / self.sub_dt))
        self.delay_steps, self._delay_substeps = divmod(delay, self.substeps)
        weights = loop_step_weights(self.substeps, self._delay_substeps,
                                    first.command_interpolation)
        steps = [_loop_step(p.Ad, p.Bd, weights) for p in self.plants]
        self.Ad = np.array([phi for phi, _ in steps])
        gammas = np.array([gamma for _, gamma in steps])
        self.Bd = gammas[:, 0]  # the command applied latest: u_{n-q}
        self._weights = weights
        self.A = np.array([p.A for p in self.plants])
        self.B = np.array([p.B for p in self.plants])
        self.force_row = np.array([p.force_row() for p in self.plants])
        # rows: measured displacement, load-cell force
        self._outputs = np.stack([np.eye(self.A.shape[1])[ServoHydraulicPlant.X][None]
                                  .repeat(len(self.plants), 0), self.force_row], axis=1)
        self._command_outputs = (self._outputs @ self.Bd[:, :, None])[:, :, 0]
        self.converter = first.converter
        if first.limits.stroke > first.converter.full_scale:
            raise ValueError(f'limits.stroke ({first.limits.stroke} m) exceeds '
                             f'plant.converter_full_scale ({first.converter.full_scale} m): the '
                             'D/A converter cannot command the whole stroke')
        self.supply = first.valve_supply_force
        self._hysteresis = np.zeros((self.channels, LAW_WIDTH))
        for row, p in zip(self._hysteresis, self.plants):
            if p.law_kind:
                law = p.specimen.hysteresis.parameters()
                row[:4 + len(law)] = [p.law_state, p.X, p.X + p.specimen.n_dofs,
                                      np.linalg.inv(p.specimen.M)[0, 0], *law]
        # each channel's MR damper command schedule (a channel without one: a single row)
        self._schedules = padded_schedules(
            [p.specimen.hysteresis.schedule() if p.law_kind == MR_DAMPER else np.zeros((1, 2))
             for p in self.plants])
        hysteretic = any(p.law_kind for p in self.plants)
        #: integrated by RK4 sub-steps (the valve law, a hysteretic specimen), not by Phi
        self.integrated = self.supply is not None or hysteretic
        # the loop commands before the newest matter only with a delay, sub-steps that ramp
        # or hold them, or an integrated plant (which reads them all); else the newest is all
        self._keeps_history = bool(self.delay_steps or self.substeps > 1 or self.integrated)
        self.limiter = CommandLimiter(first.limits, dt, len(self.configs))
        self._sigma = np.array([[c.sensor_noise.displacement, c.sensor_noise.force]
                                if c.noise else [0.0, 0.0] for c in self.configs])
        self._noisy = any(c.noise for c in self.configs)
        self._no_noise = np.zeros((len(self.configs), 2))
        self._rngs = [np.random.default_rng(c.noise_seed) for c in self.configs]
        self._gammas = kernel_array(gammas)  # (channels, 3, states): G0, G1, G2
        self._converter = np.array([self.converter.step, self.converter.full_scale],
                                   dtype=float)
        self._none_acted = np.zeros((self.channels, 3), dtype=bool)
        self._none_acted.flags.writeable = False
        self.reset()
        if ENABLED:  # compiled now, not in a loop's first step (on copies of the state)
            n, bank = self.channels, self.bank_state
            limiter = bank.limiter
            copy = bank._replace(
                state=bank.state.copy(), history=bank.history.copy(), ints=bank.ints.copy(),
                limiter=LimiterState(np.zeros(n), limiter.bounds, np.zeros_like(limiter.counts),
                                     np.zeros_like(limiter.first_step)))
            signals = (np.zeros(n), np.zeros(n), 0, np.empty(n), np.zeros((n, 3), dtype=bool),
                       np.empty((2, n)), np.empty((2, n)))
            bank_step(copy, np.zeros((n, 2)), *signals)
            bank_prepare(copy, np.zeros((n, 2)))
            bank_apply(copy, *signals)

    @property
    def channels(self) -> int:
        return len(self.configs)

    def reset(self) -> None:
        n, states = self.channels, self.A.shape[1]
        first = self.plants[0]
        rk_steps = first.substeps if self.integrated else 0
        #: the arrays the bank's kernels step (a batch's loop steps them in place)
        self.bank_state = BankState(
            self.Ad, self._gammas, self._outputs, self._command_outputs,
            np.zeros((n, states)), self.limiter.state, self._converter,
            np.zeros((self.delay_steps + 3, n)),
            flags(0, self.delay_steps, self._keeps_history, self.integrated, rk_steps,
                  self.plants[0].law_kind),
            self.A, self.B, kernel_array(self._weights),
            np.array([self.supply if self.supply is not None else np.inf,
                      self.sub_dt / max(rk_steps, 1), self.dt]), self._hysteresis,
            np.zeros((n, 2)), np.zeros((n, states)), np.zeros((n, 2)), np.zeros((n, 2)),
            np.zeros((6, n, states)), self._schedules)
        for c, p in enumerate(self.plants):
            if p.law_kind == MR_DAMPER:  # its coil is energized before the test
                voltage = p.specimen.hysteresis.voltage
                self.bank_state.state[c, p.law_state + 2] = voltage
                self._hysteresis[c, COMMAND_COLUMN] = voltage  # a schedule moves it
        self._last_force = np.zeros(n)
        self._noise = np.zeros((0, n, 2))
        self._noise_index = 0
        self.step_count = 0
        self._prepared = False

    @property
    def state(self) -> np.ndarray:
        """Plant states of every channel, (channels, states), after the last step."""
        return self.bank_state.state

    def prepare_next(self) -> None:
        """Everything of the next step that does not need its command: the sensor noise and,
        for the linear plant, its free response and what the sensors would read from it.
        Idempotent; :meth:`step` calls it if the node did not."""
        if not self._prepared:
            bank_prepare(self.bank_state, self._step_noise())
            self._prepared = True

    def steps_taken(self, steps: int, last_force: np.ndarray, noise_index: int) -> None:
        """A kernel stepped :attr:`bank_state` ``steps`` times, the last measuring
        ``last_force`` (N), and used this block's noise up to ``noise_index``."""
        self.step_count += steps
        self._last_force = np.array(last_force, dtype=float)
        self._noise_index = int(noise_index)

    def _step_noise(self) -> np.ndarray:
        """The next step's noise (channels, 2): drawn, or zeros without noise."""
        return self._draw_noise() if self._noisy else self._no_noise

    def _draw_noise(self) -> np.ndarray:
        """(channels, 2) noise of displacement (m) and force (N), sigma applied."""
        if self._noise_index >= len(self._noise):
            self._noise = np.stack([rng.standard_normal((NOISE_BLOCK, 2)) for rng in self._rngs],
                                   axis=1) * self._sigma
            self._noise_index = 0
        sample = self._noise[self._noise_index]
        self._noise_index += 1
        return sample

    def noise_block(self) -> tuple[np.ndarray, int]:
        """(block, index): the sensor noise drawn ahead, (samples, channels, 2) with sigma
        applied (zeros without noise), and the index of the next step's sample, a new block
        drawn if this one is used up; for a kernel that steps this bank (and then sets
        ``_noise_index`` past what it used)."""
        if not self._noisy:
            if len(self._noise) != NOISE_BLOCK:
                self._noise = np.zeros((NOISE_BLOCK, self.channels, 2))
            self._noise_index %= NOISE_BLOCK
        elif self._noise_index >= len(self._noise):
            self._draw_noise()
            self._noise_index = 0
        return self._noise, self._noise_index

    def step(self, step: int, command: np.ndarray) -> ActuatorStep:
        """Apply each channel's command of ``step`` (held over [t_{step-1}, t_step)) and
        return the measurements sampled at t_step. Step 0 only samples the specimens at rest."""
        n = self.channels
        applied, acted = np.empty(n), np.zeros((n, 3), dtype=bool)
        measured, truth = np.empty((2, n)), np.empty((2, n))
        command, force = kernel_array(command), kernel_array(self._last_force)
        if self._prepared:
            changed = bank_apply(self.bank_state, command, force, int(step), applied, acted,
                                 measured, truth)
        else:
            changed = bank_step(self.bank_state, self._step_noise(), command, force,
                                int(step), applied, acted, measured, truth)
        self._prepared = False
        self._last_force = measured[1]
        self.step_count += 1
        return ActuatorStep(measured[0], measured[1], applied,
                            acted if changed else self._none_acted, truth[0], truth[1])


INTERPOLATIONS = ('linear', 'hold')


def controller_substeps(controller_rate: float | None, dt: float) -> int:
    """N: controller sub-steps per loop step (1 without a controller rate)."""
    if controller_rate is None:
        return 1
    n = controller_rate * dt
    if not (np.isfinite(n) and n >= 1 - 1e-9 and abs(n - round(n)) < 1e-6):
        raise ValueError(f'controller_rate {controller_rate:g} Hz must be a whole multiple of the '
                         f'loop rate {1 / dt:g} Hz (1, 2, 4 ... times it)')
    return int(round(n))


def loop_step_weights(substeps: int, delay_substeps: int, interpolation: str) -> np.ndarray:
    """(N, 3): the command of each sub-step j = 1..N of a loop step as weights of the loop
    commands u_{n-q}, u_{n-q-1}, u_{n-q-2} (the delay's whole loop steps q aside; r =
    ``delay_substeps`` sub-steps of it shift the sequence within the loop step)."""
    n, r = substeps, delay_substeps
    weights = np.zeros((n, 3))
    for j in range(1, n + 1):
        newer, i = (0, j - r) if j > r else (1, j - r + n)  # which pair, step in its ramp
        if interpolation == 'hold':
            weights[j - 1, newer] = 1.0
        else:  # from the older of the pair to the newer, reached on its last sub-step
            weights[j - 1, newer] = i / n
            weights[j - 1, newer + 1] = 1.0 - i / n
    return weights


def _loop_step(ad: np.ndarray, bd: np.ndarray,
               weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phi = Ad^N and (3, states) G: the loop step of N sub-steps with these weights."""
    n = len(weights)
    if n == 1 and weights[0, 0] == 1.0:
        return ad, np.stack([bd, np.zeros_like(bd), np.zeros_like(bd)])
    gammas = np.zeros((3, len(bd)))
    power = np.eye(len(ad))  # Ad^(N - j), j from N down; Ad^N at the end
    for j in range(n, 0, -1):
        gammas += weights[j - 1][:, None] * (power @ bd)[None]
        power = ad @ power
    return power, gammas


def _default_stiffness(specimen: str) -> float:
    """The specimen factory's default stiffness, the centre of the perturbed draws."""
    return float(inspect.signature(SPECIMENS[specimen]).parameters['stiffness'].default)
