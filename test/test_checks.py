"""The one validation helper: numbers with ranges, choices, keys; one line naming file and key."""
import pytest

from train_rough_ros.checks import check_bool, check_choice, check_keys, check_number
from train_rough_ros.errors import UserError


def _message(call, *args, **kwargs) -> str:
    with pytest.raises(UserError) as info:
        call(*args, **kwargs)
    text = str(info.value)
    assert '\n' not in text
    return text


def test_numbers_in_range_come_back_as_floats():
    assert check_number(3, key='k', source='f.yaml', low=0, low_open=True) == 3.0
    assert isinstance(check_number(3, key='k', source='f.yaml'), float)
    assert check_number(0, key='k', source='f.yaml', low=0) == 0.0
    assert check_number(-2.5, key='k', source='f.yaml') == -2.5
    assert check_number('4.1e5', key='k', source='f.yaml') == 4.1e5     # a typed ROS string
    assert check_number(10000, key='k', source='f.yaml', low=500, high=10000) == 10000.0


@pytest.mark.parametrize('value, kwargs, expected', [
    ('abc', dict(low=0, low_open=True), "f.yaml: a.b: must be a number > 0, got 'abc'"),
    (True, dict(low=0, low_open=True), 'f.yaml: a.b: must be a number > 0, got True'),
    (None, {}, 'f.yaml: a.b: must be a number, got None'),
    ([1.0], {}, 'f.yaml: a.b: must be a number, got [1.0]'),
    (float('nan'), {}, 'f.yaml: a.b: must be finite, got nan'),
    (float('-inf'), dict(low=0), 'f.yaml: a.b: must be finite, got -inf'),
    ('inf', {}, "f.yaml: a.b: must be finite, got 'inf'"),
    (0, dict(low=0, low_open=True), 'f.yaml: a.b: must be > 0, got 0'),
    (-1, dict(low=0), 'f.yaml: a.b: must be >= 0, got -1'),
    (100.0, dict(low=500, high=10000), 'f.yaml: a.b: must be within 500..10000, got 100'),
    (2.0, dict(high=1), 'f.yaml: a.b: must be <= 1, got 2'),
    (1.5, dict(low=0, low_open=True, high=1), 'f.yaml: a.b: must be > 0 and <= 1, got 1.5'),
])
def test_bad_numbers_name_file_key_range_and_value(value, kwargs, expected):
    assert _message(check_number, value, key='a.b', source='f.yaml', **kwargs) == expected


def test_integers():
    assert check_number(3.0, key='n', source='s', integer=True, low=1) == 3
    assert isinstance(check_number(3.0, key='n', source='s', integer=True), int)
    assert _message(check_number, 2.5, key='n', source='s', integer=True) == \
        's: n: must be an integer, got 2.5'
    assert _message(check_number, 'x', key='n', source='s', integer=True, low=1) == \
        "s: n: must be an integer >= 1, got 'x'"
    assert _message(check_number, 5, key='n', source='s', integer=True, low=1, high=4) == \
        's: n: must be 1..4, got 5'


def test_booleans():
    assert check_bool(False, key='b', source='s') is False
    assert _message(check_bool, 1, key='b', source='s') == 's: b: must be true or false, got 1'


def test_choices_list_what_is_allowed():
    assert check_choice('left', key='side', source='s', choices=('left', 'right')) == 'left'
    assert _message(check_choice, 'middle', key='side', source='s', choices=('left', 'right')) \
        == "s: side: must be 'left' or 'right', got 'middle'"
    assert _message(check_choice, 3, key='m', source='s', choices=('a', 'b', 'c')) == \
        "s: m: must be one of 'a', 'b', 'c', got 3"


def test_keys_unknown_lists_the_allowed_and_missing_names_the_key():
    data = {'mass_kg': 1.0}
    assert check_keys(data, allowed=('mass_kg', 'pitch_kgm2'), required=('mass_kg',),
                      source='s') is data
    assert _message(check_keys, {'mass_lb': 1}, allowed=('mass_kg', 'pitch_kgm2'),
                    source='s', section='bogie') == \
        's: bogie.mass_lb: unknown key (allowed: mass_kg, pitch_kgm2)'
    assert _message(check_keys, {'x': 1}, allowed=('y',), source='s', noun='parameter') == \
        's: x: unknown parameter (allowed: y)'
    assert _message(check_keys, {}, allowed=('a', 'b'), required=('b',), source='s',
                    section='c') == 's: c.b: missing'
    assert _message(check_keys, [1, 2], allowed=('a',), source='s', section='c') == \
        's: c: expected a mapping'
    assert _message(check_keys, 'text', allowed=('a',), source='s') == 's: expected a mapping'
