"""The simulator makes a fleet (issue #14, item 6): ``sim/fleet.py``, ``simulate-fleet``.

A 160 m line and four passes of two coaches, both ways, at 30 m/s (5 s each): the fleet
file's validation, the same rails met the other way, the growing section, the grinding and
the squat on the passes' own truth, and the bag list ``train-rough batch`` reads.
"""
import copy
import csv
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest
import yaml

from train_rough_ros.analysis.spectra import iso3095_level_db, third_octave_levels_db
from train_rough_ros.app.cli import main
from train_rough_ros.errors import UserError
from train_rough_ros.fleet.batch import Job, read_list
from train_rough_ros.sim.fleet import _margin_m, fleet_from_dict, LineRails, load_fleet, \
    pass_rails, simulate_fleet, to_line_m, to_line_rail
from train_rough_ros.sim.rails import RAILS
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import rail_span_m, simulate

TINY = {
    'name': 'tiny', 'description': 'test fleet',
    'line': {'name': 'tiny', 'length_m': 160.0, 'roughness_seed': 5, 'smooth_ends_m': 16.0,
             'run_in_m': 5.0},
    'start_date': '2025-01-01T08:00:00Z',
    'vehicles': [{'name': 'coach8', 'file': 'manchester_coach.yaml', 'speed_mps': 30.0},
                 {'name': 'coach4', 'file': 'manchester_coach_4sensors.yaml',
                  'speed_mps': 30.0}],
    'passes': [
        {'date': '2025-01-01T08:00:00Z', 'vehicle': 'coach8', 'direction': 'increasing',
         'offset_m': 3.0, 'scale_error': 0.004},
        {'date': '2025-05-02T08:00:00Z', 'vehicle': 'coach4', 'direction': 'decreasing',
         'offset_m': -4.5, 'scale_error': -0.003},
        {'date': '2025-09-01T08:00:00Z', 'vehicle': 'coach8', 'direction': 'decreasing',
         'offset_m': 2.0},
        {'date': '2026-01-01T08:00:00Z', 'vehicle': 'coach4', 'direction': 'increasing',
         'offset_m': -1.0}],
    'growth': [{'from_m': 45.0, 'to_m': 95.0, 'shortest_m': 0.05, 'longest_m': 0.10,
                'level_db': -3.0, 'db_per_year': 3.0, 'transition_m': 2.0, 'seed': 4}],
    'grinding': [{'date': '2025-07-01', 'from_m': 105.0, 'to_m': 130.0, 'db': -10.0,
                  'transition_m': 1.0}],
    'defects': [{'chainage_m': 30.0, 'rail': 'right', 'kind': 'squat', 'depth_m': 0.5e-3,
                 'length_m': 0.05, 'appears': '2025-04-01', 'depth_per_year_m': 1.0e-3},
                {'chainage_m': 38.0, 'rail': 'left', 'kind': 'weld', 'depth_m': 0.3e-3,
                 'length_m': 0.6}],
}


@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    """The tiny fleet written by ``train-rough simulate-fleet`` (its file, its folder)."""
    folder = tmp_path_factory.mktemp('fleet')
    path = folder / 'tiny.yaml'
    path.write_text(yaml.safe_dump(TINY, sort_keys=False))
    out = folder / 'out'
    assert main(['simulate-fleet', str(path), '--out', str(out), '--quiet']) == 0
    return load_fleet(str(path)), out


def _read_csv(path):
    with open(path, newline='', encoding='utf-8') as stream:
        return list(csv.DictReader(stream))


def _error(data) -> str:
    with pytest.raises(UserError) as info:
        fleet_from_dict(data, source='f.yaml')
    text = str(info.value)
    assert '\n' not in text and text.startswith('f.yaml: '), text
    return text


def _changed(path, value):
    """TINY with ``value`` at ``path`` (keys and list indices); None deletes it."""
    data = copy.deepcopy(TINY)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize('path, value, expected', [
    (('line',), None, 'line: missing'),
    (('colour',), 'red', 'colour: unknown key'),
    (('start_date',), 'soon', 'start_date: must be a date'),
    (('line', 'length_m'), -5, 'line.length_m: must be >= 50'),
    (('vehicles', 0, 'speed_mps'), 'fast', 'vehicles[0].speed_mps: must be a number'),
    (('vehicles', 1, 'file'), 'no_such_coach.yaml', 'vehicles[1].file: '),
    (('passes', 1, 'vehicle'), 'tram', "passes[1].vehicle: must be 'coach8' or 'coach4'"),
    (('passes', 2, 'direction'), 'up', 'passes[2].direction: must be'),
    (('passes', 0, 'offset_m'), 12.0, 'passes[0].offset_m: +12 m puts a wheel'),
    (('passes', 0, 'scale_error'), 0.2, 'passes[0].scale_error: must be within'),
    (('growth', 0, 'to_m'), 40.0, 'growth[0].to_m: must be > from_m (45)'),
    (('growth', 0, 'shortest_m'), 0.2, 'growth[0].shortest_m: must be < longest_m'),
    (('grinding', 0, 'to_m'), 900.0, 'grinding[0]: 105..900 m is not on the line'),
    (('grinding', 0, 'date'), 'July', 'grinding[0].date: must be a date'),
    (('defects', 0, 'rail'), 'middle', "defects[0].rail: must be 'left' or 'right'"),
    (('defects', 1, 'depth_per_year_m'), 1e-3, 'defects[1].depth_per_year_m: needs appears'),
    (('schedule',), {'passes': 3, 'interval_days': 10}, 'passes: give schedule: '),
    (('sensors',), {'rate_hz': 50.0}, 'sensors.rate_hz: must be within 500..10000'),
])
def test_fleet_file_mistakes_are_one_line(path, value, expected):
    assert expected in _error(_changed(path, value))


def test_schedule_generates_both_directions_for_every_vehicle():
    data = _changed(('passes',), None)
    data['schedule'] = {'passes': 8, 'interval_days': 40.0, 'max_offset_m': 5.0,
                        'max_scale_error': 0.005, 'seed': 2}
    fleet = fleet_from_dict(data, source='f.yaml')
    combos = {(p.vehicle, p.direction) for p in fleet.passes}
    assert len(combos) == 4 and len(fleet.passes) == 8
    assert all(abs(p.offset_m) <= 5.0 and abs(p.scale_error) <= 0.005 for p in fleet.passes)
    assert fleet.passes[-1].date == datetime(2025, 10, 8, 8, tzinfo=timezone.utc)
    data['schedule']['max_offset_m'] = 20.0
    assert 'schedule.max_offset_m: ' in _error(data)


def test_shipped_fleets_validate():
    small, year = load_fleet('small'), load_fleet('year')
    assert len(small.passes) == 8 and small.length_m == 600.0
    assert len(year.passes) >= 20 and len(year.vehicles) >= 2
    assert {p.direction for p in year.passes} == {'increasing', 'decreasing'}
    assert (year.passes[-1].date - year.passes[0].date).days >= 300


def test_rails_given_to_simulate_must_cover_the_run():
    scenario = load_scenario('short')
    from train_rough_ros.model.vehicle import load_vehicle
    vehicle = load_vehicle(scenario.vehicle_path())
    result = simulate(scenario, vehicle)
    x0, x1 = rail_span_m(scenario, vehicle)
    assert result.rails.x_m[0] == pytest.approx(x0) and result.rails.x_m[-1] >= x1
    # The same rails given: the same run, sample for sample.
    again = simulate(scenario, vehicle, rails=result.rails)
    np.testing.assert_array_equal(again.accel_mps2, result.accel_mps2)
    short = type(result.rails)(result.rails.x_m[100:], result.rails.rail_m[:, 100:],
                               result.rails.contact_m[:, 100:], result.rails.defects)
    with pytest.raises(ValueError, match='the run needs'):
        simulate(scenario, vehicle, rails=short)


def _truth_on_line(fleet, out, fleet_pass):
    """Return a pass's truth roughness in line chainage and rails: x (n,), {rail: (n,)}."""
    rows = np.loadtxt(out / 'passes' / fleet_pass.pass_id / 'truth' / 'roughness.csv',
                      delimiter=',', skiprows=1)
    x = to_line_m(rows[:, 0], fleet_pass, fleet)
    values = {to_line_rail(rail, fleet_pass): rows[:, 1 + i] for i, rail in enumerate(RAILS)}
    order = np.argsort(x)
    return x[order], {rail: v[order] for rail, v in values.items()}


def test_a_reversed_pass_meets_the_same_rails(tiny):
    fleet, out = tiny
    line = LineRails(fleet, _margin_m(fleet))
    for fleet_pass in fleet.passes:
        x, truth = _truth_on_line(fleet, out, fleet_pass)
        index = np.rint((x - line.x_m[0]) / line.dx_m).astype(int)
        # Every truth point is a point of the line's grid (reflected exactly, not resampled).
        np.testing.assert_allclose(line.x_m[index], x, atol=2e-4)
        rails = line.rail_m(fleet_pass.date)
        for i, rail in enumerate(RAILS):
            np.testing.assert_allclose(truth[rail], rails[i, index], rtol=2e-4, atol=1e-11)
    # Two passes of one date but opposite ways see the same rails where they overlap.
    dec = fleet.passes[1]
    start = fleet.start_chainage_m(dec)             # its own chainage runs from there
    rails = pass_rails(line, dec, (start + 10.0, start + 140.0), 0.46, envelope=False)
    mirrored = line.rail_m(dec.date)
    index = np.rint((2 * start - rails.x_m - line.x_m[0])
                    / line.dx_m).astype(int)
    np.testing.assert_array_equal(rails.rail_m[0], mirrored[1, index])   # left <- right
    np.testing.assert_array_equal(rails.rail_m[1], mirrored[0, index])


def test_the_growing_section_rises_at_its_rate(tiny):
    fleet, out = tiny
    section, grinding = fleet.growth[0], fleet.grinding[0]
    bands = np.array([0.063, 0.08])               # wholly inside 5-10 cm
    years, levels, ground = [], [], []
    for fleet_pass in fleet.passes:
        x, truth = _truth_on_line(fleet, out, fleet_pass)
        inside = (x >= section.from_m) & (x < section.to_m)
        dx = float(np.median(np.diff(x)))
        levels.append(third_octave_levels_db(truth['left'][inside], dx, bands))
        years.append((fleet_pass.date - fleet.start_date).total_seconds() / (365.25 * 86400))
        stretch = (x >= grinding.from_m) & (x < grinding.to_m)
        ground.append(third_octave_levels_db(truth['right'][stretch], dx,
                                             np.array([0.315]))[0])
    levels = np.array(levels)
    for k, band in enumerate(bands):
        slope = np.polyfit(years, levels[:, k], 1)[0]
        assert slope == pytest.approx(section.db_per_year, abs=0.05)
        # At the start the component's stated level, ISO 3095 + level_db.
        assert levels[0, k] == pytest.approx(iso3095_level_db(band) + section.level_db, abs=1.5)
    # Ground on 1 July: the passes before and after differ by the grinding's -10 dB.
    before = [g for g, p in zip(ground, fleet.passes) if p.date < grinding.date]
    after = [g for g, p in zip(ground, fleet.passes) if p.date >= grinding.date]
    assert np.mean(after) - np.mean(before) == pytest.approx(grinding.db, abs=0.2)
    # The truth's section table has the same growth (its 100 m sections: none whole here).
    growth = _read_csv(out / 'truth' / 'growth.csv')
    assert float(growth[0]['db_per_year']) == 3.0 and float(growth[0]['from_m']) == 45.0


def test_the_squat_appears_at_its_date_and_deepens(tiny):
    fleet, out = tiny
    squat = fleet.defects[0]
    for fleet_pass in fleet.passes:
        rows = _read_csv(out / 'passes' / fleet_pass.pass_id / 'truth' / 'defects.csv')
        found = [r for r in rows if r['kind'] == 'squat']
        if fleet_pass.date < squat.appears:
            assert not found
            continue
        assert len(found) == 1
        row = found[0]
        assert float(to_line_m(float(row['chainage_m']), fleet_pass, fleet)) == \
            pytest.approx(squat.chainage_m, abs=1e-6)
        assert to_line_rail(row['rail'], fleet_pass) == squat.rail
        years = (fleet_pass.date - squat.appears).total_seconds() / (365.25 * 86400)
        assert float(row['depth_m']) == pytest.approx(squat.depth_m + 1e-3 * years, rel=1e-3)
    events = _read_csv(out / 'truth' / 'events.csv')
    assert [e['kind'] for e in events] == ['squat', 'grinding']
    assert events[0]['date'] == '2025-04-01T00:00:00Z'
    seen = _read_csv(out / 'truth' / 'pass_defects.csv')
    assert sum(r['kind'] == 'squat' for r in seen) == 3      # the last three passes


def test_batch_list_and_pass_truth(tiny):
    fleet, out = tiny
    jobs = read_list(out / 'batch.csv', Job(bag='', vehicle='unused.yaml'))
    passes = _read_csv(out / 'truth' / 'passes.csv')
    assert len(jobs) == len(passes) == 4
    for job, row, fleet_pass in zip(jobs, passes, fleet.passes):
        bag = Path(job.bag)
        assert (bag / 'metadata.yaml').is_file() and Path(job.vehicle).is_file()
        assert job.line == 'tiny' and job.direction == row['direction'] == fleet_pass.direction
        nominal = 0.0 if job.direction == 'increasing' else 160.0
        assert job.start_chainage_m == nominal == float(row['nominal_start_m'])
        assert float(row['start_chainage_m']) == pytest.approx(nominal + fleet_pass.offset_m)
        truth = yaml.safe_load((bag / 'truth' / 'pass.yaml').read_text())
        assert truth['pass_id'] == row['pass_id'] and truth['offset_m'] == fleet_pass.offset_m
        scenario = yaml.safe_load((bag / 'truth' / 'scenario.yaml').read_text())
        assert scenario['odometry']['scale_error'] == fleet_pass.scale_error
        # The bag's first stamp is the pass's date.
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
        first_ns = meta['rosbag2_bagfile_information']['starting_time'][
            'nanoseconds_since_epoch']
        assert first_ns == int(fleet_pass.date.timestamp() * 1e9)
    assert {p['vehicle'] for p in passes} == {'coach8', 'coach4'}


def test_a_second_run_keeps_the_passes_and_refuses_others(tiny, capsys):
    fleet, out = tiny
    outcome = simulate_fleet(fleet, out)
    assert outcome.simulated == [] and len(outcome.kept) == 4
    other = fleet_from_dict(_changed(('passes', 0, 'offset_m'), 1.0), source='f.yaml')
    with pytest.raises(UserError, match='another pass is there'):
        simulate_fleet(other, out)
    assert main(['simulate-fleet', 'no_such_fleet', '--out', str(out)]) == 2
    assert "unknown fleet 'no_such_fleet'" in capsys.readouterr().err


def test_truth_section_levels_of_the_small_fleet():
    """``truth/section_levels.csv``'s rows: growth in its sections, the grinding's step."""
    from train_rough_ros.sim.fleet import section_level_rows
    fleet = load_fleet('small')
    line = LineRails(fleet, _margin_m(fleet))
    first, last = fleet.passes[0], fleet.passes[-1]
    years = (last.date - first.date).total_seconds() / (365.25 * 86400)
    names, before = section_level_rows(line, first.date)
    _, after = section_level_rows(line, last.date)
    assert [row[0] for row in before[::2]] == [100.0, 200.0, 300.0, 400.0]
    column = {name: 2 + i for i, name in enumerate(names)}
    for b, a in zip(before, after):
        for band in ('L_8cm_db', 'L_6.3cm_db', 'L_31.5cm_db'):
            change = a[column[band]] - b[column[band]]
            if b[0] == 200.0 and band != 'L_31.5cm_db':        # wholly inside the growth
                assert change == pytest.approx(3.0 * years, abs=0.01)
            elif b[0] == 400.0:                                 # ground on 2 June
                assert change == pytest.approx(-10.0, abs=0.01)
            elif band == 'L_31.5cm_db' and b[0] == 100.0:       # neither
                assert change == pytest.approx(0.0, abs=0.01)
