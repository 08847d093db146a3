"""The simulator's wheels (issue #16 item 1): profiles, flats, radii, the contact, the truth."""
from dataclasses import replace

import numpy as np
import pytest
import yaml

from train_rough_ros.errors import UserError
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario, scenario_from_dict, Sensors
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.sim.wheels import (
    flat_depth_m, make_wheel, make_wheels, periodic_envelope, Polygon, RandomPolygons,
    read_wheel_truth, TreadRoughness, WheelFlat, WheelsSpec)

from conftest import ROOT

QUIET = Sensors(noise_std_mps2=0.0, bias_std_mps2=0.0)
R_M = 0.46


def _short(**changes):
    base = replace(load_scenario('default'), length_m=60.0, defects=())
    return replace(base, **changes)


def test_tread_roughness_is_periodic_on_the_wheels_own_circumference():
    spec = WheelsSpec(roughness=TreadRoughness(level_offset_db=0.0), radius_spread_m=2e-3)
    wheels = make_wheels(spec, R_M, 0.001)
    radii = np.array([w.radius_m for w in wheels])
    assert np.ptp(radii) > 1e-3 and np.all(np.abs(radii - R_M) <= 2e-3)
    for wheel in wheels:
        n = len(wheel.s_m)
        assert wheel.s_m[1] * n == pytest.approx(2 * np.pi * wheel.radius_m, rel=1e-12)
        assert abs(wheel.s_m[1] - 0.001) < 0.001 / n       # about 1 mm, closing exactly
        # Periodic: the spectrum has only whole orders, so a shift by one circumference (in
        # the Fourier sense, the wrap) is seamless: the jump across it is a typical step.
        steps = np.abs(np.diff(np.append(wheel.profile_m, wheel.profile_m[0])))
        assert steps[-1] < 5 * np.median(steps)
        assert np.std(wheel.profile_m) > 1e-6
    # Its own stream: another wheel's roughness is another profile.
    assert np.corrcoef(wheels[0].profile_m[:2800], wheels[1].profile_m[:2800])[0, 1] < 0.5


def test_a_polygon_is_its_wheels_largest_harmonic_and_replaces_the_random_one():
    spec = WheelsSpec(roughness=TreadRoughness(-6.0, longest_m=0.5),
                      random_polygons=RandomPolygons(1, 20, 1e-6, 5e-6),
                      polygons=(Polygon(wheel=2, order=18, amplitude_m=30e-6, phase_rad=1.0),))
    wheels = make_wheels(spec, R_M, 0.001)
    order, amplitude = wheels[2].dominant_order()
    assert order == 18
    # The roughness adds ~1 um at order 18; the random order-18 polygon (<= 5 um) is replaced.
    assert amplitude == pytest.approx(30e-6, abs=2e-6)
    assert all(w.dominant_order()[1] < 11e-6 for w in wheels if w.wheel != 2)   # 5 + 5 um
    # Order 18 given as 0 on wheel 2: only the tread roughness is left there (random: >= 1 um).
    silent = replace(spec, polygons=(Polygon(wheel=2, order=18, amplitude_m=0.0),))
    random = replace(spec, polygons=())
    without = make_wheels(silent, R_M, 0.001)[2].harmonics_m()[18]
    with_random = make_wheels(random, R_M, 0.001)[2].harmonics_m()[18]
    roughness_only = make_wheels(replace(spec, polygons=(), random_polygons=None), R_M,
                                 0.001)[2].harmonics_m()[18]
    assert without == pytest.approx(roughness_only, rel=1e-9)
    assert abs(with_random - roughness_only) > 0.2e-6


def test_a_flat_has_the_depth_of_its_chord_and_rides_on_its_corners():
    length, position = 0.05, 1.2345
    wheel = make_wheel(WheelsSpec(flats=(WheelFlat(0, length, position),)), 0, R_M, 0.0005)
    depth = R_M - np.sqrt(R_M ** 2 - (length / 2) ** 2)
    assert flat_depth_m(length, R_M) == pytest.approx(depth, rel=1e-12)
    assert depth == pytest.approx(length ** 2 / (8 * R_M), rel=2e-3)      # not L^2 / 16R
    u = wheel.s_m - position
    inside = np.abs(u) < 0.02
    # The plane's radial deviation, and what the contact sees: the wheel pivots on a corner.
    chord = -((length / 2) ** 2 - u ** 2) / (2 * R_M)
    pivot = -(length / 2 - np.abs(u)) ** 2 / (2 * R_M)
    assert np.abs(wheel.profile_m[inside] - chord[inside]).max() < 2e-6
    # The corner lies between grid points: the pivot is off by up to slope x grid step.
    assert np.abs(wheel.contact_m[inside] - pivot[inside]).max() < length / (2 * R_M) * 0.0005
    assert np.abs(wheel.contact_m[inside] - chord[inside]).max() > 1e-4
    assert wheel.profile_m.min() == pytest.approx(-depth, abs=1e-7)
    assert np.all(wheel.profile_m[np.abs(u) > length / 2 + 1e-3] == 0.0)
    assert [f.s_m for f in wheel.flats] == [position] and wheel.flats[0].depth_m == depth


def test_the_periodic_envelope_wraps_round_the_wheel():
    profile = np.zeros(1000)
    profile[0] = 1e-4                      # a bump at s = 0 is felt just before the seam too
    out = periodic_envelope(profile, 0.001, R_M)
    assert out[-1] == pytest.approx(1e-4 - 0.001 ** 2 / (2 * R_M))
    assert out[1] == pytest.approx(out[-1])


def test_the_axle_box_rings_at_the_polygon_order_times_v_over_c():
    v, order = 20.0, 18
    spec = WheelsSpec(polygons=(Polygon(wheel=2, order=order, amplitude_m=5e-6),),
                      radius_offsets_m=(0, 0, 1.5e-3, 0, 0, 0, 0, 0))
    result = simulate(_short(length_m=80.0, random_roughness=False, sensors=QUIET,
                             run_in_m=5.0, wheels=spec))
    c = result.wheels[2].circumference_m
    fs = result.scenario.sensors.rate_hz
    accel = result.accel_mps2[int(0.5 * fs):, :] - np.mean(result.accel_mps2[int(0.5 * fs):, :],
                                                           axis=0)
    spectrum = np.abs(np.fft.rfft(accel * np.hanning(len(accel))[:, None], axis=0))
    f = np.fft.rfftfreq(len(accel), 1 / fs)
    peak_hz = f[np.argmax(spectrum[:, 2])]
    assert peak_hz == pytest.approx(order * v / c, abs=f[1])
    # 1.5 mm on the radius moves the line by 0.3 %: the nominal wheel's line is off by > 1 bin.
    assert abs(order * v / (2 * np.pi * R_M) - peak_hz) > 0.25
    assert spectrum[:, 2].max() > 20 * spectrum[:, 4].max()     # a wheel of another axle


def _flat_scenario(length_m=60.0):
    spec = WheelsSpec(roughness=TreadRoughness(-6.0, 0.5), flats=(WheelFlat(4, 0.05, 1.0),),
                      radius_spread_m=1e-3)
    return _short(length_m=length_m, wheels=spec)


def test_a_flat_strikes_once_per_revolution_through_the_nonlinear_contact(tmp_path):
    result = simulate(_flat_scenario())
    wheel = result.wheels[4]
    strikes = [start for w, start, _ in result.contact_loss_intervals if w == 4]
    lost = result.contact_loss_per_wheel
    # The flat's wheel bounces; its axle's other wheel rocks (roll), the others hardly move.
    assert lost[4] > 0.05 and lost[5] < 0.02 and max(lost[[0, 1, 2, 3, 6, 7]]) < 0.003
    first = wheel.first_strike_chainage_m(wheel.flats[0])
    assert first == pytest.approx(result.vehicle.wheelset_offsets_m[2] + 1.0)
    # The wheel leaves the rail as the flat's leading corner passes, at each revolution.
    expected = first + wheel.circumference_m * np.arange(int(50 / wheel.circumference_m))
    for x in expected[2:]:
        assert min(abs(np.array(strikes) - x)) < 0.03


def test_truth_files_parse_back(tmp_path):
    result = simulate(_flat_scenario(length_m=20.0))
    write_simulation(result, tmp_path / 'bag')
    truth = tmp_path / 'bag' / 'truth'
    wheels = read_wheel_truth(truth)
    assert [w.wheel for w in wheels] == list(range(8))
    for got, made in zip(wheels, result.wheels):
        assert got.rail == made.rail and got.radius_m == pytest.approx(made.radius_m, abs=1e-7)
        assert got.circumference_m == pytest.approx(made.circumference_m, abs=1e-6)
        assert np.allclose(got.s_m, made.s_m, atol=1e-6)
        assert np.allclose(got.profile_m, made.profile_m, atol=1e-9, rtol=1e-4)
        assert got.dominant_order == made.dominant_order()[0]
    assert [len(w.flats) for w in wheels] == [0, 0, 0, 0, 1, 0, 0, 0]
    flat = wheels[4].flats[0]
    assert flat['rail'] == 'left' and flat['length_m'] == 0.05
    assert flat['depth_m'] == pytest.approx(flat_depth_m(0.05, result.wheels[4].radius_m),
                                            rel=1e-4)
    scenario = yaml.safe_load((truth / 'scenario.yaml').read_text())
    again = scenario_from_dict({k: v for k, v in scenario.items() if k != 'run'})
    assert again.wheels == result.scenario.wheels
    # The rail truth stays the rail's: no wheel in roughness.csv.
    rail = np.loadtxt(truth / 'roughness.csv', delimiter=',', skiprows=1)
    assert np.allclose(rail[:, 1], np.interp(rail[:, 0], result.rails.x_m,
                                             result.rails.rail_m[0]), atol=1e-9)


def test_without_wheels_the_run_is_bit_identical_and_the_truth_has_no_wheels(tmp_path):
    scenario = _short(length_m=30.0)
    before = simulate(scenario)
    assert scenario.wheels is None and before.wheels is None
    # Round wheels of the nominal radius add exactly zero: the same bits as without.
    round_wheels = simulate(replace(scenario, wheels=WheelsSpec()))
    assert np.array_equal(before.accel_mps2, round_wheels.accel_mps2)
    rough = simulate(replace(scenario, wheels=WheelsSpec(roughness=TreadRoughness())))
    assert not np.array_equal(before.accel_mps2, rough.accel_mps2)
    write_simulation(before, tmp_path / 'bag')
    truth = tmp_path / 'bag' / 'truth'
    assert not (truth / 'wheels.csv').exists() and read_wheel_truth(truth) == []
    assert 'wheels' not in yaml.safe_load((truth / 'scenario.yaml').read_text())


def _default():
    return yaml.safe_load((ROOT / 'config' / 'scenarios' / 'wheel_flats.yaml').read_text())


@pytest.mark.parametrize('edit, message', [
    (lambda d: d.update(wheels=5), 'wheels: must be a mapping'),
    (lambda d: d['wheels'].update(colour='red'), 'wheels.colour: unknown key'),
    (lambda d: d['wheels'].pop('radius_spread_m') and d['wheels'].update(
        radius_offsets_m=[0.0] * 7), 'wheels.radius_offsets_m: must be a list of 8 offsets'),
    (lambda d: d['wheels'].update(radius_offsets_m=[0.0] * 8),
     'wheels.radius_spread_m: give radius_offsets_m or radius_spread_m, not both'),
    (lambda d: d['wheels'].update(radius_spread_m=-1e-3), 'wheels.radius_spread_m: must be'),
    (lambda d: d['wheels']['roughness'].update(level_offset_db='loud'),
     'wheels.roughness.level_offset_db: must be a number'),
    (lambda d: d['wheels']['roughness'].update(shortest_m=0.6),
     'wheels.roughness.shortest_m: must be < longest_m'),
    (lambda d: d['wheels']['random_polygons'].update(min_order=30),
     'wheels.random_polygons.min_order: must be <= max_order'),
    (lambda d: d['wheels']['random_polygons'].update(max_amplitude_m=0.0),
     'wheels.random_polygons.max_amplitude_m: must be'),
    (lambda d: d['wheels']['polygons'][0].update(wheel=8), 'wheels.polygons[0].wheel: must be'),
    (lambda d: d['wheels']['polygons'][0].update(order=2.5),
     'wheels.polygons[0].order: must be an integer'),
    (lambda d: d['wheels']['polygons'][0].pop('amplitude_m'),
     'wheels.polygons[0].amplitude_m: missing'),
    (lambda d: d['wheels']['flats'][1].update(length_m=0.2), 'wheels.flats[1].length_m: must be'),
    (lambda d: d['wheels']['flats'][1].update(side='left'), 'wheels.flats[1].side: unknown'),
    (lambda d: d['wheels'].update(flats={'wheel': 1}), 'wheels.flats: expected a list'),
])
def test_bad_wheels_are_one_line_errors(edit, message):
    data = _default()
    edit(data)
    with pytest.raises(UserError, match=message.replace('[', r'\[').replace(']', r'\]')) as err:
        scenario_from_dict(data, source='bad.yaml')
    assert str(err.value).startswith('bad.yaml: ') and '\n' not in str(err.value)


def test_wheel_scenarios_ship_and_keep_their_promises():
    for name in ('wheels', 'wheels_fast', 'wheels_4sensors', 'wheels_4sensors_fast',
                 'wheel_flats'):
        scenario = load_scenario(name)
        assert scenario.wheels is not None and scenario.wheels.radius_spread_m == 1e-3
        wheels = make_wheels(scenario.wheels, R_M, scenario.profile_dx_m)
        # The order-18 polygon on wheel 2 is its largest harmonic among the orders an axle box
        # resolves (from 6 up; order 1, the eccentricity, may be larger).
        assert wheels[2].dominant_order(min_order=6)[0] == 18
    flats = load_scenario('wheel_flats').wheels.flats
    assert {f.wheel % 2 for f in flats} == {0, 1}                 # one on each rail
    assert sorted(f.length_m for f in flats) == [0.035, 0.05]
    assert load_scenario('wheels_4sensors').vehicle == 'manchester_coach_4sensors.yaml'
