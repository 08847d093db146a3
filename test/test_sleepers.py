"""estimation/sleepers.py: the sleeper spacing, the streaming line remover, the support numbers.

Synthetic profiles: a broadband random roughness (one-sided spectrum ~ k^-3, band-limited as
the binner's output is) plus, where asked, a sleeper line at ``d_s`` with a few harmonics
whose amplitude and phase wander slowly along the line.
"""
import numpy as np
import pytest

from synthetic import BIN_M, broadband_profile, SHORTEST_M
from train_rough_ros.analysis.spectra import band_edges_m, section_bands_m
from train_rough_ros.analysis.spectra import third_octave_levels_db
from train_rough_ros.estimation.binning import Bins
from train_rough_ros.estimation.sleepers import (
    band_loss_fraction, CLIP_MARGIN_M, CONTRAST_MIN, DEFAULT_WINDOW_M, detect_spacing,
    EMIT_M, LineBins,
    pad_line_factor, periodic_amplitude_m, relative_stiffness_variation, SleeperLine,
    static_deflection_m)
from train_rough_ros.model.linear import Track

LINE_RMS_M = 80e-6              # the fundamental, ~17 dB above the 63 cm band's roughness


def roughness(length_m, seed, rms_m=15e-6):
    """A broadband profile on the bin grid, band-passed like the binner's bins."""
    return broadband_profile(length_m, seed, rms_m)


def sleeper_line(x, spacing_m, seed=0, rms_m=LINE_RMS_M):
    """Fundamental and two harmonics, amplitude +-20 % and phase +-0.3 rad over ~100 m."""
    rng = np.random.default_rng(seed)
    slow = [np.interp(x, np.arange(x[0] - 50, x[-1] + 100, 50.0),
                      rng.standard_normal(len(np.arange(x[0] - 50, x[-1] + 100, 50.0))))
            for _ in range(2)]
    amplitude = np.sqrt(2) * rms_m * (1 + 0.2 * np.tanh(slow[0]))
    phase = 2 * np.pi * x / spacing_m + 0.3 * np.tanh(slow[1])
    return amplitude * (np.cos(phase) + 0.3 * np.cos(2 * phase + 1.0)
                        + 0.1 * np.cos(3 * phase + 2.0))


def run(remover, x, y, sizes=None, seed=0):
    """Push ``(x, y)`` in one block or in random blocks up to ``sizes``; flush; join."""
    parts, i = [], 0
    rng = np.random.default_rng(seed)
    while i < len(x):
        j = len(x) if sizes is None else min(len(x), i + int(rng.integers(1, sizes)))
        parts.append(remover.push(Bins(x[i:j], y[i:j])))
        i = j
    parts.append(remover.flush())
    return LineBins.concatenate(parts)


def band_error_db(estimate, truth):
    """Level error per 1/3-octave band (dB), the first and last 30 m left out."""
    inner = slice(3000, len(truth) - 3000)
    bands = section_bands_m(SHORTEST_M)
    return bands, (third_octave_levels_db(estimate[inner], BIN_M, bands)
                   - third_octave_levels_db(truth[inner], BIN_M, bands))


@pytest.mark.parametrize('spacing_m', [0.6, 0.65, 0.5, 0.8])
def test_spacing_is_found_within_a_tenth_of_a_percent(spacing_m):
    x, r = roughness(100.0, seed=1)
    fit = detect_spacing(r + sleeper_line(x, spacing_m), BIN_M, SHORTEST_M)
    assert fit.found and fit.contrast > 10 * CONTRAST_MIN
    assert abs(fit.spacing_m / spacing_m - 1) < 1e-3           # the issue asks 1 %
    assert fit.harmonics == (1, 2, 3)                          # those of the line, no more


def test_a_pure_tone_is_not_taken_for_two_thirds_of_its_spacing():
    """Without background the weak harmonics weigh as much as the fundamental (eq. 1)."""
    x = BIN_M * np.arange(10000)
    phase = 2 * np.pi * x / 0.83
    fit = detect_spacing(np.cos(phase) + 0.3 * np.cos(2 * phase) + 0.1 * np.cos(3 * phase),
                         BIN_M, SHORTEST_M)
    assert abs(fit.spacing_m / 0.83 - 1) < 1e-3                # not 2/3 of it (0.553 m)


@pytest.mark.parametrize('seed', range(6))
def test_no_line_is_found_in_broadband_roughness(seed):
    x, r = roughness(100.0, seed=seed)
    fit = detect_spacing(r, BIN_M, SHORTEST_M)
    assert not fit.found and fit.contrast < 0.5 * CONTRAST_MIN


def test_a_squat_neither_hides_the_line_nor_makes_one():
    x, r = roughness(100.0, seed=2)
    squat = np.where(np.abs(x - 60.0) < 0.03, -1e-3, 0.0)      # 1 mm deep, 6 cm long
    assert not detect_spacing(r + squat, BIN_M, SHORTEST_M).found
    fit = detect_spacing(r + squat + sleeper_line(x, 0.6), BIN_M, SHORTEST_M)
    assert fit.found and abs(fit.spacing_m / 0.6 - 1) < 1e-3


def test_removal_brings_every_band_back_to_the_roughness():
    x, r = roughness(500.0, seed=3)
    y = r + sleeper_line(x, 0.6)
    out = run(SleeperLine(BIN_M, SHORTEST_M), x, y)
    assert np.array_equal(out.chainage_m, x)
    bands, before = band_error_db(y, r)
    _, after = band_error_db(out.roughness_m, r)
    lines = [0.63, 0.315, 0.2]                                 # the fundamental, harmonics
    held = np.isin(np.round(bands, 2), [round(b, 2) for b in lines])
    assert np.all(before[held] > 10.0)
    assert np.all(np.abs(after) < 1.5), after
    # What the notch takes of a band holding a harmonic (module doc): no more than predicted
    # for a flat spectrum plus the residual, no less than half of it.
    long_edge, short_edge = band_edges_m(bands)
    loss = 10 * np.log10(1 - band_loss_fraction(DEFAULT_WINDOW_M,
                                                1 / short_edge[2] - 1 / long_edge[2]))
    assert loss - 1.0 < after[2] < 0.5 * loss + 1.0
    assert np.all(np.abs(after[~held]) < 0.3)                  # the other bands untouched


def test_the_line_and_its_size_are_reported():
    x, r = roughness(500.0, seed=4)
    line = sleeper_line(x, 0.6, seed=4)
    remover = SleeperLine(BIN_M, SHORTEST_M)
    out = run(remover, x, r + line)
    inner = slice(3000, len(x) - 3000)
    assert np.std(out.line_m[inner] - line[inner]) < 0.15 * np.std(line)
    sections = remover.take_sections()
    assert [s.start_m for s in sections] == [0.0, 100.0, 200.0, 300.0, 400.0, 500.0]
    for s in sections[1:-1]:
        inside = (x >= s.start_m) & (x < s.start_m + 100)
        fundamental = periodic_amplitude_m(x[inside], line[inside], 0.6)
        assert abs(20 * np.log10(s.fundamental_m / fundamental)) < 0.5
        assert abs(20 * np.log10(s.harmonics_m / np.std(line[inside]))) < 0.5
        assert abs(s.spacing_m / 0.6 - 1) < 1e-3 and s.engaged_fraction == 1.0
    assert remover.spacing_m == pytest.approx(0.6, rel=1e-3)
    assert not remover.take_sections()                         # taken once


def test_output_does_not_depend_on_the_blocks():
    x, r = roughness(400.0, seed=5)
    y = r + sleeper_line(x, 0.65, seed=5)
    y[20000:20100] = np.nan                                    # a gap in the bins
    one = run(SleeperLine(BIN_M, SHORTEST_M), x, y)
    one_sections = None
    for seed, sizes in ((1, 50), (2, 3000), (3, 20000)):
        remover = SleeperLine(BIN_M, SHORTEST_M)
        many = run(remover, x, y, sizes=sizes, seed=seed)
        assert np.array_equal(many.chainage_m, one.chainage_m)
        assert np.array_equal(np.isnan(many.roughness_m), np.isnan(one.roughness_m))
        scale = np.nanmax(np.abs(one.roughness_m))
        assert np.nanmax(np.abs(many.roughness_m - one.roughness_m)) < 1e-12 * scale
        assert np.nanmax(np.abs(many.fundamental_m - one.fundamental_m)) < 1e-12 * scale
        sections = [(s.start_m, s.spacing_m, s.fundamental_m) for s in remover.take_sections()]
        one_sections = one_sections or sections
        assert np.allclose(sections, one_sections, rtol=1e-12, atol=0)
    assert np.all(np.isnan(one.roughness_m[20000:20100]))


def test_without_a_line_the_bins_pass_unchanged():
    x, r = roughness(350.0, seed=6)
    remover = SleeperLine(BIN_M, SHORTEST_M)
    out = run(remover, x, r, sizes=500)
    assert remover.mode == 'pass' and remover.spacing_m is None
    assert np.array_equal(out.chainage_m, x) and np.array_equal(out.roughness_m, r)
    assert not out.line_m.any() and np.all(np.isnan(out.fundamental_m))
    sections = remover.take_sections()
    assert len(sections) == 4 and all(np.isnan(s.spacing_m) and np.isnan(s.fundamental_m)
                                      and s.engaged_fraction == 0.0 for s in sections)


def test_bins_are_held_until_the_first_decision_then_delayed_by_the_window():
    x, r = roughness(300.0, seed=7)
    y = r + sleeper_line(x, 0.6)
    remover = SleeperLine(BIN_M, SHORTEST_M)
    first_section_end = np.searchsorted(x, 100.0)
    assert not len(remover.push(Bins(x[:first_section_end], y[:first_section_end])).chainage_m)
    out = remover.push(Bins(x[first_section_end:25000], y[first_section_end:25000]))
    assert remover.delay_m == pytest.approx(0.5 * DEFAULT_WINDOW_M + CLIP_MARGIN_M, abs=BIN_M)
    assert out.chainage_m[0] == x[0]
    behind_m = x[24999] - out.chainage_m[-1]
    assert remover.delay_m - BIN_M < behind_m < remover.delay_m + EMIT_M + BIN_M
    # Without holding, the first section passes as it comes, unchanged.
    eager = SleeperLine(BIN_M, SHORTEST_M, hold=False)
    passed = eager.push(Bins(x[:5000], y[:5000]))
    assert np.array_equal(passed.roughness_m, y[:5000])


def test_a_change_of_spacing_is_followed():
    x, r = roughness(600.0, seed=8)
    y = r + np.where(x < 300.0, sleeper_line(x, 0.6), sleeper_line(x, 0.65))
    remover = SleeperLine(BIN_M, SHORTEST_M)
    out = run(remover, x, y, sizes=4000)
    assert [round(p.spacing_m, 3) for p in remover.phases][:2] == [0.6, 0.65]
    assert all(round(p.spacing_m, 3) == 0.65 for p in remover.phases[1:])
    later = x > 420.0
    before = third_octave_levels_db(y[later][:10000], BIN_M, np.array([0.63]))
    after = third_octave_levels_db(out.roughness_m[later][:10000], BIN_M, np.array([0.63]))
    truth = third_octave_levels_db(r[later][:10000], BIN_M, np.array([0.63]))
    assert before - truth > 10.0 and abs(after - truth) < 2.0


def test_an_isolated_event_does_not_spread_over_the_window():
    x, r = roughness(400.0, seed=9)
    y = r + sleeper_line(x, 0.6)
    event = np.where(np.abs(x - 250.0) < 0.5, -2e-3 * np.cos(np.pi * (x - 250.0)) ** 2, 0.0)
    clean = run(SleeperLine(BIN_M, SHORTEST_M), x, y)
    hit = run(SleeperLine(BIN_M, SHORTEST_M), x, y + event)
    near = (np.abs(x - 250.0) > 1.5) & (np.abs(x - 250.0) < DEFAULT_WINDOW_M)
    # A linear fit would spread ~2 area / W ~ 80 um of ripple per harmonic around it; what
    # is left is the fit's change for the bins it leaves out.
    assert np.max(np.abs(hit.roughness_m[near] - clean.roughness_m[near])) < 5e-6


def test_skipped_bins_are_not_published_and_order_is_checked():
    x, r = roughness(250.0, seed=10)
    y = r + sleeper_line(x, 0.6)
    keep = np.ones(len(x), dtype=bool)
    keep[12000:12050] = False
    out = run(SleeperLine(BIN_M, SHORTEST_M), x[keep], y[keep], sizes=2000)
    assert np.array_equal(out.chainage_m, x[keep])
    remover = SleeperLine(BIN_M, SHORTEST_M)
    remover.push(Bins(x[:100], y[:100]))
    with pytest.raises(ValueError):
        remover.push(Bins(x[50:60], y[50:60]))


def test_support_numbers_of_a_modulated_pad():
    track = Track()
    load_n, eps_pad, spacing_m = 55.5e3, 0.15, 0.6
    x = np.arange(0.0, 100.0, BIN_M)
    pad = track.pad_stiffness_n_per_m * (1 + eps_pad * np.cos(2 * np.pi * x / spacing_m))
    deflection = static_deflection_m(load_n, pad, track.ballast_stiffness_n_per_m)
    mean = static_deflection_m(load_n, track.pad_stiffness_n_per_m,
                               track.ballast_stiffness_n_per_m)
    amplitude = periodic_amplitude_m(x, deflection, spacing_m)
    # First order: P0 eps_pad / k_pad, as an rms.
    expected = load_n * eps_pad / track.pad_stiffness_n_per_m / np.sqrt(2)
    assert amplitude == pytest.approx(expected, rel=0.03)     # 1.7 % of second order
    k_total = 1 / (1 / track.pad_stiffness_n_per_m + 1 / track.ballast_stiffness_n_per_m)
    assert relative_stiffness_variation(amplitude, mean) == pytest.approx(
        eps_pad * k_total / track.pad_stiffness_n_per_m, rel=0.03)
    factor = pad_line_factor(track, [0.0, 20.0 / 0.6, 30.0 / 0.6])
    assert factor[0] == pytest.approx(1.0)
    assert 1.0 < factor[1] < factor[2] < 1.1                   # below the rail's resonance
