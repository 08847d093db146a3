"""The fixed-lag smoother in isolation: a small system with a known input (fast)."""
import numpy as np
import pytest
from scipy import signal

from train_rough_ros.estimation.dkf import Covariances, SteadyStateDKF
from train_rough_ros.estimation.smoother import (dkf_response, FixedLagSmoother,
                                                 input_error_psd, smoother_response)
from train_rough_ros.model.linear import StateSpace

FS_HZ = 1000.0
LAG = 200


def _two_mass_system():
    """Two masses on springs, force on mass 1, accelerations of both measured (D != 0)."""
    m1, m2, k1, k2, c1, c2 = 10.0, 5.0, 4e5, 2e5, 200.0, 100.0
    Minv = np.linalg.inv(np.diag([m1, m2]))
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    C = np.array([[c1 + c2, -c2], [-c2, c2]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((2, 1)), Minv @ np.array([[1.0], [0.0]])])
    Cout = np.hstack([-Minv @ K, -Minv @ C])
    D = Minv @ np.array([[1.0], [0.0]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, Cout, D), 1 / FS_HZ, method='bilinear')
    return StateSpace(Ad, Bd, Cd, Dd, ('x1', 'x2', 'v1', 'v2'), ('force',), ('a1', 'a2'),
                      dt_s=1 / FS_HZ, method='tustin')


SS = _two_mass_system()
COV = Covariances(q_p=np.array([1.0]), q_x=1e-16, r=np.full(2, 0.05 ** 2))


def _simulate(n=20000, noise=0.05, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS_HZ
    force = 50 * np.sin(2 * np.pi * 7 * t) + 20 * np.sin(2 * np.pi * 31 * t + 1.0)
    _, y, _ = signal.dlsim((SS.A, SS.B, SS.C, SS.D, SS.dt_s), force[:, None])
    return force, y + rng.normal(0, noise, y.shape)


def _in_band(x):
    """The random walk's drift removed, as the estimator's drift high-pass does."""
    return signal.sosfiltfilt(signal.butter(2, 1.0, 'highpass', fs=FS_HZ, output='sos'), x)


def _smoothed(y, lag=LAG, chunks=None, **kwargs):
    """All samples' smoothed inputs, aligned with ``y``: the rows after the padding + flush."""
    smoother = FixedLagSmoother(SS, COV, lag_samples=lag, **kwargs)
    edges = [0] + ([] if chunks is None else list(chunks)) + [len(y)]
    rows = [smoother.run(y[a:b]) for a, b in zip(edges[:-1], edges[1:])]
    unknown = [smoother.last_unknown]
    tail = smoother.flush()
    return np.vstack(rows + [tail])[lag:], smoother, unknown


def test_the_smoother_recovers_a_known_input_better_than_the_filter():
    force, y = _simulate()
    smoothed, _, _ = _smoothed(y)
    filtered = SteadyStateDKF(SS, COV).run(y)
    assert smoothed.shape == filtered.shape
    skip = slice(2000, -2000)
    truth = _in_band(force)[skip]
    rms = {name: np.sqrt(np.mean((_in_band(est[:, 0])[skip] - truth) ** 2))
           for name, est in (('smoother', smoothed), ('filter', filtered))}
    assert rms['smoother'] < 0.5 * rms['filter'], rms
    assert np.corrcoef(_in_band(smoothed[:, 0])[skip], truth)[0, 1] > 0.995
    # Rows come lag samples late: taken as the current sample's, they are far off.
    late = np.sqrt(np.mean((_in_band(smoothed[:-LAG, 0])[2000:-2000] -
                            _in_band(force[LAG:])[2000:-2000]) ** 2))
    assert late > 5 * rms['smoother']


def test_the_first_lag_rows_are_padding_and_flush_completes_the_output():
    _, y = _simulate(n=3000)
    smoother = FixedLagSmoother(SS, COV, lag_samples=LAG)
    out = smoother.run(y)
    assert out.shape == (3000, 1)
    assert np.isnan(out[:LAG]).all() and smoother.last_unknown[:LAG].all()
    assert np.isfinite(out[LAG:]).all() and not smoother.last_unknown[LAG:].any()
    tail = smoother.flush()
    assert tail.shape == (LAG, 1) and np.isfinite(tail).all()
    # The last sample has no data after it: its value is the joint filter's (lag 0).
    filtered = FixedLagSmoother(SS, COV, lag_samples=0).run(y)
    assert tail[-1, 0] == pytest.approx(filtered[-1, 0], rel=1e-9)
    # After a flush the smoother starts afresh.
    again = smoother.run(y)
    np.testing.assert_array_equal(again, out)
    # Fewer samples than the lag: all padding, and the flush returns those there are.
    short = FixedLagSmoother(SS, COV, lag_samples=LAG)
    assert np.isnan(short.run(y[:50])).all()
    assert short.flush().shape == (50, 1)


def test_the_output_does_not_depend_on_the_chunking():
    _, y = _simulate(n=4000, seed=2)
    y[1000:1003] = np.nan                       # a short gap of every output: held
    y[2500:2600, 1] = np.nan                    # a long one of output 2: zero, unknown
    whole, _, _ = _smoothed(y, recover=300)
    rng = np.random.default_rng(3)
    for _ in range(3):
        chunks = np.sort(rng.choice(np.arange(1, len(y)), size=40, replace=False))
        chunks = np.unique(np.concatenate([chunks, [1, 2, 1001, 1002, 2550]]))
        pieces, _, _ = _smoothed(y, chunks=chunks, recover=300)
        np.testing.assert_allclose(pieces, whole, rtol=1e-12, atol=1e-12 * np.nanmax(
            np.abs(whole)))
        assert np.array_equal(np.isnan(pieces), np.isnan(whole))


def test_gaps_are_bridged_and_the_disturbed_samples_reported_unknown():
    force, y = _simulate(n=12000, seed=1)
    holes = y.copy()
    holes[5000:5003, :] = np.nan                # three samples with nothing at all
    recover = 500
    smoother = FixedLagSmoother(SS, COV, lag_samples=LAG, recover=recover)
    head = smoother.run(holes, blank=False)[LAG:]
    unknown_head = smoother.last_unknown[LAG:]
    raw = np.vstack([head, smoother.flush(blank=False)])
    unknown = np.vstack([unknown_head, smoother.last_unknown])
    # Unknown from lag samples before the gap (the look-ahead sees it) to recover after it.
    expected = np.zeros(len(y), dtype=bool)
    expected[5000 - LAG:5002 + recover + 1] = True
    np.testing.assert_array_equal(unknown[:, 0], expected)
    # Outside the span the estimate is the clean run's (the hold left little behind).
    clean, _, _ = _smoothed(y, recover=recover)
    outside = ~expected
    outside[:2000] = False
    error = np.abs(_in_band(raw[:, 0]) - _in_band(clean[:, 0]))[outside]
    assert error.max() < 0.05 * np.abs(force).max()
    # blank=True: the unknown samples are NaN.
    blanked, _, _ = _smoothed(holes, recover=recover)
    assert np.isnan(blanked[expected]).all() and np.isfinite(blanked[~expected]).all()


def test_readout_rows_are_smoothed_with_the_inputs():
    _, y = _simulate(n=2000)
    readout = np.array([[0.0, 0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0]])
    smoother = FixedLagSmoother(SS, COV, lag_samples=50, readout=readout)
    out = smoother.run(y)
    assert smoother.last_readout.shape == (2000, 2)
    np.testing.assert_array_equal(smoother.last_readout[50:, 0], out[50:, 0])
    assert np.isfinite(smoother.last_readout[50:, 1]).all()


def test_the_model_error_spectrum_falls_with_the_lag():
    """In the band (5-300 Hz) the model's input error falls with the lag, below the DKF's."""
    f = np.linspace(5.0, 300.0, 60)
    band = {lag: FixedLagSmoother(SS, COV, lag_samples=lag).error_psd(f)[:, 0].sum()
            for lag in (0, 50, 200)}
    assert band[200] < band[50] < band[0]
    dkf_psd = input_error_psd(SS, COV, dkf_response(SteadyStateDKF(SS, COV), f), f)[:, 0]
    assert band[200] < 0.6 * dkf_psd.sum()
    smoother = FixedLagSmoother(SS, COV, lag_samples=0)
    assert smoother_response(smoother, f).shape == (60, 1, 2)
