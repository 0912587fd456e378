"""Numerical substructures modelled in OpenSees (openseespy), stepped once per RTHS step.

A model file is the lab's own Python, written as its OpenSees scripts are (``import
openseespy.opensees as ops``: ``ops.model``, nodes, elements, materials, masses, damping,
constraints), which also names the interface of each actuator:

    interface = {'actuator_1': (2, 1)}   # node tag, DOF (OpenSees's, from 1)
    outputs = {'floor_1': (2, 1)}        # optional: the DOFs recorded as the structure's
                                         # (default: the interface DOFs, by actuator)
    ground_direction = 1                 # optional: the DOF the ground acceleration drives
    interface_motion = 'relative'        # optional: 'absolute' for a PS standing on the
                                         # interface (the actuator adds the ground's motion)
    integrator = ('KRAlphaExplicit', 0.9)  # optional: as ops.integrator takes it, one of
                                         # rths_numerical.opensees_integrators's

rths adds the rest, the same for every model: the ground motion (a ``UniformExcitation``
pattern of the record, a ``Path`` series at the loop's dt: relative coordinates, M iota a_g
on every mass), the measured forces as nodal loads -r at the interface DOFs (one
``loadAtNode`` parameter per actuator, updated each step), and the analysis. The model runs
one step behind the loop, so that the force measured at x_n enters the step that computed
x_n (:class:`OpenSeesSubstructure`). The reference of a linear model is exact, from its
matrices (:func:`linear_structure`); that of a nonlinear one (:func:`nonlinear_parts`) is the model
with the specimens coupled in (:func:`coupled_reference`).

openseespy holds one model per process: a substructure builds it fresh in :meth:`start`,
and an object whose model another has since replaced refuses to step. The wheel's loader
does not find the BLAS it ships (``import openseespy.opensees`` fails with "Failed to import
openseespy on Linux"): :func:`openseespy` loads the bundled libraries first.
"""
from __future__ import annotations

import ctypes
import importlib.util
import json
import runpy
import tempfile
from collections import deque
from itertools import chain
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np
from rths_msgs_py.signals import InterfaceMotion

from rths_numerical.integrators import State
from rths_numerical.opensees_integrators import DEFAULT_ARGUMENTS, ExplicitIntegrator, \
    IntegratorError, integrator_from
from rths_numerical.reference import PhysicalPart, PrescribedPart
from rths_numerical.structure import Substructure
from rths_numerical.substructure import GroundInput

DEFAULT_INTEGRATOR = ExplicitIntegrator('KRAlphaExplicit',
                                        DEFAULT_ARGUMENTS['KRAlphaExplicit'])
INTERFACE_MOTIONS = ('relative', 'absolute')
#: the libraries the openseespylinux wheel ships in its lib/, in dependency order
_BUNDLED = ('libquadmath.so.0', 'libgfortran.so.4', 'libblas.so.3', 'liblapack.so.3',
            'libgomp.so.1')
#: tags rths gives its own series, patterns and parameters (a model file's are below them)
_GROUND_TAG, _FORCE_TAG = 900001, 900002


class OpenSeesModelError(ValueError):
    """A model file that cannot be the numerical substructure; the message names it."""


_ops: ModuleType | None = None


def openseespy() -> ModuleType:
    """``openseespy.opensees``, imported with the wheel's own BLAS and LAPACK loaded first."""
    global _ops
    if _ops is not None:
        return _ops
    spec = importlib.util.find_spec('openseespylinux')
    if spec is None or not spec.submodule_search_locations:
        raise OpenSeesModelError('numerical.engine opensees needs openseespy: pip install '
                                 'openseespy (the project pins it in requirements.txt)')
    lib = Path(spec.submodule_search_locations[0]) / 'lib'
    for name in _BUNDLED:
        if (lib / name).is_file():
            ctypes.CDLL(str(lib / name), mode=ctypes.RTLD_GLOBAL)
    import openseespy.opensees as ops
    _ops = ops
    return ops


@dataclass(frozen=True)
class ModelFile:
    """What a model file declares besides its model: per actuator its interface (node, DOF),
    the recorded DOFs by name, the ground's direction, the interface motion and the
    integrator."""

    path: Path
    interface: dict[str, tuple[int, int]]
    outputs: dict[str, tuple[int, int]]
    ground_direction: int = 1
    interface_motion: str = 'relative'
    integrator: ExplicitIntegrator = DEFAULT_INTEGRATOR

    @property
    def name(self) -> str:
        return f'opensees {self.path.stem}'


def _dof(value: object, what: str, path: Path) -> tuple[int, int]:
    if not (isinstance(value, (tuple, list)) and len(value) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise OpenSeesModelError(f'{path}: {what} must be (node tag, DOF), two whole numbers; '
                                 f'got {value!r}')
    return int(value[0]), int(value[1])


def build_model(path: Path | str, actuators: list[str] | tuple[str, ...]) -> ModelFile:
    """Run the model file ``path`` in a wiped OpenSees domain and check what it declares
    against the model it built: every actuator of the run (and no other) has an interface,
    each named node exists and has the DOF, outputs have unique names. The model stays built
    (the caller adds rths's part and steps it, or wipes it)."""
    path = Path(path)
    if not path.is_file():
        raise OpenSeesModelError(f'numerical.model {str(path)!r} is not a file')
    ops = openseespy()
    ops.wipe()
    try:
        names = runpy.run_path(str(path), run_name='__rths_model__')
    except OpenSeesModelError:
        raise
    except Exception as exc:  # the user's script: whatever it raised, said with its file
        raise OpenSeesModelError(f'{path}: building the model failed: '
                                 f'{type(exc).__name__}: {exc}') from exc
    interface = names.get('interface')
    if not isinstance(interface, dict) or not interface:
        raise OpenSeesModelError(f'{path}: the model file must name each actuator\'s interface, '
                                 f"e.g. interface = {{'{actuators[0]}': (node, dof)}}; it "
                                 'names none')
    if list(interface) != list(actuators):
        raise OpenSeesModelError(f'{path}: interface names actuators {list(interface)}, the run '
                                 f'has {list(actuators)} (same names, same order)')
    interface = {k: _dof(v, f'interface[{k!r}]', path) for k, v in interface.items()}
    outputs = names.get('outputs', {k: v for k, v in interface.items()})
    if not isinstance(outputs, dict) or not outputs or \
            not all(isinstance(k, str) and k.isidentifier() for k in outputs):
        raise OpenSeesModelError(f'{path}: outputs must map names (identifiers) to (node, dof); '
                                 f'got {outputs!r}')
    outputs = {k: _dof(v, f'outputs[{k!r}]', path) for k, v in outputs.items()}
    nodes = set(ops.getNodeTags())
    for what, dofs in (('interface', interface), ('outputs', outputs)):
        for key, (node, dof) in dofs.items():
            if node not in nodes:
                raise OpenSeesModelError(f'{path}: {what}[{key!r}] names node {node}, which the '
                                         f'model does not have (its nodes: '
                                         f'{sorted(nodes)[:20]})')
            ndf = ops.getNDF(node)[0]
            if not 1 <= dof <= ndf:
                raise OpenSeesModelError(f'{path}: {what}[{key!r}] names DOF {dof} of node '
                                         f'{node}, which has DOFs 1..{ndf}')
    direction = names.get('ground_direction', 1)
    if not isinstance(direction, int) or isinstance(direction, bool) or direction < 1:
        raise OpenSeesModelError(f'{path}: ground_direction must be a DOF number from 1, got '
                                 f'{direction!r}')
    motion = names.get('interface_motion', 'relative')
    if motion not in INTERFACE_MOTIONS:
        raise OpenSeesModelError(f'{path}: interface_motion must be one of {INTERFACE_MOTIONS}, '
                                 f'got {motion!r}')
    try:
        integrator = integrator_from(names.get('integrator', DEFAULT_INTEGRATOR.command),
                                     str(path))
    except IntegratorError as exc:
        raise OpenSeesModelError(str(exc)) from None
    return ModelFile(path, interface, outputs, direction, motion, integrator)


def check_model(path: Path | str, actuators: list[str] | tuple[str, ...],
                dt: float) -> ModelFile:
    """:func:`build_model`, and its integrator's stability at the loop's step ``dt`` (s) on
    the model's highest mode; the domain is wiped after."""
    model = build_model(path, actuators)
    ops = openseespy()
    try:
        matrices = model_matrices(ops, model.ground_direction)
        model.integrator.check_stable(dt, matrices['M'], matrices['K'], str(model.path))
    except IntegratorError as exc:
        raise OpenSeesModelError(str(exc)) from None
    finally:
        ops.wipe()
    return model


#: the element and material types whose force is linear in the displacement and velocity
#: (OpenSees's class names, as printModel -JSON gives them)
LINEAR_ELEMENTS = ('ElasticBeam2d', 'ElasticBeam3d', 'ElasticTimoshenkoBeam2d',
                   'ElasticTimoshenkoBeam3d', 'Truss', 'TrussSection', 'ZeroLength',
                   'TwoNodeLink')
LINEAR_MATERIALS = ('ElasticMaterial', 'Viscous')
LINEAR_TRANSFORMATIONS = ('LinearCrdTransf2d', 'LinearCrdTransf3d')


def nonlinear_parts(ops: ModuleType) -> list[str]:
    """What of the built model is not linear (element, material and geometric
    transformation types outside the linear ones), from its ``printModel -JSON``."""
    with tempfile.TemporaryDirectory() as tmp:
        dump = Path(tmp) / 'model.json'
        ops.printModel('-JSON', '-file', str(dump))
        model = json.loads(dump.read_text())['StructuralAnalysisModel']
    props, geometry = model.get('properties', {}), model.get('geometry', {})
    out = []
    for e in geometry.get('elements', []):
        if e.get('type') not in LINEAR_ELEMENTS:
            out.append(f'element {e.get("name")} ({e.get("type")})')
    for m in props.get('uniaxialMaterials', []):
        if m.get('type') not in LINEAR_MATERIALS:
            out.append(f'uniaxialMaterial {m.get("name")} ({m.get("type")})')
    for kind in ('ndMaterials', 'sections'):
        out += [f'{kind[:-1]} {m.get("name")} ({m.get("type")})' for m in props.get(kind, [])]
    for t in props.get('crdTransformations', []):
        if t.get('type') not in LINEAR_TRANSFORMATIONS:
            out.append(f'geomTransf {t.get("name")} ({t.get("type")})')
    return out


@dataclass(frozen=True)
class OpenSeesStructure:
    """What the loop and the recorder know of an OpenSees substructure: its name, the
    recorded DOFs' names and how the actuators' motion is given."""

    name: str
    dof_names: tuple[str, ...]
    interface_motion: str
    model: ModelFile = field(repr=False)


_owner: OpenSeesSubstructure | None = None


def _equations(ops: ModuleType) -> list[tuple[int, int, int]]:
    """(node, DOF, equation) of every free DOF of the analysis set up."""
    return [(node, d + 1, eq) for node in ops.getNodeTags()
            for d, eq in enumerate(ops.nodeDOFs(node)) if eq >= 0]


def _analysis(ops: ModuleType, *integrator: object) -> None:
    """The analysis rths sets up, for GimmeMCK's matrices and for the steps alike, so that
    both number the equations the same way (``Plain``)."""
    ops.constraints('Transformation')
    ops.numberer('Plain')
    ops.system('FullGeneral')
    ops.algorithm('Linear')
    ops.integrator(*integrator)
    ops.analysis('Transient')


def model_matrices(ops: ModuleType, ground_direction: int) -> dict[str, object]:
    """M, C and K (its initial tangent) of the model built, over its equations (OpenSees's
    GimmeMCK, with the constraints and numbering of the substructure's analysis, which it
    leaves set up: wipeAnalysis before another), ``equations``: (node, DOF, equation) of
    every free DOF, and ``iota``: the ground's influence vector (1 on the equations of DOF
    ``ground_direction``)."""
    _analysis(ops, 'GimmeMCK', 1.0, 0.0, 0.0)
    out = {}
    for key, factors in (('M', (1.0, 0.0, 0.0)), ('C', (0.0, 1.0, 0.0)),
                         ('K', (0.0, 0.0, 1.0))):
        ops.integrator('GimmeMCK', *factors)
        ops.analyze(1, 0.0)
        flat = np.array(ops.printA('-ret'))
        n = int(round(np.sqrt(flat.size)))
        out[key] = flat.reshape(n, n)
    out['equations'] = _equations(ops)   # numbered once an analysis has run
    out['iota'] = np.zeros(out['M'].shape[0])
    for _, dof, eq in out['equations']:
        if dof == ground_direction:
            out['iota'][eq] = 1.0
    return out


class OpenSeesSubstructure:
    """The numerical substructure of an OpenSees model file (module docstring): the same
    interface as :class:`~rths_numerical.substructure.NumericalSubstructure` (``start``,
    ``advance``, ``prepare_next``, ``displacement``, ``velocity``, ``state``), one run.
    ``ground`` (a :class:`~rths_numerical.substructure.GroundInput`) has one sample per step
    0..n_steps.

    The model runs one step behind the loop, so that the force measured at x_n enters the
    equilibrium of the step that computed x_n, as in the built-in CR (and in OpenFresco's
    experimental elements): :meth:`advance` with r_n takes OpenSees's step n-1 -> n (its
    own prediction of x_n, the one commanded, then the equilibrium at t_{n-1} + alpha_F dt
    with the force there, (1 - alpha_F) r_{n-1} + alpha_F r_n) and returns x_{n+1} as
    OpenSees will predict it from the committed state n, by the integrator's predictor
    (:meth:`~rths_numerical.opensees_integrators.ExplicitIntegrator.predictor`, its rows
    for the interface and the recorded DOFs, computed once). The acceleration sent with
    x_{n+1}, whose own force is not measured yet, is the equilibrium's with r_n held, as the
    built-in's. Central difference steps n -> n+1 with r_n itself (its equilibrium is at
    t_n): the state it commits is the one sent."""

    def __init__(self, model_path: Path | str, actuators: list[str] | tuple[str, ...],
                 dt: float, ground, force_delay_steps: int = 0,
                 added_mass: tuple[float, ...] = ()) -> None:
        if force_delay_steps < 0:
            raise ValueError(f'force_delay_steps must be >= 0, got {force_delay_steps}')
        #: kg added at each interface DOF (a reference's physical parts' own, which the
        #: ground then accelerates as the model's)
        self.added_mass = tuple(float(m) for m in added_mass)
        self.model = build_model(model_path, list(actuators))
        openseespy().wipe()
        self.dt = float(dt)
        self.ground = ground
        self.n_steps = len(ground.acceleration) - 1
        self.force_delay_steps = int(force_delay_steps)
        self.structure = OpenSeesStructure(self.model.name, tuple(self.model.outputs),
                                           self.model.interface_motion, self.model)
        self._absolute = self.model.interface_motion == 'absolute'
        n = len(self.model.outputs)
        self._displacement = np.zeros((self.n_steps + 1, n))
        self._velocity = np.zeros((self.n_steps + 1, n))
        self._step: int | None = None
        self._ring: deque[np.ndarray] = deque()

    @property
    def name(self) -> str:
        return self.structure.name

    @property
    def step(self) -> int:
        return self._step or 0

    @property
    def finished(self) -> bool:
        return self.step >= self.n_steps

    @property
    def displacement(self) -> np.ndarray:
        """Displacement of the outputs relative to the ground at every step, (steps, outputs), m."""
        return self._displacement

    @property
    def velocity(self) -> np.ndarray:
        return self._velocity

    @property
    def state(self) -> State | None:
        """The outputs' displacement, velocity and acceleration at the current step (as
        sent: predicted, the acceleration with the last force held)."""
        if self._step is None:
            return None
        m = len(self.model.interface)
        x, v, a = self._here
        return State(x[m:].copy(), v[m:].copy(), a[m:].copy())

    def _ops(self) -> ModuleType:
        if _owner is not self:
            raise RuntimeError(f'{self.name}: another OpenSees model was built in this process '
                               'since this one started; openseespy holds one model per '
                               'process (run OpenSees cases in their own processes)')
        return openseespy()

    def start(self) -> InterfaceMotion:
        """The model built fresh, at rest at step 0; returns the motion of step 0."""
        global _owner
        ops = openseespy()
        build_model(self.model.path, list(self.model.interface))
        _owner = self
        for (node, dof), extra in zip(self.model.interface.values(), self.added_mass):
            ndf = ops.getNDF(node)[0]
            masses = [ops.nodeMass(node, d + 1) for d in range(ndf)]
            masses[dof - 1] += extra
            ops.mass(node, *masses)
        matrices = model_matrices(ops, self.model.ground_direction)
        ops.wipeAnalysis()
        ag = np.asarray(self.ground.acceleration, float)
        ops.timeSeries('Path', _GROUND_TAG, '-dt', self.dt, '-values', *ag.tolist())
        ops.pattern('UniformExcitation', _GROUND_TAG, self.model.ground_direction, '-accel',
                    _GROUND_TAG)
        ops.timeSeries('Constant', _FORCE_TAG)
        ops.pattern('Plain', _FORCE_TAG, _FORCE_TAG)
        self._parameters = []
        for i, (node, dof) in enumerate(self.model.interface.values()):
            ops.load(node, *([0.0] * ops.getNDF(node)[0]))
            tag = _FORCE_TAG + 1 + i
            ops.parameter(tag, 'loadPattern', _FORCE_TAG, 'loadAtNode', node, dof)
            self._parameters.append(tag)
        integrator = self.model.integrator
        try:
            integrator.check_stable(self.dt, matrices['M'], matrices['K'], str(self.model.path))
        except IntegratorError as exc:
            ops.wipe()
            raise OpenSeesModelError(str(exc)) from None
        _analysis(ops, *integrator.command)
        self._force_weight = integrator.force_weight
        self._last_force = np.zeros(len(self._parameters))
        # the integrator's predictor as one matrix from the committed v and a of every node
        # DOF (and the ground's increment) to the rows' [dx, dv, da] (interface DOFs, outputs)
        moves = integrator.predictor(self.dt, matrices['M'], matrices['C'], matrices['K'],
                                     matrices['iota'])
        self._nodes = sorted({node for node, _, _ in matrices['equations']})
        gather, size = self._gather_index(matrices['equations'])   # equation -> nodes' order
        self._gather_size, n = size, len(matrices['M'])
        rows = [{(node, dof): eq for node, dof, eq in matrices['equations']}[key] for key in
                list(self.model.interface.values()) + list(self.model.outputs.values())]
        r = len(rows)
        self._step_matrix = np.zeros((3 * r, 2 * size + 1))   # a fixed DOF's column zero
        for i, move in enumerate(moves):
            block = self._step_matrix[i * r:(i + 1) * r]
            block[:, gather] = move[rows, :n]
            block[:, size + gather] = move[rows, n:2 * n]
            if move.shape[1] > 2 * n:
                block[:, -1] = move[rows, -1]
        self._state = np.zeros(2 * size + 1)
        self._row_index = gather[rows]
        self._rows = list(self.model.interface.values()) + list(self.model.outputs.values())
        self._step = 0
        self._ring = deque(np.zeros(len(self._parameters))
                           for _ in range(self.force_delay_steps))
        zero = np.zeros(len(self._rows))
        self._here = (zero, zero, zero)
        self._predict(0)
        return self._interface_motion(0)

    def _gather_index(self, equations: list[tuple[int, int, int]]) -> tuple[np.ndarray, int]:
        """Where each equation's value sits in the nodes' DOF values laid end to end, and
        how many values those are."""
        ops = openseespy()
        offset, start = 0, {}
        for node in self._nodes:
            start[node] = offset
            offset += ops.getNDF(node)[0]
        index = np.empty(len(equations), int)
        for node, dof, eq in equations:
            index[eq] = start[node] + dof - 1
        return index, offset

    def _predict(self, step: int) -> None:
        """The motion of step + 1 from the committed state of ``step``, into ``_next`` (the
        rows) and the recorded arrays: displacement and velocity as the integrator will
        predict them, the acceleration from the equilibrium's increment with the force held
        and the initial stiffness (central difference: the committed state itself)."""
        ops = openseespy()
        size = self._gather_size
        v = np.fromiter(chain.from_iterable(map(ops.nodeVel, self._nodes)), float, size)
        a = np.fromiter(chain.from_iterable(map(ops.nodeAccel, self._nodes)), float, size)
        ag = self.ground.acceleration
        state = self._state
        state[:size], state[size:2 * size] = v, a
        state[-1] = (ag[step + 1] - ag[step]) if step + 1 < len(ag) else 0.0
        r = len(self._rows)
        x_r = np.fromiter((ops.nodeDisp(node, dof) for node, dof in self._rows), float, r)
        here = np.concatenate((x_r, v[self._row_index], a[self._row_index]))
        change = self._step_matrix @ state
        self._next = (here[:r] + change[:r], here[r:2 * r] + change[r:2 * r],
                      here[2 * r:] + change[2 * r:])
        if step + 1 <= self.n_steps:
            m = len(self.model.interface)
            self._displacement[step + 1] = self._next[0][m:]
            self._velocity[step + 1] = self._next[1][m:]

    def _interface_motion(self, step: int) -> InterfaceMotion:
        m = len(self.model.interface)
        x, v, a = (q[:m].copy() for q in self._here)
        if self._absolute:
            x += self.ground.displacement[step]
            v += self.ground.velocity[step]
            a += self.ground.acceleration[step]
        return InterfaceMotion(step, x, v, a)

    def prepare_next(self) -> None:
        """Nothing: an OpenSees step needs its force from the start."""

    def advance(self, force: np.ndarray) -> InterfaceMotion:
        """Take the measured force of the current step (N, per actuator); return the
        interface motion of the next step."""
        if self._step is None:
            raise RuntimeError('the numerical substructure has not started: start() first')
        if self.finished:
            raise RuntimeError(f'the numerical substructure has finished its {self.n_steps} '
                               'steps')
        ops = self._ops()
        now = np.asarray(force, float).reshape(len(self._parameters))
        if self.force_delay_steps:
            self._ring.append(now.copy())
            now = self._ring.popleft()
        if self._step >= self.model.integrator.steps_behind:
            # OpenSees's step n-1 -> n with the force measured at x_n (central difference:
            # n -> n+1, its equilibrium at t_n). The equilibrium is at t_{n-1} + alpha_F dt,
            # where the load is held: the force there, linear between the measurements
            # (held at r_n: first order in dt)
            at = self._force_weight * now + (1.0 - self._force_weight) * self._last_force
            for tag, value in zip(self._parameters, at):
                ops.updateParameter(tag, -float(value))   # the PS's restoring force on the NS
            code = ops.analyze(1, self.dt)
            if code != 0:
                raise RuntimeError(f'{self.name}: OpenSees could not take step {self._step} '
                                   f'(analyze returned {code})')
            self._predict(self._step)
        self._last_force = now
        self._here = self._next
        self._step += 1
        return self._interface_motion(self._step)


#: fine steps per loop step of :func:`coupled_reference`'s coarser analysis (the finer one
#: takes twice as many)
REFERENCE_SUBSTEPS = 2


@dataclass(frozen=True)
class CoupledReference:
    """The reference response of an OpenSees model with its physical parts, relative to the
    ground at every loop step: displacement (m) of each DOF named in ``dof_names`` (the
    model's outputs, then the parts' own DOFs), each actuator's interface displacement (m)
    and the force its part exerts there (N, what the load cell reads)."""

    dof_names: tuple[str, ...]
    displacement: np.ndarray
    interface: np.ndarray
    force: np.ndarray


def coupled_reference(model: ModelFile, parts: list[PhysicalPart], ground_acceleration,
                      dt: float, substeps: int = REFERENCE_SUBSTEPS) -> CoupledReference:
    """The whole structure, model and parts, as OpenSees analyses at a fine step (the
    ground acceleration, m/s^2 at each loop step, linear in between): each part
    (:class:`~rths_numerical.reference.PrescribedPart`, one per actuator in the model's
    order) carries its own DOFs and law by RK4 under the interface motion, its interface
    mass is added to the model's, and its force enters the model at the interface as the
    hybrid test's measured force does (:class:`OpenSeesSubstructure`: a perfect actuator
    and load cell at the fine step). So a nonlinear model (Steel01, fibers) has a
    reference, scored as the built-in's (J4-J9).

    An explicit step treats the interface force to first order in the step (its velocity
    update sees the force's rate only through the next acceleration): at ``dt / substeps``
    and at half that step the errors are e and e / 2 to a few per cent, so the two
    analyses' Richardson extrapolation 2 R(h / 2) - R(h) is second order. On a 1000 kg
    bilinear story (Steel01) with the 1.19e6 N/m yielding brace under it, yielding, against
    the built-in reference of the same: 1.7, 0.82 and 0.41 % of the peak at 2, 4 and 8
    steps per loop step, 0.043 % extrapolated from 2 and 4; with an MR damper 0.0065 %."""
    coarse = _coupled_analysis(model, parts, ground_acceleration, dt, substeps)
    fine = _coupled_analysis(model, parts, ground_acceleration, dt, 2 * substeps)
    for analysis, n in ((coarse, substeps), (fine, 2 * substeps)):
        if not np.all(np.isfinite(analysis.displacement)):
            raise ValueError(f'{model.path}: the reference analysis at dt/{n} diverged (its '
                             'displacement is not finite): the model or a specimen is '
                             'unstable at this step')
    return CoupledReference(fine.dof_names, *(2.0 * getattr(fine, key) - getattr(coarse, key)
                                              for key in ('displacement', 'interface',
                                                          'force')))


def _coupled_analysis(model: ModelFile, parts: list[PhysicalPart], ground_acceleration,
                      dt: float, substeps: int) -> CoupledReference:
    """One analysis of :func:`coupled_reference` at ``dt / substeps``."""
    if len(parts) != len(model.interface):
        raise ValueError(f'{model.path}: {len(model.interface)} interfaces, {len(parts)} '
                         'physical parts')
    ag = np.asarray(ground_acceleration, float)
    h = dt / substeps
    n_fine = (len(ag) - 1) * substeps
    fine = GroundInput.from_acceleration(
        np.interp(np.arange(n_fine + 1) * h, np.arange(len(ag)) * dt, ag), h)
    prescribed = [PrescribedPart(part) for part in parts]
    ns = OpenSeesSubstructure(model.path, list(model.interface), h, fine,
                              added_mass=tuple(p.interface_mass for p in prescribed))
    absolute = model.interface_motion == 'absolute'
    own = sum(p.displacement.size for p in prescribed)
    samples = len(ag)
    inner = np.zeros((samples, own))
    interface = np.zeros((samples, len(parts)))
    force = np.zeros((samples, len(parts)))

    def relative(motion: InterfaceMotion, k: int) -> tuple[np.ndarray, np.ndarray]:
        x, v = np.asarray(motion.position, float), np.asarray(motion.velocity, float)
        if absolute:
            x, v = x - fine.displacement[k], v - fine.velocity[k]
        return x, v

    x, v = relative(ns.start(), 0)
    for k in range(n_fine + 1):
        r = np.array([p.force(x[i], v[i], k * h) for i, p in enumerate(prescribed)])
        if k % substeps == 0:
            sample = k // substeps
            interface[sample], force[sample] = x, r
            if own:
                inner[sample] = np.concatenate([p.displacement for p in prescribed])
        if k == n_fine:
            break
        x_next, v_next = relative(ns.advance(r), k + 1)
        for i, p in enumerate(prescribed):
            p.advance(k * h, h, (x[i], v[i], fine.acceleration[k]),
                      (x_next[i], v_next[i], fine.acceleration[k + 1]))
        x, v = x_next, v_next
    names = tuple(model.outputs) + tuple(n for part in parts for n in part.dof_names)
    displacement = np.concatenate([ns.displacement[::substeps], inner], axis=1)
    return CoupledReference(names, displacement, interface, force)


def linear_matrices(model: ModelFile) -> dict[str, object]:
    """M, C, K of the linear model ``model`` over its equations (OpenSees's GimmeMCK), the
    ground's influence vector (1 on the equations of DOF ``ground_direction``), the equation
    of each output and interface DOF. Refuses a model with nonlinear parts, naming them
    (its reference is :func:`coupled_reference`)."""
    ops = openseespy()
    build_model(model.path, list(model.interface))
    try:
        nonlinear = nonlinear_parts(ops)
        if nonlinear:
            raise OpenSeesModelError(
                f'{model.path}: {", ".join(nonlinear[:5])} '
                f'{"is" if len(nonlinear) == 1 else "are"} not linear: the model has no '
                'matrices of its own')
        matrices = model_matrices(ops, model.ground_direction)

        def equation(node: int, dof: int, what: str) -> int:
            eq = ops.nodeDOFs(node)[dof - 1]
            if eq < 0:
                raise OpenSeesModelError(f'{model.path}: {what} node {node} DOF {dof} is fixed '
                                         'or constrained: it has no equation of its own')
            return int(eq)

        outputs = {k: equation(*v, f'outputs[{k!r}]') for k, v in model.outputs.items()}
        interface = [equation(*v, f'interface[{k!r}]') for k, v in model.interface.items()]
    finally:
        ops.wipe()
    return {**matrices, 'outputs': outputs, 'interface': interface}


def linear_structure(model: ModelFile) -> Substructure:
    """The linear model ``model`` as a built-in :class:`Substructure` (its equations as
    DOFs, the outputs by their names, the others ``eq<i>``): the reference structure's
    numerical part, and the built-in integrators' twin of the OpenSees run."""
    m = linear_matrices(model)
    names = [f'eq{i}' for i in range(len(m['iota']))]
    for name, eq in m['outputs'].items():
        names[eq] = name
    return Substructure(model.name, m['M'], m['C'], m['K'], m['iota'], m['M'],
                        tuple(m['interface']), model.interface_motion, tuple(names))
