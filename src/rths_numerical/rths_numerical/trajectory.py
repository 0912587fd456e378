"""Prescribed desired motions for actuator tests without a numerical substructure.

A :class:`TrajectorySource` steps like :class:`~rths_numerical.substructure.NumericalSubstructure`
(``start``, ``advance``), ignoring the measured force, so the same nodes and the same
offline loop play it. Displacement m, velocity m/s, acceleration m/s^2, all exact
derivatives of the played displacement (spectral for noise, analytic for chirps, cubic
spline for files), so the feedforward compensator sees consistent derivatives.

- ``blwn``: Gaussian noise band-limited to [f_min, f_max] Hz, scaled to ``rms`` m, with
  smooth ramps of ``ramp`` s in and out (the paper's W10 ... W40 are 0-10 ... 0-40 Hz);
- ``chirp``: linear sweep f_min -> f_max Hz, amplitude m, ramps as above;
- ``file``: two columns, time s and displacement m.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.interpolate
from rths_msgs_py.signals import InterfaceMotion

from rths_numerical.ground_motion import band_limited_spectrum

TRAJECTORY_KINDS = ('blwn', 'chirp', 'file')


def _ramp(t: np.ndarray, duration: float, ramp: float) -> tuple[np.ndarray, ...]:
    """Window w (quintic smoothstep ramps of ``ramp`` s in and out, so w, w' and w'' are
    continuous and x, v, a all start and end at zero) and its first two derivatives."""
    w, dw, ddw = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
    if ramp <= 0:
        return w, dw, ddw
    for mask, tau, sign in ((t < ramp, t, 1.0), (t > duration - ramp, duration - t, -1.0)):
        u = tau[mask] / ramp
        w[mask] = u ** 3 * (10 - 15 * u + 6 * u * u)
        dw[mask] = sign * 30 * u * u * (1 - u) ** 2 / ramp
        ddw[mask] = 60 * u * (1 - u) * (1 - 2 * u) / ramp ** 2
    return w, dw, ddw


def band_limited_motion(n_steps: int, dt: float, f_min: float, f_max: float, rms: float,
                        seed: int, ramp: float) -> np.ndarray:
    """Rows (x, v, a) at steps 0..n_steps of windowed band-limited white noise."""
    n = n_steps + 1
    f, spectrum = band_limited_spectrum(n, dt, f_min, f_max, seed, label='trajectory band')
    jw = 2j * np.pi * f
    s = np.fft.irfft(spectrum, n)
    scale = rms / np.sqrt(np.mean(s ** 2))
    s, ds, dds = (scale * np.fft.irfft(spectrum * jw ** k, n) for k in range(3))
    t = np.arange(n) * dt
    w, dw, ddw = _ramp(t, t[-1], ramp)
    return np.stack([w * s, dw * s + w * ds, ddw * s + 2 * dw * ds + w * dds])


def chirp_motion(n_steps: int, dt: float, f_min: float, f_max: float, amplitude: float,
                 ramp: float) -> np.ndarray:
    t = np.arange(n_steps + 1) * dt
    duration = t[-1]
    rate = (f_max - f_min) / duration
    phase = 2 * np.pi * (f_min * t + 0.5 * rate * t ** 2)
    dphase = 2 * np.pi * (f_min + rate * t)
    ddphase = 2 * np.pi * rate
    s = amplitude * np.sin(phase)
    ds = amplitude * np.cos(phase) * dphase
    dds = amplitude * (-np.sin(phase) * dphase ** 2 + np.cos(phase) * ddphase)
    w, dw, ddw = _ramp(t, duration, ramp)
    return np.stack([w * s, dw * s + w * ds, ddw * s + 2 * dw * ds + w * dds])


def file_motion(path: Path | str, n_steps: int, dt: float) -> np.ndarray:
    path = Path(path)
    try:
        data = np.loadtxt(path, comments='#', ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f'trajectory file {path}: cannot read (time s, displacement m) '
                         f'columns: {exc}') from exc
    if data.shape[1] != 2 or data.shape[0] < 4 or np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f'trajectory file {path}: expected at least 4 rows of (time s, '
                         'displacement m) with time increasing')
    spline = scipy.interpolate.CubicSpline(data[:, 0] - data[0, 0], data[:, 1])
    t = np.clip(np.arange(n_steps + 1) * dt, 0, data[-1, 0] - data[0, 0])
    return np.stack([spline(t), spline(t, 1), spline(t, 2)])


class TrajectorySource:
    """Plays rows (x, v, a) of one motion on every actuator, one step per ``advance``."""

    def __init__(self, name: str, motion: np.ndarray, n_actuators: int) -> None:
        self.name = name
        self.motion = motion
        self.n_actuators = n_actuators
        self.n_steps = motion.shape[1] - 1
        self.step = 0

    def _at(self, step: int) -> InterfaceMotion:
        x, v, a = (np.full(self.n_actuators, self.motion[i, step]) for i in range(3))
        return InterfaceMotion(step, x, v, a)

    def start(self) -> InterfaceMotion:
        self.step = 0
        return self._at(0)

    @property
    def finished(self) -> bool:
        return self.step >= self.n_steps

    def prepare_next(self) -> None:
        """Nothing to prepare: the motion is prescribed (the NS node calls this)."""

    def advance(self, force: np.ndarray) -> InterfaceMotion:
        del force  # a prescribed motion does not react to the specimen
        if self.finished:
            raise RuntimeError(f'the trajectory has finished its {self.n_steps} steps')
        self.step += 1
        return self._at(self.step)
