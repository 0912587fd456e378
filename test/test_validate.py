"""A reduced `rths validate`: every stage runs from recordings and the report is complete."""
import json

import numpy as np
from rths_bringup.validate import ValidationSettings, run_validation
from rths_compensator.parameters import read_parameter_file


def test_reduced_validation_writes_the_report_and_says_it_on_the_console(tmp_path, capsys):
    # a transport delay of 1.23 sub-steps: realized as 1, which must be said (issue 22, 4)
    plant = {'transport_delay': 3.0e-4}  # over validate's own plant: noise, seed 2 kept
    settings = ValidationSettings(identification_duration=12.0, error_model_duration=12.0,
                                  case_duration=4.0, closed_loop_duration=8.0,
                                  identification={'segment': 2.0}, error_model={'segment': 2.0},
                                  cases=('W10', 'W30'), plant=plant)
    results = run_validation(settings, tmp_path)
    console = capsys.readouterr().err
    assert 'tracking tests: RMSE %' in console and 'closed loop (benchmark case 1' in console
    for case in ('W10', 'W30'):
        row, = [line for line in console.splitlines() if line.startswith(case + ' ')]
        rmse = results['cases'][case]['two_stage']['normalized_rms_error_percent']
        assert f'{rmse:.2f}' in row
    for method, v in results['closed_loop'].items():
        row, = [line for line in console.splitlines() if line.startswith(f'  {method} ')]
        assert f'{v["criteria"]["J4"]:.2f}' in row
    assert any('transport_delay 0.3 ms is 1.229' in n for n in results['notes'])
    for note in results['notes']:
        assert f'note: {note}' in console
    for warning in results['warnings']:
        assert f'WARNING: {warning}' in console
    if not results['warnings']:
        assert 'no warnings' in console
    for name in ('index.html', 'results.json', 'plant_bode.png', 'error_model.png',
                 'cases_frequency_response.png', 'cases_synchronization.png',
                 'feedforward.yaml', 'two_stage.yaml'):
        assert (tmp_path / name).is_file(), name
    two_stage = read_parameter_file(tmp_path / 'two_stage.yaml')
    assert two_stage['algorithm'] == 'two_stage'
    assert two_stage['second_stage.actuator_1.dt'] == settings.dt   # its sections' rate
    assert json.loads((tmp_path / 'results.json').read_text())['cases'].keys() == {'W10', 'W30'}
    # every test left its recording behind
    assert len(list((tmp_path / 'tests').glob('*/recording/segment_0000/metadata.yaml'))) == 11
    for case in results['cases'].values():
        for m in case.values():
            assert np.isfinite(m['normalized_rms_error_percent'])
            assert m['limited_steps'] == 0
    closed = results['closed_loop']
    assert set(closed) == {'feedforward', 'two_stage', 'adaptive_two_stage'}
    assert all(v['normalized_rms_error_percent'] < 20 for v in closed.values())
    for v in closed.values():  # the simulated rig records its truth: scored against it too
        assert v['criteria']['J2true'] < v['criteria']['J2']
    page = (tmp_path / 'index.html').read_text()
    assert 'W30' in page and 'true RMSE' in page and 'J2true' in page
    assert 'transport_delay 0.3 ms' in page
    error_model, = results['error_model'].values()
    assert error_model['bands'][0]['f_max'] == 5.0 and error_model['lead_s'] >= 0


def test_on_the_nominal_plant_the_adaptive_stage_is_never_worse_than_the_two_stages(tmp_path):
    """The paper's eight tracking cases as rths validate runs them (issue 22, part 6): the
    adaptive correction is no worse than the two fixed stages it wraps by more than 2 % of
    their RMSE in any case, measured and against the plant's truth. Before, W30 and C30 were
    1.24 and 1.40 times two_stage's measured RMSE (its correction acted where it had not
    fitted), W20 and C20 1.03 and 1.07."""
    results = run_validation(ValidationSettings(closed_loop_duration=8.0), tmp_path)
    assert list(results['cases']) == ['W10', 'W20', 'W30', 'W40', 'C10', 'C20', 'C30', 'C40']
    for case, by_method in results['cases'].items():
        fixed, adaptive = by_method['two_stage'], by_method['adaptive_two_stage']
        for key in ('normalized_rms_error_percent', 'normalized_rms_error_percent_true'):
            assert adaptive[key] <= 1.02 * fixed[key], (case, key, adaptive[key], fixed[key])
    # where the motion is inside its band it still corrects what the fixed stages leave
    for case in ('W10', 'C10'):
        by_method = results['cases'][case]
        assert by_method['adaptive_two_stage']['normalized_rms_error_percent_true'] < \
            0.8 * by_method['two_stage']['normalized_rms_error_percent_true']
