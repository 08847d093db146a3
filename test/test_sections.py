"""Streaming section spectra: the same numbers as the whole-profile function, bounded memory."""
import numpy as np
import pytest

from train_rough_ros.analysis.defects import bridge_reach_m, DefectDetector, defect_zones
from train_rough_ros.analysis.plausibility import IMPLAUSIBLE_EXCESS_DB, LevelMonitor
from train_rough_ros.analysis.sections import Section, SectionLevels, write_sections_csv
from train_rough_ros.analysis.spectra import (iso3095_level_db, section_bands_m,
                                              section_levels_db)
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.sim.rails import Defect as TrueDefect

BIN_M = 0.01
SHORTEST_M = 0.0625
TAPS = bandpass_taps(BIN_M, 3.0, SHORTEST_M)
BANDS = section_bands_m(SHORTEST_M)


def _profile(seed=4, length_m=1234.5, x0_m=10.79):
    """A band-limited rail with welds (two near section ends) and a stretch of NaN bins."""
    rng = np.random.default_rng(seed)
    x = x0_m + BIN_M * np.arange(int(length_m / BIN_M))
    raw = np.cumsum(rng.normal(0, 1e-6, len(x)))
    for c in (150.0, 199.6, 300.4, 640.0, 999.2):
        raw += TrueDefect(c, 'left', 'weld', 0.4e-3, 0.6).shape_m(x)
    r = apply_bandpass(raw, TAPS)
    r[30000:30400] = np.nan                  # 4 m unknown: the section keeps its levels
    r[70000:71500] = np.nan                  # 15 m unknown: that section has none
    return x, r


def _stream(x, r, seed=0, max_block=3000):
    """Feed bins to a detector and a SectionLevels as the pipeline does, in random blocks."""
    rng = np.random.default_rng(seed)
    detector = DefectDetector('left', BIN_M, TAPS)
    sections = SectionLevels(BANDS, BIN_M, 100.0, 'left')
    found, emitted, held, start = [], [], [], 0
    while start < len(x):
        stop = min(len(x), start + int(rng.integers(1, max_block)))
        known_before = detector.final_m
        emitted += sections.push_bins(x[start:stop], r[start:stop])
        new = detector.push(x[start:stop], r[start:stop])
        # final_m's promise: no defect comes later below it.
        assert all(d.chainage_m >= known_before for d in new), (new, known_before)
        found += new
        sections.push_defects(new)
        emitted += sections.advance(detector.final_m)
        held.append(sections.held_bins)
        start = stop
    new = detector.flush()
    found += new
    sections.push_defects(new)
    emitted += sections.finish()
    return sections, found, emitted, detector, held


@pytest.mark.parametrize('seed, max_block', [(0, 3000), (1, 40), (2, 20000)])
def test_streamed_sections_equal_the_whole_profile_function(seed, max_block):
    x, r = _profile()
    sections, found, emitted, _, _ = _stream(x, r, seed, max_block)
    assert len(found) >= 5
    starts, levels = section_levels_db(x, r, 100.0, BANDS, defect_zones(x, found))
    got_starts, got_levels = sections.table()
    np.testing.assert_array_equal(got_starts, starts)
    np.testing.assert_array_equal(got_levels, levels)           # identical, NaN included
    assert [s.start_m for s in emitted] == list(starts)
    assert np.isnan(levels[7]).all() and np.isfinite(levels[3]).all()
    # Without the bridging the sections holding welds would differ: the zones matter.
    _, unbridged = section_levels_db(x, r, 100.0, BANDS)
    assert np.nanmax(np.abs(unbridged - levels)) > 0.5


def test_a_section_waits_for_the_detections_that_can_reach_it():
    x, r = _profile()
    sections, _, _, detector, held = _stream(x, r)
    # Memory: a section plus the detector's delay and a defect's reach (and one block).
    bound_m = 100.0 + detector.delay_m + max(0.5, 0.2) + bridge_reach_m() + 30.0
    assert max(held) * BIN_M <= bound_m
    lazy = SectionLevels(BANDS, BIN_M, 100.0, 'left')
    assert lazy.push_bins(x[:50000], r[:50000]) == []           # no detections known yet
    # Every detection below 250 m known: a later one can still bridge bins from 249 m on.
    done = lazy.advance(250.0)
    assert [s.start_m for s in done] == [0.0, 100.0] and isinstance(done[0], Section)
    assert lazy.advance(300.9) == [] and len(lazy.advance(301.0)) == 1


def test_other_rails_defects_are_not_bridged():
    x, r = _profile()
    mine = SectionLevels(BANDS, BIN_M, 100.0, 'right')
    weld = TrueDefect(150.0, 'left', 'weld', 0.4e-3, 0.6)
    mine.push_defects([weld])
    mine.push_bins(x, r)
    mine.finish()
    np.testing.assert_array_equal(mine.table()[1], section_levels_db(x, r, 100.0, BANDS)[1])


def test_level_monitor_follows_the_sections():
    limit = iso3095_level_db(BANDS)
    monitor = LevelMonitor(BANDS, keep=5)
    monitor.push([Section('left', 100.0 * k, limit + 5.0) for k in range(4)])
    assert not monitor.implausible and monitor.excess_db == pytest.approx([5.0] * 4)
    monitor.push([Section('left', 500.0 + 100.0 * k, limit + IMPLAUSIBLE_EXCESS_DB + 8.0)
                  for k in range(3)])
    assert monitor.implausible and len(monitor.excess_db) == 5
    monitor.push([Section('left', 900.0, np.full(len(BANDS), np.nan))])   # no levels: skipped
    assert len(monitor.excess_db) == 5


def test_sections_csv(tmp_path):
    x, r = _profile(length_m=450.0)
    rails = []
    for rail in ('right', 'left'):
        accumulator = SectionLevels(BANDS, BIN_M, 100.0, rail)
        accumulator.push_bins(x, r)
        accumulator.finish()
        rails.append(accumulator)
    write_sections_csv(tmp_path / 'sections.csv', rails)
    lines = (tmp_path / 'sections.csv').read_text().splitlines()
    assert lines[0].startswith('section_start_m,rail,L_1m_db,L_80cm_db')
    assert lines[0].endswith(',L_8cm_db,max_excess_db,sleeper_spacing_m,sleeper_line_um,'
                             'sleeper_line_all_um,support_variation,valid_fraction')
    assert len(lines) == 1 + 2 * 5
    assert lines[1].startswith('0.0,left,') and lines[6].startswith('0.0,right,')
    assert lines[2].count(',') == len(BANDS) + 2 + 5   # + the 4 sleeper columns, valid_fraction
    assert lines[2].endswith(',1.000')


def test_a_sections_levels_are_those_of_its_valid_bins():
    """Half a section made invalid (values replaced by garbage) keeps the levels of the rest.

    Its levels are those of the valid half (within the spread of a 50 m estimate, 1.5 dB in
    these bands), not diluted by the invalid half (-3 dB) nor raised by its garbage; below
    half valid the section has no levels.
    """
    x, r = _profile(length_m=100.0, x0_m=0.0)
    clean = SectionLevels(BANDS, BIN_M, 100.0, 'left')
    clean.push_bins(x, r)
    reference = clean.finish()[0]
    spoiled = r.copy()
    spoiled[x >= 50.0] = 1e-3                     # 1 mm of nonsense where not valid
    half = SectionLevels(BANDS, BIN_M, 100.0, 'left')
    half.push_bins(x, spoiled, x < 50.0)
    section = half.finish()[0]
    assert section.valid_fraction == pytest.approx(0.5, abs=0.01)
    assert np.nanmax(np.abs(section.levels_db - reference.levels_db)) < 1.5
    little = SectionLevels(BANDS, BIN_M, 100.0, 'left')
    little.push_bins(x, r, x < 40.0)
    assert np.isnan(little.finish()[0].levels_db).all()
