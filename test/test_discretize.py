"""Tustin discretisation: agreement with scipy and with the continuous frequency response."""
import numpy as np
import pytest
from scipy.signal import cont2discrete

from train_rough_ros import model as mdl
from train_rough_ros.discretize import discrete_model, frequency_response, tustin

FS_HZ = 1000.0


@pytest.mark.parametrize('which', ['full', 'reduced'])
def test_tustin_matches_scipy(which, request):
    ss = mdl.state_space(request.getfixturevalue(which))
    mine = tustin(ss, FS_HZ)
    theirs = cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / FS_HZ, method='bilinear')
    for a, b in zip((mine.A, mine.B, mine.C, mine.D), theirs[:4]):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize('which', ['full', 'reduced'])
def test_prewarped_frequency_response_within_1_percent_below_tenth_of_fs(which, request):
    model = request.getfixturevalue(which)
    f_hz = np.geomspace(1.0, 0.1 * FS_HZ, 200)
    H_c = frequency_response(mdl.state_space(model), f_hz)
    H_d = frequency_response(discrete_model(model, FS_HZ), f_hz)
    for sensor in range(H_c.shape[1]):
        wheelset = int(model.sensor_names[sensor].split('_')[1])
        for wheel in (2 * wheelset - 2, 2 * wheelset - 1):
            rel = np.abs(H_d[:, sensor, wheel] - H_c[:, sensor, wheel]) / np.abs(
                H_c[:, sensor, wheel])
            assert rel.max() < 0.01


def test_plain_tustin_is_warped_where_prewarping_is_not(reduced):
    """The reason for the default: at 100 Hz Tustin is > 5 % off, prewarped < 1 %."""
    H_c = frequency_response(mdl.state_space(reduced), [100.0])[0, 0, 0]
    plain = frequency_response(discrete_model(reduced, FS_HZ, 'tustin'), [100.0])[0, 0, 0]
    warped = frequency_response(discrete_model(reduced, FS_HZ), [100.0])[0, 0, 0]
    assert abs(plain / H_c - 1) > 0.05
    assert abs(warped / H_c - 1) < 0.01


@pytest.mark.parametrize('method', ['tustin', 'tustin_prewarped'])
def test_discrete_model_keeps_feedthrough_and_stability(reduced, method):
    d = discrete_model(reduced, FS_HZ, method)
    assert np.abs(np.linalg.eigvals(d.A)).max() < 1.0
    # The DKF input stage gains through D: it must be well conditioned.
    assert np.linalg.cond(d.D) < 2.0
    assert np.abs(np.diag(d.D)).min() > 1e5
