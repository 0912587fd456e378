"""What makes the two-stage compensator win the hybrid test (issue 10): an unbiased static
gain of G_m, and a second stage whose in-band gain follows the measured error response."""
import numpy as np
import pytest
import scipy.signal
from conftest import short_config
from rths_actuator_sim.plant import ServoHydraulicParameters, ServoHydraulicPlant
from rths_actuator_sim.specimens import spring_mass_damper
from rths_bringup.offline import run_offline
from rths_compensator.error_model import error_model_warnings, fit_weights, lead_response
from rths_compensator.frequency_response import estimate_frf
from rths_compensator.feedforward import AllPoleModel
from rths_compensator.identification import ErrorModelSettings, IdentificationSettings, \
    IdentifiedPlant, first_stage_models, identify_error_recording, identify_recording, \
    parameter_file_text
from rths_compensator.parameters import read_parameter_file
from rths_compensator.model_fit import static_gain

DT = 1 / 4096


def true_dc_gain() -> float:
    plant = ServoHydraulicPlant(ServoHydraulicParameters(), spring_mass_damper(), DT)
    num, den = plant.transfer_function()
    return float(num[-1] / den[-1])


def blwn(algorithm='none', params=None, f_max=50.0, rms=3e-4, seed=3, noise_seed=1):
    """The identification tests of rths validate and rths compare, benchmark rig, noise on."""
    return short_config('benchmark_el_centro', duration=20.0, trajectory__kind='blwn',
                        trajectory__f_max=f_max, trajectory__rms=rms, trajectory__seed=seed,
                        trajectory__ramp=1.0, compensator__algorithm=algorithm,
                        compensator__parameters=params, plant__noise_seed=noise_seed)


@pytest.mark.parametrize('noise_seed', [1, 2, 3])
def test_static_gain_of_g_m_is_the_plant_dc_gain_with_noise_on(noise_seed):
    """|X/U| of the benchmark plant falls from 1.0075 at 0 Hz to 0.976 at 2 Hz: a mean over
    a low band read 1.5 % low. The identified G_m(0) is within 0.3 %."""
    rec = run_offline(blwn(noise_seed=noise_seed), progress=False)
    plant, = identify_recording(rec, IdentificationSettings())
    assert plant.model.b0 / plant.model.a[0] == pytest.approx(true_dc_gain(), rel=3e-3)
    frf = estimate_frf(rec.command[:, 0], rec.measured_position[:, 0], DT, 4.0)
    low_band_mean = np.mean(np.abs(frf.band(0.1, 2.0).response))
    assert abs(low_band_mean / true_dc_gain() - 1) > 3e-3  # the old estimate would fail
    assert static_gain(frf, 10.0) == pytest.approx(true_dc_gain(), rel=3e-3)


@pytest.fixture(scope='module')
def first_stage_test(tmp_path_factory):
    """G_m from W50, then the W40 first-stage test that G_e is identified from; with a first
    stage whose static gain is 1.5 % low too (what the old G_m(0) estimate gave)."""
    folder = tmp_path_factory.mktemp('first_stage')
    settings = IdentificationSettings()
    plants = identify_recording(run_offline(blwn(), progress=False), settings)
    out = {}
    for label, scale in (('unbiased', 1.0), ('gain 1.5 % low', 0.985)):
        plant = plants[0]
        biased = [IdentifiedPlant(plant.name, AllPoleModel(scale * plant.model.b0, plant.model.a),
                                  plant.frf, plant.errors)]
        ff = folder / f'ff_{scale}.yaml'
        ff.write_text(parameter_file_text(biased, 'test', settings))
        rec = run_offline(blwn('feedforward', str(ff), 40.0, 1.2e-4, 5), progress=False)
        out[label] = (rec, first_stage_models(read_parameter_file(ff), rec.names, ff))
    return out


def in_band_gain_error(rec, model, f=3.7):
    """|G_e^-1| at ``f`` (lead included) times the measured |X_m/X_d| around it, minus 1."""
    measured = estimate_frf(rec.desired_position[:, 0], rec.measured_position[:, 0], DT,
                            4.0).band(f - 0.75, f + 0.75)
    return float(np.mean(np.abs(measured.response)) / np.abs(model.response(np.array([f])))[0]
                 - 1)


@pytest.mark.parametrize('first_stage', ['unbiased', 'gain 1.5 % low'])
@pytest.mark.parametrize('envelopes', [('lower', 'upper'), ('none', 'none')])
def test_in_band_gain_of_the_second_stage_follows_the_measured_error(first_stage_test,
                                                                     first_stage, envelopes):
    """Earthquake responses sit below 5 Hz (El Centro on case 1: 3.7 Hz). There |G_e^-1|
    must be the inverse of the measured |X_m/X_d| within 1 %, and the second stage must
    remove most of the first stage's phase error instead of trading it for amplitude."""
    rec, models = first_stage_test[first_stage]
    m, = identify_error_recording(rec, ErrorModelSettings(magnitude_envelope=envelopes[0],
                                                          phase_envelope=envelopes[1]), models)
    assert abs(in_band_gain_error(rec, m.model)) < 0.01
    structure_band = m.bands[0]
    assert structure_band.f_max == 5.0
    assert structure_band.two_stage_deg < 0.5 * structure_band.first_stage_deg
    assert m.model.lead > 0.5e-3  # what the 3rd-order G_m misses looks like a delay


def test_the_old_fit_fails_the_in_band_gain_check(first_stage_test):
    """The paper's weighting per hertz, G_e(0) fixed to 1, complex G_e = 1 above the band and
    no delay, after the old first stage: the check above can fail (it read 4 % here)."""
    rec, models = first_stage_test['gain 1.5 % low']
    m, = identify_error_recording(rec, ErrorModelSettings(
        weighting='linear', static_gain_range=0.0, out_of_band_weight=0.3, max_lead=0.0))
    assert abs(in_band_gain_error(rec, m.model)) > 0.01


def test_a_lead_is_realized_by_the_first_stage():
    """G_e's delay is absorbed by the first stage: trunc(D(s) e^{s tau}) / D(s) ~ e^{s tau} in
    the band, and a two_stage file's lead changes the feedforward exactly so."""
    from rths_compensator.error_model import lead_response
    from rths_compensator.feedforward import ModelFeedforward, lead_polynomial
    a = (3.68e6, 8.8e4, 284.0)
    tau = 1.2e-3
    np.testing.assert_allclose(lead_polynomial(a, 0.0), list(a) + [1.0])
    f = np.array([0.5, 2.0, 5.0])
    r = lead_response(a, tau, 2j * np.pi * f)
    np.testing.assert_allclose(np.angle(r), 2 * np.pi * f * tau, rtol=0.02)
    np.testing.assert_allclose(np.abs(r), 1.0, atol=1e-3)
    model = AllPoleModel(3.7e6, a)
    plain = ModelFeedforward([model], DT)
    led = ModelFeedforward([model], DT, leads=[tau])
    # u = w_x x + w_v v + ...: the lead adds tau to the velocity weight over the position's
    assert led._w_x[0] == plain._w_x[0]
    assert led._w_v[0] - plain._w_v[0] == pytest.approx(tau * plain._w_x[0], rel=1e-12)
    with pytest.raises(ValueError, match='lead'):
        ModelFeedforward([model], DT, leads=[float('nan')])


def test_log_weighting_gives_every_decade_the_same_weight():
    from rths_compensator.frequency_response import FrequencyResponse
    f = np.arange(0.25, 40.01, 0.25)
    frf = FrequencyResponse(f, np.ones_like(f, complex), np.ones_like(f))
    w = fit_weights(frf, 'log')
    decade = lambda lo: w[(f >= lo) & (f < 10 * lo)].sum()  # noqa: E731
    assert decade(0.5) == pytest.approx(decade(4.0), rel=0.1)
    assert np.all(fit_weights(frf, 'linear') == 1.0)
    with pytest.raises(ValueError, match='weighting'):
        fit_weights(frf, 'cubic')
    with pytest.raises(ValueError, match='weighting'):
        ErrorModelSettings(weighting='cubic')


def test_error_model_warnings_name_the_band():
    from rths_compensator.error_model import ErrorModelBand
    fine = ErrorModelBand(0.0, 5.0, 0.5, 0.3, 0.2, 0.1, 0.5, 2.0, 0.4, 0.3, 0.1, 0.3)
    assert error_model_warnings('a1', [fine]) == []
    phase_left = ErrorModelBand(5.0, 10.0, 0.5, 0.3, 0.2, 0.1, 0.5, 3.0, 0.4, 2.0, 0.1, 0.3)
    gain_moved = ErrorModelBand(20.0, 30.0, 0.5, 0.3, 0.2, 0.1, 0.5, 3.0, 0.4, 0.3, -3.5, 0.2)
    warnings = error_model_warnings('a1', [phase_left, gain_moved])
    assert len(warnings) == 2
    assert 'a1 5-10 Hz' in warnings[0] and 'phase error in place' in warnings[0]
    assert 'a1 20-30 Hz' in warnings[1] and '-3.50 %' in warnings[1]


def exact_error_response(specimen, dt: float, df: float, static_gain_band: float = 0.0):
    """H_e = G / G_m of a rig, exact: G the simulated plant's transfer function with
    ``specimen``, G_m the third-order fit that identification makes of it over 0.25-50 Hz
    (static gain fixed to the plant's, or, with ``static_gain_band``, to identification's
    extrapolation over (0, static_gain_band] Hz), on 0.5-40 Hz every ``df`` Hz. No noise:
    what is tested is the model structure of G_e. Returns the target, H_e and G_m."""
    from rths_compensator.error_model import envelope_target
    from rths_compensator.frequency_response import FrequencyResponse
    from rths_compensator.model_fit import all_pole_response, fit_all_pole
    num, den = ServoHydraulicPlant(ServoHydraulicParameters(), specimen, dt).transfer_function()
    f = np.arange(0.25, 50.01, df)
    g = np.polyval(num, 2j * np.pi * f) / np.polyval(den, 2j * np.pi * f)
    frf = FrequencyResponse(f, g, np.ones_like(f))
    gain = static_gain(frf, static_gain_band) if static_gain_band else float(num[-1] / den[-1])
    model = fit_all_pole(frf, 3, static_gain=gain)
    band = (f >= 0.5) & (f <= 40.0)
    h = FrequencyResponse(f[band], g[band] / all_pole_response(model, f[band]),
                          np.ones(band.sum()))
    return envelope_target(h, 'none', 'none'), h, model


def test_a_resonance_section_follows_the_specimen_mode_that_smooth_sections_smear():
    """The story's mode puts a narrow bump in H_e near 4 Hz, inside the band where the
    two-story structure responds (2.5 Hz). Sections damped at 0.3 cannot follow it and smear
    it over 0-5 Hz; one lightly damped section does, at the mode, and the fit of the band
    improves by more than half."""
    from rths_actuator_sim.specimens import base_excited_story
    from rths_compensator.error_model import error_model_bands, fit_error_model
    dt = 1 / 1024  # the two-story rig's loop (its upper story: the 4 Hz mode)
    target, h, model = exact_error_response(base_excited_story(), dt, 0.125)
    bump = h.frequency[np.argmax(np.abs(h.magnitude - 1))]
    assert 3.5 < bump < 4.5 and np.abs(h.magnitude - 1).max() > 0.05
    fits = {n: fit_error_model(target, dt, sections=2, weights=fit_weights(h, 'log'),
                               first_stage=tuple(model.a), max_lead=0.005, resonances=n)
            for n in (0, 1)}
    assert len(fits[0].sections) == 2 and len(fits[1].sections) == 3
    mode = fits[1].sections[-1]
    assert mode.z_pole < 0.2 and 3.5 < mode.w_pole / (2 * np.pi) < 4.5
    low = {n: error_model_bands(m, target, h)[0] for n, m in fits.items()}
    assert low[1].fit_vs_target_percent < 0.5 * low[0].fit_vs_target_percent
    assert low[1].two_stage_deg < 0.5 * low[0].two_stage_deg
    # at the structure's 2.5 Hz the two stages together are within 0.5 % and 0.2 deg
    i = np.argmin(np.abs(h.frequency - 2.5))
    residual = h.response[i] / fits[1].response(h.frequency[i:i + 1])[0]
    assert abs(abs(residual) - 1) < 5e-3 and abs(np.degrees(np.angle(residual))) < 0.2


def test_a_resonance_is_kept_only_where_it_helps():
    """On the benchmark rig's smooth H_e a lightly damped section lowers the cost by less
    than a tenth: the fit stays smooth."""
    from rths_compensator.error_model import fit_error_model
    target, h, model = exact_error_response(spring_mass_damper(), DT, 0.25)
    fit = fit_error_model(target, DT, sections=2, weights=fit_weights(h, 'log'),
                          first_stage=tuple(model.a), max_lead=0.005, resonances=1)
    assert len(fit.sections) == 2


def test_a_gain_step_lets_the_structures_band_keep_its_own_gain():
    """Issue 25, part 5. On the two-story rig the first stage's G_m(0), extrapolated over
    (0, 10] Hz as identification does, is bent 1 % high by the specimen's 4 Hz mode: H_e is
    0.9915 below 1.5 Hz, where most of the hybrid test's error lies. The smooth fit's
    static gain is a compromise with the band's top and leaves 0.9 % of it; a gain step
    between the structure's band and the rest halves that. On the benchmark rig's smooth
    H_e the step does not lower the cost and is not kept."""
    from rths_actuator_sim.specimens import base_excited_story
    from rths_compensator.error_model import fit_error_model
    dt = 1 / 1024
    target, h, model = exact_error_response(base_excited_story(), dt, 0.125, 10.0)
    assert model.b0 / model.a[0] > 1.005 * true_dc_gain()   # the bent extrapolation
    low = h.frequency <= 1.5
    assert abs(np.abs(h.response[low]).mean() - 0.9915) < 1e-3
    fits = {step: fit_error_model(target, dt, sections=2, weights=fit_weights(h, 'log'),
                                  first_stage=tuple(model.a), max_lead=0.005, resonances=1,
                                  gain_step=step) for step in (False, True)}
    assert fits[False].gain_step is None and fits[True].gain_step is not None
    left = {step: abs(np.abs(m.response(h.frequency[low]) / h.response[low]).mean() - 1)
            for step, m in fits.items()}
    assert left[False] > 6e-3 and left[True] < 0.6 * left[False]
    step = fits[True].gain_step   # its corners inside the band's lower half
    assert h.frequency.min() < step.w_zero / (2 * np.pi) < 20 and 1 < step.ratio < 1.031
    # its inverse is in the digital sections: the model and its inverse agree in band
    sos = fits[True].inverse_sos()
    _, inv = scipy.signal.sosfreqz(sos, worN=h.frequency[low], fs=1 / dt)
    assert np.allclose(inv * fits[True].at(2j * np.pi * h.frequency[low]) *
                       lead_response(tuple(model.a), fits[True].lead,
                                     2j * np.pi * h.frequency[low]), 1.0, atol=2e-3)
    target, h, model = exact_error_response(spring_mass_damper(), DT, 0.25, 10.0)
    smooth = fit_error_model(target, DT, sections=2, weights=fit_weights(h, 'log'),
                             first_stage=tuple(model.a), max_lead=0.005, resonances=1,
                             gain_step=True)
    assert smooth.gain_step is None


def test_the_inverse_bound_holds_for_the_digital_inverse_up_to_nyquist():
    """A measured H_e of the two-story rig (1024 Hz loop): checked at the analog frequencies
    only, the fit's bound missed what Tustin maps near Nyquist (a gain of 20 at 418 Hz,
    refused after the fit, which ended rths compare); penalized where the digital inverse
    has it, the fit is within the bound and still holds the band."""
    import json
    from pathlib import Path

    from rths_compensator.error_model import EnvelopeTarget, fit_error_model
    data = json.loads((Path(__file__).parent / 'data' /
                       'two_story_error_response_seed100.json').read_text())
    f = np.array(data['frequency'])
    h = np.array(data['real']) + 1j * np.array(data['imag'])
    s = ErrorModelSettings()
    target = EnvelopeTarget(f, (f, np.abs(h)), (f, np.angle(h)), h)
    model = fit_error_model(target, data['dt'], s.sections, s.min_damping, s.max_inverse_gain,
                            weights=np.array(data['weights']),
                            static_gain_range=s.static_gain_range,
                            out_of_band_weight=s.out_of_band_weight,
                            first_stage=tuple(data['first_stage']), max_lead=s.max_lead,
                            resonances=s.resonances,
                            resonance_min_damping=s.resonance_min_damping)
    assert model.inverse_peak_gain()[0] <= s.max_inverse_gain
    low = (f > 0) & (f <= 5.0)
    assert np.max(np.abs(model.response(f[low]) / h[low] - 1)) < 0.03
