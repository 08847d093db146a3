"""Isolated defects, section spectra and the HTML report, against the simulator's truth."""
from dataclasses import replace
from html.parser import HTMLParser
import base64
import json

import numpy as np
import pytest

from train_rough_ros.analysis.defects import (DefectDetector, DetectorParams, defect_zones,
                                              detect, detector_params_from_dict,
                                              read_defects_csv, write_defects_csv)
from train_rough_ros.analysis.spectra import band_edges_m, section_bands_m, section_levels_db
from train_rough_ros.app.report import MAX_TABLE_ROWS, write_report
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.estimation.params import load_params
from train_rough_ros.evaluation.accuracy import load_profile_csv, truth_on_grid, weld_separability
from train_rough_ros.evaluation.defect_accuracy import read_truth_defects
from train_rough_ros.sim.rails import Defect as TrueDefect

from conftest import params_for, ROOT

PARAMS = load_params(ROOT / 'config' / 'estimator.yaml')
FULL_M = 1000.0


@pytest.fixture(scope='module')
def processed(runs, tmp_path_factory):
    """Full-length (1 km) runs processed once: name -> (summary, out dir, bag)."""
    from train_rough_ros.app.process import process_bag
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
        kinds = [t.kind for t in read_truth_defects(bag / 'truth' / 'defects.csv')]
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
    squat longer than 2 v/fs missed (flown over), no false alarm (2 per km, both a flight's
    short rise, before those were taken for flights). The test checks that the shortfalls lie
    where the wheels left the rail, so any other cause fails it.
    """
    summary, out, bag = processed('fast_rigid_track')
    scores = summary['defect_accuracy']
    assert scores['weld_recall'] >= 0.95
    assert scores['mean_location_error_m'] <= 0.25
    assert scores['max_abs_weld_depth_error'] <= 0.3
    truth = read_truth_defects(bag / 'truth' / 'defects.csv')
    found = [(d.chainage_m, d.rail) for d in read_defects_csv(out / 'defects.csv')]
    alarms = [(x, rail) for x, rail in found
              if not any(t.rail == rail and abs(t.chainage_m - x) <= 1.0 for t in truth)]
    assert len(alarms) == scores['false_alarms'] <= 3
    assert all(_near_contact_loss(bag, x, rail) for x, rail in alarms), alarms
    missed = [m for m in scores['missed'] if m['kind'] == 'squat'
              and m['length_m'] > scores['min_squat_length_m']]
    assert all(_near_contact_loss(bag, m['chainage_m'], m['rail'], 0.1) for m in missed), missed


def test_a_short_rise_is_a_flight_not_a_weld():
    """A rise shorter than a weld is a wheel's flight: no alert, or its squat's (DetectorParams).

    Pairs of lifts 0.19 m apart (the wheels' bounce at 30 m/s on rigid track) give rises on
    the shortest weld template; one follows a squat too shallow for the squat path alone.
    """
    rng = np.random.default_rng(5)
    taps = bandpass_taps(0.01, 3.0, 0.0938)                  # the band at 30 m/s
    x = 0.01 * np.arange(30000)
    raw = np.cumsum(rng.normal(0, 1.5e-6, len(x))) + rng.normal(0, 2e-6, len(x))

    def lift(c, h):
        return h * np.exp(-0.5 * ((x - c) / 0.04) ** 2)
    for c, h in ((100.0, 25e-6), (150.0, 37.5e-6), (200.0, 50e-6)):
        raw += lift(c, h) + lift(c + 0.19, 0.7 * h)
    raw += TrueDefect(250.0, 'left', 'squat', 0.05e-3, 0.05).shape_m(x) + lift(250.11, 50e-6)
    x, r = x[:28000], apply_bandpass(raw, taps)[:28000]     # no band-pass edge at the end
    before = detect(x, r, 'left', taps, DetectorParams(weld_min_rise_length_m=0.0))
    assert [(round(d.chainage_m), d.kind, d.peak, d.length_m) for d in before] == \
        [(200, 'weld', True, 0.2), (250, 'weld', True, 0.2)]
    after = detect(x, r, 'left', taps)
    assert [(d.kind, d.peak) for d in after] == [('squat', False)]
    squat = after[0]
    assert abs(squat.chainage_m - 250.0) <= 0.1
    # Below the squat threshold on its own: the flight it caused confirms it.
    assert 0.8 * squat.threshold <= squat.significance < squat.threshold


def test_weld_separability_is_the_ideal_detectors_snr():
    """On white noise the ideal detector's d' is ||s|| / sigma; it scales with depth."""
    rng = np.random.default_rng(3)
    dx, sigma = 0.01, 20e-6
    x = np.arange(0.0, 2000.0, dx)
    noise = rng.normal(0.0, sigma, len(x))
    truth = {'chainage_m': x, 'left_m': noise, 'right_m': noise}
    weld = TrueDefect(500.0, 'left', 'weld', 0.1e-3, 0.6)
    deeper = replace(weld, depth_m=0.2e-3)
    # The whole band up to the grid's Nyquist (2 bins): white noise stays white.
    d1, d2 = weld_separability(truth, [weld, deeper], shortest_m=2 * dx, longest_m=1e4)
    xi = np.arange(-100, 101) * dx / weld.length_m
    shape = weld.depth_m * np.where(np.abs(xi) < 0.5, np.cos(np.pi * xi) ** 2, 0.0)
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
    assert [(round(d.chainage_m, 6), d.kind, round(d.depth_m, 9), round(d.score, 9))
            for d in found] == \
        [(round(d.chainage_m, 6), d.kind, round(d.depth_m, 9), round(d.score, 9))
         for d in offline]
    # Look-ahead (~7 m) + the 5 m batches + the background's lead (a block, 1 m, lead_m).
    assert live.delay_m < 15.0 + 6.0 + live.params.lead_m


def test_detections_do_not_depend_on_the_chunking():
    """Scores too: the background spread is taken in blocks aligned on the grid, not the pushes."""
    rng = np.random.default_rng(3)
    taps = bandpass_taps(0.01, 3.0, 0.0625)
    x = 0.01 * np.arange(120000)
    raw = np.cumsum(rng.normal(0, 1.5e-6, len(x)))
    for c in rng.uniform(40, 1190, 16):
        raw += TrueDefect(c, 'left', rng.choice(['weld', 'squat']), rng.uniform(0.1e-3, 1e-3),
                          rng.choice([0.04, 0.06, 0.3, 0.6])).shape_m(x)
    r = apply_bandpass(raw, taps)

    def streamed(seed):
        chunks = np.random.default_rng(seed)
        detector, found, start = DefectDetector('left', 0.01, taps), [], 0
        while start < len(x):
            stop = min(len(x), start + int(chunks.integers(1, 1500)))
            found += detector.push(x[start:stop], r[start:stop])
            start = stop
        return [(round(d.chainage_m, 6), d.kind, round(d.depth_m, 12), round(d.score, 9))
                for d in found + detector.flush()]
    first = streamed(0)
    assert len(first) >= 12 and any(score < 1.0 for *_, score in first)
    assert streamed(1) == streamed(2) == first


def test_section_levels_are_right():
    """A profile of one sinusoid per band: each band's level is exactly known."""
    dx, length = 0.01, 100.0
    x = np.arange(0, length, dx)
    bands = section_bands_m(0.0625)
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
    bands = section_bands_m(0.0625)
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
    defects = read_defects_csv(out / 'defects.csv')
    bridge = defect_zones(x, defects)          # the detected defects, as the product does
    bands = section_bands_m(shortest)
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


def test_detector_settings_from_a_parameter_file():
    params = detector_params_from_dict({'weld_threshold_sigma': 6, 'min_depth_m': 0.1e-3,
                                        'template_lengths_m': [0.05, 0.3, 0.6]}, 'P.yaml')
    assert params == DetectorParams(weld_threshold_sigma=6.0, min_depth_m=0.1e-3,
                                    template_lengths_m=(0.05, 0.3, 0.6))
    assert detector_params_from_dict(None, 'P.yaml') == DetectorParams()
    cases = [
        ({'weld_sigma': 5}, 'P.yaml: detector.weld_sigma: unknown setting (allowed: '
                            'template_lengths_m, weld_threshold_sigma,'),
        ({'min_depth_m': 0.05}, 'P.yaml: detector.min_depth_m: must be within 0..0.01, got '
                                '0.05'),
        ({'squat_threshold_sigma': -1}, 'P.yaml: detector.squat_threshold_sigma: must be > 0 '
                                        'and <= 1000, got -1'),
        ({'background_m': 'long'}, "P.yaml: detector.background_m: must be a number > 0 and "
                                   "<= 10000, got 'long'"),
        ({'template_lengths_m': 0.3}, 'P.yaml: detector.template_lengths_m: must be a list of '
                                      'lengths (m), got 0.3'),
        ({'template_lengths_m': [0.3, -0.1]}, 'P.yaml: detector.template_lengths_m[1]: must '
                                              'be > 0 and <= 10, got -0.1'),
        ({'template_lengths_m': [0.3, 0.6]}, 'P.yaml: detector.template_lengths_m: none is <= '
                                             'squat_max_length_m (0.1 m): the squat path'),
        ({'min_background_m': 40.0}, 'P.yaml: detector.min_background_m: must be <= '
                                     'background_m (30 m), got 40'),
        ({'weld_min_rise_length_m': -0.1}, 'P.yaml: detector.weld_min_rise_length_m: must be '
                                           'within 0..10, got -0.1'),
        ([1, 2], 'P.yaml: detector: expected a mapping'),
    ]
    for data, message in cases:
        with pytest.raises(UserError) as error:
            detector_params_from_dict(data, 'P.yaml')
        assert str(error.value).startswith(message), str(error.value)
        assert len(str(error.value).splitlines()) == 1


def test_defects_csv_reads_back_as_detections(tmp_path):
    x = np.arange(0.0, 400.0, 0.01)
    rng = np.random.default_rng(2)
    taps = bandpass_taps(0.01, 3.0, 0.0625)
    raw = np.cumsum(rng.normal(0, 1e-6, len(x)))
    for c, depth in ((100.0, 0.3e-3), (250.0, 0.7e-3)):
        raw += TrueDefect(c, 'left', 'weld', depth, 0.6).shape_m(x)
    found = detect(x, apply_bandpass(raw, taps), 'left', taps)
    assert [round(d.chainage_m) for d in found][:2] == [100, 250] and found[1].severe
    write_defects_csv(tmp_path / 'defects.csv', found)
    back = read_defects_csv(tmp_path / 'defects.csv')

    def described(defects):
        return [(d.rail, d.kind, d.severe) for d in defects]
    assert described(back) == described(found)
    np.testing.assert_allclose([d.depth_m for d in back], [d.depth_m for d in found], rtol=1e-4)
    assert not hasattr(back[0], 'sigma')


def test_report_tables_are_capped(tmp_path):
    """An hour's defects and sections: the page shows the first rows, says where the rest are."""
    from train_rough_ros.analysis.defects import Defect
    rows = MAX_TABLE_ROWS + 57
    defects = [Defect(10.0 * k, 'left', 'weld', 6e-4 if k % 2 else 2e-4, 0.6, 1.0)
               for k in range(rows)]
    write_defects_csv(tmp_path / 'defects.csv', defects)
    sections = ''.join(f'{100.0 * k:.1f},left,10.00,1.00\n' for k in range(1440))
    (tmp_path / 'sections.csv').write_text('section_start_m,rail,L_1m_db,max_excess_db\n'
                                           + sections)
    (tmp_path / 'summary.json').write_text(json.dumps({'defects_found': rows}))
    page = write_report(tmp_path).read_text()
    parser = _Collector()
    parser.feed(page)
    assert parser.rows == MAX_TABLE_ROWS + 1 and parser.images == []
    assert f'57 more in defects.csv (the first {MAX_TABLE_ROWS} are shown)' in page
    assert f'{1440 - MAX_TABLE_ROWS} more in sections.csv' in page
    assert page.count('<tr class="severe">') == MAX_TABLE_ROWS // 2
    assert len(page) < 200_000
