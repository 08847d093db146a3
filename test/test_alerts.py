"""Alerts where the rail changes character (issue #13, item 3), unknown bins, roughness zones.

The detector's background is learnt on a trailing window; after a smooth start or a freshly
ground section it was learnt on the smooth rail, and the rough rail's own bumps stood out as
defects. With the lead (``DetectorParams.lead_m``) they do not, and the welds after the change
are still found.
"""
from dataclasses import replace

import numpy as np
import pytest
import yaml

from train_rough_ros.analysis.defects import DefectDetector, DetectorParams, detect
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.sim.rails import Defect as TrueDefect, make_rails, RoughnessZone
from train_rough_ros.sim.scenario import load_scenario, scenario_from_dict

from conftest import ROOT

TAPS = bandpass_taps(0.01, 3.0, 0.0625)
BEFORE = DetectorParams(lead_m=0.0, weld_profile_threshold_sigma=5.2)   # before issue #13
SMOOTH_END_M, GROUND_M = 100.0, (300.0, 450.0)


def _ramp(x, at_m, length_m=3.0):
    return np.clip((x - at_m) / length_m, 0.0, 1.0)


def _changing_rail(seed=4):
    """600 m: smooth (-20 dB) to 100 m, rough, ground (-17 dB) 300-450 m, rough; two welds."""
    rng = np.random.default_rng(seed)
    x = 0.01 * np.arange(61000) - 5.0
    # The band-pass's own edges (the first and last metres) are left out.
    rough = apply_bandpass(np.cumsum(rng.normal(0, 1.5e-6, len(x))), TAPS)[500:-500]
    x = x[500:-500]
    level = 0.1 + 0.9 * _ramp(x, SMOOTH_END_M - 3.0)
    level *= 1.0 - 0.86 * (_ramp(x, GROUND_M[0]) - _ramp(x, GROUND_M[1] - 3.0))
    welds = [TrueDefect(130.0, 'left', 'weld', 0.3e-3, 0.6),       # 30 m past the smooth start
             TrueDefect(480.0, 'left', 'weld', 0.3e-3, 0.6, peak=True)]   # 30 m past the ground
    defects = apply_bandpass(sum(w.shape_m(x) for w in welds), TAPS)
    return x, level * rough + defects, welds


def _split(found, welds):
    hits = [w for w in welds if any(abs(d.chainage_m - w.chainage_m) <= 1.0 for d in found)]
    false = [d for d in found if all(abs(d.chainage_m - w.chainage_m) > 1.0 for w in welds)]
    return hits, false


def test_no_false_alarm_where_the_rail_changes_character():
    """Smooth start and a ground section: the old background alarmed past both, the new not."""
    x, r, welds = _changing_rail()
    hits, false = _split(detect(x, r, 'left', TAPS, BEFORE), welds)
    assert any(SMOOTH_END_M <= d.chainage_m <= SMOOTH_END_M + 30 for d in false), false
    assert any(GROUND_M[1] <= d.chainage_m <= GROUND_M[1] + 30 for d in false), false
    hits, false = _split(detect(x, r, 'left', TAPS), welds)
    assert not false, [(round(d.chainage_m, 2), d.kind, d.significance) for d in false]
    assert hits == welds                     # the welds past both changes are still found


def test_unknown_bins_give_no_alert_and_are_not_learnt():
    """Bins flagged invalid (or NaN) are unknown: no alert from them, not in the background."""
    rng = np.random.default_rng(5)
    x = 0.01 * np.arange(41000) - 5.0
    r = apply_bandpass(np.cumsum(rng.normal(0, 1.5e-6, len(x))), TAPS)[500:-500]
    x = x[500:-500]
    weld = TrueDefect(300.0, 'left', 'weld', 0.3e-3, 0.6)
    r = r + apply_bandpass(weld.shape_m(x), TAPS)
    plain = detect(x, r, 'left', TAPS)
    assert [round(d.chainage_m) for d in plain] == [300]
    runs = []
    for valid in (None, np.ones(len(x), dtype=bool)):
        detector = DefectDetector('left', 0.01, TAPS)
        runs.append([(d.chainage_m, d.depth_m, d.score) for d in
                     detector.push(x, r, valid=valid) + detector.flush()])
    assert runs[0] == runs[1] and len(runs[0]) == 1
    # Garbage over 150-190 m (a filter re-converging, say): flagged, it neither alarms nor
    # lifts the background (the weld 110 m later is judged as before).
    bad = (x >= 150.0) & (x < 190.0)
    noisy = np.where(bad, 30 * r, r)
    noisy[(x >= 200.0) & (x < 200.5)] = np.nan
    detector = DefectDetector('left', 0.01, TAPS)
    found = detector.push(x, noisy, valid=~bad) + detector.flush()
    assert [round(d.chainage_m) for d in found] == [300]
    assert found[0].significance == pytest.approx(plain[0].significance, rel=0.05)
    assert len(detect(x, noisy, 'left', TAPS)) > 1          # unflagged, the garbage alarms
    # A weld inside an unknown stretch is not reported.
    hidden = DefectDetector('left', 0.01, TAPS)
    assert not hidden.push(x, r, valid=np.abs(x - 300.0) > 2.0) + hidden.flush()


def test_the_lead_is_in_the_stated_delay():
    """Live: reported within ``delay_m``, the lead included; without it, the old delay."""
    old, new = DefectDetector('left', 0.01, TAPS, BEFORE), DefectDetector('left', 0.01, TAPS)
    p = new.params
    assert new.delay_m == pytest.approx(old.delay_m + p.block_m + 1.0 + p.lead_m)
    x, r, _ = _changing_rail()
    newest = -np.inf
    for start in range(0, len(x), 777):
        for d in new.push(x[start:start + 777], r[start:start + 777]):
            assert newest - d.chainage_m < new.delay_m + 0.2
        newest = x[min(start + 777, len(x)) - 1]


def _zones_data():
    data = yaml.safe_load((ROOT / 'config' / 'scenarios' / 'default.yaml').read_text())
    data['roughness_zones'] = [{'from_m': 300.0, 'to_m': 500.0, 'level_offset_db': -18.0}]
    return data


@pytest.mark.parametrize('edit, message', [
    (lambda z: z.update(to_m=200.0), r'roughness_zones\[0\].to_m: must be > from_m'),
    (lambda z: z.pop('level_offset_db'), r'roughness_zones\[0\].level_offset_db: missing'),
    (lambda z: z.update(level_offset_db=-80.0), r'roughness_zones\[0\].level_offset_db: must'),
    (lambda z: z.update(transition_m=-1.0), r'roughness_zones\[0\].transition_m: must be >= 0'),
    (lambda z: z.update(gain=2.0), r'roughness_zones\[0\].gain: unknown key'),
])
def test_bad_roughness_zones_are_one_line_errors(edit, message):
    data = _zones_data()
    edit(data['roughness_zones'][0])
    with pytest.raises(UserError, match=message) as error:
        scenario_from_dict(data, source='bad.yaml')
    assert len(str(error.value).splitlines()) == 1


def test_roughness_zones_scale_the_random_profile_only():
    scenario = scenario_from_dict(_zones_data(), source='z.yaml')
    assert scenario.roughness_zones == (RoughnessZone(300.0, 500.0, -18.0, 5.0),)
    assert scenario.to_dict()['roughness_zones'][0]['level_offset_db'] == -18.0
    assert 'roughness_zones' not in load_scenario('default').to_dict()   # truth as before
    weld = TrueDefect(400.0, 'left', 'weld', 0.3e-3, 0.6)
    common = dict(dx_m=0.001, level_offset_db=-6.0, defects=[weld], seed=1, run_in_start_m=0.0,
                  run_in_length_m=0.0, wheel_radius_m=0.46, envelope=False)
    plain = make_rails(250.0, 550.0, **common)
    zoned = make_rails(250.0, 550.0, zones=scenario.roughness_zones, **common)
    x = plain.x_m
    inside, outside = (x > 310) & (x < 390), (x < 294) | (x > 506)
    random_plain = plain.rail_m - weld.shape_m(x) * (np.arange(2) == 0)[:, None]
    random_zoned = zoned.rail_m - weld.shape_m(x) * (np.arange(2) == 0)[:, None]
    np.testing.assert_allclose(random_zoned[:, inside], 10 ** (-18 / 20) * random_plain[:, inside])
    np.testing.assert_array_equal(random_zoned[:, outside], random_plain[:, outside])


@pytest.mark.slow
def test_smooth_start_and_ground_section_end_to_end(tmp_path):
    """``smooth_start_ground`` (1.5 km): no false alarm where the rail changes character.

    Measured (docs/alerts_results.md): before issue #13 11 false alarms, 10 of them in the
    25 m past the smooth start and the ground section (squat-path "unknown"s of 0.02-0.1 mm
    at z 20-33, weld-path ones at z 9.6); now 1 (0.67 per km), a weld-like bump of the rail
    itself at 1073.3 m (z 5.52 against 5.2; the detector finds it at 5.53 on the band-limited
    true profile too), and every weld (6) and squat (6) found. The issue's 0.2 per km is not
    met over this 1.5 km: that one bump is the random rail's, not the background's.
    """
    from train_rough_ros.app.process import process_bag
    from train_rough_ros.estimation.params import load_params
    scenario = load_scenario('smooth_start_ground')
    from train_rough_ros.sim.simulate import simulate
    result = simulate(scenario)
    from train_rough_ros.sim.output import write_simulation
    write_simulation(result, tmp_path / 'bag')
    summary = process_bag(tmp_path / 'bag', result.vehicle, tmp_path / 'out',
                          load_params(ROOT / 'config' / 'estimator.yaml'), figure=False)
    scores = summary['defect_accuracy']
    assert scores['weld_recall'] == 1.0 and scores['squat_recall'] == 1.0, scores['missed']
    assert scores['matched'] == scores['true_defects'] == 12
    from train_rough_ros.analysis.defects import read_defects_csv
    from train_rough_ros.evaluation.defect_accuracy import match
    _, false, _ = match(read_defects_csv(tmp_path / 'out' / 'defects.csv'), scenario.defects)
    changes_m = [z.to_m + z.transition_m for z in scenario.roughness_zones] + \
        [z.from_m - z.transition_m for z in scenario.roughness_zones[1:]]
    assert all(abs(d.chainage_m - c) > 40.0 for d in false for c in changes_m), false
    assert len(false) <= 1 and scores['false_alarms_per_km'] <= 0.7
    assert all(d.kind == 'weld' and d.significance < 1.1 * d.threshold for d in false), false


def test_long_no_defects_is_long_and_clean():
    scenario = load_scenario('long_no_defects')
    assert scenario.length_m >= 5000.0 and not scenario.defects and scenario.random_roughness
    assert replace(scenario, defects=()).speed.speed_mps == 20.0
