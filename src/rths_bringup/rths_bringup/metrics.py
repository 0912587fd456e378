"""Tracking yardsticks (method.md section 6), plain numpy.

normalized RMS error  RMSE% = 100 RMS(x_m - x_d) / RMS(x_d)
normalized peak error        100 max|x_m - x_d| / max|x_d|
delay                        the lag (1 to ``max_lag`` samples) maximizing the Pearson
                             correlation of x_m with x_d, times dt (the benchmark's J1)
"""
from __future__ import annotations

import numpy as np


def normalized_rms_error(desired: np.ndarray, measured: np.ndarray) -> float:
    """Percent."""
    return float(100 * np.sqrt(np.mean((measured - desired) ** 2)) / np.sqrt(np.mean(desired ** 2)))


def normalized_peak_error(desired: np.ndarray, measured: np.ndarray) -> float:
    """Percent."""
    return float(100 * np.max(np.abs(measured - desired)) / np.max(np.abs(desired)))


def delay_by_correlation(desired: np.ndarray, measured: np.ndarray, dt: float,
                         max_lag: int = 50) -> float:
    """Seconds; 0 if no lag from 1 to ``max_lag`` correlates better than none."""
    best_lag, best = 0, np.corrcoef(desired, measured)[0, 1]
    for lag in range(1, min(max_lag, len(desired) - 2) + 1):
        r = np.corrcoef(desired[:-lag], measured[lag:])[0, 1]
        if r > best:
            best_lag, best = lag, r
    return best_lag * dt


def tracking_metrics(desired: np.ndarray, measured: np.ndarray, dt: float) -> dict[str, float]:
    return {'normalized_rms_error_percent': normalized_rms_error(desired, measured),
            'normalized_peak_error_percent': normalized_peak_error(desired, measured),
            'peak_error_m': float(np.max(np.abs(measured - desired))),
            'delay_s': delay_by_correlation(desired, measured, dt)}
