"""Voided sleepers: estimation/voids.py, the support stage's void defects, their scoring.

Synthetic bins: a broadband random roughness band-passed like the binner's, a sleeper line at
``d_s`` where asked, and voids shaped as the simulator makes them (``sim/track_line.py``:
flat over the voided spans, raised-cosine edges ``d_s / 2``), band-passed too. Then one run
simulated end to end (slow).
"""
import json

import numpy as np
import pytest

from train_rough_ros.analysis.defects import Defect, read_defects_csv, write_defects_csv
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps, Bins
from train_rough_ros.estimation.voids import (detect_voids, VoidDetector, VoidParams,
                                              void_shape)
from train_rough_ros.evaluation.defect_accuracy import (defect_scores, read_truth_voids,
                                                        TrueVoid, void_scores)
from train_rough_ros.pipeline.support import SupportStage, ZONE_MARGIN_M
from train_rough_ros.sim.rails import Defect as TrueDefect
from train_rough_ros.sim.track_line import TrackVariation, Void, void_factor, void_span_m

from conftest import ROOT
from synthetic import broadband_profile

BIN_M, SHORTEST_M, LONGEST_M = 0.01, 0.0625, 3.0
TAPS = bandpass_taps(BIN_M, LONGEST_M, SHORTEST_M)
SPACING_M = 0.65
START_M = 10.79
VOIDS = (Void(120.0, 1, 0.0), Void(200.0, 2, 0.0), Void(300.0, 3, 0.0))


def roughness(length_m, seed, rms_m=80e-6):
    """A broadband profile on the bin grid, band-passed like the binner's bins."""
    return broadband_profile(length_m, seed, rms_m)


def line(x, rms_m=80e-6, spacing_m=SPACING_M):
    """A sleeper line: fundamental and second harmonic."""
    phase = 2 * np.pi * x / spacing_m
    return np.sqrt(2) * rms_m * (np.cos(phase) + 0.3 * np.cos(2 * phase + 1.0))


def dips(x, voids=VOIDS, depth_m=2e-3):
    """The voids' dips as the simulator shapes their support (band-passed)."""
    shape = 1.0 - void_factor(x, TrackVariation(sleeper_spacing_m=SPACING_M, voids=voids))
    return apply_bandpass(-depth_m * shape, TAPS)


def centre_m(void):
    """The centre of a void's spans (the simulator's placement)."""
    start, end = void_span_m(void, SPACING_M, 0.0)
    return 0.5 * (start + end)


def stream(detector, x, y, spacing, sizes, seed=0, skip=()):
    """Push in random blocks up to ``sizes`` (bins ``skip`` left out); flush; all voids."""
    rng, found, i = np.random.default_rng(seed), [], 0
    keep = np.ones(len(x), dtype=bool)
    keep[list(skip)] = False
    while i < len(x):
        j = min(len(x), i + int(rng.integers(1, sizes)))
        k = keep[i:j]
        found += detector.push(x[i:j][k], y[i:j][k], spacing[i:j][k])
        i = j
    return found + detector.flush()


def described(voids):
    """Compare voids to 1e-9 (FFT rounding aside)."""
    return [(round(v.chainage_m, 6), v.sleepers, round(v.depth_m, 12), round(v.z, 6),
             round(v.weld_ratio, 6)) for v in voids]


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_voids_of_one_to_three_sleepers_are_found_counted_and_placed(seed):
    x, r = roughness(400.0, seed)
    found = detect_voids(x, r + dips(x), SPACING_M, BIN_M)
    assert [v.sleepers for v in found] == [1, 2, 3]
    for v, void in zip(found, VOIDS):
        assert abs(v.chainage_m - centre_m(void)) < 0.05
        assert v.z >= VoidParams().threshold_sigma and v.weld_ratio > 1.0
        assert v.length_m == pytest.approx(void.sleepers * SPACING_M)
        assert 0.5e-3 < v.depth_m < 2.5e-3                 # the dip, band-passed


def test_a_sleeper_line_left_in_the_bins_is_not_seen():
    """Eq. (2) vanishes at every sleeper harmonic: a line 3x the roughness, its size jumping
    threefold over 5 m (as a stiff zone's ends leave it), is no void; the voids still are."""
    x, r = roughness(400.0, 3)
    size = 1.0 + 2.0 * np.clip((x - 220.0) / 5.0, 0.0, 1.0) * np.clip((280.0 - x) / 5.0, 0, 1)
    strong = r + line(x, rms_m=240e-6) * size
    assert detect_voids(x, strong, SPACING_M, BIN_M) == []
    assert [v.sleepers for v in detect_voids(x, strong + dips(x), SPACING_M, BIN_M)] == [1, 2, 3]


def test_a_weld_is_not_a_void():
    """Welds of 0.6-1 mm (the deepest in service), 0.3-0.9 m: significant, but welds."""
    x, r = roughness(400.0, 1)
    welds = [(100.0, 1.0e-3, 0.9), (180.0, 0.8e-3, 0.6), (260.0, 1.0e-3, 0.3),
             (330.0, 0.6e-3, 0.45)]
    y = r + apply_bandpass(sum(TrueDefect(c, 'left', 'weld', depth, length).shape_m(x)
                               for c, depth, length in welds), TAPS)
    assert detect_voids(x, y, SPACING_M, BIN_M) == []
    # Without eq. (3)'s weld test the deepest long weld would pass for a void.
    loose = detect_voids(x, y, SPACING_M, BIN_M, VoidParams(weld_ratio_min=0.0))
    assert any(abs(v.chainage_m - 100.0) < 0.5 for v in loose)
    # Beside the welds, a void of the same depth is found.
    void = Void(140.0, 1, 0.0)
    beside = detect_voids(x, y + dips(x, (void,), 1e-3), SPACING_M, BIN_M)
    assert [v.sleepers for v in beside] == [1]
    assert abs(beside[0].chainage_m - centre_m(void)) < 0.05


def test_no_line_in_use_never_fires():
    x, r = roughness(400.0, 0)
    y = r + dips(x, depth_m=5e-3)
    assert detect_voids(x, y, np.nan, BIN_M) == []
    # The support stage finds no line in broadband roughness: its bins pass, no void either.
    stage = SupportStage(['left'], BIN_M, SHORTEST_M)
    stage.push_all({'left': Bins(x, y)}, flush=True)
    assert stage.spacings_m() == {'left': None} and stage.screen([]) == []


def test_the_voids_found_do_not_depend_on_the_blocks():
    x, r = roughness(400.0, 2)
    y = r + dips(x)
    spacing = np.full(len(x), SPACING_M)
    spacing[:3000] = np.nan                       # the line found from 40.8 m on
    skip = (5000, 17000)                          # two bins missing
    reference = stream(VoidDetector(BIN_M), x, y, spacing, len(x) + 1, skip=skip)
    assert [v.sleepers for v in reference] == [1, 2, 3]
    for sizes, seed in ((7, 1), (300, 2), (2500, 3)):
        found = stream(VoidDetector(BIN_M), x, y, spacing, sizes, seed, skip=skip)
        assert described(found) == described(reference)


def test_a_void_is_decided_within_the_delay():
    x, r = roughness(400.0, 0)
    y = r + dips(x)
    detector = VoidDetector(BIN_M)
    newest, reported = -np.inf, []
    for i in range(0, len(x), 150):
        for v in detector.push(x[i:i + 150], y[i:i + 150], np.full(len(x[i:i + 150]), SPACING_M)):
            # Placed up to a spacing after the bin that decides it.
            assert newest - v.chainage_m < detector.delay_m + SPACING_M
            reported.append(v)
        newest = x[min(i + 150, len(x)) - 1]
    assert [v.sleepers for v in reported + detector.flush()] == [1, 2, 3]
    assert detector.delay_m < 6.0


def test_the_shape_is_the_simulators():
    """Eq. (1) is the simulator's voided support, 1 - v(x) at a factor of 0."""
    xi = np.arange(-3.0, 3.0, 0.001)
    for n in (1, 2, 3):
        void = Void(0.0, n, 0.0)
        start, end = void_span_m(void, SPACING_M, 0.0)
        truth = 1.0 - void_factor(xi + 0.5 * (start + end),
                                  TrackVariation(sleeper_spacing_m=SPACING_M, voids=(void,)))
        np.testing.assert_allclose(void_shape(xi, n, SPACING_M), truth, atol=1e-9)


def _stage_with_voids(seed=0):
    """Two rails of roughness, a line and the voids through a support stage."""
    x, r = roughness(400.0, seed)
    _, r2 = roughness(400.0, seed + 10)
    stage = SupportStage(['left', 'right'], BIN_M, SHORTEST_M)
    bins = {'left': r + line(x) + dips(x), 'right': r2 + line(x) + dips(x)}
    return stage, x, bins


def test_the_support_stage_hands_out_voids_and_drops_welds_within_them():
    stage, x, bins = _stage_with_voids()
    void_at = centre_m(VOIDS[2])                   # three sleepers
    inside = Defect(void_at + 0.5 * 3 * SPACING_M + ZONE_MARGIN_M - 0.1, 'left', 'weld',
                    3e-3, 0.9, 1.0)
    outside = Defect(void_at + 0.5 * 3 * SPACING_M + ZONE_MARGIN_M + 0.1, 'left', 'weld',
                     3e-4, 0.6, 1.0)
    other_rail = Defect(void_at, 'right', 'squat', 2e-4, 0.04, 1.0)
    out, early, i = [], None, 0
    for j in range(2000, len(x) + 2000, 2000):
        stage.push({rail: Bins(x[i:j], b[i:j]) for rail, b in bins.items()})
        if x[min(j, len(x)) - 1] > void_at + 4.0 and early is None:
            # Detections ahead of what the void detector has decided wait.
            early = Defect(x[j - 1] - 1.0, 'left', 'weld', 3e-4, 0.6, 1.0)
            held = stage.screen([early, inside, outside, other_rail])
            assert not {id(d) for d in held} & {id(early), id(inside), id(outside)}
            out += held
        else:
            out += stage.screen([])
        i = j
    stage.flush()
    out += stage.screen([])
    voids = [d for d in out if d.kind == 'void']
    assert sorted((d.rail, d.sleepers) for d in voids) == sorted(
        (rail, v.sleepers) for rail in ('left', 'right') for v in VOIDS)
    assert all(abs(d.chainage_m - centre_m(v)) < 0.05 for d, v in
               zip(sorted(voids, key=lambda d: (d.rail, d.chainage_m)), VOIDS * 2))
    assert all(d.severe == (d.sleepers >= 2) for d in voids)
    assert outside in out and inside not in out and other_rail not in out
    assert sum(d is early for d in out) == 1      # held, then handed out once
    assert stage.summary()['voids_found'] == 6


def test_the_support_stages_voids_do_not_depend_on_the_blocks():
    results = []
    for size in (None, 777, 3000):
        stage, x, bins = _stage_with_voids(seed=4)
        step = size or len(x)
        for i in range(0, len(x), step):
            stage.push({rail: Bins(x[i:i + step], b[i:i + step]) for rail, b in bins.items()})
        stage.flush()
        results.append([(d.rail, round(d.chainage_m, 6), d.sleepers, round(d.depth_m, 12))
                        for d in stage.screen([])])
    assert len(results[0]) == 6 and results[1] == results[0] and results[2] == results[0]


def test_defects_csv_has_the_sleepers_of_voids(tmp_path):
    defects = [Defect(10.0, 'left', 'weld', 3e-4, 0.6, 1.0, significance=12.5, threshold=5.2,
                      background_m=2.4e-5),
               Defect(20.0, 'right', 'void', 1.2e-3, 1.3, 0.8, severe=True, sleepers=2)]
    write_defects_csv(tmp_path / 'defects.csv', defects)
    lines = (tmp_path / 'defects.csv').read_text().splitlines()
    assert lines[0].endswith(',score,sleepers,significance,threshold,background_m')
    assert lines[1].endswith(',1.000,,12.50,5.20,2.400e-05')
    assert lines[2].endswith(',0.800,2,,,')          # a void has no background z
    back = read_defects_csv(tmp_path / 'defects.csv')
    assert [(d.kind, d.sleepers) for d in back] == [('weld', 0), ('void', 2)]
    assert (back[0].significance, back[0].threshold, back[0].background_m) == (12.5, 5.2, 2.4e-5)
    assert np.isnan(back[1].significance)
    # A file written before voids: no column, no sleepers.
    old = tmp_path / 'old.csv'
    old.write_text('chainage_m,rail,kind,depth_m,length_m,score\n1.0,left,weld,3e-4,0.6,1.0\n')
    assert read_defects_csv(old)[0].sleepers == 0 and np.isnan(read_defects_csv(old)[0].threshold)
    bad = tmp_path / 'bad.csv'
    bad.write_text(lines[0] + '\n1.0,left,void,1e-3,0.6,1.0,two,,,\n')
    with pytest.raises(UserError, match="sleepers: expected a whole number of sleepers, got"):
        read_defects_csv(bad)


def test_voids_are_scored_found_counted_and_false_per_km(tmp_path):
    truth = [TrueVoid(100.0, 1, 0.1, 0.65), TrueVoid(300.0, 3, 0.1, 1.95)]

    def void(x, rail, n):
        return Defect(x, rail, 'void', 1e-3, n * 0.65, 1.0, sleepers=n)
    found = [void(100.4, 'left', 1), void(98.8, 'right', 1),          # 1.2 m: not found
             void(300.1, 'left', 1), void(300.0, 'right', 4),          # counts off by 2 and 1
             void(700.0, 'left', 2), Defect(500.0, 'left', 'weld', 3e-4, 0.6, 1.0)]
    scores = void_scores(found, truth, 2000.0)
    assert (scores['found'], scores['expected'], scores['counted_right'],
            scores['count_exact']) == (3, 4, 2, 1)
    assert scores['false_voids'] == 2 and scores['false_voids_per_km'] == 1.0
    assert scores['max_abs_location_error_m'] == pytest.approx(0.4)
    # The weld and squat scores leave the voids out.
    assert defect_scores(found, [], 2000.0, voids=truth)['false_alarms'] == 1
    assert defect_scores(found, [], 2000.0, voids=truth)['voids']['found'] == 3
    # The truth's voids from a simulated bag's scenario.yaml (the centre of their spans).
    (tmp_path / 'scenario.yaml').write_text(
        'track_variation:\n  sleeper_spacing_m: 0.65\n  sleeper_phase_m: 0.0\n'
        '  voids:\n  - {chainage_m: 800.0, sleepers: 3, factor: 0.1}\n')
    assert read_truth_voids(tmp_path / 'scenario.yaml') == [
        TrueVoid(pytest.approx(800.8), 3, 0.1, pytest.approx(1.95))]
    assert read_truth_voids(tmp_path / 'absent.yaml') == []


def test_rigid_track_gives_no_void(tmp_path):
    """The committed default (rigid) bag: no line found, so no void, and the welds kept."""
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import load_params
    from train_rough_ros.model.vehicle import load_vehicle
    bag = ROOT / 'bags' / 'default_short'
    summary = process_bag(bag, load_vehicle(bag / 'truth' / 'vehicle.yaml'), tmp_path / 'out',
                          load_params(ROOT / 'config' / 'estimator.yaml'), figure=False)
    kinds = [d.kind for d in read_defects_csv(tmp_path / 'out' / 'defects.csv')]
    assert 'void' not in kinds and 'weld' in kinds
    assert summary['sleepers']['voids_found'] == 0
    assert summary['defect_accuracy']['voids']['false_voids'] == 0


@pytest.mark.slow
def test_simulated_voids_are_found_within_a_metre_and_counted(runs, tmp_path):
    """A 400 m ballasted run, voids of one to three sleepers at a third of their support."""
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import load_params
    from train_rough_ros.model.linear import Track
    from conftest import params_for
    voids = (Void(130.0, 1, 0.3), Void(220.0, 2, 0.3), Void(310.0, 3, 0.3))
    bag, vehicle = runs('voided_sleepers', length_m=400.0, track=Track(),
                        track_variation=TrackVariation(sleeper_spacing_m=0.65,
                                                       pad_modulation=0.15, voids=voids))
    params = params_for('voided_sleepers', load_params(ROOT / 'config' / 'estimator.yaml'))
    summary = process_bag(bag, vehicle, tmp_path / 'out', params, figure=False)
    scores = summary['defect_accuracy']['voids']
    assert scores['found'] == scores['expected'] == 6, scores
    assert scores['counted_right'] == 6 and scores['false_voids'] == 0, scores
    assert scores['max_abs_location_error_m'] <= 1.0
    # The weld detector's dips at the voids are dropped: its false alarms are not theirs.
    found = read_defects_csv(tmp_path / 'out' / 'defects.csv')
    assert not any(d.kind != 'void' and abs(d.chainage_m - centre_m(v)) < 2.0
                   for d in found for v in voids)
    assert json.loads((tmp_path / 'out' / 'summary.json').read_text())['sleepers'][
        'voids_found'] == 6
