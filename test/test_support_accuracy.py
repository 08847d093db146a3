"""The support condition's evaluation: the truth's equivalent line and the comparison."""
import json
import math
import shutil

import numpy as np
import pytest

from train_rough_ros.estimation.sleepers import pad_line_factor
from train_rough_ros.evaluation.support_accuracy import (filter_track, flagged_sections,
                                                         format_support_accuracy, line_error_db,
                                                         section_speeds_mps, support_accuracy,
                                                         truth_line_m)
from train_rough_ros.io.yamlio import dump_yaml
from train_rough_ros.model.linear import static_wheel_loads_n, Track
from train_rough_ros.model.vehicle import load_vehicle

from conftest import ROOT, VEHICLES

PAD_N_PER_M, BALLAST_N_PER_M, EPS, SPACING_M = 6.5e7, 1.8e8, 0.15, 0.6


def _exact_fundamental(eps: float) -> float:
    """Cosine amplitude of ``1 / (1 + eps cos t)``: ``2 r / sqrt(1 - eps^2)``.

    ``r = (1 - sqrt(1 - eps^2)) / eps`` (the generating function of the Poisson kernel).
    """
    root = math.sqrt(1.0 - eps ** 2)
    return 2.0 * (1.0 - root) / eps / root


def _track(x_m, eps=EPS, spacing_m=SPACING_M):
    pad = PAD_N_PER_M * (1.0 + eps * np.cos(2.0 * np.pi * x_m / spacing_m))
    return pad, np.full(len(x_m), BALLAST_N_PER_M)


def test_truth_line_is_the_fundamental_of_the_static_deflection():
    x = np.arange(0.0, 60.0, 0.001)            # 100 whole sleeper periods
    pad, ballast = _track(x)
    load_n = 5.0e4
    line, variation = truth_line_m(x, pad, ballast, load_n, SPACING_M)
    expected = load_n / PAD_N_PER_M * _exact_fundamental(EPS) / math.sqrt(2.0)
    assert line == pytest.approx(expected, rel=1e-4)
    mean_u = load_n * (1.0 / (PAD_N_PER_M * math.sqrt(1.0 - EPS ** 2)) + 1.0 / BALLAST_N_PER_M)
    assert variation == pytest.approx(math.sqrt(2.0) * expected / mean_u, rel=1e-4)
    # The dynamic factor scales the line only; the ballast (in series) adds no line.
    assert truth_line_m(x, pad, ballast, load_n, SPACING_M, 1.06)[0] == pytest.approx(
        1.06 * expected, rel=1e-9)
    assert truth_line_m(x, pad, 2.0 * ballast, load_n, SPACING_M)[0] == pytest.approx(
        expected, rel=1e-9)
    # A uniform pad has no line; at a wrong spacing the line is not seen.
    flat, _ = truth_line_m(x, np.full(len(x), PAD_N_PER_M), ballast, load_n, SPACING_M)
    assert flat < 1e-6 * expected
    assert truth_line_m(x, pad, ballast, load_n, 0.65)[0] < 0.05 * expected


def test_line_error_db_and_flags():
    assert line_error_db(2.0, 1.0) == pytest.approx(20 * math.log10(2.0))
    assert line_error_db(0.5, 1.0) == pytest.approx(-20 * math.log10(2.0))
    assert line_error_db(float('nan'), 1.0) is None and line_error_db(1.0, 0.0) is None
    zones = [{'from_m': 395.0, 'to_m': 460.0}]
    assert flagged_sections([300.0, 400.0, 500.0, 600.0], 100.0, zones, {600.0: True}) == \
        [True, True, False, True]
    assert flagged_sections([300.0], 100.0, [], {}) == [False]


def _truth_dir(folder, length_m=300.0, scenario=True):
    truth = folder / 'bag' / 'truth'
    truth.mkdir(parents=True)
    x = np.arange(-10.0, length_m, 0.002)
    pad, ballast = _track(x)
    with open(truth / 'track.csv', 'w', encoding='utf-8') as stream:
        stream.write('chainage_m,pad_stiffness_n_per_m,ballast_stiffness_n_per_m\n')
        for row in zip(x, pad, ballast):
            stream.write('%.4f,%.6e,%.6e\n' % row)
    shutil.copyfile(VEHICLES / 'manchester_coach.yaml', truth / 'vehicle.yaml')
    if scenario:
        dump_yaml({'name': 'synthetic',
                   'track_variation': {'sleeper_spacing_m': SPACING_M}}, truth / 'scenario.yaml')
    return truth


def _expected_um(speed_mps=20.0, track=Track()):
    load_n = float(np.mean(static_wheel_loads_n(load_vehicle(VEHICLES / 'manchester_coach.yaml'))))
    factor = float(pad_line_factor(track, speed_mps / SPACING_M)[0])
    return 1e6 * factor * load_n / PAD_N_PER_M * _exact_fundamental(EPS) / math.sqrt(2.0)


def _out_dir(folder, rows, summary=None):
    out = folder / 'out'
    out.mkdir(parents=True)
    with open(out / 'sections.csv', 'w', encoding='utf-8') as stream:
        stream.write('section_start_m,rail,L_63cm_db,max_excess_db,track_flag,support_factor,'
                     'sleeper_spacing_m,sleeper_line_um,sleeper_line_all_um,support_variation\n')
        for start, rail, flag, spacing, line in rows:
            cells = ['' if v is None else f'{v}' for v in (spacing, line, line, None)]
            stream.write(f'{start},{rail},20.0,0.0,{flag},1.00,' + ','.join(cells) + '\n')
    summary = {'track': 'ballasted', 'max_speed_mps': 20.0, 'sections': {'section_m': 100.0},
               'params': {'start_chainage_m': 0.0}, **(summary or {})}
    (out / 'summary.json').write_text(json.dumps(summary))
    return out, summary


def test_support_accuracy_scores_each_section_flagged_ones_apart(tmp_path):
    truth = _truth_dir(tmp_path)
    a = _expected_um()
    one_db = 10 ** (1 / 20)
    out, summary = _out_dir(tmp_path, [
        (0.0, 'left', 0, 0.603, a * one_db),           # +1 dB, spacing +0.5 %
        (100.0, 'left', 1, '', a * 10 ** (5 / 20)),     # flagged: +5 dB, reported apart
        (200.0, 'left', 0, 0.5994, ''),                 # no line where the truth has one
        (0.0, 'right', 0, 0.6, a / one_db)])
    result = support_accuracy(out, truth, summary, (0.0, 299.99))
    left = result['left']
    assert [s['start_m'] for s in left['sections']] == [0.0, 100.0, 200.0]
    assert left['line_error_db'] == [pytest.approx(1.0, abs=0.01)]
    assert left['line_error_max_abs_db'] == pytest.approx(1.0, abs=0.01)
    assert left['line_error_flagged_db'] == [pytest.approx(5.0, abs=0.01)]
    assert left['spacing_error_max_pct'] == pytest.approx(0.5, abs=1e-3)
    assert left['sections_line_missed'] == 1 and left['sections_line_false'] == 0
    assert left['speed_source'] == 'max_speed_mps'      # no recording beside the truth
    first = left['sections'][0]
    assert first['truth_line_um'] == pytest.approx(a, rel=1e-3)
    assert first['line_factor'] == pytest.approx(float(pad_line_factor(Track(), 20 / 0.6)[0]),
                                                 rel=1e-4)
    assert result['right']['line_error_db'] == [pytest.approx(-1.0, abs=0.01)]
    lines = format_support_accuracy(result)
    assert lines[0].startswith('left rail support vs truth: spacing within 0.50 % of 0.6 m, '
                               'line within 1.0 dB over 1 sections (5.0 dB over 1 flagged')
    # A section the estimate covers less than half of is not compared.
    short = support_accuracy(out, truth, summary, (0.0, 240.0))
    assert [s['start_m'] for s in short['left']['sections']] == [0.0, 100.0]


def test_support_accuracy_uses_the_filters_track_and_zones(tmp_path):
    truth = _truth_dir(tmp_path)
    stiff = Track(pad_stiffness_n_per_m=1.3e8)
    a = _expected_um(track=stiff)
    out, summary = _out_dir(tmp_path, [(0.0, 'left', '', 0.6, a), (100.0, 'left', '', 0.6, a)],
                            {'track': 'calibration.yaml',
                             'track_changes': [{'from_m': 150.0, 'to_m': 170.0}]})
    dump_yaml({'track': {'pad_stiffness_n_per_m': 1.3e8}}, out / 'calibration.yaml')
    assert filter_track(out, summary) == stiff
    left = support_accuracy(out, truth, summary, (0.0, 299.99))['left']
    assert left['line_error_db'] == [pytest.approx(0.0, abs=0.01)]
    assert [s['flagged'] for s in left['sections']] == [False, True]     # 150-170 m
    # A rigid model: the quasi-static line (F = 1).
    out_rigid, rigid = _out_dir(tmp_path / 'r', [(0.0, 'left', '', 0.6, a)], {'track': 'rigid'})
    assert support_accuracy(out_rigid, truth, rigid, (0.0, 299.99))['left']['sections'][0][
        'line_factor'] == 1.0


def test_support_accuracy_needs_a_track_truth_and_the_sleeper_columns(tmp_path):
    truth = _truth_dir(tmp_path / 'a', scenario=False)
    out, summary = _out_dir(tmp_path / 'a', [(0.0, 'left', '', 0.6, 80.0)])
    assert support_accuracy(out, truth, summary) is None           # no true spacing
    truth = _truth_dir(tmp_path / 'b')
    out, summary = _out_dir(tmp_path / 'b', [(0.0, 'left', '', '', ''),
                                             (100.0, 'left', '', '', '')])
    scored = support_accuracy(out, truth, summary)['left']          # no line found: scored
    assert scored['line_error_db'] == [] and scored['sections_line_missed'] == 2
    (out / 'sections.csv').write_text('section_start_m,rail,L_63cm_db\n0.0,left,20.0\n')
    assert support_accuracy(out, truth, summary) is None           # written before the stage
    (truth / 'track.csv').unlink()
    assert support_accuracy(out, truth, summary) is None


def test_section_speeds_from_the_odometry(tmp_path):
    summary = {'max_speed_mps': 99.0, 'params': {'start_chainage_m': 0.0},
               'odometry_scale_error': 0.0}
    speeds, source = section_speeds_mps(ROOT / 'bags' / 'default_short', summary,
                                        [0.0, 50.0, 5000.0], 50.0)
    assert source == 'odometry'
    assert speeds[0] == pytest.approx(20.0, rel=0.01) and speeds[1] == pytest.approx(20.0,
                                                                                     rel=0.01)
    assert speeds[2] == 99.0                      # beyond the odometry: the summary's
    assert section_speeds_mps(tmp_path, summary, [0.0], 50.0) == ([99.0], 'max_speed_mps')
