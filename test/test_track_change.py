"""Where the track differs from the calibrated one: a stiff zone found, a uniform line not."""
import csv

import numpy as np
import pytest

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.estimation.track_change import (CELL_M, EXIT_MARGIN_M, flagged_zones,
                                                     SupportProfile, SUPPORT_FACTORS)
from conftest import STIFF_ZONE_M


def _profile(factors, evidence):
    cells = np.arange(len(factors)) * CELL_M
    return SupportProfile(cells, np.asarray(factors, float), np.asarray(evidence, float),
                          np.ones(len(factors)))


def test_zones_merge_flagged_cells_and_drop_lone_ones():
    """Flagged cells 15 m apart or less form one zone; a single 5 m cell is no zone."""
    factors = [1.0] * 40
    evidence = [1.0] * 40
    for i in (10, 11, 12, 14, 15, 30):
        factors[i], evidence[i] = 2.8, 4.0
    zones = flagged_zones(_profile(factors, evidence))
    assert zones == [{'from_m': 50.0, 'to_m': 80.0 + EXIT_MARGIN_M, 'support_factor': 2.8}]
    weak = flagged_zones(_profile(factors, [1.5] * 40))       # no evidence: nothing
    assert weak == []
    assert 1.0 in SUPPORT_FACTORS


@pytest.mark.slow
def test_a_stiff_zone_is_found_and_flagged(stiff_zone_calibrated):
    """A 50 m stiff zone (pad x3, ballast x4) on a ballasted line: found within 10 m."""
    _, _, summary, out = stiff_zone_calibrated
    zones = summary['track_changes']
    stiff = [z for z in zones if z['support_factor'] > 1.6]
    assert len(stiff) == 1, zones
    assert abs(stiff[0]['from_m'] - STIFF_ZONE_M[0]) <= 10.0
    assert abs(stiff[0]['to_m'] - STIFF_ZONE_M[1]) <= 10.0
    assert any('differs from the calibrated model' in w for w in summary['warnings'])
    with open(out / 'sections.csv', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    flagged = {float(r['section_start_m']) for r in rows if r['track_flag'] == '1'}
    assert 200.0 in flagged and 300.0 in flagged and 0.0 not in flagged
    outside = summary['accuracy_outside_track_changes']['left']
    assert outside['max_abs_level_error_db'] < 2.5


@pytest.mark.slow
def test_a_uniform_rigid_line_has_no_track_change(runs, tmp_path):
    """The default rigid line, calibrated: no zone, no warning of one."""
    bag, vehicle = runs('no_defects')
    summary = process_bag(bag, vehicle, tmp_path / 'out', params_from_dict(
        {'calibration': 'auto'}), figure=False)
    assert summary['track_changes'] == []
    assert not any('differs from the calibrated' in w for w in summary['warnings'])
