"""Score a hybrid run against the reference structure: the run's configuration rebuilds the
NS, the physical parts as the simulated rig really has them (a perturbed specimen included:
the reference is the structure this particular test reproduces) and the ground motion.
"""
from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rths_actuator_sim.actuator import build_plant
from rths_actuator_sim.factory import DEFAULTS as ACTUATOR_DEFAULTS
from rths_actuator_sim.factory import actuator_configs, with_perturbation_seed
from rths_msgs_py.bag import CUSTOM_RUN_CONFIG, Recording
from rths_msgs_py.yaml_files import load_yaml
from rths_numerical.factory import ground_acceleration, structure_from_parameters
from rths_numerical.ground_motion import GENERATED_SOURCES, load_ground_motion
from rths_numerical.reference import PhysicalPart, assemble_reference, simulate_history
from rths_numerical.divergence import divergence_bound
from rths_numerical.substructure import GroundInput

from rths_bringup.config import ConfigError, RunConfig, node_parameters, validate
from rths_bringup.metrics import benchmark_criteria, normalized_peak_error, \
    normalized_std_error, quiet_stretch


@dataclass(frozen=True)
class ReferenceResponse:
    """The reference structure's displacement relative to the ground per DOF (m), steps 0..n,
    and the peak of the motion it asks of each actuator (m; absolute if the rig imposes
    absolute motion); the motion (m, as the actuator imposes it) and the force (N, as its
    load cell reads it) of each physical part at its interface, (steps, actuators), where
    simulated."""

    dof_names: tuple[str, ...]
    displacement: np.ndarray
    interface_peak: np.ndarray
    interface_displacement: np.ndarray | None = None
    interface_force: np.ndarray | None = None

    def floor(self, name: str) -> np.ndarray:
        return self.displacement[:, self.dof_names.index(name)]


def recorded_config(rec: Recording, source: str) -> RunConfig:
    """The run configuration a recording carries (``rths.run_config`` custom data)."""
    text = rec.metadata.get(CUSTOM_RUN_CONFIG)
    if not text:
        raise ConfigError(f'{source}: the recording does not carry its run configuration '
                          '(recorded elsewhere or by an older version); pass --config')
    return validate(load_yaml(text), f'{source} ({CUSTOM_RUN_CONFIG})')


def ground_motion_notes(cfg: RunConfig, reference: ReferenceResponse) -> list[str]:
    """What a careful lab says of a hybrid run's ground motion before trusting its figures: a
    run longer than its record (the rest is free vibration), and a motion the sensors cannot
    tell from their noise within the run (the reference's interface peak below three sigma
    of the displacement noise)."""
    notes = []
    source = cfg['ground_motion.source']
    if source not in GENERATED_SOURCES:
        record = load_ground_motion(source).duration
        if cfg['duration'] > record + cfg['dt']:
            notes.append(f'the run lasts {cfg["duration"]:g} s, its ground motion {source!r} '
                         f'{record:g} s: the last {cfg["duration"] - record:.3g} s are the '
                         'structure\'s free vibration')
    sigma = ACTUATOR_DEFAULTS['plant.displacement_noise'] if cfg['plant.noise'] else 0.0
    peak = float(np.max(reference.interface_peak))
    if sigma and peak < 3 * sigma:
        notes.append(f'within the run\'s {cfg["duration"]:g} s the structure asks the actuators '
                     f'for at most {peak * 1e3:.3g} mm, below three times the sensor noise '
                     f'({sigma * 1e6:.3g} um): its tracking errors are the noise\'s; run longer '
                     'or scale the record up')
    return notes


def reference_response(cfg: RunConfig) -> ReferenceResponse:
    """Exact response of the whole structure of ``cfg`` to its ground motion."""
    seed = cfg['plant.perturbation_seed']
    return reference_responses(cfg, [seed])[0]


def divergence_parameters(cfg: RunConfig, reference: ReferenceResponse | None = None
                          ) -> dict[str, list[float]]:
    """The NS's ``divergence_bound`` of a run of ``cfg`` (m, per actuator: the reference
    interface peak + the margin, :mod:`rths_numerical.divergence`); none for an actuator
    test, which has no structure and no closed loop. ``reference``: ``cfg``'s, if already
    simulated."""
    if cfg['trajectory.kind'] != 'none':
        return {}
    reference = reference or reference_response(cfg)
    return {'divergence_bound': [float(b) for b in divergence_bound(reference.interface_peak)]}


def reference_responses(cfg: RunConfig,
                        perturbation_seeds: Sequence[int | None]) -> list[ReferenceResponse]:
    """The reference response of ``cfg`` with each plant (perturbation seed, None: nominal),
    simulated together."""
    if cfg['trajectory.kind'] != 'none':
        raise ConfigError(f'{cfg.source}: an actuator test (trajectory.kind '
                          f'{cfg["trajectory.kind"]}) has no structure to compare with')
    params = node_parameters(cfg)
    ground = GroundInput.from_acceleration(
        ground_acceleration(params['numerical_substructure'], cfg['dt'], cfg.n_steps), cfg['dt'])
    if cfg['numerical.engine'] == 'opensees':
        from rths_numerical.opensees import build_model, nonlinear_parts, openseespy
        model = build_model(cfg['numerical.model'], list(cfg['actuators']))   # left built
        nonlinear = nonlinear_parts(openseespy())
        openseespy().wipe()
        if nonlinear:
            return [_opensees_reference(cfg, model, _physical_parts(cfg, params, seed),
                                        ground) for seed in perturbation_seeds]
    ns = structure_from_parameters(params['numerical_substructure'])
    refs = [assemble_reference(ns, _physical_parts(cfg, params, seed, ns.interface_dofs))
            for seed in perturbation_seeds]
    history = simulate_history(refs, ground.acceleration, cfg['dt'])
    out = []
    for b, ref in enumerate(refs):
        disp = history.displacement[b]
        force = ref.part_forces(disp, history.velocity[b], history.acceleration[b],
                                history.law_forces[b])
        out.append(_response(ref.dof_names, disp, disp[:, list(ns.interface_dofs)], force,
                             ns.interface_motion, ground))
    return out


def _response(dof_names: Sequence[str], displacement: np.ndarray, interface: np.ndarray,
              force: np.ndarray, interface_motion: str,
              ground: GroundInput) -> ReferenceResponse:
    """The reference response from the interface's motion relative to the ground, made
    the actuator's (plus the ground's where the rig imposes absolute motion)."""
    if interface_motion == 'absolute':
        interface = interface + ground.displacement[:, None]
    return ReferenceResponse(tuple(dof_names), displacement, np.max(np.abs(interface), axis=0),
                             interface, force)


def _physical_parts(cfg: RunConfig, params: dict, seed: int | None,
                    interface_dofs: Sequence[int] | None = None) -> list[PhysicalPart]:
    """Each actuator's specimen (perturbed by ``seed``; None: nominal) as a part of the
    structure, at ``interface_dofs`` (the NS's; 0 each where the NS is not matrices)."""
    names = list(cfg['actuators'])
    configs = actuator_configs(with_perturbation_seed(params['actuator'], seed), len(names))
    parts = []
    for dof, config in zip(interface_dofs or [0] * len(names), configs):
        specimen = build_plant(config, cfg['dt']).specimen
        if not specimen.structural:
            raise ConfigError(f'{cfg.source}: specimen {specimen.name} has no structural '
                              'model for the reference structure')
        parts.append(PhysicalPart(*specimen.structural, dof, specimen.structural_dof_names,
                                  specimen.hysteresis))
    return parts


def _opensees_reference(cfg: RunConfig, model, parts: list[PhysicalPart],
                        ground: GroundInput) -> ReferenceResponse:
    """A nonlinear OpenSees model's reference: the model and its parts as one OpenSees
    analysis at a fine step (:func:`rths_numerical.opensees.coupled_reference`)."""
    from rths_numerical.opensees import REFERENCE_SUBSTEPS, coupled_reference
    print(f'[rths] reference structure: {model.path.name} with its specimens, two OpenSees '
          f'analyses at dt/{REFERENCE_SUBSTEPS} and dt/{2 * REFERENCE_SUBSTEPS} '
          f'({cfg.n_steps * 3 * REFERENCE_SUBSTEPS} steps)', file=sys.stderr, flush=True)
    ref = coupled_reference(model, parts, ground.acceleration, cfg['dt'])
    return _response(ref.dof_names, ref.displacement, ref.interface, ref.force,
                     model.interface_motion, ground)


def _structure_pairs(rec: Recording, reference: ReferenceResponse | None
                     ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The hybrid test's and the reference's displacement of every recorded NS DOF the
    reference has, by DOF name, over the complete rows."""
    rows = rec.complete_rows()
    hybrid, ref = {}, {}
    if rec.structure_position is not None and reference is not None:
        for j, name in enumerate(rec.structure_names):
            if name in reference.dof_names:
                hybrid[name] = rec.structure_position[rows, j]
                ref[name] = reference.floor(name)[rec.steps[rows]]
    return hybrid, ref


def structure_errors(rec: Recording,
                     reference: ReferenceResponse | None) -> dict[str, dict[str, float]]:
    """Every recorded NS DOF against the reference structure: the std-based and the peak
    error (%, J4/J5's definitions), also for structures whose DOFs are not floor_1..3."""
    hybrid, ref = _structure_pairs(rec, reference)
    return {name: {'std_error_percent': normalized_std_error(ref[name], hybrid[name]),
                   'peak_error_percent': normalized_peak_error(ref[name], hybrid[name])}
            for name in hybrid}


def sensor_noise(rec: Recording, given: float | None = None) -> dict[str, dict]:
    """Per actuator, the displacement-sensor noise sigma (m) the noise-corrected J2 uses and
    where it comes from: ``given``, else std(x_m - x_d) over the quiet stretch (the
    structure at rest, :func:`~rths_bringup.metrics.quiet_stretch`), else None."""
    rows = rec.complete_rows()
    out = {}
    for i, name in enumerate(rec.names):
        if given is not None:
            out[name] = {'sigma_m': float(given), 'source': 'given'}
            continue
        xd, xm = rec.desired_position[rows, i], rec.measured_position[rows, i]
        quiet = quiet_stretch(xd, rec.dt)
        if quiet is None:
            out[name] = {'sigma_m': None, 'source': 'no quiet stretch (x_d never still for '
                         '0.5 s); give the sensor noise to correct J2'}
            continue
        t = rec.time[rows]
        out[name] = {'sigma_m': float(np.std(xm[quiet] - xd[quiet])),
                     'source': f'quiet stretch {t[quiet.start]:.2f}-{t[quiet.stop - 1]:.2f} s'}
    return out


def run_criteria(rec: Recording, reference: ReferenceResponse | None,
                 noise: dict[str, dict] | None = None) -> dict[str, dict]:
    """J1-J9 per actuator (J4-J9 shared: they concern the structure) over the complete rows,
    then J2true/J3true (when the recording holds the plant's truth) and the noise-corrected
    J2 with its floor (``noise``: :func:`sensor_noise`, estimated if not given)."""
    rows = rec.complete_rows()
    floors, ref = _structure_pairs(rec, reference)
    noise = noise or sensor_noise(rec)
    truth = rec.true_position
    if truth is not None and np.isnan(truth[rows]).any():
        truth = None  # truth of some steps lost: scoring part of the run would mislead
    return {name: benchmark_criteria(rec.desired_position[rows, i],
                                     rec.measured_position[rows, i], rec.dt, floors, ref,
                                     truth=None if truth is None else truth[rows, i],
                                     noise_sigma=noise[name]['sigma_m'])
            for i, name in enumerate(rec.names)}


def feedback_report(rec: Recording, cfg: RunConfig) -> dict[str, dict]:
    """Per actuator of a run whose compensator closes a feedback loop (none otherwise): its
    nominal loop's figures (:func:`rths_compensator.feedback.loop_figures`: margins,
    crossover, peak sensitivity, ``command_noise_rms`` the design expects from its
    ``sensor_noise``) and, where the recording holds the plant's truth, the sensor noise it
    put into this run's command: the recorded noise x_m - x_true through the loop's
    response from noise to command (``command_noise_rms_recorded_m``); a feedforward alone
    reads no measurement and puts none in (``command_noise_rms_without_feedback_m``). Where
    the compensator cannot be built again here (its parameter file is not on this machine),
    ``unavailable`` says why."""
    import scipy.signal
    from rths_compensator.feedback import FeedbackLoop
    from rths_compensator.registry import make_compensator, split_algorithm

    params = {'feedback.kind': cfg['compensator.feedback']}
    if split_algorithm(cfg['compensator.algorithm'], params)[1] == 'none':
        return {}
    try:
        compensator = make_compensator(cfg['compensator.algorithm'],
                                       node_parameters(cfg)['compensator'],
                                       list(cfg['actuators']), cfg['dt'])
    except (ValueError, OSError) as exc:
        return {name: {'unavailable': f'the compensator cannot be built here: {exc}'}
                for name in rec.names}
    assert isinstance(compensator, FeedbackLoop)
    rows = rec.complete_rows()
    out = {}
    for i, (name, design) in enumerate(zip(rec.names, compensator.designs)):
        entry = {'kind': design.kind, **design.figures,
                 'command_noise_rms_without_feedback_m': 0.0}
        if rec.true_position is not None:
            a_cl, b_n, c_u, d_u = design.closed_loop()
            noise = rec.measured_position[rows, i] - rec.true_position[rows, i]
            _, u, _ = scipy.signal.dlsim((a_cl, b_n[:, None], c_u[None], [[d_u]], rec.dt),
                                         noise)
            entry['command_noise_rms_recorded_m'] = float(np.sqrt(np.mean(u[:, 0] ** 2)))
        out[name] = entry
    return out
