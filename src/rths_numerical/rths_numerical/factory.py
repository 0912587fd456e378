"""Build the numerical substructure from flat parameters (the node's ROS parameters).

The node and the offline backend both call :func:`substructure_from_parameters`, so the
same parameters give the same object and the same numbers.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.signal

from rths_numerical.ground_motion import load_ground_motion
from rths_numerical.integrators import INTEGRATORS
from rths_numerical.structure import Substructure, load_structure
from rths_numerical.substructure import GroundInput, NumericalSubstructure
from rths_numerical.trajectory import (TRAJECTORY_KINDS, TrajectorySource, band_limited_motion,
                                      chirp_motion, file_motion)

#: Every parameter of the numerical substructure with its default (the default fixes the type).
DEFAULTS: dict[str, object] = {
    # builtin: ``structure``'s matrices stepped by ``integrator``; opensees: the OpenSees model
    # file ``model`` (rths_numerical.opensees), stepped by its own integrator
    'engine': 'builtin',
    'model': '',
    'structure': 'two_story_frame',
    'integrator': 'cr',
    'duration': 10.0,                     # s of simulated time
    'force_delay_steps': 0,               # extra steps before a measured force is used
    'ground_motion.source': 'el_centro',  # built-in record, file path, blwn, chirp or none
    'ground_motion.scale': 1.0,
    'ground_motion.highpass': 0.0,        # Hz, zero-phase Butterworth before use; 0: off
    'ground_motion.f_min': 0.0,           # Hz, generated signals
    'ground_motion.f_max': 10.0,          # Hz, generated signals
    'ground_motion.rms': 1.0,             # m/s^2, blwn
    'ground_motion.amplitude': 1.0,       # m/s^2, chirp
    'ground_motion.seed': 0,              # blwn
    # Actuator tests: a prescribed desired motion instead of the structure (kind none: off)
    'trajectory.kind': 'none',            # none | blwn | chirp | file
    'trajectory.f_min': 0.0,              # Hz
    'trajectory.f_max': 20.0,             # Hz
    'trajectory.rms': 1.0e-3,             # m, blwn
    'trajectory.amplitude': 1.0e-3,       # m, chirp
    'trajectory.seed': 0,
    'trajectory.ramp': 1.0,               # s of smooth ramp in and out
    'trajectory.path': '',                # file
}


def ground_acceleration(params: Mapping[str, object], dt: float, n_steps: int) -> np.ndarray:
    """Ground acceleration at steps 0..n_steps (m/s^2), zero if the source is none."""
    g = {k.split('.', 1)[1]: params[k] for k in DEFAULTS if k.startswith('ground_motion.')}
    gm = load_ground_motion(str(g['source']), scale=float(g['scale']), dt=dt,
                            duration=n_steps * dt, f_min=float(g['f_min']),
                            f_max=float(g['f_max']), rms=float(g['rms']),
                            amplitude=float(g['amplitude']), seed=int(g['seed']))
    if gm is None:
        return np.zeros(n_steps + 1)
    if float(g['highpass']) <= 0:
        return gm.sample(dt, n_steps + 1)
    # filter the whole record, then cut it: a run shorter than the record must not see the
    # filter's end effects (a drift of the ground displacement) at its last steps
    whole = gm.sample(dt, max(n_steps + 1, int(np.ceil(gm.time[-1] / dt)) + 1))
    sos = scipy.signal.butter(2, float(g['highpass']), 'highpass', fs=1.0 / dt, output='sos')
    return scipy.signal.sosfiltfilt(sos, whole)[:n_steps + 1]


def trajectory_from_parameters(p: Mapping[str, object], dt: float,
                               n_steps: int) -> TrajectorySource:
    kind = str(p['trajectory.kind'])
    f_min, f_max = float(p['trajectory.f_min']), float(p['trajectory.f_max'])
    ramp = float(p['trajectory.ramp'])
    if kind == 'blwn':
        motion = band_limited_motion(n_steps, dt, f_min, f_max, float(p['trajectory.rms']),
                                     int(p['trajectory.seed']), ramp)
        name = f'blwn {f_min:g}-{f_max:g} Hz'
    elif kind == 'chirp':
        motion = chirp_motion(n_steps, dt, f_min, f_max, float(p['trajectory.amplitude']), ramp)
        name = f'chirp {f_min:g}-{f_max:g} Hz'
    elif kind == 'file':
        motion = file_motion(str(p['trajectory.path']), n_steps, dt)
        name = f'trajectory {p["trajectory.path"]}'
    else:
        raise ValueError(f'trajectory.kind must be one of none, {", ".join(TRAJECTORY_KINDS)}; '
                         f'got {kind!r}')
    return TrajectorySource(name, motion, len(p.get('actuator_names') or ['actuator_1']))


def substructure_from_parameters(params: Mapping[str, object], dt: float,
                                 batch: int | None = None,
                                 store_velocity: bool = True) -> NumericalSubstructure | TrajectorySource:
    """The numerical substructure, or the prescribed trajectory if ``trajectory.kind`` is
    not none (an actuator test). ``batch``: B copies stepped together (no trajectories)."""
    p = {**DEFAULTS, **params}
    duration = float(p['duration'])
    if not duration > 0:
        raise ValueError(f'duration must be positive, got {duration}')
    if p['trajectory.kind'] != 'none':
        if batch is not None:
            raise ValueError('batch runs need a structure, not an actuator test trajectory')
        return trajectory_from_parameters(p, dt, int(round(duration / dt)))
    n_steps = int(round(duration / dt))
    ground = GroundInput.from_acceleration(ground_acceleration(p, dt, n_steps), dt)
    engine = _engine(p)
    if engine == 'opensees':
        if batch not in (None, 1):
            raise ValueError(f'numerical.engine opensees: a batch of {batch} runs stepped '
                             'together cannot be (openseespy holds one model per process): '
                             'run them one at a time')
        from rths_numerical.opensees import OpenSeesSubstructure
        return OpenSeesSubstructure(str(p['model']),
                                    list(p.get('actuator_names') or ['actuator_1']), dt,
                                    ground, int(p['force_delay_steps']))
    if p['integrator'] not in INTEGRATORS:
        raise ValueError(f'integrator must be one of {sorted(INTEGRATORS)}, got {p["integrator"]!r}')
    structure = load_structure(str(p['structure']))
    return NumericalSubstructure(structure, str(p['integrator']), dt, ground,
                                 int(p['force_delay_steps']), batch, store_velocity)


ENGINES = ('builtin', 'opensees')


def _engine(p: Mapping[str, object]) -> str:
    engine = str(p['engine'])
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {list(ENGINES)}, got {engine!r}')
    if engine == 'opensees' and not p['model']:
        raise ValueError('engine opensees needs model: the OpenSees model file (Python)')
    return engine


def structure_from_parameters(params: Mapping[str, object]) -> Substructure:
    """The numerical substructure as matrices: ``structure``'s, or a linear OpenSees
    model's (:func:`rths_numerical.opensees.linear_structure`, which refuses a nonlinear
    one). The reference structure is built on it."""
    p = {**DEFAULTS, **params}
    if _engine(p) == 'opensees':
        from rths_numerical.opensees import build_model, linear_structure
        return linear_structure(build_model(str(p['model']),
                                            list(p.get('actuator_names') or ['actuator_1'])))
    return load_structure(str(p['structure']))
