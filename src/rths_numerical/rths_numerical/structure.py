"""The numerical substructure of a partitioned structure, and the built-in partitions.

Equation of motion of the numerical substructure (NS), relative to the ground:

    M a + C v + K x + T^T r = -M_g iota a_g

with r the measured restoring forces of the physical substructure (PS), one per actuator,
acting on the interface DOFs selected by T. ``M_g`` is the mass that the ground accelerates;
it differs from M when PS mass is accelerated numerically (the benchmark loads the whole
structure's mass, M_g = M, because its PS sits on the lab floor).

The actuator imposes on the PS either the relative interface displacement T x (a specimen
between the interface and the ground, the benchmark) or the absolute one T x + x_g (a PS
standing on the interface, the upper story of the paper's two-story frame).

A structure is a built-in one (:data:`BUILTIN_STRUCTURES`) or a user's YAML file
(:func:`structure_from_file`); :func:`load_structure` takes either.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from rths_msgs_py.compiled import kernel_array
from rths_msgs_py.hysteresis import Bilinear, BoucWen, hysteretic_history

INTERFACE_MOTIONS = ('relative', 'absolute')
#: the laws a yielding story may have
STORY_LAWS = {'bouc_wen': BoucWen, 'bilinear': Bilinear}
#: the other end of a story on the ground
GROUND = -1


@dataclass(frozen=True)
class YieldingStory:
    """A story whose restoring force is hysteretic: ``law`` (its ``stiffness`` the story's
    initial stiffness k, N/m, which the structure's K holds) on the drift x[upper] - x[lower]
    (``lower`` :data:`GROUND` for a first story). Its force beyond K's k drift is
    (1 - alpha) k (x_y zeta - drift): the NS steps it explicitly (CR), the reference as a
    rate law."""

    name: str
    upper: int
    lower: int
    law: BoucWen | Bilinear

    def direction(self, n_dofs: int) -> np.ndarray:
        """d: the drift is d . x, the story's force f acts on the DOFs as d f."""
        d = np.zeros(n_dofs)
        d[self.upper] = 1.0
        if self.lower != GROUND:
            d[self.lower] = -1.0
        return d


@dataclass(frozen=True)
class Substructure:
    """Matrices in kg, N s/m, N/m; ``interface_dofs`` one DOF index per actuator."""

    name: str
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    iota: np.ndarray
    ground_mass: np.ndarray
    interface_dofs: tuple[int, ...]
    interface_motion: str = 'relative'
    dof_names: tuple[str, ...] = field(default=())
    #: stories with a hysteretic restoring force (K holds their initial stiffness)
    yielding: tuple[YieldingStory, ...] = ()

    def __post_init__(self) -> None:
        n = self.M.shape[0]
        if not self.dof_names:
            object.__setattr__(self, 'dof_names', tuple(f'dof_{i + 1}' for i in range(n)))
        if len(self.dof_names) != n:
            raise ValueError(f'structure {self.name!r}: {len(self.dof_names)} dof_names for {n} '
                             'DOFs')
        for label, mat in (('M', self.M), ('C', self.C), ('K', self.K),
                           ('ground_mass', self.ground_mass)):
            if mat.shape != (n, n):
                raise ValueError(f'structure {self.name!r}: {label} must be {n}x{n}, got '
                                 f'{mat.shape}')
            if not np.allclose(mat, mat.T):
                raise ValueError(f'structure {self.name!r}: {label} must be symmetric')
        if np.any(np.linalg.eigvalsh(self.M) <= 0):
            raise ValueError(f'structure {self.name!r}: M must be positive definite')
        if self.iota.shape != (n,):
            raise ValueError(f'structure {self.name!r}: iota must have {n} entries')
        if not self.interface_dofs or any(not 0 <= d < n for d in self.interface_dofs):
            raise ValueError(f'structure {self.name!r}: interface_dofs {self.interface_dofs} must '
                             f'be DOF indices in 0..{n - 1}')
        if self.interface_motion not in INTERFACE_MOTIONS:
            raise ValueError(f'structure {self.name!r}: interface_motion must be one of '
                             f'{INTERFACE_MOTIONS}, got {self.interface_motion!r}')
        initial = self.K.copy()
        for story in self.yielding:
            if not 0 <= story.upper < n or not (story.lower == GROUND or 0 <= story.lower < n) \
                    or story.upper == story.lower:
                raise ValueError(f'structure {self.name!r}: yielding story {story.name!r} '
                                 f'joins DOFs {story.upper} and {story.lower}: two DOFs of '
                                 f'0..{n - 1} (or the ground)')
            d = story.direction(n)
            initial -= story.law.stiffness * np.outer(d, d)
        if self.yielding and np.any(np.linalg.eigvalsh(initial)
                                    < -1e-9 * np.max(np.abs(self.K))):
            raise ValueError(f'structure {self.name!r}: K does not hold the initial stiffness '
                             'of its yielding stories (K minus each story\'s k along its drift '
                             'is not positive semi-definite): K is the elastic stiffness, '
                             'yielding stories included')

    @property
    def n_dofs(self) -> int:
        return self.M.shape[0]

    @property
    def selection(self) -> np.ndarray:
        """T: (n_actuators x n_dofs) selection of the interface DOFs."""
        T = np.zeros((len(self.interface_dofs), self.n_dofs))
        T[np.arange(len(self.interface_dofs)), list(self.interface_dofs)] = 1.0
        return T


def story_response(structure: Substructure, displacement: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Each yielding story's drift (m) and shear (N) over a displacement history (steps,
    DOFs; m, relative to the ground, from rest): the drift d . x, the shear alpha k drift +
    (1 - alpha) k x_y zeta, zeta stepped over each step's drift increment as the NS steps
    it (so that, over the NS's own displacements, these are the forces it applied);
    (steps, stories) each."""
    n = structure.M.shape[0]
    directions = np.array([s.direction(n) for s in structure.yielding]).reshape(-1, n)
    drift = np.asarray(displacement, dtype=float) @ directions.T
    shear = np.empty_like(drift)
    zeta = np.empty(drift.shape[0])
    for j, story in enumerate(structure.yielding):
        law = story.law
        hysteretic_history(law.kind, kernel_array(drift[:, j]), law.parameters(), zeta)
        shear[:, j] = law.post_yield_ratio * law.stiffness * drift[:, j] + \
            law.hysteretic_force * zeta
    return drift, shear


def modal_damping(M: np.ndarray, K: np.ndarray, zetas: np.ndarray) -> np.ndarray:
    """Classical damping matrix with modal damping ratios ``zetas``:
    C = M Phi diag(2 zeta_i omega_i) Phi^T M, Phi mass-normalized."""
    import scipy.linalg
    w2, phi = scipy.linalg.eigh(K, M)
    return M @ phi @ np.diag(2 * np.asarray(zetas) * np.sqrt(w2)) @ phi.T @ M


# The paper's two-story frame (Zhou et al.): its section 5 values did not survive text
# extraction. Representative lab-scale values: lower story m1 = 600 kg, k1 = 2.13e5 N/m, 2 %
# damping (3.0 Hz alone), upper story (the PS, rths_actuator_sim.specimens) 150 kg at
# 4.0 Hz, so the two are close in frequency (strong NS-PS coupling), both within El Centro's
# band (the floor's motion relative to the ground is ~40 % of its absolute motion, so
# tracking errors in the absolute motion the actuator imposes do not swamp the structure's
# response, as they did with a 13 Hz lower story), and the base shear (~0.5 kN) and stroke
# (~19 mm at El Centro x0.2) stay inside the rig's limits.
TWO_STORY_LOWER = {'mass': 600.0, 'stiffness': 2.13e5, 'damping_ratio': 0.02}

# The benchmark's PS (Silva et al. 2020): part of the first story.
BENCHMARK_SPECIMEN = {'mass': 29.13, 'stiffness': 1.19e6, 'damping_ratio': 0.0097}


def two_story_frame() -> Substructure:
    """NS of the paper's section 5: the lower story; the PS (upper story) stands on floor 1,
    so the actuator imposes the absolute floor-1 displacement and the ground accelerates
    only the NS mass numerically."""
    m, k, z = (TWO_STORY_LOWER[key] for key in ('mass', 'stiffness', 'damping_ratio'))
    c = 2 * z * np.sqrt(k * m)
    M = np.array([[m]])
    return Substructure('two_story_frame', M, np.array([[c]]), np.array([[k]]), np.ones(1), M,
                        (0,), 'absolute', ('floor_1',))


def benchmark_reference(case: int) -> dict[str, np.ndarray]:
    """The benchmark's reference three-story structure of partition case 1-4 (M, C, K)."""
    if case not in (1, 2, 3, 4):
        raise ValueError(f'benchmark partition case must be 1, 2, 3 or 4, got {case}')
    ref = resources.files('rths_numerical') / 'data' / 'benchmark_reference_structure.json'
    data = json.loads(ref.read_text())[f'case_{case}']
    return {key: np.array(data[key], dtype=float) for key in ('M', 'C', 'K')}


def benchmark_three_story(case: int = 1) -> Substructure:
    """NS of the RTHS benchmark: the reference structure minus the specimen on floor 1
    (M - M_e, C - C_e, K - K_e), ground loading with the full M, relative interface motion."""
    ref = benchmark_reference(case)
    me, ke, ze = (BENCHMARK_SPECIMEN[key] for key in ('mass', 'stiffness', 'damping_ratio'))
    E = np.zeros((3, 3))
    E[0, 0] = 1.0
    ce = 2 * ze * np.sqrt(ke * me)
    return Substructure(f'benchmark_case_{case}', ref['M'] - me * E, ref['C'] - ce * E,
                        ref['K'] - ke * E, np.ones(3), ref['M'], (0,), 'relative',
                        ('floor_1', 'floor_2', 'floor_3'))


def benchmark_frame(case: int = 1) -> Substructure:
    """The benchmark's whole reference three-story structure (partition case ``case``) as
    the NS, a device between floor 1 and the ground as the physical part (relative interface
    motion): a frame whose first story holds a damper or a yielding brace on the rig."""
    ref = benchmark_reference(case)
    return Substructure(f'benchmark_frame_{case}', ref['M'], ref['C'], ref['K'], np.ones(3),
                        ref['M'], (0,), 'relative', ('floor_1', 'floor_2', 'floor_3'))


def shear_frame_stiffness(stories: np.ndarray) -> np.ndarray:
    """K of a shear building whose story i (from the ground up) has stiffness stories[i] N/m."""
    k = np.asarray(stories, dtype=float)
    above = np.append(k[1:], 0.0)
    return np.diag(k + above) - np.diag(k[1:], 1) - np.diag(k[1:], -1)


# A three-story shear frame at the benchmark's scale (1000 kg floors, its first mode near the
# benchmark's 3.6 Hz with the specimen in place), every story of the frame yielding (Bouc-Wen,
# 5 % post-yield stiffness), 2 % modal damping of the elastic frame; the physical part is a
# yielding brace (the bouc_wen specimen, 1.19e6 N/m) beside the frame's first story.
YIELDING_FRAME = {'mass': 1000.0, 'stiffness': (2.0e6, 2.6e6, 2.0e6),
                  'yield_drift': (2.0e-3, 2.0e-3, 2.0e-3), 'post_yield_ratio': 0.05,
                  'damping_ratio': 0.02}


def yielding_frame() -> Substructure:
    """NS of a yielding three-story frame (:data:`YIELDING_FRAME`): its stories hysteretic
    (Bouc-Wen, n = 2), a brace under floor 1 the physical part (relative interface motion)."""
    f = YIELDING_FRAME
    M = f['mass'] * np.eye(3)
    K = shear_frame_stiffness(f['stiffness'])
    C = modal_damping(M, K, np.full(3, f['damping_ratio']))
    names = ('floor_1', 'floor_2', 'floor_3')
    stories = tuple(YieldingStory(f'story_{i + 1}', i, i - 1 if i else GROUND,
                                  BoucWen(k, x_y, f['post_yield_ratio']))
                    for i, (k, x_y) in enumerate(zip(f['stiffness'], f['yield_drift'])))
    return Substructure('yielding_frame', M, C, K, np.ones(3), M, (0,), 'relative', names,
                        stories)


BUILTIN_STRUCTURES = {
    'yielding_frame': yielding_frame,
    'two_story_frame': two_story_frame,
    'benchmark_frame': benchmark_frame,
    'benchmark_case_1': lambda: benchmark_three_story(1),
    'benchmark_case_2': lambda: benchmark_three_story(2),
    'benchmark_case_3': lambda: benchmark_three_story(3),
    'benchmark_case_4': lambda: benchmark_three_story(4),
}


class StructureFileError(ValueError):
    """A structure file is invalid; the message names the file and the key."""


#: Keys of a structure file: SI units, matrices as nested lists (a flat list: a diagonal).
STRUCTURE_FILE_KEYS = {
    'name': 'label (default: the file name)',
    'dof_names': 'one name per DOF (default dof_1, dof_2, ...)',
    'M': 'mass matrix, kg',
    'K': 'stiffness matrix, N/m',
    'C': 'damping matrix, N s/m (or damping_ratios)',
    'damping_ratios': 'classical modal damping, one ratio per mode (or C)',
    'iota': 'ground influence vector (default all ones)',
    'ground_mass': 'mass the ground accelerates, kg (default M)',
    'interface_dofs': 'DOF names or 0-based indices, one per actuator, in actuator order',
    'interface_motion': 'relative (specimen between interface and ground) or absolute',
    'yielding_stories': 'stories with a hysteretic restoring force, each a mapping of '
                        'YIELDING_STORY_KEYS (default none: a linear structure)',
}

#: Keys of one yielding story in a structure file (SI units).
YIELDING_STORY_KEYS = {
    'name': 'label (default story_<i>)',
    'between': '[upper DOF, lower DOF or ground]: the drift is x[upper] - x[lower]',
    'law': f'{" or ".join(STORY_LAWS)}',
    'stiffness': "initial stiffness k, N/m (K holds it: K is the structure's elastic "
                 'stiffness)',
    'yield_drift': 'yield drift x_y, m',
    'post_yield_ratio': 'post-yield stiffness over k, 0 <= alpha < 1',
    'exponent': 'bouc_wen only: n >= 1, sharper yielding for larger n (default 2)',
    'beta': 'bouc_wen only (default 0.5)',
    'gamma': 'bouc_wen only (default 0.5)',
}


def structure_from_file(path: Path | str) -> Substructure:
    """The NS described by a YAML file with the keys of :data:`STRUCTURE_FILE_KEYS`."""
    import yaml

    from rths_msgs_py.yaml_files import load_yaml
    path = Path(path)
    try:
        values = load_yaml(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise StructureFileError(f'{path}: cannot read the structure file: {exc}') from None
    _check_keys(f'{path}: a structure file', values, STRUCTURE_FILE_KEYS)
    for key in ('M', 'K', 'interface_dofs'):
        if key not in values:
            raise StructureFileError(f'{path}: {key} is missing ({STRUCTURE_FILE_KEYS[key]})')
    if ('C' in values) == ('damping_ratios' in values):
        raise StructureFileError(f'{path}: give either C or damping_ratios, not '
                                 f'{"both" if "C" in values else "neither"}')

    def matrix(key: str, n: int | None) -> np.ndarray:
        try:
            a = np.array(values[key], dtype=float)
        except (TypeError, ValueError):
            raise StructureFileError(f'{path}: {key} must be a matrix of numbers, got '
                                     f'{values[key]!r}') from None
        a = np.diag(a) if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[0] != a.shape[1] or (n is not None and a.shape[0] != n) \
                or not np.all(np.isfinite(a)):
            raise StructureFileError(f'{path}: {key} must be a finite square matrix'
                                     f'{f" of {n}x{n}" if n else ""}, got shape {a.shape}')
        return a

    def vector(key: str, n: int) -> np.ndarray:
        try:
            v = np.array(values[key], dtype=float)
        except (TypeError, ValueError):
            v = None
        if v is None or v.shape != (n,) or not np.all(np.isfinite(v)):
            raise StructureFileError(f'{path}: {key} must be a list of {n} numbers, got '
                                     f'{values[key]!r}')
        return v

    M = matrix('M', None)
    n = M.shape[0]
    K = matrix('K', n)
    dof_names = tuple(str(d) for d in values.get('dof_names') or ())
    if dof_names and (len(dof_names) != n or len(set(dof_names)) != n):
        raise StructureFileError(f'{path}: dof_names must be {n} unique names, got '
                                 f'{list(dof_names)}')
    names = dof_names or tuple(f'dof_{i + 1}' for i in range(n))
    interface = values['interface_dofs']
    if not isinstance(interface, list) or not interface:
        raise StructureFileError(f'{path}: interface_dofs must be a list of DOF names or '
                                 f'indices, one per actuator, got {interface!r}')
    dofs = []
    for d in interface:
        if isinstance(d, str) and d in names:
            dofs.append(names.index(d))
        elif isinstance(d, int) and not isinstance(d, bool) and 0 <= d < n:
            dofs.append(d)
        else:
            raise StructureFileError(f'{path}: interface_dofs: {d!r} is neither a DOF name '
                                     f'({", ".join(names)}) nor an index 0..{n - 1}')
    if len(set(dofs)) != len(dofs):
        raise StructureFileError(f'{path}: interface_dofs name a DOF twice: {interface}')
    if np.any(np.linalg.eigvalsh((K + K.T) / 2) < -1e-9 * np.max(np.abs(K))):
        raise StructureFileError(f'{path}: K must be positive semi-definite')
    if 'C' in values:
        C = matrix('C', n)
    else:
        zetas = vector('damping_ratios', n)
        if np.any(zetas < 0):
            raise StructureFileError(f'{path}: damping_ratios must be >= 0, got {zetas}')
        if np.any(np.linalg.eigvalsh((M + M.T) / 2) <= 0):
            raise StructureFileError(f'{path}: M must be positive definite')
        C = modal_damping(M, K, zetas)
    iota = vector('iota', n) if 'iota' in values else np.ones(n)
    ground_mass = matrix('ground_mass', n) if 'ground_mass' in values else M
    stories = _yielding_stories(path, values.get('yielding_stories') or [], names)
    try:
        return Substructure(str(values.get('name') or path.stem), M, C, K, iota, ground_mass,
                            tuple(dofs), str(values.get('interface_motion', 'relative')),
                            dof_names, stories)
    except ValueError as exc:
        raise StructureFileError(f'{path}: {exc}') from None


def _check_keys(where: str, values: object, known: dict[str, str]) -> None:
    """``values`` is a mapping of ``known`` keys, or a StructureFileError says where not."""
    if not isinstance(values, dict):
        raise StructureFileError(f'{where} must be a mapping of the keys {sorted(known)}, got '
                                 f'{values!r}')
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise StructureFileError(f'{where}: unknown key(s) {unknown}; known: {sorted(known)}')


def _yielding_stories(path: Path, entries: object,
                      names: tuple[str, ...]) -> tuple[YieldingStory, ...]:
    """The ``yielding_stories`` of a structure file (:data:`YIELDING_STORY_KEYS`)."""
    if not isinstance(entries, list):
        raise StructureFileError(f'{path}: yielding_stories must be a list of mappings, got '
                                 f'{entries!r}')
    stories = []
    for i, entry in enumerate(entries):
        where = f'{path}: yielding_stories[{i}]'
        _check_keys(where, entry, YIELDING_STORY_KEYS)
        law_name = entry.get('law')
        if law_name not in STORY_LAWS:
            raise StructureFileError(f'{where}: law must be one of {sorted(STORY_LAWS)}, got '
                                     f'{law_name!r}')
        required = ('between', 'stiffness', 'yield_drift', 'post_yield_ratio')
        missing = [key for key in required if key not in entry]
        if missing:
            raise StructureFileError(f'{where}: {", ".join(missing)} missing ('
                                     + '; '.join(f'{k}: {YIELDING_STORY_KEYS[k]}'
                                                 for k in missing) + ')')
        own = ('exponent', 'beta', 'gamma')
        if law_name == 'bilinear' and any(key in entry for key in own):
            raise StructureFileError(f'{where}: {", ".join(k for k in own if k in entry)} '
                                     'belong to bouc_wen, not bilinear')
        between = entry['between']
        if not isinstance(between, list) or len(between) != 2:
            raise StructureFileError(f'{where}: between must be [upper DOF, lower DOF or '
                                     f'ground], got {between!r}')
        ends = []
        for end in between:
            if end == 'ground':
                ends.append(GROUND)
            elif isinstance(end, str) and end in names:
                ends.append(names.index(end))
            elif isinstance(end, int) and not isinstance(end, bool) and 0 <= end < len(names):
                ends.append(end)
            else:
                raise StructureFileError(f'{where}: between: {end!r} is neither a DOF name '
                                         f'({", ".join(names)}), an index 0..{len(names) - 1}'
                                         ' nor ground')
        if ends[0] == GROUND or ends[0] == ends[1]:
            raise StructureFileError(f'{where}: between must name the upper DOF first and two '
                                     f'different ends, got {between!r}')
        numbers = {}
        for key in ('stiffness', 'yield_drift', 'post_yield_ratio') + own:
            if key in entry:
                value = entry[key]
                if isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or not np.isfinite(value):
                    raise StructureFileError(f'{where}: {key} must be a number '
                                             f'({YIELDING_STORY_KEYS[key]}), got {value!r}')
                numbers[key] = float(value)
        try:
            if law_name == 'bilinear':
                law = Bilinear(numbers['stiffness'], numbers['yield_drift'],
                               numbers['post_yield_ratio'])
            else:
                law = BoucWen(numbers['stiffness'], numbers['yield_drift'],
                              numbers['post_yield_ratio'], 1.0, numbers.get('beta', 0.5),
                              numbers.get('gamma', 0.5), numbers.get('exponent', 2.0))
        except ValueError as exc:
            raise StructureFileError(f'{where}: {exc}'.replace('yield_displacement',
                                                                'yield_drift')) from None
        stories.append(YieldingStory(str(entry.get('name') or f'story_{i + 1}'), ends[0],
                                     ends[1], law))
    return tuple(stories)


def load_structure(name_or_path: str) -> Substructure:
    """A built-in structure by name, or a structure file (:func:`structure_from_file`)."""
    if name_or_path in BUILTIN_STRUCTURES:
        return BUILTIN_STRUCTURES[name_or_path]()
    if Path(name_or_path).suffix in ('.yaml', '.yml') or Path(name_or_path).exists():
        return structure_from_file(name_or_path)
    raise ValueError(f'unknown structure {name_or_path!r}: neither a built-in one '
                     f'({", ".join(sorted(BUILTIN_STRUCTURES))}) nor a structure file')
