"""Scenario files: every shipped scenario loads; mistakes are one-line errors."""
import subprocess
import sys

import pytest
import yaml

from train_rough_ros.errors import UserError
from train_rough_ros.sim.scenario import list_scenarios, load_scenario, scenario_from_dict

from conftest import ROOT

REQUIRED = {'default', 'seed_study', 'fast', 'variable_speed', 'stop_and_go', 'flexible_track',
            'varying_track', 'varying_track_4sensors', 'voided_sleepers'}


def test_shipped_scenarios_load():
    names = set(list_scenarios())
    assert REQUIRED <= names
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name and scenario.vehicle_path().is_file()
        assert scenario.description
    assert load_scenario('flexible_track').track is not None
    assert load_scenario('default').track is None
    assert len(load_scenario('seed_study').vehicle_path().read_text()) > 0


def _default():
    return yaml.safe_load((ROOT / 'config' / 'scenarios' / 'default.yaml').read_text())


@pytest.mark.parametrize('edit, message', [
    (lambda d: d.pop('length_m'), 'length_m: missing'),
    (lambda d: d.update(length_m=-5), 'length_m: must be > 0, got -5'),
    (lambda d: d.update(speedy=1), 'speedy: unknown key'),
    (lambda d: d['speed'].update(kind='warp'), 'speed.kind: must be one of'),
    (lambda d: d['speed'].update(speed_mps=0), 'speed.speed_mps: must be > 0'),
    (lambda d: d['sensors'].update(rate_hz=100.0), 'sensors.rate_hz: must be within'),
    (lambda d: d['sensors'].update(aa_cutoff_hz=600.0), 'below Nyquist'),
    (lambda d: d['defects'][0].update(rail='middle'), "defects[0].rail: must be 'left'"),
    (lambda d: d['defects'][1].update(depth_m=-1e-3), 'defects[1].depth_m: must be > 0'),
    (lambda d: d['defects'][1].update(peak='yes'), 'defects[1].peak: must be true or false'),
    (lambda d: d['defects'][1].pop('kind'), 'defects[1].kind: missing'),
    (lambda d: d.update(roughness_seed=1.5), 'roughness_seed: must be an integer'),
    (lambda d: d.update(shortest_wavelength_m=5.0), 'shortest_wavelength_m: must be <'),
    (lambda d: d.update(track={'pad_stifness_n_per_m': 1.0}),
     'track.pad_stifness_n_per_m: unknown parameter'),
    (lambda d: d.update(track={'rail_mass_kg': 0.0}), 'track.rail_mass_kg: must be > 0'),
    (lambda d: d.update(track='gravel'), "track 'gravel': no such track file"),
    (lambda d: d['speed'].update(kind='sinusoidal', amplitude_mps=25.0),
     'speed.amplitude_mps: must be < speed.speed_mps'),
    (lambda d: d.update(internal_rate_hz=5000.0), 'internal_rate_hz: must be >= 10000'),
])
def test_bad_scenarios(edit, message):
    data = _default()
    edit(data)
    with pytest.raises(UserError, match=message.replace('[', r'\[').replace(']', r'\]')):
        scenario_from_dict(data, source='bad.yaml')


@pytest.mark.slow
def test_simulate_cli_errors_are_one_line(tmp_path):
    data = _default()
    data['speed']['speed_mps'] = -3
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(data))
    for args in (['--scenario', 'nonexistent'], ['--scenario', str(bad)]):
        out = subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', 'simulate', *args,
                              '--out', str(tmp_path / 'bag')], capture_output=True, text=True)
        assert out.returncode == 2
        assert len(out.stderr.strip().splitlines()) == 1 and 'Traceback' not in out.stderr
    assert not (tmp_path / 'bag').exists()


@pytest.mark.slow
def test_simulate_cli_writes_a_bag_and_reports_contact_loss(tmp_path):
    data = _default()
    data.update(length_m=30.0, defects=[{'chainage_m': 25.0, 'rail': 'left', 'kind': 'weld',
                                         'depth_m': 2e-3, 'length_m': 0.06, 'peak': True}])
    path = tmp_path / 'step.yaml'
    path.write_text(yaml.safe_dump(data))
    out = subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', 'simulate',
                          '--scenario',
                          str(path), '--out', str(tmp_path / 'bag')], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert 'loss of contact' in out.stderr
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()
    assert (tmp_path / 'bag' / 'truth' / 'contact_roughness.csv').is_file()
    again = subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', 'simulate',
                            '--scenario', str(path), '--out', str(tmp_path / 'bag')],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and 'already there' in again.stderr


def test_every_field_of_every_section_is_validated():
    """A wrong value of any field is a one-line error naming it (no field without a range)."""
    from dataclasses import fields
    from train_rough_ros.sim.scenario import Odometry, Scenario, Sensors, SpeedProfile
    sections = {'speed': SpeedProfile, 'sensors': Sensors, 'odometry': Odometry}
    cases = [(section, f.name) for section, cls in sections.items() for f in fields(cls)]
    cases += [(None, f.name) for f in fields(Scenario)
              if f.name not in ('source', 'defects', 'track', 'track_variation', 'name',
                                'description', 'vehicle', *sections)]   # any text is a name
    for section, name in cases:
        data = _default()
        target = data if section is None else data.setdefault(section, {})
        target[name] = [1]                     # neither text nor flag nor number
        key = name if section is None else f'{section}.{name}'
        with pytest.raises(UserError, match=f'bad.yaml: {key}: must be'):
            scenario_from_dict(data, source='bad.yaml')


def test_a_scenario_track_is_validated_as_a_track_file():
    from train_rough_ros.model.track_file import load_track
    ballasted = load_track('ballasted')
    assert load_scenario('flexible_track').track == ballasted
    data = _default()
    for value, expected in (('ballasted', ballasted), ('rigid', None), (True, ballasted),
                            (False, None)):
        data['track'] = value
        assert scenario_from_dict(data).track == expected


def test_shipped_varying_tracks():
    from train_rough_ros.sim.track_line import Void, Zone
    flexible = load_scenario('flexible_track')
    for name, sensors in (('varying_track', 8), ('varying_track_4sensors', 4)):
        scenario = load_scenario(name)
        variation = scenario.track_variation
        assert scenario.track == flexible.track and scenario.defects == flexible.defects
        assert scenario.level_offset_db == 0.0 and scenario.length_m == 1000.0
        assert scenario.vehicle_path().read_text().count('wheelset:') >= sensors
        assert (variation.sleeper_spacing_m, variation.pad_modulation) == (0.6, 0.15)
        assert (variation.ballast_variation, variation.ballast_correlation_m) == (0.25, 10.0)
        assert variation.zones == (Zone(400.0, 460.0, 3.0, 4.0, 5.0),) and not variation.voids
    ramp = load_scenario('varying_track_4sensors').speed
    assert (ramp.kind, ramp.speed_mps, ramp.end_speed_mps) == ('ramp', 19.8, 24.2)
    voided = load_scenario('voided_sleepers').track_variation
    assert voided.sleeper_spacing_m == 0.65 and not voided.zones
    assert voided.voids == tuple(Void(x, n, 0.1) for x, n in ((300.0, 1), (550.0, 2), (800.0, 3)))


def _varying():
    data = _default()
    data['track'] = 'ballasted'
    data['track_variation'] = {
        'pad_modulation': 0.15, 'ballast_variation': 0.25,
        'zones': [{'from_m': 400.0, 'to_m': 460.0, 'pad_factor': 3.0, 'ballast_factor': 4.0,
                   'transition_m': 5.0}],
        'voids': [{'chainage_m': 300.0, 'sleepers': 2, 'factor': 0.1}]}
    return data


def _edit_variation(**changes):
    return lambda d: d['track_variation'].update(changes)


@pytest.mark.parametrize('edit, message', [
    (lambda d: d.pop('track'), 'track_variation: needs a flexible track'),
    (lambda d: d.update(track='rigid'), 'track_variation: needs a flexible track'),
    (lambda d: d.update(track_variation=[0.6]), 'track_variation: expected a mapping'),
    (_edit_variation(sleeper_pitch_m=0.6), 'track_variation.sleeper_pitch_m: unknown key'),
    (_edit_variation(sleeper_spacing_m=0.0), 'track_variation.sleeper_spacing_m: must be within'),
    (_edit_variation(pad_modulation=1.5), 'track_variation.pad_modulation: must be within 0..0.9'),
    (_edit_variation(pad_modulation=-0.1), 'track_variation.pad_modulation: must be within'),
    (_edit_variation(ballast_variation=0.8), 'track_variation.ballast_variation: must be within'),
    (_edit_variation(ballast_correlation_m=0.0), 'track_variation.ballast_correlation_m: must'),
    (_edit_variation(variation_seed=1.5), 'track_variation.variation_seed: must be an integer'),
    (_edit_variation(zones={'from_m': 1.0}), 'track_variation.zones: expected a list'),
    (lambda d: d['track_variation']['zones'][0].pop('to_m'),
     'track_variation.zones[0].to_m: missing'),
    (lambda d: d['track_variation']['zones'][0].update(to_m=390.0),
     'track_variation.zones[0].to_m: must be > from_m (400), got 390'),
    (lambda d: d['track_variation']['zones'][0].update(pad_factor=0.0),
     'track_variation.zones[0].pad_factor: must be > 0'),
    (lambda d: d['track_variation']['zones'][0].update(transition_m=-1.0),
     'track_variation.zones[0].transition_m: must be >= 0'),
    (lambda d: d['track_variation']['zones'][0].update(length_m=60.0),
     'track_variation.zones[0].length_m: unknown key'),
    (lambda d: d['track_variation']['voids'][0].update(sleepers=0),
     'track_variation.voids[0].sleepers: must be >= 1, got 0'),
    (lambda d: d['track_variation']['voids'][0].update(sleepers=1.5),
     'track_variation.voids[0].sleepers: must be an integer'),
    (lambda d: d['track_variation']['voids'][0].update(factor=1.5),
     'track_variation.voids[0].factor: must be > 0 and <= 1'),
    (lambda d: d['track_variation']['voids'][0].pop('chainage_m'),
     'track_variation.voids[0].chainage_m: missing'),
])
def test_bad_track_variations(edit, message):
    data = _varying()
    scenario_from_dict(data, source='bad.yaml')                  # the unedited one is fine
    edit(data)
    with pytest.raises(UserError, match='^bad.yaml: ' + message.replace('[', r'\[').replace(
            ']', r'\]').replace('(', r'\(').replace(')', r'\)')):
        scenario_from_dict(data, source='bad.yaml')


def test_every_field_of_track_variation_is_validated():
    from dataclasses import fields
    from train_rough_ros.sim.track_line import TrackVariation, Void, Zone
    cases = [((), f.name) for f in fields(TrackVariation) if f.name not in ('zones', 'voids')]
    cases += [(('zones', 0), f.name) for f in fields(Zone)]
    cases += [(('voids', 0), f.name) for f in fields(Void)]
    for path, name in cases:
        data = _varying()
        target = data['track_variation']
        for part in path:
            target = target[part]
        target[name] = [1]
        key = 'track_variation.' + (f'{path[0]}[0].' if path else '') + name
        with pytest.raises(UserError, match=f'bad.yaml: {key}: must be'.replace(
                '[', r'\[').replace(']', r'\]')):
            scenario_from_dict(data, source='bad.yaml')


def test_track_variation_defaults_and_plain_data():
    from train_rough_ros.sim.track_line import TrackVariation, Void
    data = _varying()
    data['track_variation'] = {'voids': [{'chainage_m': 12.0, 'sleepers': 1}]}
    variation = scenario_from_dict(data).track_variation
    assert variation == TrackVariation(voids=(Void(12.0, 1, 0.1),))
    assert (variation.sleeper_spacing_m, variation.sleeper_phase_m) == (0.6, 0.0)
    assert variation.pad_modulation == 0.0 and variation.ballast_variation == 0.0
    assert scenario_from_dict(_default()).track_variation is None
    plain = yaml.safe_load(yaml.safe_dump(scenario_from_dict(_varying()).to_dict()))
    assert plain['track_variation']['zones'][0]['ballast_factor'] == 4.0
    assert plain['track_variation']['voids'] == [{'chainage_m': 300.0, 'sleepers': 2,
                                                  'factor': 0.1}]
