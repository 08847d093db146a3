"""Scenario files: every shipped scenario loads; mistakes are one-line errors."""
import subprocess
import sys

import pytest
import yaml

from train_rough_ros.errors import UserError
from train_rough_ros.sim.scenario import list_scenarios, load_scenario, scenario_from_dict

from conftest import ROOT

REQUIRED = {'default', 'seed_study', 'fast', 'variable_speed', 'stop_and_go', 'flexible_track'}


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
              if f.name not in ('source', 'defects', 'track', 'name', 'description', 'vehicle',
                                *sections)]             # any text is a name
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
