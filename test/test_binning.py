"""estimation/binning.py: band-pass taps, zero-phase filtering, the chainage grid, rail fusion."""
import numpy as np
import pytest
from scipy import signal

from train_rough_ros.estimation.binning import (apply_bandpass, bandpass_taps, RailFuser,
                                                rails_of_wheels, WheelGrid)

BIN_M = 0.01
LONGEST_M, SHORTEST_M = 3.0, 0.1


def _gain_db(taps, wavelength_m):
    _, h = signal.freqz(taps, worN=np.atleast_1d(1.0 / np.asarray(wavelength_m)), fs=1 / BIN_M)
    return 20 * np.log10(np.abs(h))


@pytest.fixture(scope='module')
def taps():
    return bandpass_taps(BIN_M, LONGEST_M, SHORTEST_M)


def test_bandpass_taps_pass_unit_gain_mid_band_and_stop_outside(taps):
    assert len(taps) % 2 == 1 and len(taps) == 901          # 3 x longest by default, odd
    assert np.allclose(taps, taps[::-1])                     # symmetric: linear phase
    mid_m = np.sqrt(LONGEST_M * SHORTEST_M)
    assert abs(_gain_db(taps, mid_m)[0]) < 0.05
    # Beyond the short end (half the shortest wavelength) the Kaiser window's stop band.
    assert _gain_db(taps, 0.5 * SHORTEST_M)[0] < -60.0
    # Twice the longest wavelength lies in the transition of a 3 x longest filter.
    assert _gain_db(taps, 2.0 * LONGEST_M)[0] < -30.0
    assert abs(np.sum(taps)) < 1e-3                          # no gain at 0 (no drift passes)
    # The edges are the -6 dB points of a windowed-sinc design.
    assert np.allclose(_gain_db(taps, [LONGEST_M, SHORTEST_M]), -6.02, atol=0.1)


def test_bandpass_taps_reject_an_impossible_band():
    with pytest.raises(ValueError):
        bandpass_taps(BIN_M, 0.1, 0.5)                       # shortest > longest
    with pytest.raises(ValueError):
        bandpass_taps(0.1, 3.0, 0.15)                        # shortest below two bins


def test_apply_bandpass_is_zero_phase_and_keeps_nan(taps):
    x = BIN_M * np.arange(4000)
    wave = 1e-5 * np.sin(2 * np.pi * x / 0.5)
    out = apply_bandpass(wave, taps)
    interior = slice(len(taps), len(x) - len(taps))          # away from the zero padding
    # A one-bin shift would leave 2 pi 0.01 / 0.5 = 13 % of the amplitude.
    assert np.max(np.abs(out[interior] - wave[interior])) < 0.01 * 1e-5
    holes = wave.copy()
    holes[[1000, 2000, 2001]] = np.nan
    filtered = apply_bandpass(holes, taps)
    assert np.isnan(filtered[[1000, 2000, 2001]]).all()
    assert np.isfinite(np.delete(filtered, [1000, 2000, 2001])).all()
    # Rows of a 2-D array are filtered independently, as 1-D profiles.
    both = apply_bandpass(np.vstack([wave, holes]), taps)
    assert np.allclose(both[0], out, rtol=0, atol=1e-18)
    assert np.allclose(both[1], filtered, rtol=0, atol=1e-18, equal_nan=True)


def _added_and_flushed(grid, x, r):
    """The bins of one add and the flush after it, as (first, values)."""
    first, values, _ = grid.add(x, r)
    rest_first, rest, _ = grid.flush()
    if len(rest):
        assert rest_first == first + len(values)            # the held bins follow on
    return first, np.concatenate([values, rest])


def test_wheel_grid_interpolates_linearly_and_not_across_gaps():
    grid = WheelGrid(bin_m=0.1, origin_m=0.0, max_gap_m=0.5)
    x = np.array([0.05, 0.33, 0.71, 1.52, 1.64])             # 0.71 -> 1.52: a 0.81 m gap
    r = np.array([1.0, 3.0, -1.0, 5.0, 2.0])
    # Uneven spacing (no six evenly spaced samples about any bin): linear everywhere.
    first, values = _added_and_flushed(grid, x, r)
    assert first == 1 and len(values) == 16                  # bins 0.1 .. 1.6
    between = {0: 1.0 + 2.0 * 0.05 / 0.28,                  # bin 0.1: 0.05 .. 0.33
               2: 1.0 + 2.0 * 0.25 / 0.28,                  # bin 0.3
               3: 3.0 - 4.0 * 0.07 / 0.38,                  # bin 0.4: 0.33 .. 0.71
               6: 3.0 - 4.0 * 0.37 / 0.38}                  # bin 0.7
    for index, value in between.items():
        assert values[index] == pytest.approx(value, abs=1e-12)
    assert np.isnan(values[7:15]).all()                      # bins 0.8 .. 1.5 lie in the gap
    assert values[15] == pytest.approx(5.0 - 3.0 * (1.6 - 1.52) / 0.12)     # bin 1.6


def test_wheel_grid_keeps_the_band_top_where_linear_interpolation_loses_it():
    """7.94 cm roughness sampled every 2 cm (20 m/s at 1 kHz), binned at 1 cm.

    Linear interpolation keeps (2 + cos wD) / 3 of the power on average: -1.8 dB here, the
    band's top. Lanczos-3 keeps it within 0.2 dB, and a constant exactly.
    """
    t_s = np.arange(5000) / 1000.0
    x = 20.0 * t_s + 0.3 * np.sin(t_s)                       # speed varying by 1.5 %
    wavelength_m = 0.0794
    profile = np.sin(2 * np.pi * x / wavelength_m)
    levels_db = {}
    for lanczos in (True, False):
        grid = WheelGrid(bin_m=0.01, origin_m=0.0, max_gap_m=0.5, lanczos=lanczos)
        first, values = _added_and_flushed(grid, x, profile)
        inner = slice(50, -50)
        truth = np.sin(2 * np.pi * 0.01 * np.arange(first, first + len(values)) / wavelength_m)
        levels_db[lanczos] = 10 * np.log10(np.mean(values[inner] ** 2)
                                           / np.mean(truth[inner] ** 2))
        if lanczos:
            assert np.sqrt(np.mean((values - truth)[inner] ** 2)) < 0.03
    assert abs(levels_db[True]) < 0.2
    assert levels_db[False] < -1.2
    _, constant = _added_and_flushed(WheelGrid(0.01, 0.0, 0.5), x, np.full(len(x), 2.5))
    assert constant == pytest.approx(2.5, abs=1e-12)


def test_wheel_grid_sample_by_sample_equals_one_block():
    rng = np.random.default_rng(1)
    # Evenly spaced samples (Lanczos) with a stretch of uneven ones (linear) in the middle.
    x = np.cumsum(np.concatenate([np.full(1000, 0.021), rng.uniform(0.001, 0.03, 1000),
                                  np.full(1000, 0.019)]))
    x[1500:] += 0.4                                          # one gap longer than max_gap_m
    r = rng.normal(size=len(x))
    r[[100, 700]] = np.nan                                   # invalid samples are skipped

    def binned(pieces):
        grid = WheelGrid(bin_m=BIN_M, origin_m=-1.0, max_gap_m=0.25)
        out = {}
        for a, b in pieces:
            first, values, _ = grid.add(x[a:b], r[a:b])
            out.update(zip(range(first, first + len(values)), values))
        first, values, _ = grid.flush()
        out.update(zip(range(first, first + len(values)), values))
        return out
    block = binned([(0, len(x))])
    single = binned([(i, i + 1) for i in range(len(x))])
    assert sorted(block) == sorted(single) and len(block) > 4000
    keys = sorted(block)
    assert np.array_equal(np.array([block[k] for k in keys]), np.array([single[k] for k in keys]),
                          equal_nan=True)
    assert 10 < sum(np.isnan(v) for v in block.values()) < 50     # the gap, ~0.4 m of bins


def test_wheel_grid_break_gap_and_backward_samples():
    grid = WheelGrid(bin_m=0.1, origin_m=0.0, max_gap_m=10.0)
    grid.add(np.array([0.0, 0.45]), np.array([0.0, 1.0]))
    # A sample behind the last one is dropped; the grid goes on from 0.45. Its last bins wait
    # for samples beyond (the interpolation reads three each side): break_gap gives them.
    first, values, _ = grid.add(np.array([0.3, 0.65]), np.array([9.0, 2.0]))
    rest_first, rest, _ = grid.break_gap()
    got = dict(zip(range(first, first + len(values)), values))
    got.update(zip(range(rest_first, rest_first + len(rest)), rest))
    assert sorted(got) == list(range(1, 7))
    assert [got[5], got[6]] == pytest.approx([1.0 + (0.5 - 0.45) / 0.2, 1.0 + 0.15 / 0.2])
    first, values = _added_and_flushed(grid, np.array([2.05, 2.25]), np.array([4.0, 6.0]))
    assert first == 21 and values == pytest.approx([4.5, 5.5])     # nothing from 0.65 on


def _pair(bins):
    return bins.chainage_m, bins.roughness_m


def _identity_fuser(weights):
    return RailFuser([0, 2], weights, bin_m=BIN_M, origin_m=0.0, taps=np.array([1.0]))


def test_rail_fuser_weighted_mean_of_wheels():
    fuser = _identity_fuser({0: 1.0, 2: 3.0})
    a = np.array([1.0, 2.0, 3.0, np.nan, 5.0, np.nan])
    b = np.array([5.0, 6.0, np.nan, 8.0, 1.0, np.nan])
    fuser.add(0, 10, a)
    fuser.add(2, 10, b)
    x, fused = _pair(fuser.advance(16))
    assert x == pytest.approx(BIN_M * np.arange(10, 16))
    expected = [(1 + 15) / 4, (2 + 18) / 4, 3.0, 8.0, (5 + 3) / 4, np.nan]
    assert np.allclose(fused, expected, equal_nan=True)


def test_rail_fuser_bins_are_final_only_when_the_trailing_wheel_is_past(taps):
    half = len(taps) // 2
    fuser = RailFuser([0, 2], {0: 1.0, 2: 1.0}, BIN_M, 0.0, taps)
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=3000), rng.normal(size=3000)
    fuser.add(0, 0, a)                   # the leading wheel is 3000 bins ahead
    fuser.add(2, 0, b[:1000])
    x, first_out = _pair(fuser.advance(1000))   # the caller: the trailing wheel is at bin 1000
    assert len(x) == 1000 - half         # each output needs half a filter of final raw bins
    fuser.add(2, 1000, b[1000:])
    x2, rest = _pair(fuser.advance(3000, flush=True))
    assert x2[0] == pytest.approx(x[-1] + BIN_M)             # no bin twice, none left out
    whole = apply_bandpass(0.5 * (a + b), taps)
    assert np.allclose(np.concatenate([first_out, rest]), whole, rtol=0, atol=1e-12)
    # Bins the trailing wheel had not reached when the first part came out do change:
    # releasing them early would have been wrong.
    assert not np.allclose(apply_bandpass(a, taps)[1000:2000], whole[1000:2000], atol=1e-3)


def test_rail_fuser_chunked_equals_one_shot(taps):
    rng = np.random.default_rng(3)
    n = 230_000                          # past the 100 000-bin trim of the buffers
    weights = {0: 2.0, 2: 0.5}
    profiles = {w: rng.normal(size=n) for w in weights}
    profiles[2][5000:5200] = np.nan      # one wheel missing for a while
    profiles[0][5100:5150] = np.nan      # and both for a shorter while

    one = RailFuser([0, 2], weights, BIN_M, 0.0, taps)
    for w, p in profiles.items():
        one.add(w, 0, p)
    _, oneshot = _pair(one.advance(n, flush=True))

    chunked = RailFuser([0, 2], weights, BIN_M, 0.0, taps)
    done = {0: 0, 2: 0}
    pieces = []
    while min(done.values()) < n:
        for w, p in profiles.items():
            step = int(rng.integers(1, 20000))
            stop = min(n, done[w] + step)
            chunked.add(w, done[w], p[done[w]:stop])
            done[w] = stop
        pieces.append(chunked.advance(min(done.values())).roughness_m)
    pieces.append(chunked.advance(n, flush=True).roughness_m)
    together = np.concatenate(pieces)
    assert len(together) == n and len(pieces) > 10
    assert np.array_equal(np.isnan(together), np.isnan(oneshot))
    assert np.allclose(together, oneshot, rtol=0, atol=1e-12, equal_nan=True)
    # And the one-shot result is the band-passed weighted mean.
    total = sum(weights[w] * np.nan_to_num(p) for w, p in profiles.items())
    weight = sum(weights[w] * np.isfinite(p) for w, p in profiles.items())
    with np.errstate(invalid='ignore'):
        fused = np.where(weight > 0, total / weight, np.nan)
    assert np.allclose(oneshot, apply_bandpass(fused, taps), rtol=0, atol=1e-12, equal_nan=True)
    assert np.isnan(oneshot[5100:5150]).all() and np.isfinite(oneshot[5000:5100]).all()


def test_rails_of_wheels():
    assert rails_of_wheels([0, 1, 2, 5, 6]) == {'left': [0, 2, 6], 'right': [1, 5]}
    assert rails_of_wheels([3, 7]) == {'right': [3, 7]}
    assert rails_of_wheels([]) == {}
