"""The report of one run: time history and synchronization plots (PNG) and metrics.json."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rths_msgs_py.bag import Recording  # noqa: E402

from rths_bringup.metrics import tracking_metrics  # noqa: E402


def write_report(rec: Recording, folder: Path, title: str, extra: dict | None = None) -> dict:
    """Write plots and metrics.json into ``folder``; returns the metrics."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = rec.complete_rows()
    t = rec.time[rows]
    metrics: dict = {'title': title, 'dt_s': rec.dt, 'steps': int(rows.sum()),
                     'missing_steps': int((~rows).sum()), 'actuators': {}}
    fig, axes = plt.subplots(2 * len(rec.names), 1, figsize=(11, 6 * len(rec.names)),
                             sharex=True, squeeze=False)
    fig_sync, ax_sync = plt.subplots(1, len(rec.names), figsize=(5.5 * len(rec.names), 5.5),
                                     squeeze=False)
    for i, name in enumerate(rec.names):
        xd, xm = rec.desired_position[rows, i], rec.measured_position[rows, i]
        metrics['actuators'][name] = tracking_metrics(xd, xm, rec.dt)
        m = metrics['actuators'][name]
        ax = axes[2 * i, 0]
        ax.plot(t, 1e3 * xd, label='desired $x_d$', lw=1.0)
        ax.plot(t, 1e3 * xm, label='measured $x_m$', lw=0.8, alpha=0.8)
        ax.set_ylabel(f'{name}\ndisplacement (mm)')
        ax.legend(loc='upper right')
        ax.set_title(f'{title}: RMSE {m["normalized_rms_error_percent"]:.2f} %, '
                     f'delay {1e3 * m["delay_s"]:.2f} ms')
        ax = axes[2 * i + 1, 0]
        ax.plot(t, 1e3 * (xm - xd), color='C3', lw=0.8)
        ax.set_ylabel('error $x_m - x_d$ (mm)')
        ax = ax_sync[0, i]
        ax.plot(1e3 * xd, 1e3 * xm, lw=0.6)
        lim = 1e3 * max(np.max(np.abs(xd)), np.max(np.abs(xm)))
        ax.plot([-lim, lim], [-lim, lim], 'k--', lw=0.8, label='perfect tracking')
        ax.set_xlabel('desired $x_d$ (mm)')
        ax.set_ylabel('measured $x_m$ (mm)')
        ax.set_title(f'{name}: synchronization')
        ax.set_aspect('equal')
        ax.legend(loc='upper left')
    axes[-1, 0].set_xlabel('time (s)')
    fig.tight_layout()
    fig.savefig(folder / 'time_history.png', dpi=110)
    fig_sync.tight_layout()
    fig_sync.savefig(folder / 'synchronization.png', dpi=110)
    plt.close(fig)
    plt.close(fig_sync)
    metrics.update(extra or {})
    (folder / 'metrics.json').write_text(json.dumps(metrics, indent=2))
    return metrics
