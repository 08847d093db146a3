"""The evaluation step: a run's written outputs against its simulated bag's truth/."""
import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

from train_rough_ros.analysis.defects import DefectDetector, defect_zones, write_defects_csv
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.binning import bandpass_taps
from train_rough_ros.evaluation.accuracy import (band_limited_truth, compare, load_profile_csv,
                                                 median_bias, median_welch_psd,
                                                 weld_separability)
from train_rough_ros.evaluation.defect_accuracy import (defect_scores, match,
                                                        read_truth_defects)
from train_rough_ros.evaluation.run import evaluate_outputs, format_evaluation
from train_rough_ros.io.csvio import RoughnessCsvWriter
from train_rough_ros.sim.rails import Defect as TrueDefect

from conftest import ROOT

BAG = ROOT / 'bags' / 'default_short'
TRUTH = BAG / 'truth'
BIN_M, SHORTEST_M, LONGEST_M, FS_HZ, SPEED_MPS = 0.01, 0.0625, 3.0, 1000.0, 20.0


def _outputs(out_dir, seed=0):
    """A run's outputs as process writes them, from the truth plus estimation noise.

    Returns the in-memory estimate grid and the detections, the reference for the files.
    """
    truth = load_profile_csv(TRUTH / 'contact_roughness.csv')
    taps = bandpass_taps(BIN_M, LONGEST_M, SHORTEST_M)
    x = 10.79 + BIN_M * np.arange(12000)
    rng = np.random.default_rng(seed)
    grid = {'chainage_m': x}
    detections = []
    out_dir.mkdir(parents=True)
    with RoughnessCsvWriter(out_dir / 'roughness.csv', BIN_M) as writer:
        for rail in ('left', 'right'):
            estimate = band_limited_truth(truth, x, rail, taps) + rng.normal(0, 4e-6, len(x))
            grid[f'{rail}_m'] = estimate
            writer.push(rail, x, estimate)
            detector = DefectDetector(rail, BIN_M, taps)
            detections += detector.push(x, estimate) + detector.flush()
    write_defects_csv(out_dir / 'defects.csv', detections)
    summary = {'bag': str(BAG), 'vehicle': 'test',
               'identifiable_band_m': [SHORTEST_M, LONGEST_M],
               'sampling_rate_hz': FS_HZ, 'max_speed_mps': SPEED_MPS, 'rails': ['left', 'right'],
               'params': {'bin_m': BIN_M}, 'detector': {'severe_depth_m': 0.5e-3}}
    (out_dir / 'summary.json').write_text(json.dumps(summary))
    return grid, detections, truth


def test_evaluation_reproduces_the_in_memory_numbers(tmp_path):
    grid, detections, truth = _outputs(tmp_path / 'out')
    result = evaluate_outputs(tmp_path / 'out', TRUTH, figure=True)
    true_defects = read_truth_defects(TRUTH / 'defects.csv')
    x = grid['chainage_m']
    known = defect_zones(x, detections) | defect_zones(x, true_defects)
    accuracy = compare(grid, truth, SHORTEST_M, LONGEST_M, exclude=known)
    welds = [d for d in true_defects if d.kind == 'weld']
    scores = defect_scores(detections, true_defects, float(x[-1] - x[0]),
                           min_squat_length_m=2 * SPEED_MPS / FS_HZ,
                           weld_separability=weld_separability(truth, welds, SHORTEST_M,
                                                               LONGEST_M))
    assert set(result['accuracy']) == {'left', 'right'}
    for rail, acc in accuracy.items():
        got = result['accuracy'][rail]
        assert 0.9 < acc['correlation'] < 0.999                 # the noise is there
        # The files hold 5 significant digits: what the evaluation reads.
        assert got['correlation'] == pytest.approx(acc['correlation'], abs=1e-5)
        assert got['bins'] == acc['bins'] and got['bands_m'] == acc['bands_m']
        np.testing.assert_allclose(got['level_estimate_db'], acc['level_estimate_db'], atol=0.02)
        np.testing.assert_allclose(got['level_truth_db'], acc['level_truth_db'], atol=0.02)
    d = result['defect_accuracy']
    assert d['matched'] == scores['matched'] == 2 and d['false_alarms'] == scores['false_alarms']
    assert d['weld_recall'] == d['squat_recall'] == 1.0 and d['min_squat_length_m'] == 0.04
    assert d['max_abs_weld_depth_error'] == pytest.approx(scores['max_abs_weld_depth_error'],
                                                          abs=1e-4)
    written = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert written['accuracy'] == result['accuracy'] and written['vehicle'] == 'test'
    assert (tmp_path / 'out' / 'roughness.png').stat().st_size > 20000
    lines = format_evaluation(result)
    assert lines[0].startswith('left rail vs truth: correlation 0.9')
    assert lines[2].startswith('defects vs truth: 2/2 found')


def test_evaluate_command(tmp_path):
    _outputs(tmp_path / 'out')
    command = [sys.executable, '-m', 'train_rough_ros.app.cli', 'evaluate']
    done = subprocess.run(command + [str(tmp_path / 'out'), str(BAG), '--no-figure'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert 'defects vs truth: 2/2 found' in done.stdout
    assert not (tmp_path / 'out' / 'roughness.png').exists()
    (tmp_path / 'bag').mkdir()
    for args, message in [((tmp_path / 'out', tmp_path / 'bag'), 'no truth/ folder'),
                          ((tmp_path / 'none', BAG), 'no summary.json')]:
        done = subprocess.run(command + [str(a) for a in args], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 2 and message in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr


def test_missing_or_bad_truth_is_one_line(tmp_path):
    _outputs(tmp_path / 'out')
    truth = tmp_path / 'truth'
    truth.mkdir()
    shutil.copy(TRUTH / 'contact_roughness.csv', truth)
    with pytest.raises(UserError, match=r'truth: no defects.csv \(only a simulated bag'):
        evaluate_outputs(tmp_path / 'out', truth)
    (truth / 'defects.csv').write_text('chainage_m,rail,kind,depth_m,length_m\n'
                                       '60.0,left,crack,3e-4,0.6\n')
    with pytest.raises(UserError, match=r"defects.csv: defect 1: kind: must be 'weld' or "
                                        r"'squat', got 'crack'"):
        evaluate_outputs(tmp_path / 'out', truth)


def test_true_defects_are_the_simulators_type():
    truth = read_truth_defects(TRUTH / 'defects.csv')
    assert truth == [TrueDefect(60.0, 'left', 'weld', 3e-4, 0.6),
                     TrueDefect(90.0, 'right', 'squat', 1e-3, 0.05)]


def _detection(chainage_m, rail, kind, depth_m=2e-4):
    from train_rough_ros.analysis.defects import Defect
    return Defect(chainage_m, rail, kind, depth_m, 0.6, 1.0)


def test_scores_count_recall_false_alarms_and_misses():
    truth = [TrueDefect(60.0, 'left', 'weld', 2e-4, 0.6),
             TrueDefect(90.0, 'right', 'squat', 1e-3, 0.05),
             TrueDefect(300.0, 'right', 'squat', 1e-3, 0.01),     # shorter than 2 v / fs
             TrueDefect(500.0, 'left', 'weld', 1e-4, 0.6)]
    found = [_detection(60.3, 'left', 'weld', 2.2e-4), _detection(90.0, 'left', 'squat'),
             _detection(90.5, 'right', 'squat'), _detection(700.0, 'left', 'weld')]
    pairs, alarms, missed = match(found, truth)
    assert [(t.chainage_m, d.chainage_m) for t, d in pairs] == [(60.0, 60.3), (90.0, 90.5)]
    assert [d.chainage_m for d in alarms] == [90.0, 700.0]
    scores = defect_scores(found, truth, 1000.0, min_squat_length_m=0.04,
                           weld_separability=[9.0, 3.0])
    assert scores['weld_recall'] == 1.0 and scores['weld_recall_all'] == 0.5
    assert scores['squat_recall'] == 1.0 and scores['squats_counted'] == 1
    assert scores['false_alarms_per_km'] == 2.0
    assert scores['max_abs_weld_depth_error'] == pytest.approx(0.1)
    assert [(m['chainage_m'], m.get('separability')) for m in scores['missed']] == \
        [(300.0, None), (500.0, 3.0)]


@pytest.mark.parametrize('n, nperseg', [(7500, 2048),     # 6 segments: the separability's
                                        (7501, 2047),     # odd length, no Nyquist bin
                                        (3100, 2048),     # one segment
                                        (3072, 1024),     # 5 segments, the last one exact
                                        (1500, 512),      # 4 segments: median of an even count
                                        (900, 2048)])     # shorter than a segment
def test_median_welch_psd_is_scipys(n, nperseg):
    from scipy import signal
    rng = np.random.default_rng(n)
    # A trend and a random walk: the per-segment linear detrend matters.
    x = 3e-4 + 2e-6 * np.arange(n) + np.cumsum(rng.normal(0.0, 1e-6, n))
    x[n // 3] += 5e-4                                     # a spike: median != mean
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)      # scipy: nperseg > len(x)
        _, expected = signal.welch(x, fs=100.0, window='hann', nperseg=nperseg,
                                   detrend='linear', average='median')
        _, mean = signal.welch(x, fs=100.0, window='hann', nperseg=nperseg,
                               detrend='linear', average='mean')
    got = median_welch_psd(x, 100.0, nperseg)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * expected.max())
    if (n - nperseg // 2) // (nperseg - nperseg // 2) > 2:
        assert np.max(np.abs(got / mean - 1)) > 0.05          # the median, not the mean


def test_median_bias_is_the_median_over_the_mean():
    assert median_bias(1) == median_bias(2) == 1.0
    assert median_bias(3) == pytest.approx(1 + 1 / 3 - 1 / 2)
    # Periodogram bins are exponentially distributed: median / mean -> ln 2 for many segments.
    assert median_bias(2001) == pytest.approx(np.log(2.0), abs=1e-3)
    rng = np.random.default_rng(3)
    draws = rng.exponential(1.0, (200000, 7))
    assert np.mean(np.median(draws, axis=1)) == pytest.approx(median_bias(7), rel=0.01)


def test_the_evaluation_imports_no_scipy_signal(tmp_path):
    """scipy.signal costs ~0.5-1 s of import: the evaluation (and its figure) do without."""
    _outputs(tmp_path / 'out')
    script = ('import sys\n'
              'from train_rough_ros.evaluation.run import evaluate_outputs\n'
              'evaluate_outputs(sys.argv[1], sys.argv[2], figure=True)\n'
              "print(sorted(m for m in sys.modules if m.startswith('scipy.signal')))")
    done = subprocess.run([sys.executable, '-c', script, str(tmp_path / 'out'), str(TRUTH)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == '[]'
    assert (tmp_path / 'out' / 'roughness.png').is_file()
