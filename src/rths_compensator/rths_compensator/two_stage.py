"""Two-stage compensation (Zhou et al.; method.md section 3):

    u = G_e^{-1} * G_m^{-1} * x_d

the model-based feedforward (first stage, :class:`ModelFeedforward`) followed by the inverse
error model as digital second-order sections (second stage, from
:mod:`rths_compensator.error_model`), so that x_m = G G_m^{-1} G_e^{-1} x_d ~ x_d.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from rths_msgs_py.compiled import kernel, kernel_array
from rths_msgs_py.signals import InterfaceMotion

from rths_compensator.base import Compensator
from rths_compensator.feedforward import ModelFeedforward


IDENTITY_SECTION = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


def _sos_step(coefficients: np.ndarray, z: np.ndarray, x: np.ndarray,
              out: np.ndarray) -> None:
    """SosFilter.step's numpy code, signal by signal: ``coefficients`` (sections, 5,
    signals) b0 b1 b2 a1 a2, ``z`` (sections, 2, signals) updated, ``x`` in, ``out`` out."""
    for j in range(x.shape[0]):
        v = x[j]
        for i in range(coefficients.shape[0]):
            y = coefficients[i, 0, j] * v + z[i, 0, j]
            z[i, 0, j] = coefficients[i, 1, j] * v - coefficients[i, 3, j] * y + z[i, 1, j]
            z[i, 1, j] = coefficients[i, 2, j] * v - coefficients[i, 4, j] * y
            v = y
        out[j] = v


_SOS_STEP = kernel(_sos_step)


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
        # per section: (b0, b1, b2, a1, a2), scalars or one per signal
        self._sections = [tuple(sos[..., i, j] for j in (0, 1, 2, 4, 5))
                          for i in range(sos.shape[-2])]
        self._signals = int(np.prod(self.shape, dtype=int))
        # the kernel's (sections, 5, signals), every coefficient per signal
        self._coefficients = np.array([[np.broadcast_to(c, self.shape).ravel() for c in sec]
                                       for sec in self._sections])
        self.reset()
        if _SOS_STEP is not None:  # compiled now, not in a loop's first step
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
        self._z = np.zeros((len(self._sections), 2, *self.shape))
        self._z_signals = self._z.reshape(len(self._sections), 2, -1)   # the kernel's view

    @property
    def kernel_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(coefficients, state) as :func:`_sos_step` takes them, for a kernel that steps
        this filter inside its own (the state is updated in place; reset replaces it)."""
        return self._coefficients, self._z_signals

    def step(self, x: float | np.ndarray) -> float | np.ndarray:
        if _SOS_STEP is not None:
            x = np.asarray(x, dtype=float)
            if x.shape != self.shape:
                x = np.broadcast_to(x, self.shape)
            out = np.empty(self._signals)
            _SOS_STEP(self._coefficients, self._z_signals, kernel_array(x).reshape(-1), out)
            return out.reshape(self.shape) if self.shape else out[0]
        for i, (b0, b1, b2, a1, a2) in enumerate(self._sections):
            z = self._z[i]
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        return x


class TwoStageCompensator(Compensator):
    """Feedforward, then one inverse-error-model filter per actuator."""

    def __init__(self, feedforward: ModelFeedforward, filters: Sequence[SosFilter]) -> None:
        if len(filters) != len(feedforward.models):
            raise ValueError(f'two_stage needs one second stage per actuator: '
                             f'{len(feedforward.models)} models, {len(filters)} filters')
        self.feedforward = feedforward
        self.second_stage = SosFilter.bank(filters)

    def reset(self) -> None:
        self.feedforward.reset()
        self.second_stage.reset()

    def step(self, desired: InterfaceMotion) -> np.ndarray:
        return np.array(self.second_stage.step(self.feedforward.step(desired)))

    def prepare_next(self) -> None:
        self.feedforward.prepare_next()
