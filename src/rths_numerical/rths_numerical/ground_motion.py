"""Ground acceleration input: PEER NGA .AT2 files, two-column text files, generated signals.

All accelerations are in m/s^2 (AT2 files, in g, are converted with g = 9.80665 m/s^2).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import scipy.signal

STANDARD_GRAVITY = 9.80665  # m/s^2

#: Records shipped with the package (the RTHS benchmark's, unscaled, 5 s of zeros each side).
BUILTIN_RECORDS = {
    'el_centro': 'el_centro_1940_ns.txt',
    'kobe': 'kobe_1995.txt',
    'morgan_hill': 'morgan_hill_1984.txt',
}


class GroundMotionError(ValueError):
    """A ground-motion file or specification is invalid; the message names it and the problem."""


@dataclass(frozen=True)
class GroundMotion:
    """A ground acceleration record: sample times (s) and acceleration (m/s^2)."""

    name: str
    time: np.ndarray
    acceleration: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0]) if len(self.time) else 0.0

    def scaled(self, factor: float) -> GroundMotion:
        return GroundMotion(f'{self.name} x{factor:g}', self.time, self.acceleration * factor)

    def sample(self, dt: float, n_steps: int) -> np.ndarray:
        """Acceleration at t_n = n dt for n = 0..n_steps-1, linear interpolation, zero outside."""
        t = np.arange(n_steps) * dt
        return np.interp(t, self.time, self.acceleration, left=0.0, right=0.0)


def integrate_ground_motion(ag: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground velocity (m/s) and displacement (m) from samples of ag, assuming ag is linear
    between samples (exact for that assumption), starting at rest."""
    vg = np.zeros_like(ag)
    xg = np.zeros_like(ag)
    if len(ag) > 1:
        vg[1:] = np.cumsum(0.5 * dt * (ag[:-1] + ag[1:]))
        xg[1:] = np.cumsum(dt * vg[:-1] + dt * dt * (ag[:-1] / 3.0 + ag[1:] / 6.0))
    return vg, xg


_NPTS = re.compile(r'NPTS\s*=\s*(\d+)', re.IGNORECASE)
_DT = re.compile(r'DT\s*=\s*([0-9.eE+-]+)', re.IGNORECASE)


def read_at2(path: Path | str) -> GroundMotion:
    """Read a PEER NGA ``.AT2`` file: four header lines (the fourth giving NPTS and DT),
    then accelerations in g, several per line."""
    path = Path(path)
    try:
        lines = path.read_text(errors='strict').splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise GroundMotionError(f'{path}: cannot read AT2 file: {exc}') from exc
    if len(lines) < 5:
        raise GroundMotionError(f'{path}: an AT2 file has 4 header lines and data; this one has '
                                f'{len(lines)} lines')
    if 'G' not in lines[2].upper().split() and 'UNITS OF G' not in lines[2].upper():
        raise GroundMotionError(f'{path}: line 3 should state acceleration in units of g, '
                                f'got {lines[2].strip()!r}')
    npts, dt = _NPTS.search(lines[3]), _DT.search(lines[3])
    if not npts or not dt:
        raise GroundMotionError(f'{path}: line 4 must give NPTS= and DT=, got {lines[3].strip()!r}')
    n, step = int(npts.group(1)), float(dt.group(1).rstrip('.'))
    if not step > 0:
        raise GroundMotionError(f'{path}: DT must be positive, got {step}')
    values: list[float] = []
    for number, line in enumerate(lines[4:], start=5):
        for token in line.replace(',', ' ').split():
            try:
                values.append(float(token))
            except ValueError:
                raise GroundMotionError(f'{path}: line {number}: {token!r} is not a number') from None
    if len(values) != n:
        raise GroundMotionError(f'{path}: header says NPTS={n} but the file has {len(values)} '
                                'values')
    acc = np.asarray(values) * STANDARD_GRAVITY
    if not np.all(np.isfinite(acc)):
        raise GroundMotionError(f'{path}: the record contains non-finite values')
    return GroundMotion(path.stem, np.arange(n) * step, acc)


def read_two_column(path: Path | str) -> GroundMotion:
    """Read a text file of ``time [s]  acceleration [m/s^2]`` rows; ``#`` starts a comment."""
    path = Path(path)
    try:
        data = np.loadtxt(path, comments='#', ndmin=2)
    except (OSError, ValueError) as exc:
        raise GroundMotionError(f'{path}: cannot read a two-column (time, acceleration) file: '
                                f'{exc}') from exc
    if data.shape[1] != 2 or data.shape[0] < 2:
        raise GroundMotionError(f'{path}: expected at least 2 rows of 2 columns (time s, '
                                f'acceleration m/s^2), got shape {data.shape}')
    if not np.all(np.isfinite(data)):
        raise GroundMotionError(f'{path}: the record contains non-finite values')
    if np.any(np.diff(data[:, 0]) <= 0):
        raise GroundMotionError(f'{path}: time (first column) must increase strictly')
    return GroundMotion(path.stem, data[:, 0] - data[0, 0], data[:, 1])


def _ramp(n: int, n_ramp: int) -> np.ndarray:
    """Raised-cosine ramp in and out over n_ramp samples."""
    w = np.ones(n)
    n_ramp = min(n_ramp, n // 2)
    if n_ramp > 0:
        r = 0.5 * (1 - np.cos(np.pi * np.arange(n_ramp) / n_ramp))
        w[:n_ramp] = r
        w[n - n_ramp:] = r[::-1]
    return w


def band_limited_spectrum(n: int, dt: float, f_min: float, f_max: float, seed: int,
                          label: str = 'band') -> tuple[np.ndarray, np.ndarray]:
    """(frequencies Hz, rfft spectrum) of n samples of Gaussian white noise with everything
    outside [f_min, f_max] Hz zeroed."""
    if not 0 <= f_min < f_max <= 0.5 / dt:
        raise GroundMotionError(f'{label} [{f_min}, {f_max}] Hz must satisfy 0 <= f_min < '
                                f'f_max <= Nyquist = {0.5 / dt:g} Hz')
    rng = np.random.default_rng(seed)
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    spectrum[(f < f_min) | (f > f_max)] = 0.0
    return f, spectrum


def band_limited_white_noise(duration: float, dt: float, f_max: float, rms: float, seed: int,
                             f_min: float = 0.0, ramp: float = 1.0) -> GroundMotion:
    """Gaussian white noise band-limited to [f_min, f_max] Hz by zeroing its spectrum,
    scaled to ``rms`` (before the raised-cosine ramps of ``ramp`` s at each end)."""
    n = int(round(duration / dt)) + 1
    _, spectrum = band_limited_spectrum(n, dt, f_min, f_max, seed)
    signal = np.fft.irfft(spectrum, n)
    signal *= rms / np.sqrt(np.mean(signal ** 2))
    return GroundMotion(f'blwn {f_min:g}-{f_max:g} Hz', np.arange(n) * dt,
                        signal * _ramp(n, int(round(ramp / dt))))


def chirp(duration: float, dt: float, f0: float, f1: float, amplitude: float,
          ramp: float = 0.5) -> GroundMotion:
    """Linear sine sweep from f0 to f1 Hz over ``duration``, amplitude in m/s^2."""
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    signal = amplitude * scipy.signal.chirp(t, f0=f0, t1=duration, f1=f1, method='linear', phi=-90)
    return GroundMotion(f'chirp {f0:g}-{f1:g} Hz', t, signal * _ramp(n, int(round(ramp / dt))))


def builtin_record(name: str) -> GroundMotion:
    """One of the records shipped with the package, unscaled."""
    if name not in BUILTIN_RECORDS:
        raise GroundMotionError(f'unknown built-in record {name!r}; choose one of '
                                f'{sorted(BUILTIN_RECORDS)}')
    ref = resources.files('rths_numerical') / 'data' / BUILTIN_RECORDS[name]
    with resources.as_file(ref) as path:
        gm = read_two_column(path)
    return GroundMotion(name, gm.time, gm.acceleration)


#: sources generated for the run's duration, not read from a record
GENERATED_SOURCES = ('', 'none', 'blwn', 'chirp')


def load_ground_motion(source: str, scale: float = 1.0, dt: float = 1e-3,
                       duration: float = 10.0, f_min: float = 0.0, f_max: float = 10.0,
                       rms: float = 1.0, amplitude: float = 1.0, seed: int = 0) -> GroundMotion | None:
    """Resolve a ground-motion ``source``: a built-in record name, a path to an ``.AT2`` or
    two-column text file, ``blwn`` (uses f_min, f_max, rms, seed, duration), ``chirp`` (f_min
    -> f_max, amplitude, duration), or ``none``. The result is multiplied by ``scale``."""
    if source in ('', 'none'):
        return None
    if source in BUILTIN_RECORDS:
        gm = builtin_record(source)
    elif source == 'blwn':
        gm = band_limited_white_noise(duration, dt, f_max, rms, seed, f_min=f_min)
    elif source == 'chirp':
        gm = chirp(duration, dt, f_min, f_max, amplitude)
    else:
        path = Path(source)
        if not path.is_file():
            raise GroundMotionError(f'ground motion {source!r} is neither a built-in record '
                                    f'({", ".join(sorted(BUILTIN_RECORDS))}), blwn, chirp, none, nor '
                                    'an existing file')
        gm = read_at2(path) if path.suffix.lower() == '.at2' else read_two_column(path)
    return gm.scaled(scale) if scale != 1.0 else gm
