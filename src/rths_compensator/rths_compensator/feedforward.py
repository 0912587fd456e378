"""Model-based feedforward compensation (Phillips & Spencer 2012; method.md section 2).

The plant from command u to measured displacement x_m is modelled as the all-pole

    G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a1 s + a0),

whose inverse is a polynomial in s, so

    u = (x_d^(n) + a_{n-1} x_d^(n-1) + ... + a1 x_d' + a0 x_d) / b0.

x_d, v_d and a_d come from the numerical substructure; derivatives of order 3 and above are
backward differences of a_d (the jerk: (a_n - a_{n-1}) / dt).

A lead tau (the two-stage compensator's delay correction) compensates the motion x_d(t + tau)
instead: D(s) e^{s tau} truncated to D's degree, so the polynomial keeps its order and uses
the same derivatives; tau < 0 delays.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb, factorial
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import kernel_array

from rths_compensator.base import Compensator, register_compensator


class PolynomialState(NamedTuple):
    """The weights of x_d, v_d and the accelerations (newest first), the past accelerations
    ((depth, channels), m/s^2), the newest one (shifted in at the next step) and whether
    there is one (``shift[0]``)."""

    w_x: np.ndarray
    w_v: np.ndarray
    w_a: np.ndarray
    acc: np.ndarray
    latest: np.ndarray
    shift: np.ndarray


def _polynomial_weights(state: PolynomialState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                        out: np.ndarray) -> None:
    """Channel by channel: the past accelerations shifted (the newest in front, if there is
    one), then out = w_x x + w_v v + w_a[0] a + sum_{j>=1} w_a[j] acc[j-1]; ``a`` becomes
    the newest."""
    w_x, w_v, w_a, acc, latest = state.w_x, state.w_v, state.w_a, state.acc, state.latest
    depth, channels = acc.shape
    shift = state.shift[0] != 0
    for c in range(channels):
        if shift:
            for j in range(depth - 1, 0, -1):
                acc[j, c] = acc[j - 1, c]
            acc[0, c] = latest[c]
        history = 0.0
        for j in range(1, depth):
            term = w_a[j, c] * acc[j - 1, c]
            history = term if j == 1 else history + term
        out[c] = w_x[c] * x[c] + w_v[c] * v[c] + w_a[0, c] * a[c] + history
    for c in range(channels):
        latest[c] = a[c]
    state.shift[0] = 1


#: a polynomial stepped inside another kernel (the two-stage's, the adaptive basis')
polynomial_step = register_compensator(PolynomialState, _polynomial_weights)


@dataclass(frozen=True)
class AllPoleModel:
    """G_m(s) = b0 / (s^n + a[n-1] s^(n-1) + ... + a[0]); ``a`` lowest order first."""

    b0: float
    a: tuple[float, ...]

    def __post_init__(self) -> None:
        if not np.isfinite(self.b0) or self.b0 == 0:
            raise ValueError(f'b0 must be finite and non-zero, got {self.b0}')
        if len(self.a) < 1 or not np.all(np.isfinite(self.a)):
            raise ValueError(f'a must hold at least one finite coefficient, got {self.a}')
        if np.max(np.roots(self.denominator).real) >= 0:
            raise ValueError(f'the model with a = {list(self.a)} is unstable (a pole with '
                             'non-negative real part); its inverse is not a valid compensator')

    @property
    def order(self) -> int:
        return len(self.a)

    @property
    def denominator(self) -> np.ndarray:
        """Denominator coefficients, highest power first (scipy.signal convention)."""
        return np.concatenate(([1.0], np.asarray(self.a, dtype=float)[::-1]))


def lead_polynomial(a: Sequence[float], lead: float = 0.0) -> np.ndarray:
    """Coefficients, lowest power first, of D(s) e^{s lead} truncated to the degree n of
    D(s) = s^n + a[n-1] s^(n-1) + ... + a[0] (``lead`` in s; 0 gives D itself)."""
    d = np.concatenate([np.asarray(a, dtype=float), [1.0]])
    taylor = np.array([lead ** k / factorial(k) for k in range(len(d))])
    return np.array([np.dot(d[:k + 1], taylor[k::-1]) for k in range(len(d))])


class PolynomialFeedforward(Compensator):
    """u = sum_k c[k] x_d^(k) per channel, ``coefficients`` (order + 1, channels) lowest
    derivative first: the inverse of an all-pole model, and any polynomial in s of the same
    order (the adaptive stage's basis, :mod:`rths_compensator.adaptive_two_stage`)."""

    def __init__(self, coefficients: np.ndarray, dt: float) -> None:
        coefficients = kernel_array(coefficients)
        if coefficients.ndim != 2 or coefficients.shape[0] < 2 or \
                not np.all(np.isfinite(coefficients)):
            raise ValueError(f'feedforward coefficients must be finite, (order + 1 >= 2, '
                             f'channels), got shape {coefficients.shape}')
        self.dt = dt
        self.coefficients = coefficients
        order, channels = coefficients.shape[0] - 1, coefficients.shape[1]
        # Derivatives of order 2 + k are backward differences of a_d,
        # x_d^(2+k) ~ sum_j (-1)^j C(k, j) a_{n-j} / dt^k, so u is linear in x_d, v_d and
        # the last accelerations: u = w_x x_d + w_v v_d + sum_j w_a[j] a_{n-j}.
        self._w_x = coefficients[0]
        self._w_v = coefficients[1]
        self._w_a = np.zeros((max(1, order - 1), channels))
        for k in range(order - 1):
            weights = np.array([(-1) ** j * comb(k, j) for j in range(k + 1)]) / dt ** k
            self._w_a[:k + 1] += np.outer(weights, coefficients[2 + k])
        self.channels = channels
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        # The run starts from rest: past accelerations are zero.
        self.state = PolynomialState(self._w_x, self._w_v, self._w_a, np.zeros_like(self._w_a),
                                     np.zeros(self.channels), np.zeros(1, dtype=np.int64))


def model_coefficients(models: Sequence[AllPoleModel],
                       leads: Sequence[float] | None = None) -> np.ndarray:
    """(order + 1, models) coefficients of G_m^-1 e^{s lead} truncated: lead_polynomial / b0,
    zeros above a model's own order."""
    leads = [0.0] * len(models) if leads is None else [float(v) for v in leads]
    if len(leads) != len(models) or not np.all(np.isfinite(leads)):
        raise ValueError(f'feedforward needs one finite lead per model, got {leads}')
    order = max(m.order for m in models)
    coefficients = np.zeros((order + 1, len(models)))
    for i, (m, lead) in enumerate(zip(models, leads)):
        coefficients[:m.order + 1, i] = lead_polynomial(m.a, lead) / m.b0
    return coefficients


class ModelFeedforward(PolynomialFeedforward):
    """Inverse of one :class:`AllPoleModel` per actuator (or per run of a batch), each
    optionally leading by ``leads`` s (see the module docstring)."""

    def __init__(self, models: Sequence[AllPoleModel], dt: float,
                 leads: Sequence[float] | None = None) -> None:
        if not models:
            raise ValueError('feedforward needs one model per actuator')
        self.models = list(models)
        self.leads = [0.0] * len(self.models) if leads is None else [float(v) for v in leads]
        super().__init__(model_coefficients(self.models, leads), dt)
