"""Vehicle file loading and validation: every mistake is one line naming file and key."""
import copy

import pytest
import yaml

from train_rough_ros.errors import UserError
from train_rough_ros.model.vehicle import load_vehicle, vehicle_from_dict
from train_rough_ros.io.yamlio import load_yaml

from conftest import VEHICLES


def _raw():
    return load_yaml(VEHICLES / 'manchester_coach.yaml')


def test_default_vehicle_values(coach):
    assert coach.car_body.mass_kg == 32000
    assert coach.car_body.pitch_inertia_kgm2 == pytest.approx(1.97e6)
    assert coach.bogie.mass_kg == 2615 and coach.wheelset.mass_kg == 1813
    assert coach.primary.stiffness_n_per_m == pytest.approx(1.22e6)
    assert coach.secondary.damping_ns_per_m == pytest.approx(20e3)
    assert coach.contact.hertz_constant_n_per_m1p5 == pytest.approx(8.6e10)
    assert len(coach.sensors) == 8
    assert [coach.bogie_of_wheelset(j) for j in (1, 2, 3, 4)] == [1, 1, 2, 2]


def test_seed_study_layout_has_one_sensor_per_wheelset():
    v = load_vehicle(VEHICLES / 'manchester_coach_4sensors.yaml')
    assert sorted(s.wheelset for s in v.sensors) == [1, 2, 3, 4]


def test_yaml_exponent_without_dot_is_a_number(tmp_path):
    # PyYAML alone reads 4.1e5 as the string '4.1e5'; the loader must not.
    assert yaml.safe_load('x: 4.1e5')['x'] == '4.1e5'
    path = tmp_path / 'n.yaml'
    path.write_text('a: 4.1e5\nb: 1e9\nc: 8.6e10\nd: text\ne: 1.0e+9\n')
    data = load_yaml(path)
    assert data == {'a': 4.1e5, 'b': 1e9, 'c': 8.6e10, 'd': 'text', 'e': 1e9}


@pytest.mark.parametrize('edit, message', [
    (lambda d: d['car_body'].pop('mass_kg'), 'car_body.mass_kg: missing'),
    (lambda d: d['car_body'].update(mass_kg=-1), 'car_body.mass_kg: must be > 0'),
    (lambda d: d['bearing'].update(stiffness_n_per_m='stiff'), 'bearing.stiffness_n_per_m: must '
                                                               'be a number'),
    (lambda d: d['bogie'].update(mass_lb=3), 'bogie.mass_lb: unknown key'),
    (lambda d: d.update(colour='red'), 'colour: unknown key'),
    (lambda d: d['sensors'][0].update(wheelset=5), 'sensors[0].wheelset: must be 1..4'),
    (lambda d: d['sensors'][1].update(side='middle'), "sensors[1].side: must be 'left' or"),
    (lambda d: d['sensors'][1].update(name='axlebox_1_left'), 'duplicate sensor name'),
    (lambda d: d['geometry'].update(wheelset_offsets_m=[1, 2, 3, 4]), 'must decrease'),
    (lambda d: d['contact'].update(half_gauge_m=0), 'contact.half_gauge_m: must be > 0'),
    (lambda d: d['contact'].update(hertz_constant_n_per_m1p5=float('nan')), 'must be finite'),
    (lambda d: d.pop('sensors'), 'sensors: missing'),
    (lambda d: d['car_body'].update(mass_kg=None), 'car_body.mass_kg: must be a number > 0'),
    (lambda d: d['bogie'].update(mass_lb=3), 'unknown key (allowed: mass_kg, pitch_inertia'),
    (lambda d: d['sensors'][0].update(wheelset=1.5), 'sensors[0].wheelset: must be an integer'),
    (lambda d: d['primary_suspension'].update(damping_ns_per_m=-1.0),
     'primary_suspension.damping_ns_per_m: must be >= 0'),
])
def test_bad_vehicle_is_one_line_naming_the_key(edit, message):
    data = copy.deepcopy(_raw())
    edit(data)
    with pytest.raises(UserError) as info:
        vehicle_from_dict(data, source='bad.yaml')
    text = str(info.value)
    assert text.startswith('bad.yaml: ') and message in text and '\n' not in text


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(UserError, match='file not found'):
        load_vehicle(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('car_body: [1, 2\n')
    with pytest.raises(UserError, match='not valid YAML'):
        load_vehicle(bad)


def test_an_undamped_element_is_allowed():
    data = copy.deepcopy(_raw())
    data['primary_suspension']['damping_ns_per_m'] = 0
    assert vehicle_from_dict(data).primary.damping_ns_per_m == 0.0


def test_sensor_lists_from_elsewhere_are_checked_alike():
    """The node's sensor parameters go through the same check as the file's list."""
    from train_rough_ros.model.vehicle import sensors_from_list
    entries = [{'name': 'a', 'wheelset': 1, 'side': 'left'},
               {'name': 'a', 'wheelset': 2, 'side': 'left'}]
    with pytest.raises(UserError, match="node: sensors\\[1\\].name: duplicate sensor name 'a'"):
        sensors_from_list(entries, 'node')
    assert [s.axle_box_index for s in sensors_from_list(entries[:1], 'node')] == [0]


def test_rail_of_wheel_follows_the_wheel_order(coach):
    from train_rough_ros.model.vehicle import rail_of_wheel
    assert [rail_of_wheel(w) for w in range(8)] == [n.split('_')[1] for n in coach.wheel_names()]
    assert rail_of_wheel(0) == 'left' and rail_of_wheel(7) == 'right'
