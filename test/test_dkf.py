"""The Dual Kalman Filter in isolation: a small system with a known input."""
import numpy as np
import pytest
from scipy import signal

from train_rough_ros.estimation.dkf import Covariances, DualKalmanFilter, SteadyStateDKF
from train_rough_ros.model.linear import StateSpace


def _two_mass_system(fs_hz=1000.0):
    """Two masses on springs, force on mass 1, accelerations of both measured (D != 0)."""
    m1, m2, k1, k2, c1, c2 = 10.0, 5.0, 4e5, 2e5, 200.0, 100.0
    M = np.diag([m1, m2])
    K = np.array([[k1 + k2, -k2], [-k2, k2]])
    C = np.array([[c1 + c2, -c2], [-c2, c2]])
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((2, 1)), Minv @ np.array([[1.0], [0.0]])])
    Cout = np.hstack([-Minv @ K, -Minv @ C])
    D = Minv @ np.array([[1.0], [0.0]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, Cout, D), 1 / fs_hz, method='bilinear')
    return StateSpace(Ad, Bd, Cd, Dd, ('x1', 'x2', 'v1', 'v2'), ('force',), ('a1', 'a2'),
                      dt_s=1 / fs_hz, method='tustin')


def _simulate(ss, n=20000, noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    force = 50 * np.sin(2 * np.pi * 7 * t) + 20 * np.sin(2 * np.pi * 31 * t + 1.0)
    _, y, _ = signal.dlsim((ss.A, ss.B, ss.C, ss.D, ss.dt_s), force[:, None])
    return force, y + rng.normal(0, noise, y.shape)


def test_known_input_is_recovered_by_both_filters():
    ss = _two_mass_system()
    force, y = _simulate(ss)
    cov = Covariances(q_p=np.array([1.0]), q_x=1e-12, r=np.full(2, 1e-4))
    steady = SteadyStateDKF(ss, cov).run(y)[:, 0]
    varying = DualKalmanFilter(ss, cov, p0_var=1e4).run(y)[:, 0]
    skip = 2000
    sos = signal.butter(2, 1.0, 'highpass', fs=1000, output='sos')   # drop the random walk's drift
    for estimate in (steady, varying):
        est = signal.sosfiltfilt(sos, estimate)[skip:]
        ref = signal.sosfiltfilt(sos, force)[skip:]
        assert np.corrcoef(est, ref)[0, 1] > 0.995
        assert est.std() == pytest.approx(ref.std(), rel=0.03)
    # After convergence the time-varying gains equal the DARE gains: the same estimates, up to
    # the input's unobservable constant (a steady force gives no acceleration), which keeps
    # the difference of the two start-up transients.
    difference = signal.sosfiltfilt(sos, steady - varying)[skip:-skip]
    assert np.abs(difference).max() < 1e-3 * np.abs(force).max()


def test_missing_outputs_are_bridged_and_outages_survived():
    ss = _two_mass_system()
    force, y = _simulate(ss, n=30000, seed=1)
    cov = Covariances(q_p=np.array([1.0]), q_x=1e-12, r=np.full(2, 1e-4))
    holes = y.copy()
    holes[5000:5003, :] = np.nan                          # three samples with nothing at all
    holes[12000:14000, 0] = np.nan                        # sensor 1 silent for 2 s
    sos = signal.butter(2, 1.0, 'highpass', fs=1000, output='sos')
    ref = signal.sosfiltfilt(sos, force)
    estimate = SteadyStateDKF(ss, cov, recover=500).run(holes)[:, 0]
    # The input paired with the missing sensor is NaN from each gap to 500 samples after it.
    unknown = ~np.isfinite(estimate)
    expected = np.zeros(len(y), dtype=bool)
    expected[5000:5503] = expected[12000:14500] = True
    assert np.array_equal(unknown, expected)
    est = signal.sosfiltfilt(sos, np.where(unknown, 0.0, estimate))
    for lo, hi in ((1000, 4000), (17000, 30000)):        # before and after the gaps
        assert np.corrcoef(est[lo:hi], ref[lo:hi])[0, 1] > 0.95


def test_sparse_missing_samples_are_bridged_alike_in_any_chunking():
    """Runs of missing samples are counted consecutively: the result does not depend on where
    the calls split (a count carried over measured samples once put zeros where a hold was).
    """
    ss = _two_mass_system()
    _, y = _simulate(ss, n=3000, seed=2)
    y[np.random.default_rng(0).choice(3000, 150, replace=False), 0] = np.nan
    cov = Covariances(q_p=np.array([1.0]), q_x=1e-12, r=np.full(2, 1e-4))
    one = SteadyStateDKF(ss, cov).run(y.copy(), blank=False)
    chunked = SteadyStateDKF(ss, cov)
    parts = np.vstack([chunked.run(y[i:i + 50].copy(), blank=False) for i in range(0, 3000, 50)])
    np.testing.assert_array_equal(parts, one)


def test_filter_stays_bounded_with_incomplete_samples():
    """5 % of one output missing: bridged, the filter stays time-invariant and bounded."""
    ss = _two_mass_system()
    force, y = _simulate(ss, n=20000, seed=2)
    cov = Covariances(q_p=np.array([1.0]), q_x=1e-12, r=np.full(2, 1e-4))
    holes = y.copy()
    holes[np.random.default_rng(5).random(len(y)) < 0.05, 1] = np.nan
    estimate = SteadyStateDKF(ss, cov).run(holes)[:, 0]
    assert np.isfinite(estimate).all()
    sos = signal.butter(2, 1.0, 'highpass', fs=1000, output='sos')
    est = signal.sosfiltfilt(sos, estimate)[2000:]
    ref = signal.sosfiltfilt(sos, force)[2000:]
    assert np.abs(est).max() < 3 * np.abs(ref).max()
    # Measured 0.61: in this toy the bridged output has no feedthrough and the input stage is
    # near dead-beat (D^2 Q_p / R = 100), so each bridged sample perturbs the state; what
    # matters here is that it stays bounded. The vehicle case: test_live.py (5 % drops).
    assert np.corrcoef(est, ref)[0, 1] > 0.5


def test_covariances_are_validated():
    with pytest.raises(ValueError):
        Covariances(q_p=np.array([-1.0]), q_x=0.0, r=np.array([1.0]))
    with pytest.raises(ValueError):
        Covariances(q_p=np.array([1.0]), q_x=float('nan'), r=np.array([1.0]))
    with pytest.raises(ValueError):
        Covariances(q_p=np.array([1.0]), q_x=0.0, r=np.array([0.0]))
