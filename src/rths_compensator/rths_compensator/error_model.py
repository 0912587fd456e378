"""The error model of the two-stage compensator (Zhou et al.; method.md section 3).

With the first stage alone the loop from x_d to x_m is G_e = G / G_m, not 1. From a BLWN
test run with the first stage:

1. H_e = X_m / X_d (H1 estimate);
2. envelope points: second-order extrema, the extrema of the extrema, the lower envelope of
   |H_e| and the upper envelope of its phase (the paper's choice; the project's default
   target is H_e itself, whose noise the fit averages: the envelopes of a noisy estimate are
   biased by it);
3. a smooth curve through them (monotone cubic, PCHIP) is the target response of G_e;
4. G_e is fitted as a product of biproper second-order sections with unit static gain,

       G_e(s) = prod_i (w_pi^2 / w_zi^2) (s^2 + 2 z_zi w_zi s + w_zi^2) / (s^2 + 2 z_pi w_pi s + w_pi^2)

   with every w > 0 and every z >= ``min_damping`` by construction, so G_e is stable and
   minimum phase and its inverse is proper and stable too (an unconstrained rational fit
   lands roots in the right half plane; weakly damped factors become sharp notches);
5. G_e^{-1} is discretized at the loop rate (Tustin) as second-order sections; its gain,
   over all frequencies, must stay below ``max_inverse_gain``, or the fit is refused (a
   large out-of-band gain turns sensor noise and the jerk's backward difference into
   actuator chatter in closed loop).

Beyond the paper, G_e may also hold a delay: G_e = k e^{-s tau} prod(sections). What a
third-order G_m misses of the benchmark plant (its 67 Hz mode, a transport delay) looks in
the band like a pure delay with a flat magnitude, which a minimum-phase model can only
imitate with a falling magnitude (Bode's gain-phase relation): it trades amplitude error
for phase. The delay is not inverted by a filter but by the first stage, which compensates
x_d(t + tau) from the derivatives it already uses (:func:`feedforward.lead_polynomial`); the
fit models that realized lead, R(s) = trunc(D(s) e^{s tau}) / D(s), exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.interpolate
import scipy.optimize
import scipy.signal

from rths_compensator.feedforward import lead_polynomial
from rths_compensator.frequency_response import FrequencyResponse
from rths_compensator.model_fit import FitError

ENVELOPES = ('lower', 'upper')
#: relative cost and step change at which each start of the G_e fit stops before the best
#: one is refined to 1e-6
SCREEN_TOLERANCE = 1e-4
#: Envelope choices for the target: ``none`` uses the measured curve itself (clean data).
TARGET_ENVELOPES = ENVELOPES + ('none',)


def local_extrema(y: np.ndarray, envelope: str) -> np.ndarray:
    """Indices of the local minima (``lower``) or maxima (``upper``) of ``y``, ends included."""
    if envelope not in ENVELOPES:
        raise ValueError(f'envelope must be one of {ENVELOPES}, got {envelope!r}')
    y = np.asarray(y, float)
    if len(y) < 3:
        return np.arange(len(y))
    sign = 1.0 if envelope == 'lower' else -1.0
    z = sign * y
    inner = np.flatnonzero((z[1:-1] <= z[:-2]) & (z[1:-1] <= z[2:])) + 1
    return np.unique(np.concatenate(([0], inner, [len(y) - 1])))


def envelope_points(y: np.ndarray, envelope: str) -> np.ndarray:
    """Second-order extrema: the extrema of the first-order extrema (indices into ``y``)."""
    first = local_extrema(y, envelope)
    return first[local_extrema(y[first], envelope)]


@dataclass(frozen=True)
class EnvelopeTarget:
    """Envelope points and the smooth target response of G_e through them."""

    frequency: np.ndarray
    magnitude_points: tuple[np.ndarray, np.ndarray]  # (f, |H_e|) envelope points
    phase_points: tuple[np.ndarray, np.ndarray]      # (f, phase rad) envelope points
    response: np.ndarray                             # target G_e(j 2 pi f)


def envelope_target(frf: FrequencyResponse, magnitude_envelope: str = 'lower',
                    phase_envelope: str = 'upper') -> EnvelopeTarget:
    """Steps 2 and 3: envelope points of |H_e| and of the unwrapped phase, and PCHIP curves
    through them evaluated on the FRF's frequencies. The envelopes assume a noisy estimate
    scattered about a smooth curve; on a clean, smooth estimate the second-order extrema
    of a curve with one extremum are just its end points, and ``none`` (the curve itself) is
    the right choice."""
    for label, choice in (('magnitude_envelope', magnitude_envelope),
                          ('phase_envelope', phase_envelope)):
        if choice not in TARGET_ENVELOPES:
            raise ValueError(f'{label} must be one of {TARGET_ENVELOPES}, got {choice!r}')
    f, mag = frf.frequency, np.abs(frf.response)
    phase = np.unwrap(np.angle(frf.response))
    every = np.arange(len(f))
    im = every if magnitude_envelope == 'none' else envelope_points(mag, magnitude_envelope)
    ip = every if phase_envelope == 'none' else envelope_points(phase, phase_envelope)
    m_curve = scipy.interpolate.PchipInterpolator(f[im], mag[im])(f)
    p_curve = scipy.interpolate.PchipInterpolator(f[ip], phase[ip])(f)
    return EnvelopeTarget(f, (f[im], mag[im]), (f[ip], phase[ip]), m_curve * np.exp(1j * p_curve))


@dataclass(frozen=True)
class SecondOrderSection:
    """(w_p^2/w_z^2)(s^2 + 2 z_z w_z s + w_z^2)/(s^2 + 2 z_p w_p s + w_p^2), rad/s."""

    w_zero: float
    z_zero: float
    w_pole: float
    z_pole: float

    def __post_init__(self) -> None:
        # Positive frequencies and damping put zeros and poles in the open left half plane.
        if not (self.w_zero > 0 and self.z_zero > 0):
            raise FitError(f'error-model section with zero pair (w = {self.w_zero:g} rad/s, '
                           f'z = {self.z_zero:g}) is not minimum phase: its inverse is unstable')
        if not (self.w_pole > 0 and self.z_pole > 0):
            raise FitError(f'error-model section with pole pair (w = {self.w_pole:g} rad/s, '
                           f'z = {self.z_pole:g}) is unstable')

    def response(self, s: np.ndarray) -> np.ndarray:
        num = s ** 2 + 2 * self.z_zero * self.w_zero * s + self.w_zero ** 2
        den = s ** 2 + 2 * self.z_pole * self.w_pole * s + self.w_pole ** 2
        return (self.w_pole / self.w_zero) ** 2 * num / den


@dataclass(frozen=True)
class GainStep:
    """(1 + s / w_zero) / (1 + s / w_pole), rad/s: unit gain below the corners, w_pole /
    w_zero above them, and at most (ratio - 1) / 2 rad of phase between (a lag-lead)."""

    w_zero: float
    w_pole: float

    def __post_init__(self) -> None:
        if not (self.w_zero > 0 and self.w_pole > 0):
            raise FitError(f'error-model gain step with corners w_zero = {self.w_zero:g}, '
                           f'w_pole = {self.w_pole:g} rad/s is not stable and minimum phase')

    @property
    def ratio(self) -> float:
        """The gain above the corners over the gain below them."""
        return self.w_pole / self.w_zero

    def response(self, s: np.ndarray) -> np.ndarray:
        return (1 + s / self.w_zero) / (1 + s / self.w_pole)


def lead_response(first_stage: tuple[float, ...], lead: float, s: np.ndarray) -> np.ndarray:
    """R(s) = trunc(D(s) e^{s lead}) / D(s): the lead the first stage with denominator
    coefficients ``first_stage`` (a0 first) realizes (1 without a first stage or lead)."""
    if not lead or not first_stage:
        return np.ones_like(s)
    d = np.concatenate([np.asarray(first_stage, float), [1.0]])
    return np.polyval(lead_polynomial(first_stage, lead)[::-1], s) / np.polyval(d[::-1], s)


@dataclass(frozen=True)
class ErrorModel:
    """G_e = k e^{-s lead} prod(sections), the delay as the first stage (its denominator
    coefficients ``first_stage``, a0 first) realizes its inverse; the sections' inverse as
    digital second-order sections at ``dt``."""

    sections: tuple[SecondOrderSection, ...]
    dt: float
    static_gain: float = 1.0
    lead: float = 0.0
    first_stage: tuple[float, ...] = ()
    #: a lag-lead between the gain of the structure's band and the gain above it
    gain_step: GainStep | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.static_gain) and self.static_gain > 0):
            raise FitError(f'error-model static gain must be positive and finite, got '
                           f'{self.static_gain}')
        if self.lead and not self.first_stage:
            raise FitError('an error model with a lead needs the first stage that realizes it')

    def response(self, frequency: np.ndarray) -> np.ndarray:
        """G_e(j 2 pi f) at ``frequency`` (Hz)."""
        return self.at(2j * np.pi * np.asarray(frequency, float))

    def at(self, s: np.ndarray) -> np.ndarray:
        """G_e(s) at the complex frequencies ``s`` (rad/s)."""
        out = np.full_like(s, self.static_gain) / lead_response(self.first_stage, self.lead, s)
        for sec in self.sections:
            out = out * sec.response(s)
        if self.gain_step is not None:
            out = out * self.gain_step.response(s)
        return out

    def inverse_sos(self) -> np.ndarray:
        """G_e^{-1} by Tustin at dt, one digital section per analog section (scipy layout);
        1 / static_gain is folded into the first section's numerator."""
        rows = []
        for sec in self.sections:
            gain = (sec.w_zero / sec.w_pole) ** 2
            num = gain * np.array([1.0, 2 * sec.z_pole * sec.w_pole, sec.w_pole ** 2])
            den = np.array([1.0, 2 * sec.z_zero * sec.w_zero, sec.w_zero ** 2])
            bz, az = scipy.signal.bilinear(num, den, fs=1.0 / self.dt)
            rows.append(np.concatenate([bz / az[0], az / az[0]]))
        if self.gain_step is not None:
            step = self.gain_step
            bz, az = scipy.signal.bilinear([1.0 / step.w_pole, 1.0], [1.0 / step.w_zero, 1.0],
                                           fs=1.0 / self.dt)
            rows.append(np.concatenate([bz / az[0], [0.0], az / az[0], [0.0]]))
        if not rows:
            rows.append(np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]))
        rows[0][:3] /= self.static_gain
        return np.array(rows)

    def inverse_peak_gain(self) -> tuple[float, float]:
        """(max |G_e^{-1}| of the digital inverse, its lead included, up to Nyquist, frequency
        in Hz)."""
        f = np.linspace(0, 0.5 / self.dt, 4096)
        _, h = scipy.signal.sosfreqz(self.inverse_sos(), worN=f, fs=1.0 / self.dt)
        h = h * lead_response(self.first_stage, self.lead, 2j * np.pi * f)
        i = int(np.argmax(np.abs(h)))
        return float(np.abs(h[i])), float(f[i])


#: Per-frequency weights of the G_e fit: ``log`` (coherence / f, equal weight per
#: log-frequency: the structure's band counts as much as the decade above it) or ``linear``
#: (coherence alone, equal weight per hertz: the paper's fit, dominated by 10-40 Hz).
WEIGHTINGS = ('log', 'linear')


def fit_weights(frf: FrequencyResponse, weighting: str = 'log') -> np.ndarray:
    """Weights of the G_e fit at the FRF's frequencies (see :data:`WEIGHTINGS`)."""
    if weighting not in WEIGHTINGS:
        raise ValueError(f'weighting must be one of {WEIGHTINGS}, got {weighting!r}')
    coherence = np.clip(frf.coherence, 0.0, 1.0)
    if weighting == 'linear':
        return coherence
    positive = frf.frequency[frf.frequency > 0]
    return coherence / np.maximum(frf.frequency, positive.min() if len(positive) else 1.0)


def fit_error_model(target: EnvelopeTarget, dt: float, sections: int = 2,
                    min_damping: float = 0.3, max_inverse_gain: float = 3.0,
                    weights: np.ndarray | None = None, static_gain_range: float = 0.03,
                    out_of_band_weight: float = 0.05,
                    first_stage: tuple[float, ...] = (), max_lead: float = 0.0,
                    resonances: int = 0, resonance_min_damping: float = 0.005,
                    gain_step: bool = False) -> ErrorModel:
    """Step 4 and 5: fit G_e = k e^{-s tau} prod(sections) to ``target`` and check its
    inverse. 0 <= tau <= ``max_lead`` s (0: no delay), realized by the first stage whose
    denominator coefficients are ``first_stage`` (module docstring).

    Minimizes the relative complex error |G_e - H| / |H| weighted by ``weights`` (default 1)
    over the band. The static gain k is free within 1 +- ``static_gain_range`` (0: fixed to
    1): the first stage's gain error is not pinned to zero, and a section below the band
    cannot act as a free gain step. Above the band (1.5 times its top to 0.45 / dt) only
    |G_e| = 1 is asked, at ``out_of_band_weight`` times the mean weight: it rolls the
    inverse's gain off to unity where nothing was measured, without asking the phase to
    vanish there (which a minimum-phase model can only meet with an in-band magnitude error).
    Above the band, to Nyquist, the digital |G_e^{-1}| above ``max_inverse_gain`` is
    penalized, so that the multi-start does not settle on a section whose inverse rings
    near Nyquist.

    ``resonances`` more sections, each damped down to ``resonance_min_damping``, follow the
    smooth fit: each starts at the frequency, in the lower half of the band, where the
    target departs most from the model so far, and is kept if the joint refit lowers the
    cost by a tenth. They represent a lightly damped mode of the specimen that loads the
    actuator (the two-story rig's story at 4 Hz: a 12 % bump of |H_e| 0.4 Hz wide), which
    no section damped at ``min_damping`` can follow: a smooth fit smears it over the band
    where the structure responds.

    ``gain_step`` adds, last, a lag-lead (:class:`GainStep`) with its corners in the band's
    lower half and its ratio within 1 +- ``static_gain_range``: the gain of the band where
    structures respond is then k and the gain above it k times the ratio, each fitted on
    its own. Without it k is the compromise that the sections' fit of the band's top (the
    plant's delay and its modes above 30 Hz) leaves, and a wrong k is most of the hybrid
    test's error where the structure's response is below 2 Hz (issue 25, part 5). Kept if
    the refit lowers the cost by a hundredth.
    """
    if sections < 0 or resonances < 0:
        raise FitError(f'sections and resonances must be >= 0, got {sections}, {resonances}')
    if not 0 <= static_gain_range < 1:
        raise FitError(f'static_gain_range must be in [0, 1), got {static_gain_range}')
    if not 0 < resonance_min_damping <= min_damping:
        raise FitError(f'resonance_min_damping must be in (0, min_damping = {min_damping:g}], '
                       f'got {resonance_min_damping}')
    f = target.frequency
    keep = f > 0
    f, h = f[keep], target.response[keep]
    w = np.ones_like(f) if weights is None else np.asarray(weights, float)[keep]
    if len(f) < 4 * sections + 1:
        raise FitError(f'{len(f)} frequency points cannot determine {sections} error-model '
                       'section(s)')
    if max_lead and not first_stage:
        raise FitError('a delay in the error model needs the first stage (its denominator) '
                       'that realizes its inverse')
    s = 2j * np.pi * f
    sqrt_w = np.sqrt(w / np.mean(w))
    top = 2 * np.pi * f.max()
    s_out = np.zeros(0, complex)
    if 1.5 * f.max() < 0.45 / dt:
        s_out = 2j * np.pi * np.geomspace(1.5 * f.max(), 0.45 / dt, 40)
    sqrt_w_out = np.sqrt(out_of_band_weight)
    # the inverse's bound holds for the digital sections (Tustin): at f its gain is the analog
    # one at tan(pi f dt) 2 / dt, which runs to infinity at Nyquist; a check at the analog f
    # alone let a section above the band put a gain of 20 at 418 Hz into a 1024 Hz loop
    f_pen = np.geomspace(min(1.5 * f.max(), 0.45 / dt), 0.499 / dt, 80)
    s_pen, s_pen_warped = 2j * np.pi * f_pen, 2j * np.tan(np.pi * f_pen * dt) / dt
    # where the residual evaluates the model: the sections on the band, above it and (the
    # digital inverse's bound) at the warped frequencies; the lead on the band and at f_pen
    s_all = np.concatenate([s, s_out, s_pen_warped])
    s_all2 = s_all ** 2
    s_lead = np.concatenate([s, s_pen])
    d_lead = np.polyval(np.concatenate([np.asarray(first_stage, float), [1.0]])[::-1],
                        s_lead) if first_stage else None

    # theta: per section log w_p, log(w_z / w_p), log(z_z - floor), log(z_p - floor); then
    # the static gain's log and the delay (ms). The ratio is bounded so the inverse's
    # high-frequency gain (w_z / w_p)^2 / k respects the bound.
    k_bound = np.log1p(static_gain_range) if static_gain_range > 0 else 0.0
    ratio = 0.5 * (np.log(0.99 * max_inverse_gain) - k_bound)
    lead_ms = 1e3 * max_lead
    smooth_lo = [np.log(2 * np.pi * max(f.min(), 0.1)), -ratio, np.log(1e-3), np.log(1e-3)]
    # a section's pole stays below 0.4 / dt: Tustin folds anything above into the last
    # tenth below Nyquist, where the inverse would ring
    smooth_hi = [np.log(min(20 * top, 2 * np.pi * 0.4 / dt)), ratio, np.log(5.0), np.log(5.0)]
    # a resonance: inside the band, its zero and pole close (the bump, not a gain step)
    res_lo = [np.log(2 * np.pi * f.min()), -0.3, np.log(1e-4), np.log(1e-4)]
    res_hi = [np.log(top), 0.3, np.log(1.0), np.log(1.0)]
    # a gain step: log of its corners' geometric mean, log of its ratio
    step_lo = [np.log(2 * np.pi * max(f.min(), 0.1)), -k_bound]
    step_hi = [np.log(0.5 * top), k_bound]

    def layout(n_res: int, n_step: int = 0) -> tuple[np.ndarray, np.ndarray]:
        lo = smooth_lo * sections + res_lo * n_res + step_lo * n_step
        hi = smooth_hi * sections + res_hi * n_res + step_hi * n_step
        return np.array(lo + [-k_bound, 0.0]), np.array(hi + [k_bound, lead_ms])

    def step_corners(theta: np.ndarray, n_res: int) -> tuple[float, float]:
        lw, lr = theta[4 * (sections + n_res): 4 * (sections + n_res) + 2]
        return float(np.exp(lw - 0.5 * lr)), float(np.exp(lw + 0.5 * lr))

    def unpack(theta: np.ndarray, n_res: int, n_step: int = 0) -> ErrorModel:
        secs = []
        for i in range(sections + n_res):
            floor = min_damping if i < sections else resonance_min_damping
            lwp, lr, lzz, lzp = theta[4 * i: 4 * i + 4]
            wp = float(np.exp(lwp))
            secs.append(SecondOrderSection(wp * float(np.exp(lr)), float(floor + np.exp(lzz)),
                                           wp, float(floor + np.exp(lzp))))
        lead = 1e-3 * float(theta[-1])
        step = GainStep(*step_corners(theta, n_res)) if n_step else None
        return ErrorModel(tuple(secs), dt, float(np.exp(theta[-2])), lead,
                          tuple(first_stage) if lead else (), step)

    def solve(n_res: int, starts: list[np.ndarray], n_step: int = 0
              ) -> tuple[np.ndarray, float]:
        lo, hi = layout(n_res, n_step)
        free = hi > lo

        def full(x: np.ndarray) -> np.ndarray:
            theta = lo.copy()
            theta[free] = x
            return theta

        floors = np.array([min_damping] * sections + [resonance_min_damping] * n_res)

        def residual(x: np.ndarray) -> np.ndarray:
            # ErrorModel.at on the band, and its sections alone above it, with the same
            # operations in the same order (so the same numbers), without building the
            # model: its construction was most of a residual's time
            theta = full(x)
            per = theta[:4 * (sections + n_res)].reshape(-1, 4)
            wp = np.exp(per[:, 0])
            wz, zz, zp = wp * np.exp(per[:, 1]), floors + np.exp(per[:, 2]), \
                floors + np.exp(per[:, 3])
            k, lead = float(np.exp(theta[-2])), 1e-3 * float(theta[-1])
            out = np.full(len(s_all), k, complex)
            if lead and first_stage:
                r_lead = np.polyval(lead_polynomial(first_stage, lead)[::-1], s_lead) / d_lead
                out[:len(s)] = out[:len(s)] / r_lead[:len(s)]
                r_pen = r_lead[len(s):]
            else:
                r_pen = np.ones(len(s_pen))
            for i in range(len(wp)):
                num = s_all2 + 2 * zz[i] * wz[i] * s_all + wz[i] ** 2
                den = s_all2 + 2 * zp[i] * wp[i] * s_all + wp[i] ** 2
                out = out * ((wp[i] / wz[i]) ** 2 * num / den)
            if n_step:
                w_zero, w_pole = step_corners(theta, n_res)
                out = out * ((1 + s_all / w_zero) / (1 + s_all / w_pole))
            r = (out[:len(s)] - h) / np.abs(h) * sqrt_w
            # the sections only: the lead's own gain is the first stage's, bounded below
            g_out = np.abs(out[len(s):len(s) + len(s_out)])
            inverse = np.abs(r_pen / out[len(s) + len(s_out):])
            return np.concatenate([r.real, r.imag, (g_out - 1.0) * sqrt_w_out,
                                   10.0 * np.maximum(inverse - 0.95 * max_inverse_gain, 0.0)])

        if not free.any():
            return lo, 0.0
        def fit(x0: np.ndarray, tolerance: float) -> scipy.optimize.OptimizeResult:
            return scipy.optimize.least_squares(residual, x0, bounds=(lo[free], hi[free]),
                                                method='trf', max_nfev=3000, ftol=tolerance,
                                                xtol=tolerance, x_scale='jac')

        # every start to SCREEN_TOLERANCE, then the best of them to the final one: the
        # starts that reach the same valley crawl along its floor (a damping towards its
        # bound) for hundreds of iterations, each to a cost a few 1e-4 apart
        best = None
        for theta0 in starts:
            sol = fit(np.clip(theta0, lo + 1e-9, hi - 1e-9)[free], SCREEN_TOLERANCE)
            if best is None or sol.cost < best.cost:
                best = sol
        best = fit(best.x, 1e-6)
        return full(best.x), float(best.cost)

    # A few starts: the fit is nonlinear and cheap. The delay starts from none and from the
    # target's phase slope below a fifth of the band (where a delay is most of the phase).
    low = f <= 0.2 * f.max()
    slope = -np.polyfit(2 * np.pi * f[low], np.unwrap(np.angle(h[low])), 1)[0] \
        if low.sum() >= 2 else 0.0
    delays = sorted({0.0, float(np.clip(1e3 * slope, 0.0, lead_ms))})
    starts = [np.array([v for i in range(sections) for v in (
        np.log(scale * top * (1 + 0.5 * i)), 0.0, np.log(0.2), np.log(0.2))] + [0.0, delay])
        for scale in (0.5, 1.0, 2.0, 4.0) for delay in delays]
    theta, cost = solve(0, starts)
    lower_half = f <= 0.5 * f.max()
    n_res = 0
    for _ in range(resonances):
        model = unpack(theta, n_res)
        departure = np.where(lower_half, np.abs(h / model.at(s) - 1.0) * sqrt_w, 0.0)
        w0 = 2 * np.pi * f[int(np.argmax(departure))]
        starts = [np.concatenate([theta[:-2], [np.log(w0), r, np.log(z), np.log(z)],
                                  theta[-2:]])
                  for r in (-0.05, 0.05) for z in (0.02, 0.05, 0.1)]
        theta_r, cost_r = solve(n_res + 1, starts)
        if not cost_r < 0.9 * cost:
            break
        theta, cost, n_res = theta_r, cost_r, n_res + 1
    n_step = 0
    if gain_step and k_bound:
        at = 4 * (sections + n_res)
        starts = [np.concatenate([theta[:at], [np.log(2 * np.pi * fc), 0.0], theta[at:]])
                  for fc in (0.05 * f.max(), 0.15 * f.max(), 0.3 * f.max())]
        theta_s, cost_s = solve(n_res, starts, 1)
        if cost_s < 0.99 * cost:
            theta, cost, n_step = theta_s, cost_s, 1
    model = unpack(theta, n_res, n_step)
    peak, where = model.inverse_peak_gain()
    if not peak <= max_inverse_gain:
        raise FitError(f'the inverse error model has gain {peak:.3g} at {where:.1f} Hz, above '
                       f'max_inverse_gain = {max_inverse_gain:g}; refusing it (it would amplify '
                       'noise into actuator chatter). Narrow the band or allow more damping')
    return model


#: Hz: the bands of the error model's fit report; the first is where structures respond
ERROR_MODEL_BANDS = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 40.0))


@dataclass(frozen=True)
class ErrorModelBand:
    """How the error model does over one band, as RMS deviations over the band's points
    (magnitude %, phase deg): the target against the measured H_e, the fit against the
    target, the first stage's error (H_e against 1) and what remains with the second stage
    (H_e / G_e against 1). ``gain_shift_percent`` is the mean |G_e| against the mean |H_e| of
    the band, ``gain_support_percent`` how well the data know that mean (three standard
    errors)."""

    f_min: float
    f_max: float
    target_vs_data_percent: float
    target_vs_data_deg: float
    fit_vs_target_percent: float
    fit_vs_target_deg: float
    first_stage_percent: float
    first_stage_deg: float
    two_stage_percent: float
    two_stage_deg: float
    gain_shift_percent: float
    gain_support_percent: float


def _rms_deviation(ratio: np.ndarray) -> tuple[float, float]:
    """(RMS of |ratio| - 1 in %, RMS of its phase in deg)."""
    return (float(100 * np.sqrt(np.mean((np.abs(ratio) - 1) ** 2))),
            float(np.sqrt(np.mean(np.degrees(np.angle(ratio)) ** 2))))


def error_model_bands(model: ErrorModel, target: EnvelopeTarget, data: FrequencyResponse,
                      bands: tuple[tuple[float, float], ...] = ERROR_MODEL_BANDS
                      ) -> list[ErrorModelBand]:
    """The fit report of ``model`` per band (bands with fewer than two target points are
    left out); ``data`` is the measured H_e over the target's band."""
    f = target.frequency
    h = np.interp(f, data.frequency, data.response.real) + \
        1j * np.interp(f, data.frequency, data.response.imag)
    fit = model.response(f)
    out = []
    for lo, hi in bands:
        keep = (f >= lo) & (f <= hi) & (f > 0)
        if keep.sum() < 2:
            continue
        mag = np.abs(h[keep])
        support = 3 * np.std(mag, ddof=1) / np.sqrt(keep.sum()) / np.mean(mag)
        out.append(ErrorModelBand(
            float(lo), float(hi), *_rms_deviation(target.response[keep] / h[keep]),
            *_rms_deviation(fit[keep] / target.response[keep]), *_rms_deviation(h[keep]),
            *_rms_deviation(h[keep] / fit[keep]),
            float(100 * (np.mean(np.abs(fit[keep])) / np.mean(mag) - 1)), float(100 * support)))
    return out


#: deg RMS: a first-stage phase error below this is not worth a warning
PHASE_WARNING_FLOOR = 0.5


def error_model_warnings(name: str, bands: list[ErrorModelBand]) -> list[str]:
    """What a user should know before running the second stage: a band where it leaves
    most (over half) of the first stage's phase error in place, or moves the gain by more
    than the data support (and by more than 0.5 %)."""
    out = []
    for b in bands:
        where = f'{name} {b.f_min:g}-{b.f_max:g} Hz'
        if b.first_stage_deg > PHASE_WARNING_FLOOR and b.two_stage_deg > 0.5 * b.first_stage_deg:
            out.append(f'{where}: the second stage leaves {b.two_stage_deg:.1f} deg of the first '
                       f'stage\'s {b.first_stage_deg:.1f} deg phase error in place; try more '
                       'sections, another weighting, or a first stage identified with more '
                       'order')
        if abs(b.gain_shift_percent) > max(b.gain_support_percent, 0.5):
            out.append(f'{where}: the second stage moves the gain by {b.gain_shift_percent:+.2f} % '
                       f'from the measured H_e, where the data support '
                       f'{b.gain_support_percent:.2f} %; it adds that amplitude error')
    return out
