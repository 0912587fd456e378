"""The report of one run: time history, synchronization, the specimen's force-displacement
loops, a yielding NS's story loops and (with a reference structure) floor-response plots
(PNG), and metrics.json with the tracking metrics, J1-J9, every NS
DOF's error against the reference structure, the real-time loop's timing and the run's
warnings (:mod:`health`), which the time history also shows."""
from __future__ import annotations

import json
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rths_msgs_py.bag import Recording  # noqa: E402
from rths_numerical.structure import Substructure, story_response  # noqa: E402

from rths_bringup.evaluation import ReferenceResponse, run_criteria, sensor_noise, \
    structure_errors  # noqa: E402
from rths_bringup.health import real_time, run_warnings  # noqa: E402
from rths_bringup.metrics import show, show_delay, tracking_metrics  # noqa: E402


def write_report(rec: Recording, folder: Path, title: str, extra: dict | None = None,
                 reference: ReferenceResponse | None = None,
                 noise_sigma: float | None = None, notes: list[str] | None = None,
                 structure: Substructure | None = None) -> dict:
    """Write plots and metrics.json into ``folder``; returns the metrics. With the run's
    reference response, also the benchmark criteria J1-J9 and the floors plot; beside them
    J2true/J3true (if the truth is recorded) and the noise-corrected J2 (``noise_sigma`` m,
    or estimated from a quiet stretch). ``notes`` (the run configuration's) lead the
    warnings. With the NS's ``structure``, its yielding stories' loops too."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = rec.complete_rows()
    t = rec.time[rows]
    metrics: dict = {'title': title, 'dt_s': rec.dt, 'steps': int(rows.sum()),
                     'missing_steps': int((~rows).sum()), 'warnings': list(notes or []) + run_warnings(rec),
                     'real_time': real_time(rec),
                     'actuators': {}}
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
        ax.set_title('\n'.join(textwrap.wrap(
            f'{title}: RMSE {show(m["normalized_rms_error_percent"])} %, '
            f'{show_delay(m["delay_s"])}', 110)), fontsize=10)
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
    lines = [line for w in metrics['warnings'] for line in textwrap.wrap(f'WARNING: {w}', 130)]
    inches = 0.16 * len(lines) + (0.1 if lines else 0.0)  # below the plots, in red
    fig.set_figheight(fig.get_figheight() + inches)
    fig.tight_layout(rect=(0, inches / fig.get_figheight(), 1, 1))
    if lines:
        fig.text(0.01, 0.1 / fig.get_figheight(), '\n'.join(lines), color='C3', fontsize=9,
                 va='bottom')
    fig.savefig(folder / 'time_history.png', dpi=110)
    fig_sync.tight_layout()
    fig_sync.savefig(folder / 'synchronization.png', dpi=110)
    plt.close(fig)
    plt.close(fig_sync)
    metrics['sensor_noise'] = sensor_noise(rec, noise_sigma)
    metrics['criteria'] = run_criteria(rec, reference, metrics['sensor_noise'])
    metrics['criteria_units'] = {'J1': 's', **{k: '%' for k in next(iter(
        metrics['criteria'].values())) if k != 'J1'}}
    metrics['structure'] = structure_errors(rec, reference)
    if reference is not None and rec.structure_position is not None:
        _floors_plot(rec, reference, folder / 'floors.png', title)
    metrics['specimen'] = _loops_plot(rec, rows, folder / 'specimen_loops.png', title,
                                      reference)
    if structure is not None and structure.yielding:
        metrics['stories'] = _stories_plot(rec, structure, reference,
                                           folder / 'story_loops.png', title)
    metrics.update(extra or {})
    (folder / 'metrics.json').write_text(json.dumps(metrics, indent=2))
    return metrics


def specimen_work(force: np.ndarray, displacement: np.ndarray) -> float:
    """J: the work the actuator did on the specimen, the integral of F dx over the record
    (trapezoid): what a hysteretic or viscous specimen dissipated, plus what it holds at
    the end."""
    ok = np.isfinite(force) & np.isfinite(displacement)
    return float(np.trapezoid(force[ok], displacement[ok])) if ok.sum() > 1 else 0.0


def _loops_plot(rec: Recording, rows: np.ndarray, path: Path, title: str,
                reference: ReferenceResponse | None = None) -> dict:
    """Each actuator's force-displacement loops, measured, (in a rehearsal) true and the
    reference structure's, with the work each says the specimen took (J): hysteresis is
    what a test of a damper or a yielding part is about, and the reference's loop is what
    the test should have given it. Returns the work per actuator."""
    fig, axes = plt.subplots(1, len(rec.names), figsize=(5.5 * len(rec.names), 5.0),
                             squeeze=False)
    out = {}
    for i, name in enumerate(rec.names):
        ax = axes[0, i]
        x, f = rec.measured_position[rows, i], rec.measured_force[rows, i]
        out[name] = {'work_measured_J': specimen_work(f, x)}
        ax.plot(1e3 * x, 1e-3 * f, color='0.55', lw=0.6,
                label=f'measured ({out[name]["work_measured_J"]:.3g} J)')
        if rec.true_position is not None and rec.true_force is not None:
            xt, ft = rec.true_position[rows, i], rec.true_force[rows, i]
            out[name]['work_true_J'] = specimen_work(ft, xt)
            ax.plot(1e3 * xt, 1e-3 * ft, color='C1', lw=0.8,
                    label=f'true ({out[name]["work_true_J"]:.3g} J)')
        if reference is not None and reference.interface_force is not None:
            steps = rec.steps[rows]
            xr, fr = (a[steps, i] for a in (reference.interface_displacement,
                                             reference.interface_force))
            out[name]['work_reference_J'] = specimen_work(fr, xr)
            ax.plot(1e3 * xr, 1e-3 * fr, color='k', lw=0.6, ls='--',
                    label=f'reference structure ({out[name]["work_reference_J"]:.3g} J)')
        ax.set_xlabel('displacement (mm)')
        ax.set_ylabel('force (kN)')
        ax.set_title('\n'.join(textwrap.wrap(f'{title}: {name}, force-displacement', 60)),
                     fontsize=10)
        ax.legend(loc='upper left', title='work on the specimen')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return out


def _stories_plot(rec: Recording, structure: Substructure,
                  reference: ReferenceResponse | None, path: Path, title: str) -> dict:
    """Each yielding story's shear against its drift, the hybrid test's (from the NS's
    recorded floors, the law stepped as the NS stepped it) and the reference structure's,
    with the energy each dissipated (J) and the peak drift: where a yielding structure
    yields, and whether the test put it there. Returns those per story."""
    stories = structure.yielding
    fig, axes = plt.subplots(1, len(stories), figsize=(5.0 * len(stories), 4.8),
                             squeeze=False)
    histories = {}
    if rec.structure_position is not None and \
            set(structure.dof_names) <= set(rec.structure_names):
        columns = [rec.structure_names.index(n) for n in structure.dof_names]
        x = rec.structure_position[:, columns]
        histories['hybrid'] = story_response(structure, x[np.isfinite(x).all(axis=1)])
    if reference is not None and set(structure.dof_names) <= set(reference.dof_names):
        x = np.stack([reference.floor(n) for n in structure.dof_names], axis=1)
        histories['reference'] = story_response(structure, x)
    styles = {'hybrid': dict(color='C1', lw=0.8, label='hybrid test'),
              'reference': dict(color='k', lw=0.6, ls='--', label='reference structure')}
    out = {}
    for j, (ax, story) in enumerate(zip(axes[0], stories)):
        out[story.name] = {'yield_drift_m': story.law.yield_displacement}
        for which, (drift, shear) in histories.items():
            work = specimen_work(shear[:, j], drift[:, j])
            out[story.name][f'work_{which}_J'] = work
            out[story.name][f'peak_drift_{which}_m'] = float(np.max(np.abs(drift[:, j])))
            style = dict(styles[which])
            style['label'] += f' ({work:.3g} J)'
            ax.plot(1e3 * drift[:, j], 1e-3 * shear[:, j], **style)
        for side in (-1, 1):
            ax.axvline(side * 1e3 * story.law.yield_displacement, color='0.7', lw=0.6,
                       ls=':')
        ax.set_xlabel('drift (mm)')
        ax.set_ylabel('story shear (kN)')
        ax.set_title('\n'.join(textwrap.wrap(f'{title}: story {story.name}', 50)),
                     fontsize=10)
        ax.legend(loc='upper left', title='energy dissipated', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return out


def _floors_plot(rec: Recording, reference: ReferenceResponse, path: Path, title: str) -> None:
    """Each NS floor of the hybrid test over the reference structure's (the paper's fig. 15)."""
    shared = [n for n in rec.structure_names if n in reference.dof_names]
    fig, axes = plt.subplots(len(shared), 1, figsize=(11, 2.8 * len(shared) + 0.6),
                             sharex=True, squeeze=False)
    t = rec.time
    for ax, name in zip(axes[:, 0], shared):
        x = rec.structure_position[:, rec.structure_names.index(name)]
        ref = reference.floor(name)[rec.steps]
        ax.plot(t, 1e3 * ref, 'k', lw=1.2, label='reference structure')
        ax.plot(t, 1e3 * x, 'C1', lw=0.8, alpha=0.9, label='hybrid test')
        ax.set_ylabel(f'{name}\nrelative disp. (mm)')
        ax.legend(loc='upper right')
    axes[0, 0].set_title('\n'.join(textwrap.wrap(
        f'{title}: floor displacements against the reference structure', 110)), fontsize=10)
    axes[-1, 0].set_xlabel('time (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
