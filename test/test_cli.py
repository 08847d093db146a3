"""The ``train-rough`` command line: model summary, JSON and one-line errors."""
import json
import subprocess
import sys

import pytest
import yaml

from conftest import VEHICLES


def run(*args):
    return subprocess.run([sys.executable, '-m', 'train_rough_ros.app.cli', *args],
                          capture_output=True, text=True, timeout=120)


def test_model_json_has_the_interface_keys():
    out = run('model', '--vehicle', str(VEHICLES / 'manchester_coach.yaml'), '--json')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['full_states'] == 50 and data['reduced_states'] == 32
    assert len(data['inputs']) == 8 and len(data['outputs']) == 8
    assert len(data['full_frequencies_hz']) == 25 and len(data['reduced_frequencies_hz']) == 16


def test_model_text_lists_the_modes():
    out = run('model')
    assert out.returncode == 0, out.stderr
    assert 'car body bounce' in out.stdout and 'wheelset bounce' in out.stdout


def _bad_file(tmp_path, edit):
    data = yaml.safe_load((VEHICLES / 'manchester_coach.yaml').read_text())
    data['car_body']['mass_kg'] = 32000.0
    edit(data)
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_wrong_vehicle_files_exit_nonzero_with_one_line(tmp_path):
    cases = [
        (lambda d: d['bogie'].pop('mass_kg'), 'bogie.mass_kg: missing'),
        (lambda d: d['car_body'].update(mass_kg=-32000.0), 'car_body.mass_kg: must be > 0'),
        (lambda d: d['sensors'][2].update(wheelset=5), 'sensors[2].wheelset: must be 1..4'),
    ]
    for edit, message in cases:
        out = run('model', '--vehicle', str(_bad_file(tmp_path, edit)))
        assert out.returncode == 2
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and 'Traceback' not in out.stderr
    out = run('model', '--vehicle', str(tmp_path / 'missing.yaml'))
    assert out.returncode == 2 and 'file not found' in out.stderr


def test_model_on_ballasted_track_has_the_track_modes():
    out = run('model', '--track', 'ballasted', '--json')
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data['track'] == 'flexible' and data['reduced_states'] == 64
    assert 'rail' in ' '.join(data['reduced_mode_labels'])
    assert 'sleeper' in ' '.join(data['reduced_mode_labels'])


@pytest.mark.slow
def test_wrong_tracks_exit_nonzero_with_one_line(tmp_path):
    unknown = tmp_path / 'unknown.yaml'
    unknown.write_text('track: {rail_mass_kg: 60.0, pad_stifness_n_per_m: 6.5e7}\n')
    negative = tmp_path / 'negative.yaml'
    negative.write_text('track: {ballast_stiffness_n_per_m: -1.8e8}\n')
    params = tmp_path / 'params.yaml'
    params.write_text('track: 3\n')
    cases = [
        (['model', '--track', 'gravel'], "track 'gravel': no such track file"),
        (['model', '--track', str(unknown)], 'track.pad_stifness_n_per_m: unknown parameter'),
        (['model', '--track', str(negative)], 'track.ballast_stiffness_n_per_m: must be > 0'),
        (['process', str(tmp_path), '--vehicle', str(VEHICLES / 'manchester_coach.yaml'),
          '--out', str(tmp_path / 'o'), '--params', str(params)],
         'track: must be a name or a path'),
        (['process', str(tmp_path), '--vehicle', str(VEHICLES / 'manchester_coach.yaml'),
          '--out', str(tmp_path / 'o'), '--track', 'gravel'], "track 'gravel'"),
    ]
    for args, message in cases:
        out = run(*args)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr
        assert not (tmp_path / 'o').exists()


def test_demo_runs_the_main_job(tmp_path):
    """``train-rough demo`` (what ``make demo`` runs) processes its bag into the outputs.

    Given a bag already simulated (the committed 6 s one, where the demo looks for it), it
    reuses it and goes on to process, evaluate and report, as on a fresh machine after the
    simulation.
    """
    import shutil
    from conftest import ROOT
    shutil.copytree(ROOT / 'bags' / 'default_short', tmp_path / 'bag')
    result = run('demo', '--out', str(tmp_path))
    assert result.returncode == 0, result.stderr[-2000:]
    assert 'reusing the simulated bag' in result.stdout
    for name in ('roughness.csv', 'quality.csv', 'sections.csv', 'summary.json',
                 'report.html', 'roughness.png'):
        assert (tmp_path / 'processed' / name).is_file(), name
