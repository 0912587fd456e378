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
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rths_msgs_py.compiled import ENABLED, kernel, kernel_array
from rths_msgs_py.limits import ActuatorLimits, CommandLimiter, LimiterState, limit
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.sensors import Converter, SensorNoise
from rths_actuator_sim.specimens import SPECIMENS, make_specimen, perturbed_stiffness

NOISE_BLOCK = 4096  # noise samples drawn at a time per channel (the same stream as one by one)


def _free_response(ad: np.ndarray, state: np.ndarray, outputs: np.ndarray,
                   noise: np.ndarray, free: np.ndarray, clean: np.ndarray,
                   reading: np.ndarray) -> None:
    """The linear plant's free step per channel, free = Ad z, and what the sensors read of
    it: clean = outputs free, reading = clean + noise (``noise`` (channels, 2), zeros for
    none); sums in index order."""
    for c in range(state.shape[0]):
        for i in range(state.shape[1]):
            total = 0.0
            for j in range(state.shape[1]):
                total += ad[c, i, j] * state[c, j]
            free[c, i] = total
        for r in range(2):
            total = 0.0
            for j in range(state.shape[1]):
                total += outputs[c, r, j] * free[c, j]
            clean[c, r] = total
            reading[c, r] = total + noise[c, r]


_FREE_RESPONSE = kernel(_free_response)


class LinearBankState(NamedTuple):
    """The arrays of a bank of linear plants without older loop commands: per channel the
    loop step's Ad (states, states) and Bd (states,), the sensors' rows of the state
    (2, states) and of the command (2,), the plant state, the limiter's state, and the
    converter's ``[quantum (m), full scale (m)]``."""

    ad: np.ndarray
    bd: np.ndarray
    outputs: np.ndarray
    command_outputs: np.ndarray
    state: np.ndarray
    limiter: LimiterState
    converter: np.ndarray


def _linear_step(bank: LinearBankState, noise: np.ndarray, command: np.ndarray,
                 force: np.ndarray, step: int, applied: np.ndarray, acted: np.ndarray,
                 measured: np.ndarray, truth: np.ndarray) -> int:
    """ActuatorBank.step of the linear plant with no older loop commands, in one call, in
    the operation order of its prepared path (free response, the limiter with the force
    measured before, the converters; the state settled at once): ``applied`` and ``acted``
    the limiter's, ``measured`` and ``truth`` (2, channels) displacement and force, the
    state updated (step 0 only samples). Returns how many commands the limiter changed."""
    state, bd, command_outputs = bank.state, bank.bd, bank.command_outputs
    quantum, full_scale = bank.converter[0], bank.converter[1]
    channels, states = state.shape
    free, clean, reading = np.empty((channels, states)), np.empty((channels, 2)), \
        np.empty((channels, 2))
    _FREE_RESPONSE(bank.ad, state, bank.outputs, noise, free, clean, reading)
    changed = limit(bank.limiter, step, command, force, applied, acted)
    for c in range(channels):
        u = np.rint(applied[c] / quantum) * quantum if step > 0 else 0.0
        for r in range(2):
            measured[r, c] = reading[c, r] + command_outputs[c, r] * u
            truth[r, c] = clean[c, r] + command_outputs[c, r] * u
        x = min(max(measured[0, c], -full_scale), full_scale)
        measured[0, c] = np.rint(x / quantum) * quantum
        if step > 0:
            for i in range(states):
                state[c, i] = free[c, i] + bd[c, i] * u
    return changed


#: a bank of linear plants stepped by a kernel (its own step, a batch's loop)
linear_step = kernel(_linear_step)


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
    poles = np.linalg.eigvals(plant.A)
    if np.max(poles.real) >= 0:
        raise ValueError(f'the configured plant (specimen {config.specimen}) is unstable: '
                         f'pole at {poles[np.argmax(poles.real)]:.3g} rad/s')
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
        self._older = gammas[:, 1:] if np.count_nonzero(gammas[:, 1:]) else None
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
        # the loop commands before the newest matter only with a delay, sub-steps that ramp
        # or hold them, or the valve law (which reads them all); else the newest is all
        self._keeps_history = bool(self.delay_steps or self.substeps > 1 or
                                   self.supply is not None)
        self.limiter = CommandLimiter(first.limits, dt, len(self.configs))
        self._sigma = np.array([[c.sensor_noise.displacement, c.sensor_noise.force]
                                if c.noise else [0.0, 0.0] for c in self.configs])
        self._noisy = any(c.noise for c in self.configs)
        self._no_noise = np.zeros((len(self.configs), 2))
        self._rngs = [np.random.default_rng(c.noise_seed) for c in self.configs]
        #: the linear plant without older loop commands steps in one kernel call
        self.one_call = ENABLED and not self._keeps_history and self._older is None
        self._bd_rows = kernel_array(self.Bd)  # C order, as every kernel takes
        self._converter = np.array([self.converter.step, self.converter.full_scale],
                                   dtype=float)
        self._none_acted = np.zeros((self.channels, 3), dtype=bool)
        self._none_acted.flags.writeable = False
        self.reset()
        if ENABLED:  # compiled now, not in a loop's first step
            _FREE_RESPONSE(self.Ad, self._state, self._outputs, self._no_noise,
                           np.empty_like(self._state), *np.empty((2, self.channels, 2)))
        if self.one_call:  # on copies: the noise streams and the limiter stay untouched
            n, bank = self.channels, self.linear_state()
            limiter = bank.limiter
            linear_step(bank._replace(state=bank.state.copy(), limiter=LimiterState(
                np.zeros(n), limiter.bounds, np.zeros_like(limiter.counts),
                np.zeros_like(limiter.first_step))), self._no_noise, np.zeros(n), np.zeros(n),
                0, np.empty(n), np.zeros((n, 3), dtype=bool), np.empty((2, n)),
                np.empty((2, n)))

    @property
    def channels(self) -> int:
        return len(self.configs)

    def reset(self) -> None:
        n = self.channels
        self._state = np.zeros((n, self.A.shape[1]))
        # the quantized loop commands applied, newest last: u_{n-q}, and the two before
        self._applied = deque([np.zeros(n)] * (self.delay_steps + 3),
                              maxlen=self.delay_steps + 3)
        self._last_force = np.zeros(n)
        self._noise = np.zeros((0, n, 2))
        self._noise_index = 0
        self.step_count = 0
        self._unsettled: tuple[np.ndarray, np.ndarray] | None = None  # (free state, u)
        self._next: tuple | None = None

    @property
    def state(self) -> np.ndarray:
        """Plant states of every channel, (channels, states), after the last step."""
        self._settle()
        return self._state

    def _settle(self) -> None:
        """Complete the state of the step last taken from the command it applied."""
        if self._unsettled is not None:
            free, u = self._unsettled
            self._unsettled = None
            self._state = free + self.Bd * u[:, None]

    def prepare_next(self) -> None:
        """Everything of the next step that does not need its command: the limits' interval,
        the sensor noise and, for the linear plant, its free response and what the sensors
        would read from it. Idempotent; :meth:`step` calls it if the node did not."""
        self._settle()
        if self._next is not None:
            return
        self.limiter.prepare(self._last_force)
        noise = self._draw_noise() if self._noisy else None
        free = clean = reading = None
        if self.supply is None:
            if ENABLED and self._older is None:
                free, clean = np.empty_like(self._state), np.empty((self.channels, 2))
                reading = np.empty_like(clean) if noise is not None else clean
                _FREE_RESPONSE(self.Ad, self._state, self._outputs,
                               noise if noise is not None else self._no_noise, free, clean,
                               reading)
                self._next = (noise, free, clean, reading)
                return
            free = (self.Ad @ self._state[:, :, None])[:, :, 0]
            if self._older is not None:  # sub-steps still on the loop commands before
                q = self.delay_steps
                free = free + self._older[:, 0] * self._applied[-1 - q][:, None] + \
                    self._older[:, 1] * self._applied[-2 - q][:, None]
            clean = (self._outputs @ free[:, :, None])[:, :, 0]
            reading = clean + noise if noise is not None else clean
        self._next = (noise, free, clean, reading)

    def linear_state(self) -> LinearBankState:
        """The bank's arrays as :func:`linear_step` takes them (``one_call`` banks only; the
        plant state settled first). A kernel that steps the bank updates them in place and
        then says so with :meth:`linear_steps_taken`."""
        self._settle()
        return LinearBankState(self.Ad, self._bd_rows, self._outputs, self._command_outputs,
                               self._state, self.limiter.state, self._converter)

    def linear_steps_taken(self, steps: int, last_force: np.ndarray, noise_index: int) -> None:
        """A kernel stepped :meth:`linear_state` ``steps`` times, the last measuring
        ``last_force`` (N), and used this block's noise up to ``noise_index``."""
        self.step_count += steps
        self._last_force = np.array(last_force, dtype=float)
        self._noise_index = int(noise_index)

    def _step_linear(self, step: int, command: np.ndarray) -> ActuatorStep:
        """:meth:`step` in one kernel call (what it does prepared, the same numbers)."""
        n = self.channels
        noise = self._draw_noise() if self._noisy else self._no_noise
        applied, acted = np.empty(n), np.zeros((n, 3), dtype=bool)
        measured, truth = np.empty((2, n)), np.empty((2, n))
        if not linear_step(self.linear_state(), noise, command, kernel_array(self._last_force),
                           int(step), applied, acted, measured, truth):
            acted = self._none_acted
        self._last_force = measured[1]
        self.step_count += 1
        return ActuatorStep(measured[0], measured[1], applied, acted, truth[0], truth[1])

    def _derivative(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        dz = np.einsum('bij,bj->bi', self.A, z) + self.B * u[:, None]
        q, force = z[:, ServoHydraulicPlant.Q], z[:, ServoHydraulicPlant.F]
        phi = np.sqrt(np.maximum(0.0, 1.0 - np.sign(q) * force / self.supply))
        dz[:, ServoHydraulicPlant.F] += (phi - 1.0) * q
        return dz

    def _advance_valve_law(self) -> None:
        """One loop step through the nonlinear valve: each controller sub-step's command held
        for its dt / N, RK4 steps in each (the linear plant's exact step is split between
        prepare_next and _settle)."""
        substeps = self.plants[0].substeps
        h = self.sub_dt / substeps
        q = self.delay_steps
        loop = np.stack([self._applied[-1 - q], self._applied[-2 - q], self._applied[-3 - q]])
        z = self._state
        for w in self._weights:  # (N, 3): each sub-step's weights of u_{n-q}, u_{n-q-1}, ...
            u = w @ loop
            for _ in range(substeps):
                k1 = self._derivative(z, u)
                k2 = self._derivative(z + 0.5 * h * k1, u)
                k3 = self._derivative(z + 0.5 * h * k2, u)
                k4 = self._derivative(z + h * k3, u)
                z = z + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._state = z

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
        if self.one_call and self._next is None:
            return self._step_linear(step, kernel_array(command))
        self.prepare_next()
        (noise, free, clean, reading), self._next = self._next, None
        applied, limited = self.limiter.apply(step, np.asarray(command, dtype=float))
        u = self.converter.quantize(applied)  # within the stroke, so within full scale
        if step > 0 and self._keeps_history:
            self._applied.append(u)
            u = self._applied[-1 - self.delay_steps]
        if step > 0 and free is not None:
            y = reading + self._command_outputs * u[:, None]
            truth = clean + self._command_outputs * u[:, None] if noise is not None else y
            self._unsettled = (free, u)
        else:
            if step > 0:
                self._advance_valve_law()
            truth = (self._outputs @ self._state[:, :, None])[:, :, 0]
            y = truth + noise if noise is not None else truth
        x, f = self.converter(y[:, 0]), y[:, 1]
        self._last_force = f
        self.step_count += 1
        return ActuatorStep(x, f, applied, limited, truth[:, 0], truth[:, 1])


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
