"""The per-bin roughness uncertainty (estimation/uncertainty.py): formula, streaming, coverage."""
from pathlib import Path

import numpy as np
import pytest

from train_rough_ros.estimation import uncertainty as unc
from train_rough_ros.estimation.binning import bandpass_taps, merge_bins
from train_rough_ros.estimation.estimator import RoughnessEstimator
from train_rough_ros.estimation.params import EstimatorParams, params_from_dict
from train_rough_ros.model.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ROOT / 'config' / 'vehicles'


def _toy_noise(bin_m=0.01, taps=None):
    """A NoiseFloor of a one-state toy filter (fast): p_k = 0.5 p_{k-1} + 1e-6 y_k."""
    F = np.array([[0.9, 0.0], [0.0, 0.5]])
    H = np.array([[0.0], [1e-6]])
    taps = bandpass_taps(bin_m, 3.0, 0.0625) if taps is None else taps
    return unc.NoiseFloor(F, H, 1, 0.0025, 1000.0, [0], [1.0], [0.0], taps, bin_m,
                          speeds_mps=np.array([5.0, 20.0, 40.0]), n_freq=1024)


@pytest.mark.parametrize('lookahead_m', [0.0, 1.0, None])
def test_push_is_chunk_invariant(lookahead_m):
    u = unc.BinUncertainty(0.01, 0.0625, 3.0, _toy_noise(), unc.MODEL_ERROR['both_rails'],
                           lookahead_m=lookahead_m)
    rng = np.random.default_rng(3)
    n = 3000
    r = rng.normal(0.0, 1e-5, n)
    r[1000:1010] = np.nan                    # a gap: NaN in, NaN out
    v = 20.0 + 3.0 * np.sin(np.arange(n) / 400.0)
    whole = u.std_m(r, v)
    assert whole.shape == (n,)
    assert np.all(np.isnan(whole[1000:1010])) and np.all(np.isfinite(whole[:1000]))
    chunks, start = [], 0
    for size in [1, 7, 450, 2, 999, 13, 600]:
        chunks.append(u.push(r[start:start + size], v[start:start + size]))
        start += size
    chunks.append(u.push(r[start:], v[start:]))
    chunks.append(u.flush())
    streamed = np.concatenate(chunks)
    np.testing.assert_allclose(streamed, whole, rtol=1e-10, equal_nan=True)
    if lookahead_m == 0.0:                 # causal: one std per bin pushed, at once
        assert u.delay_bins == 0


def test_model_error_scales_with_the_roughness():
    u = unc.BinUncertainty(0.01, 0.0625, 3.0, _toy_noise(), unc.MODEL_ERROR['both_rails'])
    r = np.random.default_rng(4).normal(0.0, 1e-4, 4000)
    v = np.full(len(r), 20.0)
    floor = np.sqrt(u.noise_variance_m2(20.0))
    small, large = u.std_m(r, v), u.std_m(10 * r, v)
    inner = slice(600, 3400)
    # var = var_n + var_m: ten times the roughness, ten times the model part.
    np.testing.assert_allclose(large[inner] ** 2 - floor ** 2,
                               100 * (small[inner] ** 2 - floor ** 2), rtol=1e-8)
    assert np.all(u.std_m(np.zeros(500), v[:500]) == pytest.approx(floor))


def test_noise_floor_matches_white_noise_through_the_estimator():
    """Component (a) against Monte Carlo: pure sensor noise through the whole estimator."""
    vehicle = load_vehicle(VEHICLES / 'manchester_coach_4sensors.yaml')
    fs, v, r_noise = 1000.0, 17.3, 0.0025
    params = EstimatorParams(sensor_delay_s=0.0, scale_calibration=False, max_speed_mps=20.0)
    est = RoughnessEstimator(vehicle, params, fs, r_mps2_sq=r_noise, max_speed_mps=20.0)
    u = unc.rail_uncertainties(est)['left']
    predicted = float(np.sqrt(u.noise_variance_m2(v)))
    n = 60_000
    t = np.arange(n) / fs
    acc = np.random.default_rng(0).normal(0.0, np.sqrt(r_noise), (n, len(vehicle.sensors)))
    est.push_odometry(t[::10], v * t[::10], np.full(len(t[::10]), v))
    out = {}
    for a in range(0, n, 10_000):
        out = merge_bins(out, est.push_imu(t[a:a + 10_000], acc[a:a + 10_000]))
    out = merge_bins(out, est.finish())
    x, r = out['left'].chainage_m, out['left'].roughness_m
    ok = np.isfinite(r) & (x > x[0] + 40) & (x < x[-1] - 20)
    # Within 3 % (measured 1.1 %): the Monte Carlo's own spread (~1 %). On a grid
    # commensurate with the samples (exactly 20 m/s at 1 kHz on 1 cm) the interpolation's
    # images add coherently, not at random phases: 3.9 % low there.
    assert r[ok].std() == pytest.approx(predicted, rel=0.03)
    assert 0.2e-6 < predicted < 3e-6


def test_noise_floor_grows_with_speed_and_noise():
    base = _toy_noise()
    assert base.variance_m2(40.0) > 1.5 * base.variance_m2(5.0)   # a wider band in time
    F = np.array([[0.9, 0.0], [0.0, 0.5]])
    H = np.array([[0.0], [1e-6]])
    four = unc.NoiseFloor(F, H, 1, 4 * 0.0025, 1000.0, [0], [1.0], [0.0], base.taps, 0.01,
                          speeds_mps=base.speeds_mps, n_freq=1024)
    np.testing.assert_allclose(four.table_m2, 4 * base.table_m2, rtol=1e-12)


def test_section_level_error_formula():
    """The calibrated table at its points, x2 for a quarter of the length, noise in quadrature."""
    lam, u = (np.array(a) for a in unc.SECTION_LEVEL_ERROR_DB)
    np.testing.assert_allclose(unc.section_level_error_db(lam, 100.0), u, rtol=1e-12)
    np.testing.assert_allclose(unc.section_level_error_db(lam, 25.0), 2 * u, rtol=1e-12)
    with_noise = unc.section_level_error_db(lam[:2], 100.0, np.array([0.0, 1.0]))
    assert with_noise[0] == pytest.approx(u[0])
    assert with_noise[1] == pytest.approx(np.hypot(u[1], 10 * np.log10(2.0)))


def test_octave_bands_cover_the_band():
    edges = unc.octave_bands_m(0.0755, 3.0)
    assert edges[0] == 3.0 and edges[-1] == 0.0755
    assert np.all(edges[:-1] / edges[1:] >= 2 ** 0.5 - 1e-9)


# ----------------------------------------------------------------------------- coverage
COVERAGE_RUNS = (   # scenario, vehicle, track, length (shared with the other tests' runs)
    ('default', 'manchester_coach.yaml', 'rigid', 1000.0),
    ('seed_study', 'manchester_coach_4sensors.yaml', 'rigid', 1000.0),
    ('flexible_track', 'manchester_coach.yaml', 'ballasted', 1000.0),
    ('variable_speed', 'manchester_coach.yaml', 'rigid', 1000.0),
    ('study_layout_fast', 'manchester_coach_4sensors.yaml', 'rigid', 1000.0),
)


@pytest.mark.slow
@pytest.mark.parametrize('scenario_name,vehicle_file,track,length_m', COVERAGE_RUNS)
def test_coverage_on_simulated_truth(runs, tmp_path, scenario_name, vehicle_file, track,
                                     length_m):
    """68 % interval covers 60-76 %, 95 % covers 90-98 % of the valid bins, per rail.

    ``roughness.csv``'s own ``<rail>_std_m`` against the error on its valid bins outside
    the defect zones (the evaluation's ``uncertainty_coverage``), on each 1 km scenario.
    Measured (docs/uncertainty_results.md): default 67/93 and seed_study 69/93 (training
    runs of the tables), flexible_track, variable_speed and study_layout_fast (25-30 m/s,
    wheels lifting) verify them. Over 500 m stretches of a run the 95 % coverage spreads by
    2-3 % about the run's (the first 50 m, after a smooth start, ~80 %).
    """
    from train_rough_ros.app.process import process_bag
    bag, _ = runs(scenario_name, length_m=length_m)
    vehicle = load_vehicle(VEHICLES / vehicle_file)
    summary = process_bag(bag, vehicle, tmp_path / 'out', params_from_dict({'track': track}),
                          figure=False)
    coverage = summary['uncertainty_coverage']
    assert set(coverage) == set(summary['rails'])
    for rail, c in coverage.items():
        assert c['bins'] > 30_000, (scenario_name, rail, c)
        assert 0.60 <= c['within_1_std'] <= 0.76, (scenario_name, rail, c)
        assert 0.90 <= c['within_1.96_std'] <= 0.98, (scenario_name, rail, c)
