"""`rths validate` on the nominal plant: every stage runs from recordings, the report is
complete, the console says it, and the adaptive stage is never worse than the two stages it
wraps."""
import contextlib
import io
import json

import numpy as np
import pytest
from rths_bringup.validate import ValidationSettings, _index_page, plant_notes, \
    run_validation, summary_text
from rths_compensator.parameters import read_parameter_file

CASES = ['W10', 'W20', 'W30', 'W40', 'C10', 'C20', 'C30', 'C40']


@pytest.fixture(scope='module')
def validation(tmp_path_factory):
    """The default validation with shorter tracking tests and closed-loop check, with what it
    printed."""
    out = tmp_path_factory.mktemp('validate')
    console = io.StringIO()
    with contextlib.redirect_stderr(console):
        results = run_validation(ValidationSettings(closed_loop_duration=8.0, case_duration=6.0),
                                 out)
    return out, results, console.getvalue()


def test_validation_writes_the_report_and_says_it_on_the_console(validation):
    out, results, console = validation
    assert 'tracking tests: RMSE %' in console and 'closed loop (benchmark case 1' in console
    for case in CASES:
        row, = [line for line in console.splitlines() if line.startswith(case + ' ')]
        rmse = results['cases'][case]['two_stage']['normalized_rms_error_percent']
        assert f'{rmse:.2f}' in row
    for method, v in results['closed_loop'].items():
        row, = [line for line in console.splitlines() if line.startswith(f'  {method} ')]
        assert f'{v["criteria"]["J4"]:.2f}' in row
    for warning in results['warnings']:   # the identification's at least, here
        assert f'WARNING: {warning}' in console
    assert any(w.startswith('error model: ') for w in results['warnings'])
    for name in ('index.html', 'results.json', 'plant_bode.png', 'error_model.png',
                 'cases_frequency_response.png', 'cases_synchronization.png',
                 'feedforward.yaml', 'two_stage.yaml'):
        assert (out / name).is_file(), name
    two_stage = read_parameter_file(out / 'two_stage.yaml')
    assert two_stage['algorithm'] == 'two_stage'
    assert two_stage['second_stage.actuator_1.dt'] == ValidationSettings().dt   # its rate
    assert two_stage['rig.name'] == 'simulated spring_mass_damper'
    assert list(json.loads((out / 'results.json').read_text())['cases']) == CASES
    # every test left its recording behind: 2 identification tests, 8 x 4 cases, 4 closed
    assert len(list((out / 'tests').glob('*/recording/segment_0000/metadata.yaml'))) == 38
    for case in results['cases'].values():
        for m in case.values():
            assert np.isfinite(m['normalized_rms_error_percent'])
    closed = results['closed_loop']
    assert set(closed) == {'feedforward', 'two_stage', 'adaptive_two_stage', 'two_stage_lqi'}
    assert all(v['normalized_rms_error_percent'] < 20 for v in closed.values())
    for v in closed.values():  # the simulated rig records its truth: scored against it too
        assert v['criteria']['J2true'] < v['criteria']['J2']
    page = (out / 'index.html').read_text()
    assert 'W30' in page and 'true RMSE' in page and 'J2true' in page
    assert all(w.split(':')[0] in page for w in results['warnings'])
    error_model, = results['error_model'].values()
    assert error_model['bands'][0]['f_max'] == 5.0 and error_model['lead_s'] >= 0


def test_a_plant_realized_otherwise_than_asked_is_said_first_and_last(validation, tmp_path):
    """A transport delay of 1.23 sub-steps is realized as 1 (issue 22, part 4): the note is
    in validate's notes, printed at the start and in the summary, and on the page."""
    _, results, _ = validation
    notes = plant_notes(ValidationSettings(plant={'transport_delay': 3.0e-4}))
    assert len(notes) == 1 and 'transport_delay 0.3 ms is 1.229 steps' in notes[0]
    assert plant_notes(ValidationSettings()) == [] == results['notes']
    said = {**results, 'notes': notes}
    assert f'note: {notes[0]}' in summary_text(said)
    _index_page(said, tmp_path)
    assert 'transport_delay 0.3 ms' in (tmp_path / 'index.html').read_text()


def test_on_the_nominal_plant_the_adaptive_stage_is_never_worse_than_the_two_stages(
        validation):
    """The paper's eight tracking cases as rths validate runs them (issue 22, part 6): the
    adaptive correction is no worse than the two fixed stages it wraps by more than 2 % of
    their RMSE in any case, measured and against the plant's truth. Before, W30 and C30 were
    1.24 and 1.40 times two_stage's measured RMSE (its correction acted where it had not
    fitted), W20 and C20 1.03 and 1.07."""
    _, results, _ = validation
    assert list(results['cases']) == CASES
    for case, by_method in results['cases'].items():
        fixed, adaptive = by_method['two_stage'], by_method['adaptive_two_stage']
        for key in ('normalized_rms_error_percent', 'normalized_rms_error_percent_true'):
            assert adaptive[key] <= 1.02 * fixed[key], (case, key, adaptive[key], fixed[key])
    # where the motion is inside its band it still corrects what the fixed stages leave
    for case in ('W10', 'C10'):
        by_method = results['cases'][case]
        assert by_method['adaptive_two_stage']['normalized_rms_error_percent_true'] < \
            0.8 * by_method['two_stage']['normalized_rms_error_percent_true']
