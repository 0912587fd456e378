"""Two-stage compensation (Zhou et al.; method.md section 3):

    u = G_e^{-1} * G_m^{-1} * x_d

the model-based feedforward (first stage, :class:`ModelFeedforward`) followed by the inverse
error model as digital second-order sections (second stage, from
:mod:`rths_compensator.error_model`), so that x_m = G G_m^{-1} G_e^{-1} x_d ~ x_d.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from rths_msgs_py.compiled import ENABLED, kernel, kernel_array

from rths_compensator.base import Compensator, register_compensator
from rths_compensator.feedforward import ModelFeedforward, PolynomialState, polynomial_step


IDENTITY_SECTION = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


class SosState(NamedTuple):
    """A cascade's coefficients (sections, 5, signals): b0 b1 b2 a1 a2 per signal, and its
    state (sections, 2, signals)."""

    coefficients: np.ndarray
    z: np.ndarray


def _sos_filter(state: SosState, x: np.ndarray, out: np.ndarray) -> None:
    """One sample of each signal through its cascade (transposed direct form II), signal by
    signal: ``x`` in, ``out`` out."""
    coefficients, z = state.coefficients, state.z
    for j in range(x.shape[0]):
        v = x[j]
        for i in range(coefficients.shape[0]):
            y = coefficients[i, 0, j] * v + z[i, 0, j]
            z[i, 0, j] = coefficients[i, 1, j] * v - coefficients[i, 3, j] * y + z[i, 1, j]
            z[i, 1, j] = coefficients[i, 2, j] * v - coefficients[i, 4, j] * y
            v = y
        out[j] = v


#: a cascade stepped by a kernel (a compensator's, a fit's)
sos_step = kernel(_sos_filter)


class SosFilter:
    """Per-sample cascade of digital second-order sections (transposed direct form II),
    rows [b0 b1 b2 a0 a1 a2] with a0 = 1 (scipy's sos layout). ``shape`` is the shape of
    the samples: one filter applied to several signals at once (() for a scalar). ``sos`` of
    shape (signals, sections, 6) gives each of ``shape = (signals,)`` its own coefficients."""

    def __init__(self, sos: np.ndarray, shape: tuple[int, ...] = ()) -> None:
        sos = np.asarray(sos, dtype=float)
        sos = sos[None] if sos.ndim == 1 else sos
        if sos.ndim not in (2, 3) or sos.shape[-1] != 6 or sos.shape[-2] < 1:
            raise ValueError(f'second-order sections must be rows of 6 coefficients, got shape '
                             f'{sos.shape}')
        if sos.ndim == 3 and tuple(shape) != sos.shape[:1]:
            raise ValueError(f'per-signal sections {sos.shape} need shape ({sos.shape[0]},), '
                             f'got {shape}')
        rows = sos.reshape(-1, 6)
        if not np.allclose(rows[:, 3], 1.0):
            raise ValueError('second-order sections must be normalized (a0 = 1)')
        poles = np.concatenate([np.roots(row[3:]) for row in rows])
        if np.any(np.abs(poles) >= 1.0):
            raise ValueError(f'the second-stage filter is unstable: pole at '
                             f'{poles[np.argmax(np.abs(poles))]:.4g} (|z| >= 1)')
        self.sos = sos
        self.shape = tuple(shape)
        self._signals = int(np.prod(self.shape, dtype=int))
        # (sections, 5, signals): every coefficient per signal
        self._coefficients = kernel_array([[np.broadcast_to(sos[..., i, j], self.shape).ravel()
                                            for j in (0, 1, 2, 4, 5)]
                                           for i in range(sos.shape[-2])])
        self.reset()
        if ENABLED:  # compiled now, not in a loop's first step
            self.step(np.zeros(self.shape))
            self.reset()

    @classmethod
    def bank(cls, filters: Sequence[SosFilter]) -> SosFilter:
        """One filter running each of ``filters`` on its own signal (padded with identity
        sections to the longest cascade)."""
        depth = max(f.sos.shape[-2] for f in filters)
        stacked = np.array([np.vstack([f.sos] + [IDENTITY_SECTION] * (depth - f.sos.shape[-2]))
                            for f in filters])
        return cls(stacked, (len(filters),))

    def reset(self) -> None:
        self.state = SosState(self._coefficients,
                              np.zeros((len(self._coefficients), 2, self._signals)))

    def step(self, x: float | np.ndarray) -> float | np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != self.shape:
            x = np.broadcast_to(x, self.shape)
        out = np.empty(self._signals)
        sos_step(self.state, kernel_array(x).reshape(-1), out)
        return out.reshape(self.shape) if self.shape else out[0]


class TwoStageState(NamedTuple):
    """The first stage's polynomial, the second stage's cascades and the first stage's
    command of the step (a buffer)."""

    first: PolynomialState
    second: SosState
    first_out: np.ndarray


def _two_stage_step(state: TwoStageState, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                    out: np.ndarray) -> None:
    """u = G_e^-1 (G_m^-1 x_d): the first stage, then the second."""
    polynomial_step(state.first, x, v, a, state.first_out)
    sos_step(state.second, state.first_out, out)


register_compensator(TwoStageState, _two_stage_step)


class TwoStageCompensator(Compensator):
    """Feedforward, then one inverse-error-model filter per actuator."""

    def __init__(self, feedforward: ModelFeedforward, filters: Sequence[SosFilter]) -> None:
        if len(filters) != len(feedforward.models):
            raise ValueError(f'two_stage needs one second stage per actuator: '
                             f'{len(feedforward.models)} models, {len(filters)} filters')
        self.feedforward = feedforward
        self.second_stage = SosFilter.bank(filters)
        self.channels = feedforward.channels
        self.reset()
        self.compile_kernels()

    def reset(self) -> None:
        self.feedforward.reset()
        self.second_stage.reset()
        self.state = TwoStageState(self.feedforward.state, self.second_stage.state,
                                   np.empty(self.channels))
