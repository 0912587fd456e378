"""Fit the all-pole model G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0) to a measured
frequency response.

1. Linear start (Levy 1959) with Sanathanan-Koerner iterations: minimize
   sum w |D(s) H - b0|^2 / |D_prev(s)|^2, linear in (a, b0), with s normalized by the top
   frequency of the band so the columns are well scaled.
2. Nonlinear refinement (scipy.optimize.least_squares) of the relative complex error
   (G_m - H) / |H|, weighted by coherence and by ``weights``.

A fit with a pole in the closed right half plane is refused: its inverse is no compensator.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from rths_compensator.feedforward import AllPoleModel
from rths_compensator.frequency_response import FrequencyResponse

DEFAULT_BANDS = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 40.0), (40.0, 50.0))


class FitError(ValueError):
    """A fit was refused; the message says why."""


@dataclass(frozen=True)
class BandError:
    """Fit error over one band: largest magnitude error % and phase error in degrees."""

    f_min: float
    f_max: float
    magnitude_percent: float
    phase_deg: float


def all_pole_response(model: AllPoleModel, frequency: np.ndarray) -> np.ndarray:
    s = 2j * np.pi * np.asarray(frequency)
    return model.b0 / np.polyval(model.denominator, s)


#: order of the local model whose DC gain is the plant's static gain
STATIC_GAIN_ORDER = 2


def static_gain(frf: FrequencyResponse, f_max: float = 10.0) -> float:
    """The plant's DC gain H(0): b0 / a0 of a second-order all-pole model fitted (complex
    error, coherence weights) over (0, ``f_max``] Hz, i.e. the measured response extrapolated
    to 0 Hz along the curve of the plant's dominant poles.

    Averaging |H| over a low band reads a falling magnitude as the gain (the benchmark plant:
    |X/U| is 1.0075 at 0 Hz and 0.976 at 2 Hz, so a 0-2 Hz mean is 1.5 % low), and a
    polynomial in f^2 through noisy bins extrapolates their scatter; the local model is both
    unbiased and averages over every bin of the band (method.md section 3). A specimen mode
    inside the band bends it: the two-story rig's 4 Hz story puts it 1.0 % high over (0, 10]
    Hz (1.0179 against 1.0075 on the exact response); below the mode it is unbiased but
    noisier, and moves the third-order fit where that frame responds (README, "Comparing
    compensators")."""
    keep = (frf.frequency > 0) & (frf.frequency <= f_max) & np.isfinite(frf.response)
    if keep.sum() < STATIC_GAIN_ORDER + 3:
        raise FitError(f'{keep.sum()} frequency point(s) in (0, {f_max:g}] Hz cannot fix the '
                       f'static gain (at least {STATIC_GAIN_ORDER + 3} needed); use longer '
                       'segments or a wider static_gain_band')
    local = FrequencyResponse(frf.frequency[keep], frf.response[keep], frf.coherence[keep])
    model = fit_all_pole(local, STATIC_GAIN_ORDER, weights=np.ones(int(keep.sum())))
    return float(model.b0 / model.a[0])


def fit_all_pole(frf: FrequencyResponse, order: int = 3,
                 weights: np.ndarray | None = None, iterations: int = 5,
                 static_gain: float | None = None) -> AllPoleModel:
    """Fit G_m of ``order`` to ``frf`` (use :meth:`FrequencyResponse.band` to choose the band).

    ``weights`` (one per frequency, default 1/(1 + f/10 Hz)) multiply the coherence.
    ``static_gain``, if given, fixes G_m(0) = b0/a0: a 3rd-order model cannot follow the
    plant's 67 Hz mode, and a free fit trades a few percent of static gain for it, which is
    what dominates the error of earthquake tests (method.md section 3).
    """
    if order < 1:
        raise FitError(f'order must be >= 1, got {order}')
    good = np.isfinite(frf.response) & (frf.frequency > 0)
    f, h, coh = frf.frequency[good], frf.response[good], frf.coherence[good]
    if len(f) < order + 2:
        raise FitError(f'{len(f)} frequency points cannot determine an order-{order} model')
    w_user = 1.0 / (1.0 + f / 10.0) if weights is None else np.asarray(weights, float)[good]
    w = np.clip(coh, 0.0, 1.0) * w_user
    w0 = 2 * np.pi * f.max()
    s = 2j * np.pi * f / w0
    g = static_gain

    def denominator(th: np.ndarray) -> np.ndarray:
        return s ** order + sum(th[k] * s ** k for k in range(order))

    def gain(th: np.ndarray) -> float:
        return g * th[0] if g is not None else th[-1]

    # Linear Levy / SK in the normalized variable: theta = [a'_0 .. a'_{n-1}] (+ b'_0 if free),
    # residual D(s) H - b0, with b0 = g a0 when the static gain is fixed.
    denom_prev = np.ones_like(s)
    theta = None
    for _ in range(max(1, iterations)):
        scale = np.sqrt(w) / np.abs(denom_prev)
        cols = [s ** k * h for k in range(order)]
        if g is None:
            cols.append(-np.ones_like(s))
        else:
            cols[0] = h - g
        A = np.column_stack(cols) * scale[:, None]
        rhs = -(s ** order) * h * scale
        theta, *_ = np.linalg.lstsq(np.vstack([A.real, A.imag]),
                                    np.concatenate([rhs.real, rhs.imag]), rcond=None)
        denom_prev = denominator(theta)

    def residual(th: np.ndarray) -> np.ndarray:
        r = (gain(th) / denominator(th) - h) / np.abs(h) * np.sqrt(w)
        return np.concatenate([r.real, r.imag])

    theta = scipy.optimize.least_squares(residual, theta, method='lm').x
    a = tuple(float(theta[k] * w0 ** (order - k)) for k in range(order))
    b0 = float(gain(theta) * w0 ** order)
    poles = np.roots(np.concatenate(([1.0], np.asarray(a)[::-1])))
    if np.max(poles.real) >= 0:
        raise FitError(f'the order-{order} fit is unstable (pole at '
                       f'{poles[np.argmax(poles.real)]:.4g} rad/s); refusing it. Try another '
                       'order or band, or check the recording')
    return AllPoleModel(b0, a)


def band_errors(model: AllPoleModel, frf: FrequencyResponse,
                bands: tuple[tuple[float, float], ...] = DEFAULT_BANDS) -> list[BandError]:
    """Fit error of ``model`` against ``frf`` per band (bands with no data are left out)."""
    out = []
    fit = all_pole_response(model, frf.frequency)
    for lo, hi in bands:
        keep = (frf.frequency >= lo) & (frf.frequency <= hi) & (frf.frequency > 0) & \
            np.isfinite(frf.response)
        if not keep.any():
            continue
        ratio = fit[keep] / frf.response[keep]
        out.append(BandError(lo, hi, float(100 * np.max(np.abs(np.abs(ratio) - 1))),
                             float(np.max(np.abs(np.degrees(np.angle(ratio)))))))
    return out
