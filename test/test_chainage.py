"""estimation/chainage.py: the odometry buffer (distance or integrated speed), scale calibrator."""
import numpy as np
import pytest

from train_rough_ros.estimation.chainage import OdometryBuffer, ScaleCalibrator


def test_distance_source_interpolates_in_time():
    odom = OdometryBuffer('distance')
    assert odom.latest_s == -np.inf
    assert odom.push([0.0, 1.0, 2.0], [0.0, 10.0, 30.0], [10.0, 10.0, 20.0]) == 0
    d, v = odom.at(np.array([0.5, 1.5, 2.0]))
    assert d == pytest.approx([5.0, 20.0, 30.0]) and v == pytest.approx([10.0, 15.0, 20.0])
    assert odom.latest_s == 2.0


def test_late_out_of_order_and_nan_samples_are_dropped():
    odom = OdometryBuffer('distance')
    odom.push([0.0, 1.0, 2.0], [0.0, 10.0, 20.0], [10.0] * 3)
    # 1.5 is behind 2.0; 2.5 behind 3.0 in the same batch; 3.0 again is a duplicate.
    dropped = odom.push([1.5, 3.0, 2.5, 3.0, 4.0], [15.0, 30.0, 25.0, 31.0, 40.0], [10.0] * 5)
    assert dropped == 3
    assert odom.t_s == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.0])
    assert odom.d_m == pytest.approx([0.0, 10.0, 20.0, 30.0, 40.0])
    odom.push([5.0, 6.0, np.nan], [np.nan, 60.0, 70.0], [10.0, np.nan, 10.0])
    assert odom.t_s == pytest.approx([0.0, 1.0, 2.0, 3.0, 4.0])      # none of the three kept
    assert np.isfinite(odom.at(np.array([4.5]))[0]).all()


def test_unknown_source_is_refused():
    with pytest.raises(ValueError, match='speed'):
        OdometryBuffer('gps')


def test_speed_source_integrates_twist_by_trapezoids():
    odom = OdometryBuffer('speed')
    t = np.concatenate([[0.0], np.cumsum(np.random.default_rng(4).uniform(0.005, 0.02, 200))])
    v = 2.0 + 3.0 * t                                    # constant acceleration: exact
    odom.push(t, np.full(len(t), 123.0), v)              # pose.position.x is not used
    assert odom.d_m == pytest.approx(2.0 * t + 1.5 * t ** 2, abs=1e-12)
    d, speed = odom.at(np.array([t[50]]))
    assert d[0] == pytest.approx(2.0 * t[50] + 1.5 * t[50] ** 2) and speed[0] == v[50]


def test_speed_source_in_pieces_equals_one_push_and_skips_late_samples():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.005, 0.02, 1000))
    v = 20.0 + np.sin(t) + rng.normal(0.0, 0.1, len(t))
    whole = OdometryBuffer('speed')
    whole.push(t, np.zeros(len(t)), v)
    pieces = OdometryBuffer('speed')
    cuts = [0, 1, 2, 17, 400, 401, 999, 1000]
    late = 0
    for a, b in zip(cuts[:-1], cuts[1:]):
        pieces.push(t[a:b], np.zeros(b - a), v[a:b])
        late += pieces.push(t[a:b][:1], [0.0], [1e6])    # a repeated stamp must not count
    assert late == len(cuts) - 1
    assert np.allclose(pieces.d_m, whole.d_m, rtol=1e-13, atol=1e-9)
    assert pieces.d_m[-1] == pytest.approx(np.trapezoid(v, t), rel=1e-12)


def test_forget_before_keeps_a_sample_to_interpolate_from():
    odom = OdometryBuffer('distance')
    odom.push(np.arange(10.0), 10.0 * np.arange(10.0), np.full(10, 10.0))
    odom.forget_before(6.5)
    assert odom.t_s[0] <= 6.0 and len(odom.t_s) < 10
    assert odom.at(np.array([6.5]))[0][0] == pytest.approx(65.0)


# ------------------------------------------------------------------ scale calibration
X0_M = 0.0
DX_M = 0.01
OFFSETS = {0: 0.0, 2: -17.5}                 # two wheelsets of one rail, 17.5 m apart
RAILS = {0: 'left', 2: 'left'}


def _profile(seed):
    """A random rail profile of wavelengths 0.1 .. 3 m, evaluable at any chainage."""
    rng = np.random.default_rng(seed)
    wavelengths_m = np.exp(rng.uniform(np.log(0.1), np.log(3.0), 150))
    phases = rng.uniform(0.0, 2 * np.pi, 150)
    amplitudes = rng.normal(size=150) * wavelengths_m

    def at(x_m):
        return np.sin(2 * np.pi * np.outer(x_m, 1 / wavelengths_m) + phases) @ amplitudes
    return at


def _seen(profile, wheel, grid_m, scale_error):
    """What ``wheel`` reports on the uncorrected chainage grid ``X = x0 + d + o_j``.

    The odometry reads ``d = (1 + s) D`` for a true distance ``D``; the wheel is then truly at
    ``x = x0 + D + o_j``.
    """
    distance_true_m = (grid_m - X0_M - OFFSETS[wheel]) / (1.0 + scale_error)
    return profile(X0_M + distance_true_m + OFFSETS[wheel])


@pytest.mark.parametrize('scale_error', [0.008, -0.005, 0.0])
def test_scale_calibrator_recovers_a_known_scale_error(scale_error):
    profile = _profile(6)
    calibrator = ScaleCalibrator(OFFSETS, RAILS, DX_M)
    assert calibrator.pairs == [(0, 2)]
    estimates = []
    for start_m in (20.0, 70.0, 120.0, 170.0):          # four 50 m windows
        grid = start_m + DX_M * np.arange(5000)
        estimates.append(calibrator.update({w: _seen(profile, w, grid, scale_error)
                                            for w in OFFSETS}))
    assert estimates[-1] == calibrator.scale_error
    # A 1 % error is a 0.175 m lag over 17.5 m: 17.5 bins, found to a fraction of a bin.
    assert calibrator.scale_error == pytest.approx(scale_error, abs=2e-4)
    # The sign is the module's: x = x0 + d / (1 + s) puts 200 m of odometry back on the true
    # chainage (the opposite sign would be 2 s 200 m = 3 m off).
    odometry_m = (1.0 + scale_error) * 200.0
    assert odometry_m / (1.0 + calibrator.scale_error) == pytest.approx(200.0, abs=0.05)


def test_scale_calibrator_without_information_gives_none():
    grid = 20.0 + DX_M * np.arange(5000)
    profile = _profile(7)
    seen = {w: _seen(profile, w, grid, 0.01) for w in OFFSETS}
    calibrator = ScaleCalibrator(OFFSETS, RAILS, DX_M)
    assert calibrator.update({0: seen[0]}) is None                        # one wheel only
    holed = seen[2].copy()
    holed[100] = np.nan
    assert calibrator.update({0: seen[0], 2: holed}) is None              # a gap in the window
    assert calibrator.update({w: p[:50] for w, p in seen.items()}) is None   # too short
    assert calibrator.update({w: np.zeros(5000) for w in OFFSETS}) is None   # nothing to see
    assert calibrator.scale_error is None
    # Wheels on different rails, or closer than a metre, make no pair at all.
    apart = ScaleCalibrator({0: 0.0, 1: -17.5, 2: -0.5}, {0: 'left', 1: 'right', 2: 'left'},
                            DX_M)
    assert apart.pairs == []
    assert apart.update({0: seen[0], 1: seen[2], 2: seen[2]}) is None


def test_invalid_odometry_is_counted_apart_and_does_not_make_later_samples_late():
    buffer = OdometryBuffer('distance')
    late = buffer.push(np.array([0.0, 0.1, np.nan, 0.2]), np.array([0.0, 2.0, 3.0, 4.0]),
                       np.array([20.0, 20.0, 20.0, np.nan]))
    assert (late, buffer.invalid) == (0, 2)
    # A NaN speed dropped the 0.2 s sample: 0.15 s is not late, 0.1 s is.
    assert buffer.push(np.array([0.15, 0.1]), np.array([3.0, 2.0]), np.array([20.0, 20.0])) == 1
    np.testing.assert_array_equal(buffer.t_s, [0.0, 0.1, 0.15])
    speed = OdometryBuffer('speed')              # the distance is not used: NaN is fine there
    speed.push(np.array([0.0, 1.0]), np.array([np.nan, np.nan]), np.array([10.0, 10.0]))
    assert speed.invalid == 0 and speed.d_m[-1] == 10.0
