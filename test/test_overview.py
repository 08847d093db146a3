"""The figures' overview: a min/max envelope in bounded memory and zooms at the defects."""
from types import SimpleNamespace
import warnings

import numpy as np
import pytest

from train_rough_ros.analysis.overview import overview_of, ProfileOverview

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
