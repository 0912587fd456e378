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


def delay_by_correlation(desired: np.ndarray, measured: np.ndarray, dt: float,
                         max_lag: int = 50, min_lag: int = 0) -> float | None:
    """Seconds: the lag from ``min_lag`` to ``max_lag`` samples at which x_m correlates best
    with x_d (None if either is constant)."""
    desired, measured = np.asarray(desired, float), np.asarray(measured, float)
    n = len(desired)
    lags = np.arange(min_lag, min(max_lag, n - 2) + 1)
    if not np.std(desired) > 0 or not np.std(measured) > 0:
        return None
    # Pearson r of x_d[0:n-L] with x_m[L:n] for every lag L, from running sums: one dot
    # product per lag instead of a correlation matrix per lag (long sweeps call this a lot)
    cd, cm = np.concatenate([[0.0], np.cumsum(desired)]), np.concatenate([[0.0], np.cumsum(measured)])
    cd2 = np.concatenate([[0.0], np.cumsum(desired ** 2)])
    cm2 = np.concatenate([[0.0], np.cumsum(measured ** 2)])
    count = n - lags
    sd, sm = cd[count], cm[n] - cm[lags]
    sdd, smm = cd2[count], cm2[n] - cm2[lags]
    sdm = np.array([np.dot(desired[:n - lag], measured[lag:]) for lag in lags])
    cov = sdm - sd * sm / count
    var = (sdd - sd ** 2 / count) * (smm - sm ** 2 / count)
    with np.errstate(invalid='ignore', divide='ignore'):
        r = cov / np.sqrt(var)
    if not np.any(np.isfinite(r)):
        return None
    return int(lags[int(np.nanargmax(r))]) * dt


def tracking_metrics(desired: np.ndarray, measured: np.ndarray,
                     dt: float) -> dict[str, float | None]:
    return {'normalized_rms_error_percent': normalized_rms_error(desired, measured),
            'normalized_peak_error_percent': normalized_peak_error(desired, measured),
            'peak_error_m': float(np.max(np.abs(measured - desired))),
            'delay_s': delay_by_correlation(desired, measured, dt)}


#: (std criterion, peak criterion, floor DOF name)
FLOOR_CRITERIA = (('J4', 'J5', 'floor_1'), ('J6', 'J8', 'floor_2'), ('J7', 'J9', 'floor_3'))
CRITERIA = tuple(f'J{i}' for i in range(1, 10))


def benchmark_criteria(desired: np.ndarray, measured: np.ndarray, dt: float,
                       floors: Mapping[str, np.ndarray] | None = None,
                       reference: Mapping[str, np.ndarray] | None = None) -> dict[str, float | None]:
    """J1 (s) and J2-J9 (%) of one actuator's x_d, x_m and the floors' displacements (by DOF
    name) of the hybrid test and of the reference structure."""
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
    return {key: out[key] for key in CRITERIA}


def show(value: float | None, scale: float = 1.0, spec: str = '.2f') -> str:
    """A metric for people: ``value * scale`` formatted, or n/a when it is undefined."""
    return 'n/a' if value is None else format(value * scale, spec)
