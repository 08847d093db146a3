"""estimation/preprocess.py: grouping of per-sensor samples by stamp, causal bias removal."""
import numpy as np
import pytest

from train_rough_ros.estimation.preprocess import BiasRemover, group_samples


def test_group_samples_aligns_on_instants_within_the_tolerance():
    stamps = [np.array([0, 1000, 2000, 4000]), np.array([60, 1030, 1090, 3000])]
    values = [np.array([1.0, 2.0, 3.0, 4.0]), np.array([10.0, 20.0, 21.0, 30.0])]
    extra = [np.array([0.1, 0.2, 0.3, 0.4]), np.array([1.1, 1.2, 1.3, 1.4])]
    instants, table, more = group_samples(stamps, values, 100, extra)
    # 0/60 and 1000/1030/1090 join (each within 100 ns of the previous stamp); 2000, 3000 and
    # 4000 stand alone. 1090 is sensor 1's second sample in its instant: a duplicate, dropped.
    assert instants.tolist() == [0, 1000, 2000, 3000, 4000]
    assert instants.dtype == np.int64
    assert np.array_equal(table, [[1.0, 10.0], [2.0, 20.0], [3.0, np.nan], [np.nan, 30.0],
                                  [4.0, np.nan]], equal_nan=True)
    assert np.array_equal(more, [[0.1, 1.1], [0.2, 1.2], [0.3, np.nan], [np.nan, 1.4],
                                 [0.4, np.nan]], equal_nan=True)


def test_group_samples_tolerance_separates_stamps_further_apart():
    stamps = [np.array([0, 500]), np.array([150, 650])]
    values = [np.array([1.0, 2.0]), np.array([3.0, 4.0])]
    instants, table = group_samples(stamps, values, 100)
    assert instants.tolist() == [0, 150, 500, 650]
    assert np.isnan(table).sum() == 4
    instants, table = group_samples(stamps, values, 200)
    assert instants.tolist() == [0, 500] and table.tolist() == [[1.0, 3.0], [2.0, 4.0]]


def test_group_samples_of_nothing():
    instants, table, more = group_samples([np.zeros(0, np.int64)] * 3, [np.zeros(0)] * 3, 100,
                                          [np.zeros(0)] * 3)
    assert instants.shape == (0,) and table.shape == (0, 3) and more.shape == (0, 3)


def test_group_samples_of_a_regular_stream_with_jitter():
    rng = np.random.default_rng(8)
    base = 1_000_000 * np.arange(2000)                       # 1 kHz
    stamps = [base + rng.integers(-50_000, 50_000, len(base)) for _ in range(8)]
    values = [rng.normal(size=len(base)) for _ in range(8)]
    instants, table = group_samples(stamps, values, 200_000)
    assert len(instants) == 2000 and np.isfinite(table).all()
    assert np.array_equal(table[:, 3], values[3])


FS_HZ = 100.0
TAU_S = 0.5                                                  # 50 samples


def _accel(n=1000):
    t = np.arange(n) / FS_HZ
    wave = 0.01 * np.sin(2 * np.pi * 10.0 * t)
    rng = np.random.default_rng(9)
    return np.column_stack([9.81 + 0.3 + wave, -9.81 + 0.001 * rng.normal(size=n)]), wave


def test_bias_remover_takes_out_gravity_and_offset():
    accel, wave = _accel()
    out = BiasRemover(2, TAU_S, FS_HZ).apply(accel)
    settled = slice(300, None)                                # after six time constants
    # A 10 Hz wave passes the exponential mean (corner 0.32 Hz) with ~3 % leaking into the bias.
    assert np.max(np.abs(out[settled, 0] - wave[settled])) < 1e-3
    assert abs(np.mean(out[settled, 0])) < 1e-4 and abs(np.mean(out[settled, 1])) < 1e-3
    assert np.std(out[settled, 1]) == pytest.approx(0.001, rel=0.2)


def test_bias_remover_warm_up_is_the_running_mean_then_exponential():
    accel, _ = _accel(200)
    out = BiasRemover(2, TAU_S, FS_HZ).apply(accel)
    y = accel[:, 0]
    running = np.cumsum(y[:50]) / np.arange(1, 51)
    assert np.allclose(out[:50, 0], y[:50] - running, rtol=0, atol=1e-12)
    bias = running[-1]
    for k in range(50, 60):                                   # b_k = b_{k-1} + (y_k - b_{k-1})/50
        bias += (y[k] - bias) / 50
        assert out[k, 0] == pytest.approx(y[k] - bias, abs=1e-12)


def test_bias_remover_chunked_equals_one_shot_and_skips_nan():
    accel, _ = _accel(1000)
    accel[[10, 49, 50, 400], 0] = np.nan
    accel[500:520, 1] = np.nan
    whole = BiasRemover(2, TAU_S, FS_HZ).apply(accel)
    assert np.array_equal(np.isnan(whole), np.isnan(accel))
    remover = BiasRemover(2, TAU_S, FS_HZ)
    cuts = [0, 1, 3, 49, 50, 51, 130, 505, 510, 999, 1000]   # across the warm-up's end
    chunked = np.vstack([remover.apply(accel[a:b]) for a, b in zip(cuts[:-1], cuts[1:])])
    assert np.allclose(chunked, whole, rtol=0, atol=1e-12, equal_nan=True)
    # A NaN sample does not move the bias: the result elsewhere is as if it were not there.
    kept = np.isfinite(accel[:, 0])
    without = BiasRemover(1, TAU_S, FS_HZ).apply(accel[kept, :1])
    assert np.allclose(whole[kept, 0], without[:, 0], rtol=0, atol=1e-12)
