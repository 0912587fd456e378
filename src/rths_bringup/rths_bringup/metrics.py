"""Tracking yardsticks and the RTHS benchmark's criteria (method.md section 6), plain numpy.

normalized RMS error  RMSE% = 100 RMS(x_m - x_d) / RMS(x_d)
normalized peak error        100 max|x_m - x_d| / max|x_d|
delay                        the lag (0 to ``max_lag`` samples) maximizing the Pearson
                             correlation of x_m with x_d, times dt

Benchmark criteria (Silva et al. 2020, in the order of its evaluation code):

J1  tracking delay: as delay, lags 1 to 50 samples only (s)
J2  100 std(x_m - x_d) / std(x_d)                     tracking, std-based (%)
J3  100 max|x_m - x_d| / max|x_d|                     tracking, peak (%)
J4  100 std(x_1 - x_1,ref) / std(x_1,ref)             floor 1 against the reference (%)
J5  100 max|x_1 - x_1,ref| / max|x_1,ref|             floor 1, peak (%)
J6, J7  as J4 for floors 2 and 3;  J8, J9  as J5 for floors 2 and 3

Sensor noise floors J2 and J3: x_m = x_true + n with n independent of the tracking error,
so J2^2 = J2true^2 + floor^2, floor = 100 sigma_n / std(x_d). Beside the criteria:

J2true, J3true  J2 and J3 with the plant's true displacement for x_m (a simulator records it)
J2corrected     100 sqrt(max(0, var(x_m - x_d) - sigma_n^2)) / std(x_d): J2 less the noise,
                sigma_n given or estimated from a stretch where x_d is still
noise_floor     100 sigma_n / std(x_d), the J2 that perfect tracking would read

x_i is the NS's displacement of floor i relative to the ground in the hybrid test, x_i,ref the
reference structure's (:mod:`rths_numerical.reference`). A criterion whose floor is not in
both (the two-story frame's floor 2 is physical and unmeasured), or whose reference signal
is zero throughout (nothing to normalize by), is None.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def _percent(error: float, scale: float) -> float | None:
    return float(100 * error / scale) if scale > 0 else None


def normalized_rms_error(desired: np.ndarray, measured: np.ndarray) -> float | None:
    """Percent."""
    return _percent(np.sqrt(np.mean((measured - desired) ** 2)), np.sqrt(np.mean(desired ** 2)))


def normalized_peak_error(desired: np.ndarray, measured: np.ndarray) -> float | None:
    """Percent."""
    return _percent(np.max(np.abs(measured - desired)), np.max(np.abs(desired)))


def normalized_std_error(reference: np.ndarray, value: np.ndarray) -> float | None:
    """Percent: 100 std(value - reference) / std(reference)."""
    return _percent(np.std(value - reference), np.std(reference))


def _lag_correlations(lead: np.ndarray, lag: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Pearson r of lead[0:n-L] with lag[L:n] for every L in ``lags`` (>= 0), from running
    sums: one dot product per lag instead of a correlation matrix per lag (long sweeps call
    this a lot)."""
    n = len(lead)
    cd, cm = np.concatenate([[0.0], np.cumsum(lead)]), np.concatenate([[0.0], np.cumsum(lag)])
    cd2 = np.concatenate([[0.0], np.cumsum(lead ** 2)])
    cm2 = np.concatenate([[0.0], np.cumsum(lag ** 2)])
    count = n - lags
    sd, sm = cd[count], cm[n] - cm[lags]
    sdd, smm = cd2[count], cm2[n] - cm2[lags]
    sdm = np.array([np.dot(lead[:n - k], lag[k:]) for k in lags])
    cov = sdm - sd * sm / count
    var = (sdd - sd ** 2 / count) * (smm - sm ** 2 / count)
    with np.errstate(invalid='ignore', divide='ignore'):
        return cov / np.sqrt(var)


def delay_by_correlation(desired: np.ndarray, measured: np.ndarray, dt: float,
                         max_lag: int = 50, min_lag: int = 0) -> float | None:
    """Seconds: the whole number of samples from ``min_lag`` to ``max_lag`` at which x_m
    correlates best with x_d (None if either is constant). With ``min_lag`` 1 it is the
    benchmark's J1, whose floor is one sample even for perfect tracking."""
    desired, measured = np.asarray(desired, float), np.asarray(measured, float)
    lags = np.arange(min_lag, min(max_lag, len(desired) - 2) + 1)
    if not np.std(desired) > 0 or not np.std(measured) > 0:
        return None
    r = _lag_correlations(desired, measured, lags)
    if not np.any(np.isfinite(r)):
        return None
    return int(lags[int(np.nanargmax(r))]) * dt


def tracking_delay(desired: np.ndarray, measured: np.ndarray, dt: float,
                   max_lag: int = 50) -> float | None:
    """Seconds x_m lags x_d (negative: it leads), to a fraction of a sample: the peak of the
    correlation over -``max_lag``..``max_lag`` samples, refined by the parabola through it
    and its neighbours. Unlike J1, zero when the tracking has no delay."""
    desired, measured = np.asarray(desired, float), np.asarray(measured, float)
    if not np.std(desired) > 0 or not np.std(measured) > 0 or len(desired) < 4:
        return None
    k = np.arange(0, min(max_lag, len(desired) - 2) + 1)
    r = np.concatenate([_lag_correlations(measured, desired, k[:0:-1]),
                        _lag_correlations(desired, measured, k)])
    lags = np.concatenate([-k[:0:-1], k])
    if not np.any(np.isfinite(r)):
        return None
    i = int(np.nanargmax(r))
    shift = 0.0
    if 0 < i < len(r) - 1 and np.isfinite(r[i - 1:i + 2]).all():
        curvature = r[i - 1] - 2 * r[i] + r[i + 1]
        if curvature < 0:
            shift = 0.5 * (r[i - 1] - r[i + 1]) / curvature
    return (lags[i] + shift) * dt


def tracking_metrics(desired: np.ndarray, measured: np.ndarray,
                     dt: float) -> dict[str, float | None]:
    return {'normalized_rms_error_percent': normalized_rms_error(desired, measured),
            'normalized_peak_error_percent': normalized_peak_error(desired, measured),
            'peak_error_m': float(np.max(np.abs(measured - desired))),
            'delay_s': tracking_delay(desired, measured, dt)}


#: (std criterion, peak criterion, floor DOF name)
FLOOR_CRITERIA = (('J4', 'J5', 'floor_1'), ('J6', 'J8', 'floor_2'), ('J7', 'J9', 'floor_3'))
CRITERIA = tuple(f'J{i}' for i in range(1, 10))


def benchmark_criteria(desired: np.ndarray, measured: np.ndarray, dt: float,
                       floors: Mapping[str, np.ndarray] | None = None,
                       reference: Mapping[str, np.ndarray] | None = None,
                       truth: np.ndarray | None = None,
                       noise_sigma: float | None = None) -> dict[str, float | None]:
    """J1 (s) and J2-J9 (%) of one actuator's x_d, x_m and the floors' displacements (by DOF
    name) of the hybrid test and of the reference structure, then :data:`NOISE_CRITERIA`
    (``truth``: the plant's true displacement, if known; ``noise_sigma`` m, if known)."""
    out: dict[str, float | None] = {
        'J1': delay_by_correlation(desired, measured, dt, max_lag=50, min_lag=1),
        'J2': normalized_std_error(desired, measured),
        'J3': normalized_peak_error(desired, measured)}
    floors, reference = floors or {}, reference or {}
    for std_key, peak_key, floor in FLOOR_CRITERIA:
        if floor in floors and floor in reference:
            out[std_key] = normalized_std_error(reference[floor], floors[floor])
            out[peak_key] = normalized_peak_error(reference[floor], floors[floor])
        else:
            out[std_key] = out[peak_key] = None
    return {**{key: out[key] for key in CRITERIA},
            **noise_criteria(desired, measured, dt, truth, noise_sigma)}


#: Beside J1-J9: the truth-based and noise-corrected tracking errors (%) and the noise floor
NOISE_CRITERIA = ('J2true', 'J3true', 'J2corrected', 'noise_floor')
#: a quiet stretch: |x_d| within this fraction of its peak ...
QUIET_FRACTION = 1.0e-3
#: ... for at least this long (s)
QUIET_DURATION = 0.5


def quiet_stretch(desired: np.ndarray, dt: float, fraction: float = QUIET_FRACTION,
                  duration: float = QUIET_DURATION) -> slice | None:
    """The longest run of steps in which |x_d| stays within ``fraction`` of its peak (the
    structure at rest: the lead-in of an earthquake record), if it lasts ``duration`` s."""
    still = np.abs(np.asarray(desired, float)) <= fraction * np.max(np.abs(desired))
    edges = np.flatnonzero(np.diff(np.concatenate(([0], still.astype(np.int8), [0]))))
    starts, ends = edges[::2], edges[1::2]
    if not len(starts):
        return None
    i = int(np.argmax(ends - starts))
    return slice(int(starts[i]), int(ends[i])) if ends[i] - starts[i] >= duration / dt else None


def estimate_sensor_noise(desired: np.ndarray, measured: np.ndarray, dt: float) -> float | None:
    """Displacement-sensor noise sigma (m): std(x_m - x_d) over the quiet stretch, or None
    if the run has none (then give sigma)."""
    quiet = quiet_stretch(desired, dt)
    if quiet is None:
        return None
    return float(np.std(np.asarray(measured)[quiet] - np.asarray(desired)[quiet]))


def noise_criteria(desired: np.ndarray, measured: np.ndarray, dt: float,
                   truth: np.ndarray | None = None,
                   noise_sigma: float | None = None) -> dict[str, float | None]:
    """J2true, J3true (None without ``truth``), J2corrected and noise_floor (None without a
    noise sigma, given or estimated from a quiet stretch); see the module docstring."""
    out: dict[str, float | None] = dict.fromkeys(NOISE_CRITERIA)
    if truth is not None:
        out['J2true'] = normalized_std_error(desired, truth)
        out['J3true'] = normalized_peak_error(desired, truth)
    sigma = noise_sigma if noise_sigma is not None else \
        estimate_sensor_noise(desired, measured, dt)
    scale = float(np.std(desired))
    if sigma is not None and scale > 0:
        variance = max(0.0, float(np.var(np.asarray(measured) - desired)) - sigma ** 2)
        out['J2corrected'] = float(100 * np.sqrt(variance) / scale)
        out['noise_floor'] = float(100 * sigma / scale)
    return out


def show(value: float | None, scale: float = 1.0, spec: str = '.2f') -> str:
    """A metric for people: ``value * scale`` formatted, or n/a when it is undefined."""
    return 'n/a' if value is None else format(value * scale, spec)


def show_delay(delay_s: float | None) -> str:
    """:func:`tracking_delay` for people: x_m behind x_d, or ahead of it, by so many ms."""
    if delay_s is None:
        return 'x_m against x_d: delay n/a'
    side = 'ahead of' if delay_s < 0 else 'behind'
    return f'x_m {side} x_d by {show(abs(delay_s), 1e3, ".3f")} ms'

