"""Frequency response estimation from input/output records (H1 estimator).

    H1(f) = P_uy(f) / P_uu(f),   coherence C(f) = |P_uy|^2 / (P_uu P_yy)

with Welch-averaged spectra (the equivalent of MATLAB's tfestimate). scipy's ``csd``
conjugates its first argument, so the input goes first.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal


@dataclass(frozen=True)
class FrequencyResponse:
    """Frequencies (Hz), complex response, coherence (0..1)."""

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray

    def band(self, f_min: float, f_max: float) -> FrequencyResponse:
        keep = (self.frequency >= f_min) & (self.frequency <= f_max)
        return FrequencyResponse(self.frequency[keep], self.response[keep], self.coherence[keep])

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.response)))


def estimate_frf(u: np.ndarray, y: np.ndarray, dt: float, segment: float = 4.0,
                 window: str = 'hann', overlap: float = 0.5) -> FrequencyResponse:
    """H1 estimate from input ``u`` to output ``y`` sampled at ``dt``; ``segment`` is the Welch
    segment length in s (frequency resolution 1/segment Hz), ``overlap`` its fraction."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f'input and output must be 1-D of the same length, got {u.shape} '
                         f'and {y.shape}')
    nperseg = int(round(segment / dt))
    if nperseg < 16 or nperseg > len(u):
        raise ValueError(f'segment = {segment} s gives {nperseg} samples; it must be between 16 '
                         f'samples and the record length ({len(u) * dt:g} s)')
    if not 0 <= overlap < 1:
        raise ValueError(f'overlap must be in [0, 1), got {overlap}')
    kw = dict(fs=1.0 / dt, window=window, nperseg=nperseg, noverlap=int(overlap * nperseg),
              detrend='constant')
    f, puu = scipy.signal.welch(u, **kw)
    _, puy = scipy.signal.csd(u, y, **kw)
    _, coh = scipy.signal.coherence(u, y, **kw)
    with np.errstate(divide='ignore', invalid='ignore'):
        h = np.where(puu > 0, puy / puu, np.nan)
    return FrequencyResponse(f, h, coh)


def output_noise(u: np.ndarray, y: np.ndarray, dt: float, f_above: float,
                 segment: float = 4.0, window: str = 'hann', overlap: float = 0.5) -> float:
    """sigma (m, in ``y``'s units) of white noise on ``y`` that ``u`` does not explain: the
    residual spectrum P_yy (1 - C) averaged over ``f_above`` Hz to 0.45 / dt (above a test's
    excitation, where y is mostly its noise; over (0, 0.45 / dt] if that band is empty), with
    Welch's bias of (K - 1) / K for K segments removed, as a one-sided density of white
    noise: sigma = sqrt(P_nn / (2 dt)). Above the excitation a rig's nonlinearity adds little:
    on the simulated MR damper and yielding brace rigs' W50 tests it is within 0.5 % of the
    recorded x_m - x_true."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    nperseg = int(round(segment / dt))
    noverlap = int(overlap * nperseg)
    if nperseg < 16 or nperseg > len(u):
        raise ValueError(f'segment = {segment} s gives {nperseg} samples; it must be between 16 '
                         f'samples and the record length ({len(u) * dt:g} s)')
    kw = dict(fs=1.0 / dt, window=window, nperseg=nperseg, noverlap=noverlap,
              detrend='constant')
    f, pyy = scipy.signal.welch(y, **kw)
    _, coh = scipy.signal.coherence(u, y, **kw)
    segments = (len(u) - noverlap) // (nperseg - noverlap)
    residual = pyy * (1 - np.nan_to_num(coh)) * segments / max(segments - 1, 1)
    band = (f > f_above) & (f < 0.45 / dt)
    if not band.any():
        band = (f > 0) & (f < 0.45 / dt)
    return float(np.sqrt(np.mean(residual[band]) / (2 * dt)))
