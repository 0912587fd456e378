"""Identify the plant G_m from a recording and write the compensator's parameter file.

From the recording's command u (what the actuator was told) to its measured displacement
x_m, per actuator: H1 estimate with coherence, all-pole fit, fit error per band. The
result is a ROS 2 parameter file for the compensator node (``algorithm: feedforward``)
and a Bode plot of data against fit. Nothing here reads the simulated plant: only the bag.

Timing: x_m[n] is sampled at t_n after u[n] was held over [t_{n-1}, t_n) (rths_msgs_py
stamps), so the estimate includes that half-sample hold, exactly what the compensator,
which uses the same step indexing, must invert.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rths_msgs_py.bag import CUSTOM_RIG, Recording
from rths_msgs_py.plots import plain_log_yscale
from rths_msgs_py.progress import progress_bar

from rths_compensator.error_model import EnvelopeTarget, ErrorModel, ErrorModelBand, \
    GainStep, WEIGHTINGS, envelope_target, error_model_bands, error_model_warnings, fit_error_model, \
    fit_weights
from rths_compensator.feedback import FeedbackDesign, FeedbackSettings, design_figures, \
    figures_line, loop_plot
from rths_compensator.feedforward import AllPoleModel
from rths_compensator.frequency_response import FrequencyResponse, estimate_frf, \
    output_noise
from rths_compensator.model_fit import DEFAULT_BANDS, BandError, FitError, all_pole_response, \
    band_errors, fit_all_pole, static_gain
from rths_compensator.parameters import nest
from rths_compensator.registry import MAX_LEAD, CompensatorConfigError, feedforward_models


@dataclass(frozen=True)
class SpectralSettings:
    """What every identification here shares: the fit band (Hz), the Welch segment (s),
    window and overlap, and the coherence below which a frequency is not fitted."""

    f_min: float = 0.5
    f_max: float = 50.0
    segment: float = 4.0
    window: str = 'hann'
    overlap: float = 0.5
    min_coherence: float = 0.8

    def __post_init__(self) -> None:
        if not 0 <= self.f_min < self.f_max:
            raise ValueError(f'f_min must be >= 0 and below f_max, got {self.f_min}, {self.f_max}')
        if not 0 < self.min_coherence <= 1:
            raise ValueError(f'min_coherence must be in (0, 1], got {self.min_coherence}')


@dataclass(frozen=True)
class IdentificationSettings(SpectralSettings):
    """G_m: the spectral settings, the model order and the static-gain band."""

    order: int = 3
    #: Hz; G_m(0) is fixed to the plant's DC gain extrapolated from (0, static_gain_band]
    #: (:func:`~rths_compensator.model_fit.static_gain`). 0: free.
    static_gain_band: float = 10.0


@dataclass(frozen=True)
class AmplitudeBand:
    """How the response at another amplitude differs from the fitted one over a band: the
    band's mean of H_other / H_fitted as magnitude (%) and phase (deg), over the frequencies
    both estimates hold with coherence, and that mean's random error (%, 1 sigma)."""

    f_min: float
    f_max: float
    magnitude_percent: float
    phase_deg: float
    noise_percent: float

    @property
    def significant(self) -> bool:
        """Beyond :data:`AMPLITUDE_TOLERANCE` and beyond 3 sigma of the random error."""
        beyond = abs(self.magnitude_percent) > AMPLITUDE_TOLERANCE[0] or \
            abs(self.phase_deg) > AMPLITUDE_TOLERANCE[1]
        noise_deg = np.degrees(self.noise_percent / 100)  # a relative error is as many rad
        return beyond and (abs(self.magnitude_percent) > 3 * self.noise_percent
                           or abs(self.phase_deg) > 3 * noise_deg)


@dataclass(frozen=True)
class AmplitudeComparison:
    """One actuator's response in another recording (``source``) against the recording
    G_m was fitted to, per band; ``rms`` and ``fitted_rms`` the measured displacement's RMS
    in each (m)."""

    source: str
    rms: float
    fitted_rms: float
    bands: list[AmplitudeBand]
    frf: FrequencyResponse


@dataclass
class IdentifiedPlant:
    name: str
    model: AllPoleModel
    frf: FrequencyResponse
    errors: list[BandError] = field(default_factory=list)
    #: the response at other amplitudes (:func:`compare_amplitudes`), if recorded
    amplitudes: list[AmplitudeComparison] = field(default_factory=list)
    #: the measured displacement's RMS in the fitted recording (m)
    rms: float = 0.0
    #: the displacement sensor's noise sigma read off that recording (m,
    #: :func:`~rths_compensator.frequency_response.output_noise` above the fitted band)
    sensor_noise: float = 0.0


def limited_steps(rec: Recording) -> dict[str, int]:
    """Non-zero ``*_limited_steps`` counts of the stages that clip (Recording.limit_counts)."""
    return {k: int(v) for k, v in rec.limit_counts().items()
            if k.endswith('_limited_steps') and int(v)}


def identify_recording(rec: Recording, settings: IdentificationSettings) -> list[IdentifiedPlant]:
    """One identified model per actuator of ``rec``."""
    rows = _complete_rows(rec)
    if rows.sum() < 4 * int(round(settings.segment / rec.dt)):
        raise FitError(f'the recording has {rows.sum()} complete steps ({rows.sum() * rec.dt:.1f} '
                       f's); identification with {settings.segment:g} s segments needs at least '
                       f'4 segments')
    clipped = limited_steps(rec)
    if clipped:
        raise FitError(f'the safety limits clipped commands during this recording ({clipped}); '
                       'the response from command to measurement is then not the plant\'s. '
                       'Record again with a smaller amplitude or a narrower band')
    out = []
    for i, name in enumerate(rec.names):
        frf = estimate_frf(rec.command[rows, i], rec.measured_position[rows, i], rec.dt,
                           settings.segment, settings.window, settings.overlap)
        band = frf.band(settings.f_min, settings.f_max)
        low = band.coherence < settings.min_coherence
        if np.median(band.coherence) < settings.min_coherence:
            worst = band.frequency[np.argmin(band.coherence)]
            raise FitError(f'{name}: coherence too low for identification: median '
                           f'{np.median(band.coherence):.2f} < {settings.min_coherence} over '
                           f'{settings.f_min:g}-{settings.f_max:g} Hz ({low.sum()} of '
                           f'{len(low)} points below, worst at {worst:.1f} Hz); excite the band '
                           'harder or narrow it')
        gain = static_gain(frf, settings.static_gain_band) \
            if settings.static_gain_band > 0 else None
        model = fit_all_pole(band, settings.order, static_gain=gain)
        noise = output_noise(rec.command[rows, i], rec.measured_position[rows, i], rec.dt,
                             1.2 * settings.f_max, settings.segment, settings.window,
                             settings.overlap)
        out.append(IdentifiedPlant(name, model, frf, band_errors(model, band),
                                   rms=float(np.std(rec.measured_position[rows, i])),
                                   sensor_noise=noise))
    return out


#: what a response may change with the amplitude before a linear G_m is said not to describe
#: the rig (magnitude %, phase deg): the second stage's own scale, which it fits to about
#: half a percent and a degree (rths identify-error's band report)
AMPLITUDE_TOLERANCE = (1.0, 1.0)


def _complete_rows(rec: Recording) -> np.ndarray:
    return ~(np.isnan(rec.command).any(axis=1) | np.isnan(rec.measured_position).any(axis=1))


def _welch_averages(samples: int, settings: SpectralSettings, dt: float) -> float:
    """Segments a Welch estimate of ``samples`` averages."""
    nperseg = int(round(settings.segment / dt))
    step = max(1, nperseg - int(settings.overlap * nperseg))
    return max(1.0, (samples - nperseg) / step + 1)


def compare_amplitudes(plants: list[IdentifiedPlant], fitted: Recording, other: Recording,
                       source: str, settings: IdentificationSettings) -> None:
    """Add to each plant how its actuator responds in ``other`` (a recording of the same
    rig at another amplitude or band) against ``fitted``, the recording its G_m was fitted
    to: per band of the fit report, the mean of H_other / H_fitted where both have
    coherence, and its random error from the coherence (Bendat and Piersol: a H1 estimate's
    relative error is sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d)) per frequency, n_d the
    segments averaged). A linear rig's responses agree within that error whatever the
    amplitude; a yielding or frictional specimen's do not."""
    if list(other.names) != [p.name for p in plants]:
        raise FitError(f'{source}: its actuators {list(other.names)} are not those of the '
                       f'identified recording {[p.name for p in plants]}')
    if abs(other.dt - fitted.dt) > 1e-9 * fitted.dt:
        raise FitError(f'{source}: dt {other.dt:g} s differs from the identified '
                       f'recording\'s {fitted.dt:g} s; compare recordings at one loop rate')
    clipped = limited_steps(other)
    if clipped:
        raise FitError(f'{source}: the safety limits clipped commands during this recording '
                       f'({clipped}); record it again with a smaller amplitude or a narrower '
                       'band')
    rows = _complete_rows(other)
    averages = [_welch_averages(int(r.sum()), settings, fitted.dt)
                for r in (_complete_rows(fitted), rows)]
    for i, plant in enumerate(plants):
        frf = estimate_frf(other.command[rows, i], other.measured_position[rows, i], other.dt,
                           settings.segment, settings.window, settings.overlap)
        f = frf.frequency
        both = (plant.frf.coherence >= settings.min_coherence) & \
            (frf.coherence >= settings.min_coherence) & (f > 0) & (f >= settings.f_min) & \
            (f <= settings.f_max)
        bands = []
        for lo, hi in DEFAULT_BANDS:
            keep = both & (f >= lo) & (f <= hi)
            if keep.sum() < 3:
                continue
            ratio = np.mean(frf.response[keep] / plant.frf.response[keep])
            variance = sum((1 - c[keep]) / c[keep] / (2 * n)
                           for c, n in ((plant.frf.coherence, averages[0]),
                                        (frf.coherence, averages[1])))
            noise = float(np.sqrt(np.mean(variance) / keep.sum()))
            bands.append(AmplitudeBand(lo, hi, float(100 * (abs(ratio) - 1)),
                                       float(np.degrees(np.angle(ratio))), 100 * noise))
        plant.amplitudes.append(AmplitudeComparison(
            source, float(np.std(other.measured_position[rows, i])), plant.rms, bands, frf))


def amplitude_warnings(plant: IdentifiedPlant) -> list[str]:
    """Per band where the response at another amplitude differs beyond
    :data:`AMPLITUDE_TOLERANCE` and its random error, a sentence saying the rig is amplitude
    dependent and what to do."""
    out = []
    for c in plant.amplitudes:
        for b in c.bands:
            if b.significant:
                out.append(f'{plant.name} {b.f_min:g}-{b.f_max:g} Hz: the response at '
                           f'{1e3 * c.rms:.2g} mm RMS ({c.source}) differs from the one G_m '
                           f'was fitted to, at {1e3 * c.fitted_rms:.2g} mm, by '
                           f'{b.magnitude_percent:+.1f} % and {b.phase_deg:+.1f} deg (random '
                           f'error {b.noise_percent:.1f} %): the rig is amplitude dependent '
                           '(a nonlinear specimen), so no linear G_m describes it at both; '
                           'identify at the amplitude of the test, or rely on an adaptive '
                           'compensator')
    return out


def peer_parameters(models: Iterable[tuple[str, AllPoleModel]]) -> dict[str, dict]:
    """The nested parameters every single-model compensator needs, from one identified G_m
    per actuator (in actuator order): the model itself (feedforward); the delay estimate
    tau = a1 / a0, G_m's phase slope at zero frequency (polynomial, inverse); and the ATS's
    initial coefficients, G_m^-1 without its s^3 term: [a0, a1, a2] / b0."""
    out: dict[str, dict] = {'model': {}, 'delay': {}, 'ats': {}}
    for name, model in models:
        a = list(model.a) + [0.0] * 3
        out['model'][name] = {'b0': model.b0, 'a': list(model.a)}
        out['delay'][name] = a[1] / a[0]
        out['ats'][name] = {'initial': [v / model.b0 for v in a[:3]]}
    return out


#: a fit error beyond these (magnitude %, phase deg) in a band below ``FIT_WARNING_BAND`` Hz
#: is warned of with what to try: there structures respond and the paper's tracking cases
#: run (W30, C30), and the nominal benchmark rig's third-order G_m stays within 2 % and 8 deg;
#: above it G_m misses the servo-valve's 67 Hz mode by design, which the second stage absorbs
FIT_WARNING = (5.0, 10.0)
FIT_WARNING_BAND = 30.0


def fit_warnings(plant: IdentifiedPlant, settings: IdentificationSettings) -> list[str]:
    """Per band below 30 Hz, a sentence when G_m misses the data by more than 5 % or 10 deg
    (a lightly damped mode of the specimen or the rig that the order cannot follow), then
    the amplitude warnings (:func:`amplitude_warnings`)."""
    out = []
    for e in plant.errors:
        if e.f_max <= FIT_WARNING_BAND and (e.magnitude_percent > FIT_WARNING[0]
                                             or e.phase_deg > FIT_WARNING[1]):
            out.append(f'{plant.name} {e.f_min:g}-{e.f_max:g} Hz: G_m misses the measured '
                       f'response by {e.magnitude_percent:.1f} % and {e.phase_deg:.1f} deg '
                       f'(RMS); try a higher order (--order {settings.order + 2}: a mode of '
                       'the specimen or the rig), a narrower band (--f-max), or rely on the '
                       'second stage (rths identify-error) to absorb it')
    return out + amplitude_warnings(plant)


def amplitude_lines(plant: IdentifiedPlant) -> list[str]:
    """The amplitude comparison as report lines, one per recording and band."""
    out = []
    for c in plant.amplitudes:
        out.append(f'{plant.name} at {1e3 * c.rms:.3g} mm RMS ({c.source}) against '
                   f'{1e3 * c.fitted_rms:.3g} mm, H_other / H_fitted per band:')
        out += [f'    {b.f_min:4g}-{b.f_max:<4g} Hz: {b.magnitude_percent:+6.2f} % '
                f'{b.phase_deg:+6.2f} deg (random error {b.noise_percent:.2f} %)'
                + (': beyond tolerance' if b.significant else '') for b in c.bands]
    return out


def write_frf_csv(plants: list[IdentifiedPlant], path: Path) -> None:
    """The measured X_m / U per actuator as data: frequency (Hz), magnitude (m/m), phase
    (deg), coherence, real and imaginary parts."""
    rows = ['actuator,frequency_hz,magnitude,phase_deg,coherence,real,imag']
    for p in plants:
        f = p.frf
        rows += [f'{p.name},{fi:.6g},{abs(h):.9g},{ph:.6g},{c:.6g},{h.real:.9g},{h.imag:.9g}'
                 for fi, h, ph, c in zip(f.frequency, f.response, f.phase_deg, f.coherence)]
    path.write_text('\n'.join(rows) + '\n')


def rig_parameters(rig: str | None, names: Iterable[str]) -> dict[str, object]:
    """The flat ``rig.*`` parameters of a file identified on ``rig`` (the recording's
    ``rths.rig``, None if it has none) for the actuators ``names``: a run on another rig, or
    with other actuators, refuses the file (``rths_bringup.config``)."""
    return {**({'rig.name': rig} if rig else {}), 'rig.actuators': list(names)}


#: m: a sensor noise estimate below this is a noise-free simulation's, which a Kalman filter
#: cannot be designed on (it would trust the measurement without bound)
NOISE_FREE = 1e-9


def feedback_settings_of(plants: Sequence[IdentifiedPlant]) -> FeedbackSettings:
    """The feedback loops' settings for ``plants``: :class:`FeedbackSettings`' weights with
    the largest sensor noise the identification read (the default's where every estimate
    is below :data:`NOISE_FREE`)."""
    noise = max((p.sensor_noise for p in plants), default=0.0)
    return FeedbackSettings(sensor_noise=noise) if noise > NOISE_FREE else FeedbackSettings()


def parameter_file_text(plants: list[IdentifiedPlant], source: str,
                        settings: IdentificationSettings, rig: str | None = None,
                        feedback: Sequence[tuple[str, FeedbackDesign]] = ()) -> str:
    """ROS 2 parameter file of the feedforward compensator identified on ``rig``, with the fit
    report as comments, the feedback loops' weights (:class:`FeedbackSettings`' defaults)
    (their sensor noise the recording's, :func:`feedback_settings_of`) and the nominal
    figures of ``feedback``, those loops on the fitted models
    (:func:`~rths_compensator.feedback.design_figures`)."""
    lines = [f'# Identified by rths identify from {source}'
             + (f' (rig {rig!r})' if rig else ''),
             f'# settings: {asdict(settings)}',
             '# G_m(s) = b0 / (s^n + a_{n-1} s^{n-1} + ... + a0), a listed a0 first']
    for p in plants:
        for e in p.errors:
            lines.append(f'# {p.name} {e.f_min:g}-{e.f_max:g} Hz: magnitude error '
                         f'{e.magnitude_percent:.2f} %, phase error {e.phase_deg:.2f} deg')
        lines += [f'# {line}' for line in amplitude_lines(p)]
    params = {'algorithm': 'feedforward', **nest(rig_parameters(rig, (p.name for p in plants))),
              **peer_parameters((p.name, p.model) for p in plants)}
    for p in plants:
        lines.append(f'# {p.name}: delay {1e3 * params["delay"][p.name]:.2f} ms (a1 / a0)')
    params['feedback'] = {k: v for k, v in asdict(feedback_settings_of(plants)).items()
                          if k != 'kind'}
    lines.append('# sensor noise read off the recording above the fitted band (the '
                 'feedback\'s sensor_noise, their largest): ' + ', '.join(
                     f'{p.name} {p.sensor_noise:.3g} m' for p in plants))
    if feedback:
        lines.append('# feedback (feedback.kind, or algorithm <feedforward>_lqg / _lqi), the '
                     'nominal loop on G_m (the gains are computed at the loop\'s rate when the '
                     'file is loaded):')
        lines += [f'#   {figures_line(name, d)}' for name, d in feedback]
    lines += [f'# WARNING: {w}' for p in plants for w in fit_warnings(p, settings)]
    return '\n'.join(lines) + '\n' + yaml.safe_dump({'/**': {'ros__parameters': params}},
                                                    sort_keys=False)


def bode_plot(plants: list[IdentifiedPlant], path: Path, settings: IdentificationSettings) -> None:
    """|X_m/U| (log scale), phase and coherence over the fitted band and a little beyond;
    points below ``min_coherence`` are drawn apart (grey crosses): they were not fitted."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(plants), figsize=(7 * len(plants), 9), sharex=True,
                             squeeze=False)
    for j, p in enumerate(plants):
        data = p.frf.band(max(settings.f_min, 1e-3) / 2, settings.f_max * 1.2)
        good = data.coherence >= settings.min_coherence
        fit = all_pole_response(p.model, data.frequency)
        mag_ax, phase_ax, coh_ax = axes[:, j]
        for ax, values, fitted in ((mag_ax, data.magnitude, np.abs(fit)),
                                   (phase_ax, data.phase_deg,
                                    np.degrees(np.unwrap(np.angle(fit))))):
            ax.plot(data.frequency[good], values[good], '.', ms=3, color='C0', label='data (H1)')
            ax.plot(data.frequency[~good], values[~good], 'x', ms=3, color='0.6',
                    label=f'coherence < {settings.min_coherence:g} (not fitted)')
            ax.plot(data.frequency, fitted, '-', color='C1', label=f'fit, order {p.model.order}')
        for k, c in enumerate(p.amplitudes):  # the same rig at other amplitudes
            other = c.frf.band(max(settings.f_min, 1e-3) / 2, settings.f_max * 1.2)
            coherent = other.coherence >= settings.min_coherence
            for ax, values in ((mag_ax, other.magnitude), (phase_ax, other.phase_deg)):
                ax.plot(other.frequency[coherent], values[coherent], '.', ms=3,
                        color=f'C{3 + k}', label=f'data at {1e3 * c.rms:.2g} mm RMS')
        if good.any():  # the unfitted points beyond the excited band do not set the scale
            mag_ax.set_ylim(0.7 * data.magnitude[good].min(), 1.4 * data.magnitude[good].max())
            phase_ax.set_ylim(data.phase_deg[good].min() - 20, data.phase_deg[good].max() + 20)
        plain_log_yscale(mag_ax)
        mag_ax.set_ylabel('|X_m / U|')
        mag_ax.set_title(f'{p.name}: plant identification, G_m(0) = '
                         f'{p.model.b0 / p.model.a[0]:.4f}'
                         + (f', fitted at {1e3 * p.rms:.2g} mm RMS' if p.amplitudes else ''))
        mag_ax.legend(fontsize=8)
        phase_ax.set_ylabel('phase (deg)')
        coh_ax.plot(data.frequency, data.coherence, color='C2')
        coh_ax.axhline(settings.min_coherence, color='k', ls='--', lw=0.8)
        coh_ax.set_ylim(0, 1.05)
        coh_ax.set_ylabel('coherence')
        coh_ax.set_xlabel('frequency (Hz)')
        for ax in axes[:, j]:
            ax.axvspan(settings.f_min, settings.f_max, color='0.93', zorder=0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def recording_note(rec: Recording, bag: Path | str) -> str:
    """What an identification read: the steps, the loop period and where it came from."""
    return (f'{bag}: {len(rec.steps)} steps of {", ".join(rec.names)} at dt = {rec.dt:.6g} s '
            f'({1 / rec.dt:.6g} Hz), from {rec.dt_source}')


def identify_bag(bag: Path | str, output: Path | str, settings: IdentificationSettings,
                 topic_names: dict[str, str] | None = None, dt: float | None = None,
                 plot: Path | str | None = None, progress: bool = True,
                 log: Callable[[str], None] | None = None,
                 amplitude_bags: Sequence[Path | str] = ()) -> list[IdentifiedPlant]:
    """Read ``bag``, identify every actuator, write the parameter file ``output``, the Bode
    plot (default: next to ``output``, ``<stem>_bode.png``) and the measured response as data
    (``<stem>_frf.csv``), and the feedback loops' sensitivities on the fitted G_m
    (``<stem>_feedback.png``). ``amplitude_bags``: recordings of the same rig at other amplitudes,
    whose responses are compared with the fitted one (:func:`compare_amplitudes`), in the
    file's report, its warnings and the plot. ``log`` is told what was read
    (:func:`recording_note`)."""
    from rths_msgs_py.bag import read_recording

    def read(path: Path | str) -> Recording:
        rec = read_recording(path, topic_names=topic_names, dt=dt,
                             progress=progress_bar(f'reading {path}') if progress else None,
                             required=('command', 'measurement'))
        if log is not None:
            log(recording_note(rec, path))
        return rec

    rec = read(bag)
    plants = identify_recording(rec, settings)
    for other in amplitude_bags:
        compare_amplitudes(plants, rec, read(other), str(other), settings)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    feedback = design_figures([(p.name, p.model) for p in plants], rec.dt,
                              feedback_settings_of(plants))
    output.write_text(parameter_file_text(plants, str(bag), settings,
                                          rec.metadata.get(CUSTOM_RIG), feedback))
    loop_plot(feedback, output.with_name(f'{output.stem}_feedback.png'))
    bode_plot(plants, Path(plot) if plot else output.with_name(f'{output.stem}_bode.png'),
              settings)
    write_frf_csv(plants, output.with_name(f'{output.stem}_frf.csv'))
    return plants


@dataclass(frozen=True)
class ErrorModelSettings(SpectralSettings):
    """G_e (method.md section 3): the spectral settings, envelopes, sections, damping floor
    and inverse-gain bound."""

    f_max: float = 40.0
    #: the target: the measured H_e itself ('none', the default), or the paper's envelopes
    #: (magnitude 'lower', phase 'upper'). The least-squares fit averages the noise; the
    #: envelope of a noisy estimate is biased by it (on the two-story rig's 20 s test the lower
    #: envelope put G_e(0) at 0.98: 2 % of overshoot at the structure's 2.5 Hz)
    magnitude_envelope: str = 'none'
    phase_envelope: str = 'none'
    #: two sections bring X_m/X_d within +-5 deg to 30 Hz on the benchmark rig; one does not
    sections: int = 2
    min_damping: float = 0.3
    max_inverse_gain: float = 3.0
    #: per-frequency weights of the fit (error_model.WEIGHTINGS): log = coherence / f
    weighting: str = 'log'
    #: G_e(0) is free within 1 +- this (0: fixed to 1)
    static_gain_range: float = 0.03
    #: weight of |G_e| = 1 above the band, relative to the mean in-band weight
    out_of_band_weight: float = 0.05
    #: s: G_e may hold a delay of at most this, which the first stage absorbs (0: none)
    max_lead: float = 0.005
    #: lightly damped sections for a specimen mode that loads the actuator (kept only where
    #: they lower the fit's cost by a tenth), and their damping floor
    resonances: int = 1
    resonance_min_damping: float = 0.005
    #: a lag-lead that lets the gain of the band's lower half differ from the gain above it
    #: (error_model.GainStep)
    gain_step: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f'weighting must be one of {WEIGHTINGS}, got {self.weighting!r}')
        if not 0 <= self.static_gain_range < 1:
            raise ValueError(f'static_gain_range must be in [0, 1), got '
                             f'{self.static_gain_range}')
        if not self.out_of_band_weight >= 0:
            raise ValueError(f'out_of_band_weight must be >= 0, got {self.out_of_band_weight}')
        if self.sections < 0:
            raise ValueError(f'sections must be >= 0, got {self.sections}')
        if self.resonances < 0:
            raise ValueError(f'resonances must be >= 0, got {self.resonances}')
        if not 0 < self.resonance_min_damping <= self.min_damping:
            raise ValueError(f'resonance_min_damping must be in (0, min_damping = '
                             f'{self.min_damping:g}], got {self.resonance_min_damping}')
        if not 0 <= self.max_lead <= MAX_LEAD:
            raise ValueError(f'max_lead must be in [0, {MAX_LEAD}] s, got {self.max_lead}')


@dataclass
class IdentifiedErrorModel:
    name: str
    model: ErrorModel
    target: EnvelopeTarget
    frf: FrequencyResponse
    bands: list[ErrorModelBand] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def identify_error_recording(rec: Recording, settings: ErrorModelSettings,
                             first_stage: dict[str, AllPoleModel] | None = None
                             ) -> list[IdentifiedErrorModel]:
    """G_e per actuator from a test run with the first stage (``first_stage``, the G_m per
    actuator that ran: needed for a delay in G_e, which it absorbs): H_e = X_m / X_d."""
    clipped = limited_steps(rec)
    if clipped:
        raise FitError(f'the safety limits clipped commands during this recording ({clipped}); '
                       'X_m / X_d is then not the error model. Record again with a smaller '
                       'amplitude or a narrower band')
    rows = rec.complete_rows()
    out = []
    for i, name in enumerate(rec.names):
        frf = estimate_frf(rec.desired_position[rows, i], rec.measured_position[rows, i], rec.dt,
                           settings.segment, settings.window, settings.overlap)
        band = frf.band(settings.f_min, settings.f_max)
        if np.median(band.coherence) < settings.min_coherence:
            worst = band.frequency[np.argmin(band.coherence)]
            raise FitError(f'{name}: coherence of X_m / X_d too low: median '
                           f'{np.median(band.coherence):.2f} < {settings.min_coherence} over '
                           f'{settings.f_min:g}-{settings.f_max:g} Hz, worst at {worst:.1f} Hz')
        target = envelope_target(band, settings.magnitude_envelope, settings.phase_envelope)
        model = fit_error_model(target, rec.dt, settings.sections, settings.min_damping,
                                settings.max_inverse_gain,
                                weights=fit_weights(band, settings.weighting),
                                static_gain_range=settings.static_gain_range,
                                out_of_band_weight=settings.out_of_band_weight,
                                first_stage=tuple(first_stage[name].a) if first_stage else (),
                                max_lead=settings.max_lead if first_stage else 0.0,
                                resonances=settings.resonances,
                                resonance_min_damping=settings.resonance_min_damping,
                                gain_step=settings.gain_step)
        bands = error_model_bands(model, target, band)
        out.append(IdentifiedErrorModel(name, model, target, frf, bands,
                                        error_model_warnings(name, bands)))
    return out


def band_report_lines(m: IdentifiedErrorModel) -> list[str]:
    """The error model's fit report, a line per band, then its warnings."""
    lines = [f'{m.name} per band, RMS deviations (magnitude %, phase deg): target vs data '
             f'| fit vs target | first stage alone | with the second stage | gain shift '
             f'(supported)']
    for b in m.bands:
        lines.append(f'  {b.f_min:4g}-{b.f_max:<4g} Hz: {b.target_vs_data_percent:5.2f} % '
                     f'{b.target_vs_data_deg:5.2f} deg | {b.fit_vs_target_percent:5.2f} % '
                     f'{b.fit_vs_target_deg:5.2f} deg | {b.first_stage_percent:5.2f} % '
                     f'{b.first_stage_deg:5.2f} deg | {b.two_stage_percent:5.2f} % '
                     f'{b.two_stage_deg:5.2f} deg | {b.gain_shift_percent:+.2f} % '
                     f'({b.gain_support_percent:.2f} %)')
    lines += [f'WARNING: {w}' for w in m.warnings]
    return lines


def first_stage_models(params: dict[str, object], names: list[str],
                       source: Path | str) -> dict[str, AllPoleModel]:
    """The G_m per actuator of a feedforward parameter file (``source``, for errors)."""
    try:
        return dict(zip(names, feedforward_models(params, names, 'first stage')))
    except CompensatorConfigError as exc:
        raise FitError(f'{source}: {exc}') from None


def gain_step_text(step: GainStep | None) -> str:
    """The error model's gain step for a report line ('' without one)."""
    if step is None:
        return ''
    return (f', gain step x{step.ratio:.4f} between {step.w_zero / (2 * np.pi):.2f} and '
            f'{step.w_pole / (2 * np.pi):.2f} Hz')


def two_stage_parameter_text(first_stage: dict[str, object], models: list[IdentifiedErrorModel],
                             source: str, settings: ErrorModelSettings,
                             rig: str | None = None) -> str:
    """The first stage's flat parameters plus the second stages identified on ``rig`` (None:
    the first stage's), as a two_stage file."""
    params = {k: v for k, v in first_stage.items() if k != 'algorithm'}
    params['algorithm'] = 'two_stage'
    params.update(rig_parameters(rig or first_stage.get('rig.name'), (m.name for m in models)))
    lines = [f'# Error model identified by rths identify-error from {source}',
             f'# settings: {asdict(settings)}']
    for m in models:
        peak, where = m.model.inverse_peak_gain()
        params[f'second_stage.{m.name}.sos'] = [float(v) for v in m.model.inverse_sos().ravel()]
        params[f'second_stage.{m.name}.lead'] = m.model.lead
        params[f'second_stage.{m.name}.dt'] = float(m.model.dt)  # the sections' sample time
        lines.append(f'# {m.name}: G_e static gain {m.model.static_gain:.5f}, delay '
                     f'{1e3 * m.model.lead:.3f} ms (the first stage leads by it), sections '
                     f'(w_z, z_z, w_p, z_p) = '
                     f'{[tuple(round(x, 4) for x in asdict(s).values()) for s in m.model.sections]}'
                     f'{gain_step_text(m.model.gain_step)}; inverse peak gain {peak:.3f} at '
                     f'{where:.1f} Hz')
        lines += [f'# {line}' for line in band_report_lines(m)]
    return '\n'.join(lines) + '\n' + yaml.safe_dump(
        {'/**': {'ros__parameters': nest(params)}}, sort_keys=False)


def error_model_plot(models: list[IdentifiedErrorModel], path: Path) -> None:
    """Per actuator: |H_e| (log scale) and phase with the envelope points, the target curve
    and the G_e fit (its delay included), and what remains with the second stage (H_e / G_e),
    which should lie on 1 and 0 deg; low-coherence points drawn apart."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(models), figsize=(7 * len(models), 10), sharex=True,
                             squeeze=False)
    for j, m in enumerate(models):
        f = m.target.frequency
        data = m.frf.band(f.min(), f.max())
        good = data.coherence >= 0.8
        fit = m.model.response(data.frequency)
        mag_ax, phase_ax, rest_ax = axes[:, j]
        for ax, values, points, target, fitted in (
                (mag_ax, data.magnitude, m.target.magnitude_points, np.abs(m.target.response),
                 np.abs(fit)),
                (phase_ax, data.phase_deg, (m.target.phase_points[0],
                                            np.degrees(m.target.phase_points[1])),
                 np.degrees(np.unwrap(np.angle(m.target.response))),
                 np.degrees(np.unwrap(np.angle(fit))))):
            ax.plot(data.frequency[good], values[good], '.', ms=3, color='0.55',
                    label='H_e = X_m / X_d')
            ax.plot(data.frequency[~good], values[~good], 'x', ms=3, color='0.8',
                    label='coherence < 0.8')
            ax.plot(*points, 'o', ms=4, color='C0', label='envelope points')
            ax.plot(f, target, '-', color='C1', label='target curve')
            ax.plot(data.frequency, fitted, 'k-', lw=1.2,
                    label=f'G_e fit (delay {1e3 * m.model.lead:.2f} ms)')
        plain_log_yscale(mag_ax)
        mag_ax.set_ylabel('|H_e|')
        mag_ax.set_title(f'{m.name}: error model, static gain {m.model.static_gain:.4f}')
        mag_ax.legend(fontsize=8)
        phase_ax.set_ylabel('phase (deg)')
        rest = data.response / fit
        rest_ax.plot(data.frequency, 100 * (np.abs(rest) - 1), color='C3', lw=0.9,
                     label='magnitude error (%)')
        rest_ax.plot(data.frequency, np.degrees(np.angle(rest)), color='C4', lw=0.9,
                     label='phase error (deg)')
        rest_ax.axhspan(-5, 5, color='0.93', zorder=0)
        rest_ax.axhline(0, color='k', lw=0.6)
        rest_ax.set_ylabel('with the second stage:\nH_e / G_e')
        rest_ax.set_xlabel('frequency (Hz)')
        rest_ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def identify_error_bag(bag: Path | str, first_stage: Path | str, output: Path | str,
                       settings: ErrorModelSettings, progress: bool = True,
                       topic_names: dict[str, str] | None = None, dt: float | None = None,
                       log: Callable[[str], None] | None = None) -> list[IdentifiedErrorModel]:
    """Read a first-stage test recording (``topic_names`` and ``dt`` as for
    :func:`identify_bag`, for a bag recorded elsewhere), identify G_e, write the two_stage
    parameter file (first stage copied from ``first_stage``) and the envelope/fit plot."""
    from rths_msgs_py.bag import read_recording

    from rths_compensator.parameters import read_parameter_file
    first = read_parameter_file(first_stage)
    rec = read_recording(bag, topic_names=topic_names, dt=dt,
                         progress=progress_bar(f'reading {bag}') if progress else None)
    if log is not None:
        log(recording_note(rec, bag))
    rig = rec.metadata.get(CUSTOM_RIG)
    if rig and first.get('rig.name') and first['rig.name'] != rig:
        raise FitError(f'{first_stage} was identified on rig {first["rig.name"]!r} (its '
                       f'rig.name), but {bag} was recorded on rig {rig!r}: the error model is '
                       'the first stage\'s error on its own rig')
    models = identify_error_recording(rec, settings, first_stage_models(first, rec.names,
                                                                        first_stage))
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(two_stage_parameter_text(first, models, str(bag), settings, rig))
    error_model_plot(models, output.with_name(f'{output.stem}_error_model.png'))
    return models
