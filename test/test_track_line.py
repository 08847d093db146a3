"""The simulated track's support stiffness along the line: sleepers, zones, voids, ballast."""
import numpy as np
import pytest

from train_rough_ros.model.linear import Track
from train_rough_ros.sim.track_line import (
    TrackLine, TrackVariation, Void, Zone, random_ballast, void_span_m)

TRACK = Track()
K_PAD, K_BALLAST = TRACK.pad_stiffness_n_per_m, TRACK.ballast_stiffness_n_per_m


def _line(x0_m=0.0, x1_m=1000.0, **variation):
    return TrackLine(TRACK, TrackVariation(**variation), x0_m, x1_m)


def test_without_variation_the_springs_are_the_track_files():
    x = np.linspace(0.0, 100.0, 1001)
    for line in (TrackLine(TRACK, None, 0.0, 100.0), _line(0.0, 100.0)):
        assert np.all(line.pad_stiffness_n_per_m(x) == K_PAD)
        assert np.all(line.ballast_stiffness_n_per_m(x) == K_BALLAST)


def test_pad_is_stiffest_over_each_sleeper():
    line = _line(pad_modulation=0.15, sleeper_spacing_m=0.65, sleeper_phase_m=0.2)
    x = np.arange(100.0, 110.0, 0.001)
    k = line.pad_stiffness_n_per_m(x)
    assert k.max() == pytest.approx(1.15 * K_PAD, rel=1e-6)
    assert k.min() == pytest.approx(0.85 * K_PAD, rel=1e-6)
    peaks = x[1:-1][(k[1:-1] > k[:-2]) & (k[1:-1] >= k[2:])]
    assert np.allclose((peaks - 0.2) / 0.65, np.round((peaks - 0.2) / 0.65), atol=2e-3)
    assert np.all(line.ballast_stiffness_n_per_m(x) == K_BALLAST)     # the pad only


def test_stiff_zone_has_its_factors_and_transitions():
    zone = Zone(from_m=400.0, to_m=460.0, pad_factor=3.0, ballast_factor=4.0, transition_m=5.0)
    line = _line(zones=(zone,))
    x = np.arange(380.0, 480.0, 0.01)
    z_pad = line.pad_stiffness_n_per_m(x) / K_PAD
    z_ballast = line.ballast_stiffness_n_per_m(x) / K_BALLAST
    inside = (x >= 400.0) & (x <= 460.0)
    assert np.allclose(z_pad[inside], 3.0) and np.allclose(z_ballast[inside], 4.0)
    outside = (x < 395.0) | (x > 465.0)
    assert np.allclose(z_pad[outside], 1.0) and np.allclose(z_ballast[outside], 1.0)
    for z, factor in ((z_pad, 3.0), (z_ballast, 4.0)):
        between = (z > 1.0 + 1e-9) & (z < factor - 1e-9)
        assert between.sum() * 0.01 == pytest.approx(2 * 5.0, abs=0.05)   # 5 m at each end
        assert np.all(np.diff(z[x < 430.0]) >= 0) and np.all(np.diff(z[x > 430.0]) <= 0)
        # Raised cosine: halfway up at the middle of each ramp.
        mid = np.interp([397.5, 462.5], x, z)
        assert mid == pytest.approx([0.5 * (1 + factor)] * 2, rel=1e-6)


def test_voided_sleepers_span_their_bays():
    d = 0.6
    void = Void(chainage_m=300.1, sleepers=2, factor=0.1)
    start, end = void_span_m(void, d, 0.0)
    assert (start, end) == pytest.approx((299.7, 300.9))   # sleepers at 300.0 and 300.6
    line = _line(voids=(void,))
    x = np.arange(295.0, 305.0, 0.001)
    v_pad = line.pad_stiffness_n_per_m(x) / K_PAD
    v_ballast = line.ballast_stiffness_n_per_m(x) / K_BALLAST
    assert np.allclose(v_pad, v_ballast)                       # the whole support
    full = (x >= start + d / 4) & (x <= end - d / 4)
    assert np.allclose(v_pad[full], 0.1)
    assert np.allclose(v_pad[(x < start - d / 4) | (x > end + d / 4)], 1.0)
    assert np.interp([start, end], x, v_pad) == pytest.approx([0.55, 0.55], rel=1e-3)
    # The softened area equals the sharp spans' 2 sleepers x 0.6 m x (1 - 0.1).
    assert np.sum(1.0 - v_pad) * 0.001 == pytest.approx(2 * d * 0.9, rel=1e-3)


def test_random_ballast_has_the_requested_std_and_correlation_length():
    sigma, length_m = 0.25, 10.0
    x, b = random_ballast(0.0, 50_000.0, sigma, length_m, seed=4)
    dx = x[1] - x[0]
    assert abs(b.mean()) < 0.02
    assert b.std() == pytest.approx(sigma, rel=0.2)
    centred = b - b.mean()

    def correlation(lag_m):
        n = int(round(lag_m / dx))
        return np.mean(centred[:-n] * centred[n:]) / centred.var()
    # exp(-(lag / L_b)^2): 1/e at L_b, 0.78 at L_b / 2, nothing left at 3 L_b.
    assert correlation(length_m) == pytest.approx(np.exp(-1.0), abs=0.06)
    assert correlation(length_m / 2) == pytest.approx(np.exp(-0.25), abs=0.06)
    assert abs(correlation(3 * length_m)) < 0.06
    # Smooth: neighbours on the grid are nearly equal.
    assert np.abs(np.diff(b)).max() < 0.1 * sigma


def test_random_ballast_is_seeded_and_scales_the_ballast_only():
    kwargs = dict(ballast_variation=0.25, ballast_correlation_m=10.0)
    x = np.arange(0.0, 2000.0, 0.05)
    one = _line(0.0, 2000.0, variation_seed=1, **kwargs).ballast_stiffness_n_per_m(x)
    again = _line(0.0, 2000.0, variation_seed=1, **kwargs).ballast_stiffness_n_per_m(x)
    other = _line(0.0, 2000.0, variation_seed=2, **kwargs).ballast_stiffness_n_per_m(x)
    assert np.array_equal(one, again) and not np.allclose(one, other)
    assert (one / K_BALLAST).std() == pytest.approx(0.25, rel=0.2)
    assert one.min() > 0
    assert np.all(_line(0.0, 2000.0, **kwargs).pad_stiffness_n_per_m(x) == K_PAD)
