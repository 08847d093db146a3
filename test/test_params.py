"""estimation/params.py: defaults, validation in one line naming file and key, layering."""
from dataclasses import fields, replace

import pytest

from conftest import ROOT
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.params import (EstimatorParams, load_params,
                                               params_from_dict)

SOURCE = 'my_estimator.yaml'


def test_defaults():
    params = EstimatorParams()
    assert (params.model, params.track, params.filter) == ('reduced', 'rigid', 'steady_state')
    assert params.q_p_m2 == 1e-11 and params.bin_m == 0.01 and params.max_gap_m == 0.25
    assert params.longest_wavelength_m == 3.0 and params.shortest_wavelength_m is None
    assert params.chainage_source == 'distance' and params.scale_calibration is True
    assert params_from_dict({}) == params and params_from_dict(None) == params
    # The committed parameter file states every parameter, at its default.
    assert load_params(ROOT / 'config' / 'estimator.yaml') == params


def test_values_are_taken_and_numbers_become_floats():
    params = params_from_dict({'bin_m': 1, 'q_x': 0, 'start_chainage_m': -250.0,
                               'r_mps2_sq': None, 'filter': 'time_varying',
                               'chainage_source': 'speed', 'scale_calibration': False})
    assert params.bin_m == 1.0 and isinstance(params.bin_m, float)
    assert params.q_x == 0.0 and params.start_chainage_m == -250.0      # zero, sign allowed
    assert params.filter == 'time_varying' and params.chainage_source == 'speed'
    assert params.scale_calibration is False and params.r_mps2_sq is None


def test_base_keeps_what_the_data_do_not_name():
    base = replace(EstimatorParams(), q_p_m2=1e-9, chainage_source='speed')
    params = params_from_dict({'bin_m': 0.02}, base=base)
    assert (params.q_p_m2, params.chainage_source, params.bin_m) == (1e-9, 'speed', 0.02)
    assert params_from_dict({'q_p_m2': 1e-12}, base=base).q_p_m2 == 1e-12
    # The cross-check applies to the merged result: the base's long end, the data's short end.
    with pytest.raises(UserError, match='shortest_wavelength_m'):
        params_from_dict({'shortest_wavelength_m': 2.5},
                         base=replace(EstimatorParams(), longest_wavelength_m=2.0))


def _one_line_error(data):
    with pytest.raises(UserError) as info:
        params_from_dict(data, source=SOURCE)
    message = str(info.value)
    assert '\n' not in message and message.startswith(f'{SOURCE}: ')
    return message


@pytest.mark.parametrize('data, words', [
    ({'q_pm2': 1e-11}, ['q_pm2', 'unknown']),
    ({'q_p_m2': -1.0}, ['q_p_m2', '> 0', '-1']),
    ({'q_p_m2': 0.0}, ['q_p_m2', '> 0']),
    ({'bin_m': 'abc'}, ['bin_m', 'number', 'abc']),
    ({'bin_m': True}, ['bin_m', 'number']),                   # YAML yes is not a number
    ({'max_gap_m': float('nan')}, ['max_gap_m', 'finite']),
    ({'gap_reset_s': float('inf')}, ['gap_reset_s', 'finite']),
    ({'filter': 'kalman'}, ['filter', 'steady_state', 'time_varying', 'kalman']),
    ({'chainage_source': 'gps'}, ['chainage_source', 'speed', 'gps']),
    ({'scale_calibration': 'yes'}, ['scale_calibration', 'true or false']),
    ({'shortest_wavelength_m': 3.0}, ['shortest_wavelength_m', 'longest_wavelength_m']),
    ({'track': 5}, ['track']),
])
def test_a_bad_value_is_one_line_naming_file_and_key(data, words):
    message = _one_line_error(data)
    assert all(word in message for word in words), message


def test_an_unknown_track_is_one_line():
    with pytest.raises(UserError) as info:
        params_from_dict({'track': 'gravel'}, source=SOURCE)
    assert '\n' not in str(info.value) and 'gravel' in str(info.value)


def test_load_params_names_the_file_and_accepts_a_section(tmp_path):
    path = tmp_path / 'estimator.yaml'
    path.write_text('estimator:\n  q_p_m2: 2.0e-12\n  model: full\n')
    params = load_params(path)
    assert params.q_p_m2 == 2e-12 and params.model == 'full'
    path.write_text('q_p_m2: 1.0e-11\nbin_mm: 10\n')
    with pytest.raises(UserError) as info:
        load_params(path)
    assert str(info.value).startswith(f'{path}: bin_mm') and '\n' not in str(info.value)


def test_every_parameter_carries_a_unit_or_is_a_choice():
    """Names carry units (the style rule); the exceptions are choices, flags and q_x."""
    unitless = {'model', 'track', 'filter', 'discretization', 'chainage_source',
                'scale_calibration', 'q_x', 'calibration', 'other_rail_equalizer',
                'wheel_separation'}
    units = ('_m', '_m2', '_s', '_hz', '_mps', '_mps2_sq')
    for field in fields(EstimatorParams):
        assert field.name in unitless or field.name.endswith(units), field.name
