"""The figures' overview: a min/max envelope in bounded memory and zooms at the defects.

And the figures drawn from it (:mod:`train_rough_ros.app.figures`).
"""
from types import SimpleNamespace
import warnings

from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
import numpy as np
import pytest

from train_rough_ros.analysis.overview import overview_of, ProfileOverview
from train_rough_ros.analysis.spectra import section_bands_m
from train_rough_ros.app import figures

BIN_M = 0.01


def _rail(seed=0, n=40000, x0_m=10.79):
    rng = np.random.default_rng(seed)
    x = x0_m + BIN_M * np.arange(n)
    r = rng.normal(0.0, 1e-5, n)
    r[5000:5200] = np.nan
    r[int(3 / BIN_M) * 7:int(3 / BIN_M) * 7 + 250] = np.nan     # a whole cell unknown later on
    return x, r


def _push_blocks(overview, rail, x, r, seed=1):
    rng = np.random.default_rng(seed)
    start = 0
    while start < len(x):
        stop = min(len(x), start + int(rng.integers(1, 700)))
        overview.push_bins(rail, x[start:stop], r[start:stop])
        start = stop


def _reference(x, r, level):
    """Min and max of the bins of each cell (``round(x / bin) >> level``), by numpy."""
    cells = np.round(x / BIN_M).astype(np.int64) >> level
    ids = np.arange(cells[0], cells[-1] + 1)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)            # all-NaN cells
        lo = np.array([np.nanmin(r[cells == c]) if np.any(cells == c) else np.nan for c in ids])
        hi = np.array([np.nanmax(r[cells == c]) if np.any(cells == c) else np.nan for c in ids])
    return lo, hi


@pytest.mark.parametrize('max_cells', [1 << 17, 3000])
def test_envelope_is_the_min_and_max_per_cell(max_cells):
    x, r = _rail()
    overview = ProfileOverview(BIN_M, max_cells=max_cells)
    _push_blocks(overview, 'left', x, r)
    level = int(round(np.log2(overview.cell_size_m('left') / BIN_M)))
    assert (level == 0) == (max_cells > len(x))                 # 3000 cells: merged 4 times
    edges, lo, hi = overview.envelope('left')
    assert len(lo) <= max_cells
    ref_lo, ref_hi = _reference(x, r, level)
    first = int(np.flatnonzero(np.isfinite(lo))[0])                # cells before the first bin
    np.testing.assert_array_equal(lo[first:first + len(ref_lo)], ref_lo)
    np.testing.assert_array_equal(hi[first:first + len(ref_hi)], ref_hi)
    assert edges[first] <= x[0] < edges[first + 1]
    assert np.isnan(lo[first + len(ref_lo):]).all()


def test_envelope_per_pixel_keeps_every_peak():
    x, r = _rail(n=60000)
    r[33333] = 9e-4                                               # one bin, far above the rest
    overview = ProfileOverview(BIN_M)
    _push_blocks(overview, 'left', x, r)
    edges, lo, hi = overview.envelope('left', pixels=700)
    assert len(lo) <= 700 and len(edges) == len(lo) + 1
    assert np.nanmax(hi) == 9e-4 and np.nanmin(lo) == np.nanmin(r)
    peak = int(np.nanargmax(hi))
    assert edges[peak] <= x[33333] < edges[peak + 1]


def _defect(chainage_m, score, depth_m, rail='left'):
    return SimpleNamespace(chainage_m=chainage_m, rail=rail, kind='weld', score=score,
                           depth_m=depth_m, length_m=0.6)


def test_zooms_are_the_raw_bins_around_the_best_defects():
    x, r = _rail(n=80000)
    defects = [_defect(20.0 + 30.0 * k, score=min(1.0, 0.1 * k), depth_m=1e-4 * k)
               for k in range(25)]
    overview = ProfileOverview(BIN_M, max_zooms=12)
    rng = np.random.default_rng(5)
    start = 0
    while start < len(x):
        stop = min(len(x), start + int(rng.integers(1, 900)))
        overview.push_bins('left', x[start:stop], r[start:stop])
        # Reported as the detector does: once the bins are ~12 m past the defect.
        overview.push_defects([d for d in defects
                               if x[start] - 12.0 < d.chainage_m <= x[stop - 1] - 12.0])
        start = stop
    overview.finish()
    kept = sorted(d.chainage_m for d in (z.defect for z in overview.zooms))
    assert kept == [20.0 + 30.0 * k for k in range(13, 25)]    # score then depth: the last 12
    for zoom in overview.zooms:
        inside = np.abs(x - zoom.defect.chainage_m) <= overview.zoom_half_m
        np.testing.assert_array_equal(zoom.chainage_m, x[inside])
        np.testing.assert_array_equal(zoom.roughness_m, r[inside])
    assert len(overview._recent['left'][0]) <= (overview.history_m + 9.0) / BIN_M + 1


def test_whole_arrays_give_the_streamed_overview():
    x, r = _rail(n=30000)
    defects = [_defect(60.0, 1.0, 3e-4), _defect(61.0, 0.5, 1e-4, rail='right'),
               _defect(x[-1] - 1.0, 0.9, 2e-4)]
    whole = overview_of(x, {'left': r, 'right': -r}, defects, BIN_M)
    streamed = ProfileOverview(BIN_M)
    streamed.push_defects(defects)
    _push_blocks(streamed, 'left', x, r)
    _push_blocks(streamed, 'right', x, -r)
    streamed.finish()
    for rail in ('left', 'right'):
        for a, b in zip(whole.envelope(rail), streamed.envelope(rail)):
            np.testing.assert_array_equal(a, b)
    assert [(z.defect.chainage_m, len(z.chainage_m)) for z in whole.zooms] == \
        [(z.defect.chainage_m, len(z.chainage_m)) for z in streamed.zooms]
    assert len(whole.zooms) == 3 and len(whole.zooms[1].chainage_m) < 1001   # cut at the end
    assert whole.rails == ['left', 'right'] and whole.extent_m['left'] == [x[0], x[-1]]


@pytest.fixture
def drawn(monkeypatch):
    """Collect the figures as they are saved (the PNG is still written) and count each draw.

    Drawn once: a layout engine, ``tight_layout`` or ``bbox_inches='tight'`` draws the figure
    a second time to measure it, as long again as the drawing.
    """
    saved, draws = [], []
    save, draw = Figure.savefig, Figure.draw

    def keep(fig, *args, **kwargs):
        saved.append(fig)
        return save(fig, *args, **kwargs)

    def count(fig, renderer):
        draws.append(fig)
        return draw(fig, renderer)
    monkeypatch.setattr(Figure, 'savefig', keep)
    monkeypatch.setattr(Figure, 'draw', count)
    yield saved
    assert draws == saved


def _levels(rail, sections, known=True):
    bands = section_bands_m(0.0625)
    levels = np.linspace(-5.0, 25.0, sections * len(bands)).reshape(sections, len(bands))
    starts = 100.0 * np.arange(sections)
    return SimpleNamespace(rail=rail, bands_m=bands, section_m=100.0,
                           table=lambda: (starts, levels if known else levels * np.nan))


def test_roughness_figure_holds_envelopes_defects_zooms_and_spectra(tmp_path, drawn):
    x, r = _rail(n=30000)
    found = [_defect(60.0, 1.0, 3e-4), _defect(61.0, 0.5, 1e-4, rail='right'),
             _defect(200.0, 0.9, 2e-4)]
    # Many true defects: one artist for their lines, and no labels past MAX_LABELS.
    true = [SimpleNamespace(chainage_m=12.0 + 0.5 * k, rail='left', kind='weld')
            for k in range(figures.MAX_LABELS + 1)] + \
        [SimpleNamespace(chainage_m=61.0, rail='right', kind='squat')]
    estimate = overview_of(x, {'left': r, 'right': -r}, found, BIN_M)
    truth = figures.TruthOverlay(overview_of(x, {'left': r, 'right': -r}, found, BIN_M), true)
    summary = {'identifiable_band_m': [0.0625, 3.0], 'vehicle': 'coach', 'bag': 'bag'}
    path = figures.roughness_figure(estimate, found, summary, tmp_path / 'roughness.png',
                                    truth=truth, sections=[_levels('left', 3),
                                                           _levels('right', 3)])
    assert path.stat().st_size > 20000
    fig, = drawn
    left, right, *zooms, spectrum_left, spectrum_right = fig.axes
    assert len(zooms) == 3                                  # one axes per zoom, no empty ones
    assert [z.get_title().split(' at ')[0] for z in zooms] == ['left weld', 'right weld',
                                                               'left weld']
    for ax, rail, true_here, labels in [(left, 'left', 31, 0), (right, 'right', 1, 1)]:
        assert ax.get_title().startswith(f'{rail} rail: roughness, band 6.25 cm to 3 m')
        assert len(ax.collections) == 3                     # truth, estimate, true defects
        marks, = [c for c in ax.collections if isinstance(c, LineCollection)]
        assert len(marks.get_segments()) == true_here
        assert len(ax.texts) == labels
        detected, = ax.lines
        assert len(detected.get_xdata()) == sum(d.rail == rail for d in found)
        low, high = ax.get_ylim()
        assert low < -1e6 * np.nanmax(r) and high > 1e6 * np.nanmax(r)
    assert [t.get_text() for t in spectrum_left.get_xticklabels()][:2] == ['1 m', '80 cm']
    assert len(spectrum_left.lines) == 2                    # the sections' mean and ISO 3095
    # A run shorter than a section: the spectrum says so and shows the limit alone.
    figures.roughness_figure(estimate, found, summary, tmp_path / 'short.png',
                             sections=[_levels('left', 2, known=False)])
    spectrum = drawn[-1].axes[-2]
    assert spectrum.get_title().endswith('no section of 100 m with 90% of its bins known')
    assert [line.get_label() for line in spectrum.lines] == ['ISO 3095 limit']


def test_sections_figure_shares_one_colour_bar_and_says_when_no_level(tmp_path, drawn):
    figures.sections_figure([_levels('right', 720, known=False), _levels('left', 720)],
                            tmp_path / 'sections.png')
    fig, = drawn
    left, right, colour_bar = fig.axes
    image, = left.images
    assert isinstance(image, AxesImage) and image.get_array().shape == (12, 720)
    assert image.get_extent()[:2] == [0.0, 72000.0]
    assert not right.images and 'no section of 100 m with 90% of its bins known' in \
        right.texts[0].get_text()
    assert colour_bar.get_ylabel() == 'level minus ISO 3095 limit (dB)'
    assert (tmp_path / 'sections.png').stat().st_size > 5000
