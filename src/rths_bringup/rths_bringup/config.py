"""Run configurations: one YAML file describes one virtual RTHS.

Every key, its type and default is in :data:`SCHEMA`; a file names only what differs.
Errors name the file, the key and what is wrong. :func:`node_parameters` turns a validated
configuration into the flat parameters of each node, the single translation both backends
(ROS and offline) use.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import yaml

from rths_actuator_sim.actuator import INTERPOLATIONS, build_plant, controller_substeps
from rths_actuator_sim.factory import actuator_configs
from rths_actuator_sim.plant import ServoHydraulicParameters
from rths_actuator_sim.sensors import SensorNoise
from rths_actuator_sim.specimens import NON_NEGATIVE_PROPERTIES, SCHEDULE_PROPERTIES, \
    SPECIMENS, specimen_properties
from rths_msgs_py.yaml_files import load_yaml
from rths_compensator.parameters import ParameterFileError, nest, read_parameter_file, \
    resolve_parameter_file
from rths_compensator.feedback import KINDS as FEEDBACK_KINDS
from rths_compensator.registry import ALGORITHMS, CompensatorConfigError, make_compensator
from rths_numerical.ground_motion import BUILTIN_RECORDS, GENERATED_SOURCES, load_ground_motion
from rths_numerical.integrators import EXPLICIT_INTEGRATORS
from rths_numerical.factory import ENGINES
from rths_numerical.structure import BUILTIN_STRUCTURES, load_structure

#: key -> (type, default). Nested mappings are sections. ``None`` defaults mean "unset".
SCHEMA: dict[str, object] = {
    'name': (str, 'rths_run'),
    'description': (str, ''),
    'dt': (float, 1.0 / 1024.0),
    'duration': (float, 20.0),
    'mode': (str, 'lockstep'),
    'realtime_priority': (int, 50),  # realtime: SCHED_FIFO of the loop nodes where allowed
    # realtime: periods past a deadline the NS waits for the answer to its last step
    'measurement_grace': (float, 0.4),
    'processes': (str, 'separate'),  # separate: a process per node; composed: the loop in one
    'actuator_node': (str, 'simulated'),  # external: the lab's node (README: the hardware path)
    # the test rig's name; a compensator identified on one rig is refused on another (none:
    # 'simulated <plant.specimen>' for the simulated actuator, 'external' for a lab's)
    'rig': (str, None),
    'actuators': (list, ['actuator_1']),
    'numerical': {
        # builtin: structure and integrator; opensees: an OpenSees model file (Python, README:
        # "A structure modelled in OpenSees") stepped by the integrator it names
        'engine': (str, 'builtin'),
        'model': (str, None),
        'structure': (str, 'two_story_frame'),
        'integrator': (str, 'cr'),
        'force_delay_steps': (int, 0),
    },
    'trajectory': {             # actuator test: a prescribed motion instead of the NS
        'kind': (str, 'none'),  # none | blwn | chirp | file
        'f_min': (float, 0.0),
        'f_max': (float, 20.0),
        'rms': (float, 1.0e-3),
        'amplitude': (float, 1.0e-3),
        'seed': (int, 0),
        'ramp': (float, 1.0),
        'path': (str, ''),
    },
    'ground_motion': {
        'source': (str, 'el_centro'),
        'scale': (float, 1.0),
        'highpass': (float, 0.0),
        'f_min': (float, 0.0),
        'f_max': (float, 10.0),
        'rms': (float, 1.0),
        'amplitude': (float, 1.0),
        'seed': (int, 0),
    },
    'plant': {
        'specimen': (str, 'spring_mass_damper'),
        'specimen_properties': (dict, {}),   # specimens.specimen_properties: names, units
        # the servo-hydraulic actuator (Silva et al. 2020; rths_actuator_sim/plant.py)
        'servo_hydraulic': {
            'a1_beta0': (float, ServoHydraulicParameters.a1_beta0),  # N/(m s^3), valve gain
            'a2': (float, ServoHydraulicParameters.a2),      # N/m, CSI force feedback
            'a3': (float, ServoHydraulicParameters.a3),      # 1/s, actuator leakage pole
            'beta1': (float, ServoHydraulicParameters.beta1),  # 1/s, valve damping
            'beta2': (float, ServoHydraulicParameters.beta2),  # 1/s^2, valve stiffness
            'gain': (float, ServoHydraulicParameters.gain),  # -, e = gain u - x: static gain
        },
        'perturbation_seed': (int, None),
        'noise': (bool, True),
        'noise_seed': (int, 0),
        'displacement_noise': (float, SensorNoise.displacement),  # m, sigma
        'force_noise': (float, SensorNoise.force),                # N, sigma
        'transport_delay': (float, 0.0),     # s, applied in whole controller sub-steps
        # Hz: the servo-controller integrates the plant at this rate (a whole multiple of the
        # loop's, e.g. the benchmark's 4096 Hz in a 1024 Hz loop); none: the loop rate
        'controller_rate': (float, None),
        'command_interpolation': (str, 'linear'),  # between loop commands: linear or hold
        'valve_supply_force': (float, None),  # N; none: linear servo-valve
    },
    'limits': {
        'stroke': (float, 0.007),
        'velocity': (float, 0.3),
        'force': (float, 8900.0),
    },
    'compensator': {
        'algorithm': (str, 'none'),
        'parameters': (str, None),
        # an LQG or LQI loop on the measured displacement added to the feedforward
        # (rths_compensator.feedback; its weights: feedback.* in the parameter file)
        'feedback': (str, 'none'),
        # whether a running compensator takes new parameters (ros2 param set, a file)
        'accept_parameter_changes': (bool, False),
    },
    'watchdog': {
        'stall_timeout': (float, 5.0),
        'max_missed_steps': (int, 100),  # realtime; rclpy on a shared machine has 10 ms gaps
        'startup_timeout': (float, 30.0),
        # realtime: s past the run's duration (from the loop's start) after which rths run
        # ends a run the NS has not ended (an NS starved of the CPU cannot watch itself)
        'realtime_overrun': (float, 30.0),
        # realtime: a p99 of the NS's measurement lag beyond this many steps is a warning
        'max_lag_steps': (int, 1),
    },
    'recording': {
        'storage': (str, 'sqlite3'),
        'segment_messages': (int, 30000),
    },
}

CHOICES = {
    'mode': ('lockstep', 'realtime'),
    'processes': ('separate', 'composed'),
    'actuator_node': ('simulated', 'external'),
    'numerical.integrator': ('cr', 'newmark'),
    'numerical.engine': ENGINES,
    'trajectory.kind': ('none', 'blwn', 'chirp', 'file'),
    'plant.specimen': tuple(SPECIMENS),
    'plant.command_interpolation': INTERPOLATIONS,
    'compensator.algorithm': ALGORITHMS,
    'compensator.feedback': FEEDBACK_KINDS,
    'recording.storage': ('sqlite3', 'mcap'),
}
#: s: the finest loop period accepted (100 kHz); the most steps a run may hold
MIN_DT = 1e-5
MAX_STEPS = 10 ** 7  # 1024 Hz for 2.7 h; each step is held in memory and recorded
POSITIVE = ('dt', 'duration', 'limits.stroke', 'limits.velocity', 'limits.force',
            *(f'plant.servo_hydraulic.{k}' for k in ('a1_beta0', 'beta1', 'beta2', 'gain')),
            'watchdog.stall_timeout', 'watchdog.startup_timeout', 'recording.segment_messages',
            'watchdog.max_missed_steps', 'watchdog.realtime_overrun', 'watchdog.max_lag_steps')


class ConfigError(ValueError):
    """A run configuration is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class RunConfig:
    """A validated run configuration: ``values`` has every key of :data:`SCHEMA`."""

    source: str
    values: dict

    def __getitem__(self, dotted: str) -> object:
        node: object = self.values
        for part in dotted.split('.'):
            node = node[part]  # type: ignore[index]
        return node

    @property
    def n_steps(self) -> int:
        return int(round(self['duration'] / self['dt']))

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.values, sort_keys=False)


def _coerce(source: str, key: str, kind: type, value: object) -> object:
    if value is None:
        return None
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ConfigError(f'{source}: {key} must be a finite number, got {value!r}')
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind in (str, bool, list, dict) and isinstance(value, kind):
        return value
    raise ConfigError(f'{source}: {key} must be {kind.__name__}, got {value!r}')


def _merge(source: str, schema: dict, given: object, prefix: str = '') -> dict:
    if not isinstance(given, dict):
        raise ConfigError(f'{source}: {prefix.rstrip(".") or "the file"} must be a mapping, '
                          f'got {given!r}')
    unknown = sorted(set(given) - set(schema))
    if unknown:
        raise ConfigError(f'{source}: unknown key {prefix}{unknown[0]!s}; known keys here: '
                          f'{", ".join(sorted(schema))}')
    out = {}
    for key, spec in schema.items():
        if isinstance(spec, dict):
            out[key] = _merge(source, spec, given.get(key) or {}, f'{prefix}{key}.')
        else:
            kind, default = spec
            out[key] = _coerce(source, prefix + key, kind, given.get(key, copy.deepcopy(default)))
    return out


def validate(values: dict, source: str = '<config>', base: Path | None = None) -> RunConfig:
    """Check a configuration mapping against the schema and its rules.

    A relative file path in it (structure, compensator parameters, trajectory) is looked up
    in ``base`` (the configuration file's folder), then in the working directory, and stored
    absolute: the run folder's and the recording's copies then work from anywhere.
    """
    cfg = RunConfig(source, _merge(source, SCHEMA, values))
    for key, builtin in FILE_KEYS.items():
        _resolve_file(cfg, key, builtin, base)
    for key, choices in CHOICES.items():
        if cfg[key] not in choices:
            raise ConfigError(f'{source}: {key} must be one of {", ".join(choices)}, '
                              f'got {cfg[key]!r}')
    for key in POSITIVE:
        if not cfg[key] > 0:
            raise ConfigError(f'{source}: {key} must be positive, got {cfg[key]}')
    if not 0 <= cfg['realtime_priority'] <= 99:
        raise ConfigError(f'{source}: realtime_priority must be in 0..99 (0: default '
                          f'scheduling), got {cfg["realtime_priority"]}')
    if not 0 <= cfg['measurement_grace'] < 0.5:
        raise ConfigError(f'{source}: measurement_grace must be in [0, 0.5) periods (0: the '
                          f'NS never waits past a deadline), got {cfg["measurement_grace"]}')
    if cfg['numerical.force_delay_steps'] < 0:
        raise ConfigError(f'{source}: numerical.force_delay_steps must be >= 0, got '
                          f'{cfg["numerical.force_delay_steps"]}')
    if cfg['dt'] > 0.01:
        raise ConfigError(f'{source}: dt = {cfg["dt"]} s is too coarse for RTHS (at most 0.01 s)')
    if cfg['dt'] < MIN_DT:
        raise ConfigError(f'{source}: dt = {cfg["dt"]:g} s is finer than any loop can run '
                          f'(at least {MIN_DT:g} s, {1 / MIN_DT:.0f} Hz)')
    if cfg.n_steps > MAX_STEPS:
        raise ConfigError(f'{source}: duration / dt = {cfg["duration"]:g} s / {cfg["dt"]:g} s = '
                          f'{cfg.n_steps:.3g} steps, more than {MAX_STEPS:.0e} (every step is '
                          'kept in memory and recorded): shorten the run or coarsen dt')
    names = cfg['actuators']
    if not names or not all(isinstance(n, str) and n.isidentifier() for n in names) or \
            len(set(names)) != len(names):
        raise ConfigError(f'{source}: actuators must be a non-empty list of unique identifiers, '
                          f'got {names!r}')
    _check_plant(cfg, source)   # the rig first: the compensator's file must be of it
    if cfg['compensator.algorithm'] == 'none' and cfg['compensator.feedback'] != 'none':
        raise ConfigError(f'{source}: compensator.feedback {cfg["compensator.feedback"]} adds '
                          'a loop to a feedforward (its model): set compensator.algorithm to '
                          'feedforward, two_stage or adaptive_two_stage')
    if cfg['compensator.algorithm'] != 'none':
        if not cfg['compensator.parameters']:
            raise ConfigError(f'{source}: compensator.parameters must name a parameter file for '
                              f'algorithm {cfg["compensator.algorithm"]}')
        try:
            path = resolve_parameter_file(cfg['compensator.parameters'])
        except ParameterFileError as exc:
            raise ConfigError(f'{source}: compensator.parameters: {exc}{_LOOKUP}') from None
        # built once here, so that a bad coefficient stops the run before any node starts
        try:
            params = compensator_file_parameters(cfg, path)
        except ParameterFileError as exc:
            raise ConfigError(f'{source}: compensator.parameters {path}: {exc}') from None
        _check_rig(cfg, params, f'{source}: compensator.parameters {path}')
        try:
            make_compensator(cfg['compensator.algorithm'], params, names, cfg['dt'])
        except CompensatorConfigError as exc:
            raise ConfigError(f'{source}: compensator.parameters {path}: {exc}') from None
    if cfg['trajectory.kind'] == 'none':
        _check_structure(cfg, source)
        _check_ground_motion(cfg, source)
    if cfg['trajectory.kind'] == 'file' and not Path(cfg['trajectory.path']).is_file():
        raise ConfigError(f'{source}: trajectory.path {cfg["trajectory.path"]!r} is not a '
                          f'file{_LOOKUP}')
    return cfg


def rig_name(cfg: RunConfig) -> str:
    """The name of the rig a run is made on: ``rig`` if given, else the simulated plant's
    specimen ('simulated spring_mass_damper'), or 'external' for a lab's actuator node."""
    if cfg['rig']:
        return cfg['rig']
    if cfg['actuator_node'] == 'external':
        return 'external'
    return f'simulated {cfg["plant.specimen"]}'


def _check_rig(cfg: RunConfig, params: dict[str, object], where: str) -> None:
    """A parameter file that says which rig and actuators it was identified on (``rig.name``,
    ``rig.actuators``: rths identify writes them from the recording) runs on that rig only; a
    file without them (written by hand, or from another lab's recording) is taken as it is."""
    run_rig, names = rig_name(cfg), list(cfg['actuators'])
    file_rig = params.get('rig.name')
    if file_rig is not None and str(file_rig) != run_rig:
        given = 'its rig' if cfg['rig'] else 'its actuator_node and plant.specimen'
        raise ConfigError(f'{where} was identified on rig {file_rig!r} (its rig.name), but '
                          f'this run is on rig {run_rig!r} ({given}): identify the compensator '
                          'on this rig (rths identify on a recording made here), or, if it is '
                          'the same rig, give its name as rig in the run configuration')
    file_names = params.get('rig.actuators')
    if file_names is not None and sorted(map(str, file_names)) != sorted(names):
        raise ConfigError(f'{where} was identified for actuators {list(file_names)} (its '
                          f'rig.actuators), but this run has actuators {names}')


def _shown(default: float | tuple) -> str:
    return str(list(default)) if isinstance(default, tuple) else f'{default:g}'


def _check_plant(cfg: RunConfig, source: str) -> None:
    """Specimen properties the specimen has, numbers in range; a plant that is stable."""
    known = specimen_properties(cfg['plant.specimen'])
    for key, value in cfg['plant.specimen_properties'].items():
        if key not in known:
            raise ConfigError(
                f'{source}: plant.specimen_properties.{key}: the {cfg["plant.specimen"]} '
                f'specimen has no property {key!r}; its properties: '
                + ', '.join(f'{k} ({unit}, default {_shown(default)})'
                            for k, (unit, default) in known.items()))
        if key in SCHEDULE_PROPERTIES:
            if not isinstance(value, list) or not all(
                    isinstance(pair, list) and len(pair) == 2 and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) for x in pair)
                    for pair in value):
                raise ConfigError(f'{source}: plant.specimen_properties.{key} must be a list '
                                  f'of [time (s), value ({known[key][0]})] pairs, got {value!r}')
            continue
        zero = key in NON_NEGATIVE_PROPERTIES
        if not isinstance(value, (int, float)) or isinstance(value, bool) or \
                not math.isfinite(value) or not (value >= 0 if zero else value > 0):
            raise ConfigError(f'{source}: plant.specimen_properties.{key} must be a '
                              f'{"non-negative" if zero else "positive"} number '
                              f'({known[key][0]}), got {value!r}')
    for key in ('a2', 'a3'):
        if cfg[f'plant.servo_hydraulic.{key}'] < 0:
            raise ConfigError(f'{source}: plant.servo_hydraulic.{key} must be >= 0, got '
                              f'{cfg[f"plant.servo_hydraulic.{key}"]}')
    for key in ('displacement_noise', 'force_noise', 'transport_delay'):
        if cfg[f'plant.{key}'] < 0:
            raise ConfigError(f'{source}: plant.{key} must be >= 0, got {cfg[f"plant.{key}"]}')
    if cfg['plant.valve_supply_force'] is not None and not cfg['plant.valve_supply_force'] > 0:
        raise ConfigError(f'{source}: plant.valve_supply_force must be positive (N) or left '
                          f'out for a linear valve, got {cfg["plant.valve_supply_force"]}')
    if cfg['plant.controller_rate'] is not None:
        try:
            controller_substeps(cfg['plant.controller_rate'], cfg['dt'])
        except ValueError as exc:
            raise ConfigError(f'{source}: plant.{exc}') from None
    try:  # the nominal plant as the actuator node builds it: stable
        build_plant(actuator_configs(actuator_parameters(cfg), 1)[0], cfg['dt'])
    except ValueError as exc:
        raise ConfigError(f'{source}: plant: {exc}') from None


def config_notes(cfg: RunConfig) -> list[str]:
    """What a person should know about how the configuration is realized (printed at the
    start of a run and in its report)."""
    notes = []
    rate = cfg['plant.controller_rate']
    substeps = controller_substeps(rate, cfg['dt'])
    dt = cfg['dt'] / substeps
    delay = cfg['plant.transport_delay']
    steps = delay / dt
    kind = 'controller sub-steps' if rate else 'steps'
    if delay and abs(steps - round(steps)) > 1e-6:
        used = round(steps)
        notes.append(f'plant.transport_delay {1e3 * delay:g} ms is {steps:.3f} {kind} of '
                     f'{1e3 * dt:.4g} ms; the simulated plant delays by whole {kind}: '
                     f'{used} {kind if used != 1 else kind[:-1]} = {1e3 * used * dt:.4g} ms')
    if rate:
        notes.append(f'the simulated servo-controller runs at {rate:g} Hz, '
                     f'{substeps} sub-steps per loop step '
                     f'({cfg["plant.command_interpolation"]} between loop commands); the '
                     f'loop, its recording and the compensator run at {1 / cfg["dt"]:g} Hz')
    return notes


#: Keys that name a file, with the built-in names each also accepts.
FILE_KEYS: dict[str, tuple[str, ...]] = {
    'numerical.structure': tuple(BUILTIN_STRUCTURES),
    'numerical.model': (),
    'compensator.parameters': (),  # the built-in parameter files: resolve_parameter_file
    'trajectory.path': (),
    'ground_motion.source': tuple(BUILTIN_RECORDS) + GENERATED_SOURCES,
}
_LOOKUP = " (a relative path is looked up in the configuration file's folder, then in the " \
          'working directory)'


def _resolve_file(cfg: RunConfig, key: str, builtin: tuple[str, ...],
                  base: Path | None) -> None:
    """Make ``cfg[key]`` absolute if it names an existing file, as :func:`validate` says; a
    built-in name or a missing file is left for the key's own check to accept or report."""
    value = cfg[key]
    if not value or value in builtin:
        return
    for folder in ([base] if base is not None else []) + [Path.cwd()]:
        candidate = folder / value
        if candidate.is_file():
            section, leaf = key.split('.')
            cfg.values[section][leaf] = str(candidate.resolve())
            return


def _check_ground_motion(cfg: RunConfig, source: str) -> None:
    """A record file exists and reads, before a run folder exists."""
    record = cfg['ground_motion.source']
    if record in BUILTIN_RECORDS or record in GENERATED_SOURCES:
        return
    try:
        load_ground_motion(record)
    except (OSError, ValueError) as exc:
        hint = '' if Path(record).is_file() else _LOOKUP
        raise ConfigError(f'{source}: ground_motion.source: {exc}{hint}') from None


def _check_structure(cfg: RunConfig, source: str) -> None:
    """The structure loads and has one interface DOF per actuator; an OpenSees model
    builds, names an existing interface DOF per actuator and has an integrator stable at
    the loop's step."""
    if cfg['numerical.engine'] == 'opensees':
        if not cfg['numerical.model']:
            raise ConfigError(f'{source}: numerical.engine opensees needs numerical.model, the '
                              'OpenSees model file (Python)')
        from rths_numerical.opensees import OpenSeesModelError, check_model
        try:
            check_model(cfg['numerical.model'], list(cfg['actuators']), cfg['dt'])
        except OpenSeesModelError as exc:
            missing = not Path(cfg['numerical.model']).is_file()
            raise ConfigError(f'{source}: numerical.model: {exc}'
                              f'{_LOOKUP if missing else ""}') from None
        return
    try:
        structure = load_structure(cfg['numerical.structure'])
    except ValueError as exc:
        missing = cfg['numerical.structure'] not in BUILTIN_STRUCTURES and \
            not Path(cfg['numerical.structure']).is_file()
        hint = _LOOKUP if missing else ''
        raise ConfigError(f'{source}: numerical.structure: {exc}{hint}') from None
    if structure.yielding and cfg['numerical.integrator'] not in EXPLICIT_INTEGRATORS:
        stories = ', '.join(story.name for story in structure.yielding)
        raise ConfigError(f'{source}: numerical.integrator: {cfg["numerical.integrator"]} '
                          f'cannot step {structure.name}\'s yielding stories ({stories}): '
                          'it would need iterations on their restoring force within each '
                          f'step; use {" or ".join(EXPLICIT_INTEGRATORS)} (explicit in '
                          'displacement)')
    names = cfg['actuators']
    if len(structure.interface_dofs) != len(names):
        dofs = [structure.dof_names[d] for d in structure.interface_dofs]
        raise ConfigError(f'{source}: numerical.structure {structure.name} has '
                          f'{len(dofs)} interface DOF(s) {dofs} but actuators lists '
                          f'{len(names)} {names}: one actuator per interface DOF, in order')


BUILTIN_CONFIGS = ('two_story_el_centro', 'benchmark_el_centro', 'benchmark_realtime_1024',
                   'benchmark_w50_identification', 'mr_damper_el_centro',
                   'mr_damper_w50_identification', 'yielding_frame_el_centro',
                   'yielding_frame_w50_identification')


def builtin_config_path(name: str) -> Path:
    return Path(str(resources.files('rths_bringup') / 'config' / f'{name}.yaml'))


def load_config(name_or_path: str) -> RunConfig:
    """Read a run configuration from a file, or a built-in one by name."""
    path = Path(name_or_path)
    if not path.is_file():
        if name_or_path in BUILTIN_CONFIGS:
            path = builtin_config_path(name_or_path)
        else:
            raise ConfigError(f'{name_or_path}: no such file, and not a built-in configuration '
                              f'({", ".join(BUILTIN_CONFIGS)})')
    try:
        values = load_yaml(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML: {exc}') from None
    return validate(values or {}, str(path), base=path.parent)


def actuator_parameters(cfg: RunConfig) -> dict[str, object]:
    """The simulated actuator's flat ``plant.*`` and ``limits.*`` parameters."""
    plant = cfg['plant']
    return {'plant.specimen': plant['specimen'],
            'plant.perturbation_seed': plant['perturbation_seed']
            if plant['perturbation_seed'] is not None else -1,
            'plant.noise': plant['noise'], 'plant.noise_seed': plant['noise_seed'],
            'plant.displacement_noise': plant['displacement_noise'],
            'plant.force_noise': plant['force_noise'],
            **{f'plant.servo_hydraulic.{k}': v for k, v in plant['servo_hydraulic'].items()},
            'plant.transport_delay': plant['transport_delay'],
            'plant.controller_rate': plant['controller_rate'] or 0.0,
            'plant.command_interpolation': plant['command_interpolation'],
            'plant.valve_supply_force': plant['valve_supply_force'] or 0.0,
            # a schedule flat (a ROS double array; an empty one, which ROS cannot type, left out)
            **{f'plant.specimen_properties.{k}': [float(x) for pair in v for x in pair]
               if k in SCHEDULE_PROPERTIES else float(v)
               for k, v in plant['specimen_properties'].items()
               if not (k in SCHEDULE_PROPERTIES and not v)},
            **{f'limits.{k}': v for k, v in cfg['limits'].items()}}


def compensator_file_parameters(cfg: RunConfig, path: Path) -> dict[str, object]:
    """The compensator's flat parameters from its file ``path`` as the run gives them to the
    node: the run configuration, not the file, chooses the algorithm and the feedback."""
    params = read_parameter_file(path)
    params.pop('algorithm', None)
    params['feedback.kind'] = cfg['compensator.feedback']
    return params


def node_parameters(cfg: RunConfig) -> dict[str, dict[str, object]]:
    """Flat parameters of each node (numerical, compensator, actuator, recorder)."""
    common = {'dt': cfg['dt'], 'actuator_names': list(cfg['actuators']), 'mode': cfg['mode'],
              'stall_timeout': cfg['watchdog.stall_timeout'],
              'max_missed_steps': cfg['watchdog.max_missed_steps'],
              'realtime_priority': cfg['realtime_priority']}
    numerical = {**common, 'engine': cfg['numerical.engine'],
                 'model': cfg['numerical.model'] or '', 'structure': cfg['numerical.structure'],
                 'integrator': cfg['numerical.integrator'], 'duration': cfg['duration'],
                 'force_delay_steps': cfg['numerical.force_delay_steps'],
                 'startup_timeout': cfg['watchdog.startup_timeout'],
                 'measurement_grace': cfg['measurement_grace'],
                 **{f'ground_motion.{k}': v for k, v in cfg['ground_motion'].items()},
                 **{f'trajectory.{k}': v for k, v in cfg['trajectory'].items()}}
    actuator = {**common, **actuator_parameters(cfg)}
    compensator = {**common, 'algorithm': cfg['compensator.algorithm'],
                   'accept_parameter_changes': cfg['compensator.accept_parameter_changes'],
                   **{f'limits.{k}': v for k, v in cfg['limits'].items()}}
    if cfg['compensator.parameters']:
        compensator.update(compensator_file_parameters(
            cfg, resolve_parameter_file(cfg['compensator.parameters'])))
    compensator['feedback.kind'] = cfg['compensator.feedback']
    recorder = {**common, 'storage': cfg['recording.storage'],
                'segment_messages': cfg['recording.segment_messages'],
                'run_config': cfg.to_yaml(), 'rig': rig_name(cfg)}
    return {'numerical_substructure': numerical, 'compensator': compensator,
            'actuator': actuator, 'recorder': recorder}


def write_parameter_file(path: Path, node: str, flat: dict[str, object]) -> None:
    """A ROS 2 parameter file for ``node`` (any namespace)."""
    path.write_text(yaml.safe_dump({f'/**/{node}': {'ros__parameters': nest(flat)}},
                                   sort_keys=False))


def merged_plant(plant: dict, overrides: dict) -> dict:
    """A run configuration's ``plant`` section with ``overrides`` (sections merged): what the
    ``plant`` of ``rths validate``'s and ``rths compare``'s settings means."""
    out = dict(plant)
    for key, value in overrides.items():
        out[key] = {**(out.get(key) or {}), **value} if isinstance(value, dict) and \
            isinstance(out.get(key), dict) else value
    return out


def nested_settings(cls: type, values: object, where: str) -> object:
    """``cls(**values)`` for a settings mapping nested under the key ``where`` (such as
    ``validate: identification``): a value that is not a mapping, unknown keys (named, with
    the known ones) and values ``cls`` refuses raise :class:`ConfigError` naming ``where``."""
    if not isinstance(values, dict):
        raise ConfigError(f'{where} must be a mapping of {cls.__name__} keys, got {values!r}')
    known = sorted(cls.__dataclass_fields__)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f'{where}: unknown key(s) {unknown}; known: {known}')
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where}: {exc}') from None


def settings_values(cls: type, path: Path | str) -> dict:
    """The keys of a settings YAML file (``rths validate``, ``rths compare``), checked against
    the fields of the dataclass ``cls``; unknown keys are named."""
    try:
        values = load_yaml(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f'{path}: cannot read settings: {exc}') from None
    if not isinstance(values, dict):
        raise ConfigError(f'{path}: settings must be a mapping of keys, got {values!r}')
    unknown = set(values) - set(cls.__dataclass_fields__)
    if unknown:
        raise ConfigError(f'{path}: unknown key(s) {sorted(unknown)}; known: '
                          f'{sorted(cls.__dataclass_fields__)}')
    return values


def settings_keys_text(cls: type, nested: dict[str, type] | None = None) -> str:
    """The keys of a settings file of ``cls`` with their defaults, for ``--help``;
    ``nested``: the keys that hold a mapping of another dataclass's fields (listed too)."""
    import dataclasses

    def default(f: dataclasses.Field) -> object:
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        return f.default

    def shown(value: object) -> str:
        text = yaml.safe_dump(list(value) if isinstance(value, tuple) else value,
                              default_flow_style=True, width=10 ** 6).strip()
        return text[:-len('\n...')].strip() if text.endswith('...') else text

    lines = ['settings keys (a YAML mapping; every key optional, its default after it):']
    for f in dataclasses.fields(cls):
        lines.append(f'  {f.name}: {shown(default(f))}'
                     + (', a mapping of:' if nested and f.name in nested else ''))
        if nested and f.name in nested:
            lines += [f'      {g.name}: {shown(default(g))}'
                      for g in dataclasses.fields(nested[f.name])]
    return '\n'.join(lines)
