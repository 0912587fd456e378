"""The error model of the two-stage compensator (Zhou et al.; method.md section 3).

With the first stage alone the loop from x_d to x_m is G_e = G / G_m, not 1. From a BLWN
test run with the first stage:

1. H_e = X_m / X_d (H1 estimate);
2. envelope points: second-order extrema, the extrema of the extrema, by default the lower
   envelope of |H_e| and the upper envelope of its phase (the paper's choice);
3. a smooth curve through them (monotone cubic, PCHIP) is the target response of G_e;
4. G_e is fitted as a product of biproper second-order sections with unit static gain,

       G_e(s) = prod_i (w_pi^2 / w_zi^2) (s^2 + 2 z_zi w_zi s + w_zi^2) / (s^2 + 2 z_pi w_pi s + w_pi^2)

   with every w > 0 and every z >= ``min_damping`` by construction, so G_e is stable and
   minimum phase and its inverse is proper and stable too (an unconstrained rational fit
   lands roots in the right half plane; weakly damped factors become sharp notches);
5. G_e^{-1} is discretized at the loop rate (Tustin) as second-order sections; its gain,
   over all frequencies, must stay below ``max_inverse_gain``, or the fit is refused (a
   large out-of-band gain turns sensor noise and the jerk's backward difference into
   actuator chatter in closed loop).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.interpolate
import scipy.optimize
import scipy.signal

from rths_compensator.frequency_response import FrequencyResponse
from rths_compensator.model_fit import FitError

ENVELOPES = ('lower', 'upper')
#: Envelope choices for the target: ``none`` uses the measured curve itself (clean data).
TARGET_ENVELOPES = ENVELOPES + ('none',)


def local_extrema(y: np.ndarray, envelope: str) -> np.ndarray:
    """Indices of the local minima (``lower``) or maxima (``upper``) of ``y``, ends included."""
    if envelope not in ENVELOPES:
        raise ValueError(f'envelope must be one of {ENVELOPES}, got {envelope!r}')
    y = np.asarray(y, float)
    if len(y) < 3:
        return np.arange(len(y))
    sign = 1.0 if envelope == 'lower' else -1.0
    z = sign * y
    inner = np.flatnonzero((z[1:-1] <= z[:-2]) & (z[1:-1] <= z[2:])) + 1
    return np.unique(np.concatenate(([0], inner, [len(y) - 1])))


def envelope_points(y: np.ndarray, envelope: str) -> np.ndarray:
    """Second-order extrema: the extrema of the first-order extrema (indices into ``y``)."""
    first = local_extrema(y, envelope)
    return first[local_extrema(y[first], envelope)]


@dataclass(frozen=True)
class EnvelopeTarget:
    """Envelope points and the smooth target response of G_e through them."""

    frequency: np.ndarray
    magnitude_points: tuple[np.ndarray, np.ndarray]  # (f, |H_e|) envelope points
    phase_points: tuple[np.ndarray, np.ndarray]      # (f, phase rad) envelope points
    response: np.ndarray                             # target G_e(j 2 pi f)


def envelope_target(frf: FrequencyResponse, magnitude_envelope: str = 'lower',
                    phase_envelope: str = 'upper') -> EnvelopeTarget:
    """Steps 2 and 3: envelope points of |H_e| and of the unwrapped phase, and PCHIP curves
    through them evaluated on the FRF's frequencies. The envelopes assume a noisy estimate
    scattered about a smooth curve; on a clean, smooth estimate the second-order extrema
    of a curve with one extremum are just its end points, and ``none`` (the curve itself) is
    the right choice."""
    for label, choice in (('magnitude_envelope', magnitude_envelope),
                          ('phase_envelope', phase_envelope)):
        if choice not in TARGET_ENVELOPES:
            raise ValueError(f'{label} must be one of {TARGET_ENVELOPES}, got {choice!r}')
    f, mag = frf.frequency, np.abs(frf.response)
    phase = np.unwrap(np.angle(frf.response))
    every = np.arange(len(f))
    im = every if magnitude_envelope == 'none' else envelope_points(mag, magnitude_envelope)
    ip = every if phase_envelope == 'none' else envelope_points(phase, phase_envelope)
    m_curve = scipy.interpolate.PchipInterpolator(f[im], mag[im])(f)
    p_curve = scipy.interpolate.PchipInterpolator(f[ip], phase[ip])(f)
    return EnvelopeTarget(f, (f[im], mag[im]), (f[ip], phase[ip]), m_curve * np.exp(1j * p_curve))


@dataclass(frozen=True)
class SecondOrderSection:
    """(w_p^2/w_z^2)(s^2 + 2 z_z w_z s + w_z^2)/(s^2 + 2 z_p w_p s + w_p^2), rad/s."""

    w_zero: float
    z_zero: float
    w_pole: float
    z_pole: float

    def __post_init__(self) -> None:
        # Positive frequencies and damping put zeros and poles in the open left half plane.
        if not (self.w_zero > 0 and self.z_zero > 0):
            raise FitError(f'error-model section with zero pair (w = {self.w_zero:g} rad/s, '
                           f'z = {self.z_zero:g}) is not minimum phase: its inverse is unstable')
        if not (self.w_pole > 0 and self.z_pole > 0):
            raise FitError(f'error-model section with pole pair (w = {self.w_pole:g} rad/s, '
                           f'z = {self.z_pole:g}) is unstable')

    def response(self, s: np.ndarray) -> np.ndarray:
        num = s ** 2 + 2 * self.z_zero * self.w_zero * s + self.w_zero ** 2
        den = s ** 2 + 2 * self.z_pole * self.w_pole * s + self.w_pole ** 2
        return (self.w_pole / self.w_zero) ** 2 * num / den


@dataclass(frozen=True)
class ErrorModel:
    """G_e as sections; its inverse as digital second-order sections at ``dt``."""

    sections: tuple[SecondOrderSection, ...]
    dt: float

    def response(self, frequency: np.ndarray) -> np.ndarray:
        s = 2j * np.pi * np.asarray(frequency, float)
        out = np.ones_like(s)
        for sec in self.sections:
            out = out * sec.response(s)
        return out

    def inverse_sos(self) -> np.ndarray:
        """G_e^{-1} by Tustin at dt, one digital section per analog section (scipy layout)."""
        rows = []
        for sec in self.sections:
            gain = (sec.w_zero / sec.w_pole) ** 2
            num = gain * np.array([1.0, 2 * sec.z_pole * sec.w_pole, sec.w_pole ** 2])
            den = np.array([1.0, 2 * sec.z_zero * sec.w_zero, sec.w_zero ** 2])
            bz, az = scipy.signal.bilinear(num, den, fs=1.0 / self.dt)
            rows.append(np.concatenate([bz / az[0], az / az[0]]))
        return np.array(rows)

    def inverse_peak_gain(self) -> tuple[float, float]:
        """(max |G_e^{-1}| of the digital inverse up to Nyquist, frequency in Hz)."""
        f = np.linspace(0, 0.5 / self.dt, 4096)
        _, h = scipy.signal.sosfreqz(self.inverse_sos(), worN=f, fs=1.0 / self.dt)
        i = int(np.argmax(np.abs(h)))
        return float(np.abs(h[i])), float(f[i])


def fit_error_model(target: EnvelopeTarget, dt: float, sections: int = 1,
                    min_damping: float = 0.3, max_inverse_gain: float = 3.0,
                    weights: np.ndarray | None = None,
                    out_of_band_weight: float = 0.3) -> ErrorModel:
    """Step 4 and 5: fit G_e to ``target`` and check its inverse.

    Above the band the fit is also asked for |G_e| = 1 (with ``out_of_band_weight``) from
    1.5 times the top of the band to 0.45 / dt: this rolls the inverse's gain off to unity
    outside the identified band instead of letting it grow where nothing was measured.
    """
    f = target.frequency
    keep = f > 0
    f, h = f[keep], target.response[keep]
    w = np.ones_like(f) if weights is None else np.asarray(weights, float)[keep]
    top = 2 * np.pi * f.max()
    if out_of_band_weight > 0 and 1.5 * f.max() < 0.45 / dt:
        extra = np.geomspace(1.5 * f.max(), 0.45 / dt, 40)
        f = np.concatenate([f, extra])
        h = np.concatenate([h, np.ones(len(extra))])
        w = np.concatenate([w, np.full(len(extra), out_of_band_weight * np.mean(w))])
    s = 2j * np.pi * f

    # theta per section: log w_p, log(w_z / w_p), log(z_z - min), log(z_p - min). The ratio
    # is bounded so the inverse's high-frequency gain (w_z / w_p)^2 respects the bound.
    ratio = 0.5 * np.log(0.99 * max_inverse_gain)
    lo = np.tile([np.log(2 * np.pi * max(f.min(), 0.1)), -ratio, np.log(1e-3), np.log(1e-3)],
                 sections)
    hi = np.tile([np.log(20 * top), ratio, np.log(5.0), np.log(5.0)], sections)

    def unpack(theta: np.ndarray) -> tuple[SecondOrderSection, ...]:
        secs = []
        for i in range(sections):
            lwp, lr, lzz, lzp = theta[4 * i: 4 * i + 4]
            wp = float(np.exp(lwp))
            secs.append(SecondOrderSection(wp * float(np.exp(lr)), float(min_damping + np.exp(lzz)),
                                           wp, float(min_damping + np.exp(lzp))))
        return tuple(secs)

    def residual(theta: np.ndarray) -> np.ndarray:
        model = np.ones_like(s)
        for sec in unpack(theta):
            model = model * sec.response(s)
        r = (model - h) / np.abs(h) * np.sqrt(w)
        return np.concatenate([r.real, r.imag])

    best = None
    # A few starts: the fit is nonlinear and cheap.
    for scale in (0.5, 1.0, 2.0, 4.0):
        theta0 = np.concatenate([[np.log(scale * top * (1 + 0.5 * i)), 0.0, np.log(0.2),
                                  np.log(0.2)] for i in range(sections)])
        theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
        sol = scipy.optimize.least_squares(residual, theta0, bounds=(lo, hi), method='trf',
                                           max_nfev=3000)
        if best is None or sol.cost < best.cost:
            best = sol
    model = ErrorModel(unpack(best.x), dt)
    peak, where = model.inverse_peak_gain()
    if not peak <= max_inverse_gain:
        raise FitError(f'the inverse error model has gain {peak:.3g} at {where:.1f} Hz, above '
                       f'max_inverse_gain = {max_inverse_gain:g}; refusing it (it would amplify '
                       'noise into actuator chatter). Narrow the band or allow more damping')
    return model
