"""Isolated defects, section spectra and the HTML report, against the simulator's truth."""
from html.parser import HTMLParser
import base64
import json

import numpy as np
import pytest

from train_rough_ros.analysis.defects import DefectDetector, detect, read_truth_defects
from train_rough_ros.evaluation.accuracy import (evaluation_bands, load_profile_csv,
                                                 truth_on_grid, weld_separability)
from train_rough_ros.estimation.params import load_params
from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.app.report import write_report
from train_rough_ros.analysis.spectra import band_edges_m, section_levels_db

from conftest import params_for, ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
FULL_M = 1000.0


@pytest.fixture(scope='module')
def processed(runs, tmp_path_factory):
    """Full-length (1 km) runs processed once: name -> (summary, out dir, bag)."""
    cache = {}

    def get(name):
        if name not in cache:
            bag, vehicle = runs(name, length_m=FULL_M)
            out = tmp_path_factory.mktemp(f'out_{name}') / 'out'
            summary = process_bag(bag, vehicle, out, params_for(name, PARAMS),
                                  figure=(name == 'default'))
            cache[name] = (summary, out, bag)
        return cache[name]
    return get


@pytest.mark.parametrize('name', ['default', 'fast', 'variable_speed', 'many_defects'])
def test_defects_found_located_and_sized(processed, name):
    summary, _, bag = processed(name)
    scores = summary['defect_accuracy']
    if name == 'many_defects':                # 12 welds + 12 squats of varied depth
        kinds = [t['kind'] for t in read_truth_defects(bag / 'truth' / 'defects.csv')]
        assert kinds.count('weld') >= 10 and kinds.count('squat') >= 10
        assert scores['welds_counted'] >= 10
    # Welds are counted where an ideal detector could tell them from the rail's own roughness
    # (separability >= 6, from the truth alone); those missed all lie below (many_defects: the
    # 0.10 and 0.12 mm welds, separability 2.8 and 3.8 where the background reaches 4.7).
    assert scores['weld_recall'] >= 0.95, scores['missed']
    assert all(m['separability'] < scores['min_weld_separability']
               for m in scores['missed'] if m['kind'] == 'weld'), scores['missed']
    assert scores['squat_recall'] >= 0.8, scores['missed']
    assert scores['false_alarms'] <= 1                      # over 1 km of track
    assert scores['mean_location_error_m'] <= 0.25
    assert scores['max_abs_weld_depth_error'] <= 0.3


def _near_contact_loss(bag, chainage_m, rail, within_m=1.0):
    """Whether the truth's wheels on ``rail`` left it within ``within_m`` of ``chainage_m``."""
    loss = np.loadtxt(bag / 'truth' / 'contact_loss.csv', delimiter=',', skiprows=1, ndmin=2)
    on_rail = loss[loss[:, 0] % 2 == (0 if rail == 'left' else 1)]
    return bool(np.any((on_rail[:, 1] <= chainage_m + within_m)
                       & (on_rail[:, 2] >= chainage_m - within_m)))


def test_at_30_mps_on_rigid_track_the_wheels_fly(processed):
    """Without the track's flexibility, 30 m/s lifts the wheels: the limits sit where they fly.

    On rigid track the random roughness alone lifts the wheels off the rail about 20 times per
    km and rail at 30 m/s (truth/contact_loss.csv), where the filter's linear contact does not
    hold; the squats give the same landing forces as those lifts. Measured: welds 4/4, the one
    squat longer than 2 v/fs missed (flown over), 2 false alarms per km. The test checks that
    both shortfalls lie where the wheels left the rail, so any other cause fails it.
    """
    summary, out, bag = processed('fast_rigid_track')
    scores = summary['defect_accuracy']
    assert scores['weld_recall'] >= 0.95
    assert scores['mean_location_error_m'] <= 0.25
    assert scores['max_abs_weld_depth_error'] <= 0.3
    truth = read_truth_defects(bag / 'truth' / 'defects.csv')
    found = [(float(r.split(',')[0]), r.split(',')[1])
             for r in (out / 'defects.csv').read_text().strip().splitlines()[1:]]
    alarms = [(x, rail) for x, rail in found
              if not any(t['rail'] == rail and abs(t['chainage_m'] - x) <= 1.0 for t in truth)]
    assert len(alarms) == scores['false_alarms'] <= 3
    assert all(_near_contact_loss(bag, x, rail) for x, rail in alarms), alarms
    missed = [m for m in scores['missed'] if m['kind'] == 'squat'
              and m['length_m'] > scores['min_squat_length_m']]
    assert all(_near_contact_loss(bag, m['chainage_m'], m['rail'], 0.1) for m in missed), missed


def test_weld_separability_is_the_ideal_detectors_snr():
    """On white noise the ideal detector's d' is ||s|| / sigma; it scales with depth."""
    rng = np.random.default_rng(3)
    dx, sigma = 0.01, 20e-6
    x = np.arange(0.0, 2000.0, dx)
    noise = rng.normal(0.0, sigma, len(x))
    truth = {'chainage_m': x, 'left_m': noise, 'right_m': noise}
    weld = {'rail': 'left', 'chainage_m': 500.0, 'depth_m': 0.1e-3, 'length_m': 0.6}
    deeper = dict(weld, depth_m=0.2e-3)
    # The whole band up to the grid's Nyquist (2 bins): white noise stays white.
    d1, d2 = weld_separability(truth, [weld, deeper], shortest_m=2 * dx, longest_m=1e4)
    xi = np.arange(-100, 101) * dx / weld['length_m']
    shape = weld['depth_m'] * np.where(np.abs(xi) < 0.5, np.cos(np.pi * xi) ** 2, 0.0)
    expected = np.sqrt(np.sum(shape ** 2)) / sigma
    assert abs(d1 / expected - 1) < 0.05
    assert abs(d2 / d1 - 2) < 1e-9


def test_no_defects_no_false_alarms(processed):
    summary = processed('no_defects')[0]
    assert summary['defect_accuracy']['true_defects'] == 0
    assert summary['defect_accuracy']['false_alarms'] <= 1    # over 1 km of track


def test_causal_detector_equals_offline_within_its_delay(processed):
    _, out, _ = processed('default')
    grid = load_profile_csv(out / 'roughness.csv')
    summary = json.loads((out / 'summary.json').read_text())
    shortest, longest = summary['identifiable_band_m']
    taps = bandpass_taps(0.01, longest, shortest)
    x, r = grid['chainage_m'], grid['left_m']
    offline = detect(x, r, 'left', taps)
    live = DefectDetector('left', 0.01, taps)
    found, rng = [], np.random.default_rng(0)
    start, newest = 0, -np.inf
    while start < len(x):
        stop = min(len(x), start + int(rng.integers(1, 700)))   # uneven chunks, as live
        for d in live.push(x[start:stop], r[start:stop]):
            # Reported by the first push that brought the profile ``delay_m`` past it (a
            # squat is placed up to 0.2 m before the bin that decided it).
            assert newest - d.chainage_m < live.delay_m + 0.2
            found.append(d)
        newest = x[stop - 1]
        start = stop
    found += live.flush()
    assert len(offline) >= 3
    assert [(round(d.chainage_m, 6), d.kind, round(d.depth_m, 9)) for d in found] == \
        [(round(d.chainage_m, 6), d.kind, round(d.depth_m, 9)) for d in offline]
    assert live.delay_m < 15.0            # look-ahead (~7 m) + the 5 m batches


def test_section_levels_are_right():
    """A profile of one sinusoid per band: each band's level is exactly known."""
    dx, length = 0.01, 100.0
    x = np.arange(0, length, dx)
    bands = evaluation_bands(0.0625)
    amplitudes_m = 1e-6 * np.linspace(5, 40, len(bands))
    profile = sum(a * np.sin(2 * np.pi * x / (length / np.round(length / c)) + k)
                  for k, (a, c) in enumerate(zip(amplitudes_m, bands)))
    _, levels = section_levels_db(x, profile, length, bands)
    expected = 10 * np.log10((amplitudes_m ** 2 / 2) / 1e-12)
    assert np.abs(levels[0] - expected).max() < 0.5


def test_truth_sections_match_an_independent_periodogram(processed):
    from scipy.signal import periodogram
    _, out, bag = processed('default')
    truth = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
    x = np.arange(200.0, 300.0, 0.01)
    profile = truth_on_grid(truth, x, 'left')
    bands = evaluation_bands(0.0625)
    _, ours = section_levels_db(x, profile, 100.0, bands)
    f, psd = periodogram(profile, fs=100.0, window='hann', detrend='linear')
    theirs = []
    for centre in bands:
        long_edge, short_edge = band_edges_m(centre)
        inside = (f >= 1 / long_edge) & (f < 1 / short_edge)
        theirs.append(10 * np.log10(psd[inside].sum() * (f[1] - f[0]) / 1e-12))
    assert np.abs(ours[0] - np.array(theirs)).max() < 0.5


def test_estimated_section_levels_match_truth(processed):
    summary, out, bag = processed('default')
    grid = load_profile_csv(out / 'roughness.csv')
    truth = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
    shortest, longest = summary['identifiable_band_m']
    taps = bandpass_taps(0.01, longest, shortest)
    x = grid['chainage_m']
    from train_rough_ros.analysis.defects import defect_zones, Defect
    rows = (out / 'defects.csv').read_text().strip().splitlines()[1:]
    defects = [Defect(float(r.split(',')[0]), r.split(',')[1], r.split(',')[2],
                      float(r.split(',')[3]), float(r.split(',')[4]), float(r.split(',')[5]))
               for r in rows]
    bridge = defect_zones(x, defects)          # the detected defects, as the product does
    bands = evaluation_bands(shortest)
    for rail in ('left', 'right'):
        ref = apply_bandpass(truth_on_grid(truth, x, rail), taps)
        _, est = section_levels_db(x, grid[f'{rail}_m'], 100.0, bands, bridge)
        _, tru = section_levels_db(x, ref, 100.0, bands, bridge)
        assert np.nanmax(np.abs(est - tru)) <= 2.0
    sections = (out / 'sections.csv').read_text().splitlines()
    assert sections[0].startswith('section_start_m,rail,L_1m_db') and len(sections) > 10


class _Collector(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.tables, self.rows = [], [], 0

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == 'img':
            self.images.append(attrs.get('src', ''))
        if tag == 'table':
            self.tables.append(attrs.get('id'))
        if tag == 'tr' and self.tables and self.tables[-1] == 'defects':
            self.rows += 1


def test_report_is_self_contained(processed):
    summary, out, _ = processed('default')
    page = write_report(out).read_text()
    parser = _Collector()
    parser.feed(page)
    assert len(parser.images) == 2
    for src in parser.images:
        assert src.startswith('data:image/png;base64,')
        assert base64.b64decode(src.split(',', 1)[1])[:8] == b'\x89PNG\r\n\x1a\n'
    assert {'summary', 'defects', 'sections'} <= set(parser.tables)
    assert parser.rows == summary['defects_found'] + 1          # header + one per defect
