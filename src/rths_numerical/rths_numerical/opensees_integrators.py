"""The OpenSees integrators an OpenSees numerical substructure may step with, and how rths
drives each one a step at a time against measured forces.

Each is explicit in displacement: x_{n+1} follows from the committed state of step n, so a
step costs one linear solve, no Newton iterations of unbounded count, and a nonlinear
element's force is evaluated once per step at a known displacement. rths runs the model one
step behind the loop (OpenFresco's experimental elements do the same): the step n-1 -> n
takes the force measured at x_n, and x_{n+1} is computed from the state committed at n with
the integrator's own predictor, the formulas of OpenSees's ``newStep`` (``SRC/analysis/
integrator/<Name>.cpp``). Central difference needs no predictor: its step n -> n+1 is the
equilibrium at t_n, where the force is the one measured at x_n.

A model file names one as OpenSees's ``ops.integrator`` takes it::

    integrator = 'KRAlphaExplicit'              # rths's default rho_inf 0.9
    integrator = ('KRAlphaExplicit', 0.7)       # rho_inf
    integrator = ('NewmarkExplicit', 0.5)       # gamma
    integrator = ('HHTExplicit', 0.9)           # alpha [, gamma]
    integrator = 'CentralDifference'

The implicit ones and those that need the physical part's stiffness are refused with the
reason (:data:`REFUSED`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

#: rths's arguments for a model file that names the integrator alone (OpenSees requires them)
DEFAULT_ARGUMENTS: dict[str, tuple[float, ...]] = {
    'KRAlphaExplicit': (0.9,), 'NewmarkExplicit': (0.5,), 'CentralDifference': ()}
#: OpenSees's arguments of each integrator rths steps: (name, lowest, highest) per argument;
#: the optional ones last, their defaults OpenSees's
ARGUMENTS: dict[str, tuple[tuple[str, float, float], ...]] = {
    'KRAlphaExplicit': (('rho_inf', 0.0, 0.99),),
    'NewmarkExplicit': (('gamma', 0.5, 1.0),),
    'HHTExplicit': (('alpha', 2.0 / 3.0, 1.0), ('gamma', 0.5, 1.0)),
    'CentralDifference': (),
}
OPTIONAL_DEFAULTS = {'HHTExplicit': (0.5,)}   # gamma, as OpenSees's HHTExplicit $alpha
#: why a range stops where it does
RANGE_REASONS = {
    ('rho_inf', 'high'): 'at 1 (no dissipation at high frequency) the acceleration alternates from step '
               'to step under a changing force, which the compensator reads: the two-story '
               'loop diverged',
    ('gamma', 'low'): 'below 1/2 the numerical damping is negative'}
#: a model file's line for each, as the messages suggest it
EXAMPLES = {'KRAlphaExplicit': "('KRAlphaExplicit', 0.9)", 'NewmarkExplicit':
            "('NewmarkExplicit', 0.5)", 'HHTExplicit': "('HHTExplicit', 0.9, 0.65)",
            'CentralDifference': "'CentralDifference'"}
#: why OpenSees's other integrators are not stepped (a model file naming one is refused so)
REFUSED = {
    **{name: 'an implicit integrator iterates (Newton) an unbounded number of times within '
       'a real-time step' for name in ('Newmark', 'HHT', 'GeneralizedAlpha', 'TRBDF2',
                                       'TRBDF3', 'Collocation', 'BackwardEuler',
                                       'WilsonTheta', 'HHTGeneralized')},
    **{name: 'operator splitting corrects the restoring force with the physical part\'s '
       'initial stiffness, which rths does not ask of a specimen' for name in
       ('AlphaOS', 'AlphaOS_TP', 'AlphaOSGeneralized', 'AlphaOSGeneralized_TP',
        'HHTHSIncrReduct', 'HHTHSFixedNumIter', 'NewmarkHSIncrReduct',
        'NewmarkHSFixedNumIter', 'CollocationHSIncrReduct', 'CollocationHSFixedNumIter')},
    **{name: 'its _TP form weighs the elements\' restoring forces of two steps, so the '
       'displacement it commits is not the one predicted and commanded; name it without '
       '_TP' for name in ('KRAlphaExplicit_TP', 'HHTExplicit_TP')},
    'ExplicitDifference': 'its displacement steps with a half-step velocity it keeps to '
                          'itself, so rths cannot predict the displacement it will commit; '
                          'CentralDifference is the same scheme',
}


class IntegratorError(ValueError):
    """A model file's ``integrator`` that rths does not step, said with the reason."""


@dataclass(frozen=True)
class ExplicitIntegrator:
    """One of OpenSees's explicit integrators with its arguments (OpenSees's, after the
    name): what :class:`~rths_numerical.opensees.OpenSeesSubstructure` needs to drive it."""

    name: str
    arguments: tuple[float, ...] = ()

    @property
    def command(self) -> tuple[object, ...]:
        """The arguments of ``ops.integrator``."""
        return (self.name, *self.arguments)

    @property
    def steps_behind(self) -> int:
        """How many steps the model's committed state lags the loop's step: 1 for the
        predictor schemes, 0 for central difference (its step is the equilibrium at t_n)."""
        return 0 if self.name == 'CentralDifference' else 1

    @property
    def force_weight(self) -> float:
        """w of the load in the step n-1 -> n: (1 - w) r_{n-1} + w r_n, where the
        integrator's equilibrium sits (alpha_F = 1 / (1 + rho_inf) for KRAlphaExplicit,
        alpha for HHTExplicit, t_{n} itself for the others)."""
        if self.name == 'KRAlphaExplicit':
            return 1.0 / (1.0 + self.arguments[0])
        if self.name == 'HHTExplicit':
            return self.arguments[0]
        return 1.0

    @property
    def velocity_gamma(self) -> float:
        """gamma of v_{n+1} = v* + gamma dt a_{n+1} (0: the velocity is explicit too)."""
        if self.name == 'NewmarkExplicit':
            return self.arguments[0]
        if self.name == 'HHTExplicit':
            return self.arguments[1]
        return 0.0

    def stability_limit(self) -> float | None:
        """The largest omega dt at which an undamped linear mode stays bounded, or None
        where the scheme is unconditionally stable on the linear part (KRAlphaExplicit).
        Central difference: 2. Newmark and HHT explicit: where the spectral radius of their
        one-mode recurrence (newStep's predictor, the equilibrium at t_n + alpha dt) first
        exceeds 1, bisected to 1e-9; sqrt(2 / gamma) for NewmarkExplicit."""
        if self.name == 'KRAlphaExplicit':
            return None
        if self.name == 'CentralDifference':
            return 2.0
        alpha = self.arguments[0] if self.name == 'HHTExplicit' else 1.0
        gamma = self.velocity_gamma

        def radius(omega_dt: float) -> float:
            w2 = omega_dt ** 2
            columns = []
            for x, v, a in np.eye(3):   # dt = 1, omega = omega_dt
                x1 = x + v + 0.5 * a
                a1 = -w2 * ((1.0 - alpha) * x + alpha * x1)
                columns.append((x1, v + (1.0 - gamma) * a + gamma * a1, a1))
            return max(abs(np.linalg.eigvals(np.array(columns).T)))

        high = next((w for w in np.arange(0.01, 4.0, 0.01) if radius(w) > 1.0 + 1e-12), 4.0)
        low = high - 0.01
        while high - low > 1e-9:
            middle = 0.5 * (low + high)
            low, high = (middle, high) if radius(middle) <= 1.0 + 1e-12 else (low, middle)
        return low

    def predictor(self, dt: float, m: np.ndarray, c: np.ndarray, k: np.ndarray,
                  iota: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The increments from the state committed at n (over the model's equations) to
        the one of step n+1 the loop commands: dx = X [v; a], dv = V [v; a; da_g] and
        da = A [v; a; da_g] (da_g the ground acceleration's increment, the force held;
        all zero for central difference, whose committed state is step n+1's).

        dx and the explicit part of dv are the integrator's newStep: KRAlphaExplicit's
        dx = dt v + (1/2 + gamma) dt^2 alpha_1 a, dv = dt alpha_1 a, with alpha_1 =
        (M + gamma dt C + beta dt^2 K_0)^-1 M; the Newmark family's dx = dt v + dt^2 / 2 a,
        dv = dt a + gamma dt da (dx exact, and KRAlphaExplicit's dv). da is the
        equilibrium's increment at t_{n+1} with the force held and the initial stiffness K_0
        (a prediction: the next force is not measured yet), iota the ground's influence
        vector: (M + gamma_v dt C) da = -M iota da_g - C dv_explicit - K_0 dx, solved on
        the equations with mass (or damping) and zero elsewhere."""
        n = len(m)
        if self.steps_behind == 0:
            return np.zeros((n, 2 * n)), np.zeros((n, 2 * n + 1)), np.zeros((n, 2 * n + 1))
        if self.name == 'KRAlphaExplicit':
            rho = self.arguments[0]
            gamma, beta = 0.5 * (3.0 - rho) / (1.0 + rho), 1.0 / (1.0 + rho) ** 2
            shape = np.linalg.solve(m + gamma * dt * c + beta * dt ** 2 * k, m)
            c_x = (0.5 + gamma) * dt ** 2
        else:
            shape, c_x = np.eye(n), 0.5 * dt ** 2
        g = self.velocity_gamma
        x = np.hstack((dt * np.eye(n), c_x * shape))
        v_explicit = np.hstack((np.zeros((n, n)), dt * shape))
        effective = m + g * dt * c
        held = np.flatnonzero(np.abs(np.diag(effective)) > 0.0)
        inverse = np.zeros_like(m)
        inverse[np.ix_(held, held)] = np.linalg.inv(effective[np.ix_(held, held)])
        a = np.hstack((-inverse @ (c @ v_explicit + k @ x), -(inverse @ m @ iota)[:, None]))
        return x, np.hstack((v_explicit, np.zeros((n, 1)))) + g * dt * a, a

    def check_stable(self, dt: float, m: np.ndarray, k: np.ndarray, where: str) -> None:
        """Refuse a conditionally stable integrator whose step exceeds the limit on the
        model's highest mode (K_0 condensed onto the equations with mass), naming both."""
        limit = self.stability_limit()
        if limit is None:
            return
        massive = np.abs(np.diag(m)) > 0.0
        if not massive.any():
            raise IntegratorError(f'{where}: {self.name} needs mass; the model has none')
        kmm, kms = k[np.ix_(massive, massive)], k[np.ix_(massive, ~massive)]
        kss = k[np.ix_(~massive, ~massive)]
        condensed = kmm - kms @ np.linalg.solve(kss, kms.T) if kss.size else kmm
        omega = float(np.sqrt(max(scipy.linalg.eigvalsh(
            condensed, m[np.ix_(massive, massive)]).max(), 0.0)))
        if omega * dt > limit:
            raise IntegratorError(
                f'{where}: {self.name} is stable only for omega dt <= {limit:.4g}; the model\'s '
                f'highest mode, {omega / (2 * np.pi):.4g} Hz, has omega dt = {omega * dt:.4g} at '
                f'dt = {dt:.4g} s: use KRAlphaExplicit, or a step below {limit / omega:.3g} s')


def integrator_from(value: object, where: str) -> ExplicitIntegrator:
    """The model file's ``integrator`` (a name, or a tuple of the name and OpenSees's
    arguments), checked: one rths steps, its arguments counted and in range."""
    if isinstance(value, str):
        name, arguments = value, None
    elif isinstance(value, (tuple, list)) and value and isinstance(value[0], str):
        name, arguments = value[0], tuple(value[1:])
    else:
        raise IntegratorError(f"{where}: integrator must be a name or (name, arguments...), "
                              f"e.g. ('KRAlphaExplicit', 0.9); got {value!r}")
    if name not in ARGUMENTS:
        why = REFUSED.get(name, 'not an integrator rths knows')
        raise IntegratorError(f'{where}: integrator {name!r} is not one rths steps ({why}); '
                              f'use {", ".join(ARGUMENTS)}')
    spec = ARGUMENTS[name]
    if arguments is None:
        if name not in DEFAULT_ARGUMENTS:
            raise IntegratorError(f"{where}: integrator {name!r} takes "
                                  f"{', '.join(a for a, _, _ in spec)} as OpenSees's does, e.g. "
                                  f"integrator = {EXAMPLES[name]}")
        arguments = DEFAULT_ARGUMENTS[name]
    optional = OPTIONAL_DEFAULTS.get(name, ())
    if not len(spec) - len(optional) <= len(arguments) <= len(spec):
        raise IntegratorError(f'{where}: integrator {name!r} takes '
                              f'{", ".join(a for a, _, _ in spec) or "no arguments"}; got '
                              f'{list(arguments)}: e.g. integrator = {EXAMPLES[name]}')
    missing = len(spec) - len(arguments)
    if missing:
        arguments += optional[len(optional) - missing:]
    checked: list[float] = []
    for (what, low, high), number in zip(spec, arguments):
        if isinstance(number, bool) or not isinstance(number, (int, float)) \
                or not low <= number <= high:
            side = (what, 'low' if isinstance(number, (int, float)) and number < low
                    else 'high')
            why = f' ({RANGE_REASONS[side]})' if side in RANGE_REASONS and \
                isinstance(number, (int, float)) else ''
            raise IntegratorError(f'{where}: integrator {name!r}: {what} must be a number in '
                                  f'[{low:.4g}, {high:.4g}]; got {number!r}{why}')
        checked.append(float(number))
    if name == 'HHTExplicit' and checked[0] < 1.0 and checked[1] <= 1.5 - checked[0]:
        # x_alpha lags x_{n+1} by (1 - alpha) dt v: a negative stiffness-proportional damping
        # that gamma's (gamma - 1/2) dt must outweigh, or every mode grows
        raise IntegratorError(
            f"{where}: integrator 'HHTExplicit' with alpha {checked[0]:g} needs gamma above "
            f'3/2 - alpha = {1.5 - checked[0]:g} (got {checked[1]:g}), or every mode grows '
            f"from step to step; e.g. ('HHTExplicit', {checked[0]:g}, "
            f'{min(1.0, round(1.5 - checked[0] + 0.05, 3)):g})')
    return ExplicitIntegrator(name, tuple(checked))
