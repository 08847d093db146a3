"""Tustin discretisation: agreement with scipy and with the continuous frequency response."""
import numpy as np
import pytest
from scipy.signal import cont2discrete

from train_rough_ros.model import linear as mdl
from train_rough_ros.model.discretize import (BAND_FRACTION_OF_FS, discrete_model,
                                              frequency_response, tustin)

FS_HZ = 1000.0


@pytest.mark.parametrize('which', ['full', 'reduced'])
def test_tustin_matches_scipy(which, request):
    ss = mdl.state_space(request.getfixturevalue(which))
    mine = tustin(ss, FS_HZ)
    theirs = cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / FS_HZ, method='bilinear')
    for a, b in zip((mine.A, mine.B, mine.C, mine.D), theirs[:4]):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())


def _worst_relative_error(model, method, f_hz):
    """Largest |H_d / H_c - 1| over the paths of each sensor to both wheels of its wheelset."""
    H_c = frequency_response(mdl.state_space(model), f_hz)
    H_d = frequency_response(discrete_model(model, FS_HZ, method), f_hz)
    worst = 0.0
    for sensor in range(H_c.shape[1]):
        wheelset = int(model.sensor_names[sensor].split('_')[1])
        for wheel in (2 * wheelset - 2, 2 * wheelset - 1):
            worst = max(worst, np.abs(H_d[:, sensor, wheel] / H_c[:, sensor, wheel] - 1).max())
    return worst


@pytest.mark.parametrize('which', ['full', 'reduced'])
def test_discrete_frequency_response_close_to_continuous(which, request):
    """Measured: prewarped 0.6 % below 0.05 fs and 2.5 % below 0.1 fs; plain Tustin 2 %, 16 %.

    Tustin itself cannot reach 1 % at 0.1 fs for an acceleration output: its frequency warping
    alone makes |H| ~ w^2 7 % high there. Prewarping trades 1.5 % of it at 0.1 fs for the band
    up to 0.32 fs (next test).
    """
    model = request.getfixturevalue(which)
    low = np.geomspace(1.0, 0.05 * FS_HZ, 100)
    tenth = np.geomspace(1.0, 0.1 * FS_HZ, 200)
    assert _worst_relative_error(model, 'tustin_prewarped', low) < 0.01
    assert _worst_relative_error(model, 'tustin_prewarped', tenth) < 0.03
    assert _worst_relative_error(model, 'tustin', low) < 0.025
    assert _worst_relative_error(model, 'tustin', tenth) > 0.10


def test_prewarping_keeps_the_band_to_a_third_of_fs(reduced):
    """20-320 Hz, each axle box to its own wheel: prewarped within 2.5 dB, Tustin off by > 6."""
    f_hz = np.linspace(20.0, BAND_FRACTION_OF_FS * FS_HZ, 200)
    H_c = frequency_response(mdl.state_space(reduced), f_hz)
    for method, low, high in (('tustin_prewarped', 0.0, 2.5), ('tustin', 6.0, np.inf)):
        H_d = frequency_response(discrete_model(reduced, FS_HZ, method), f_hz)
        error_db = max(np.abs(20 * np.log10(np.abs(H_d[:, i, i] / H_c[:, i, i]))).max()
                       for i in range(8))
        assert low < error_db < high, (method, error_db)


@pytest.mark.parametrize('method', ['tustin', 'tustin_prewarped'])
def test_discrete_model_keeps_feedthrough_and_stability(reduced, method):
    d = discrete_model(reduced, FS_HZ, method)
    assert np.abs(np.linalg.eigvals(d.A)).max() < 1.0
    # The DKF input stage gains through D: it must be well conditioned.
    assert np.linalg.cond(d.D) < 2.0
    assert np.abs(np.diag(d.D)).min() > 1e5


def test_prewarping_on_track_places_the_rails_too(coach):
    """With a track the rails (~710 Hz) fold into the band too; scaled, within 1.6 dB to 0.32 fs.

    Measured: prewarped 0.4-1.5 dB, plain Tustin +22 dB at 320 Hz; without the rail scaling
    the prewarped model was up to 5.9 dB high.
    """
    on_track = mdl.reduced_model(mdl.full_model(coach, mdl.Track()))
    f_hz = np.linspace(20.0, BAND_FRACTION_OF_FS * FS_HZ, 200)
    H_c = frequency_response(mdl.state_space(on_track), f_hz)
    for method, low, high in (('tustin_prewarped', 0.0, 1.6), ('tustin', 10.0, np.inf)):
        d = discrete_model(on_track, FS_HZ, method)
        H_d = frequency_response(d, f_hz)
        error_db = max(np.abs(20 * np.log10(np.abs(H_d[:, i, i] / H_c[:, i, i]))).max()
                       for i in range(8))
        assert low < error_db < high, (method, error_db)
        assert np.abs(np.linalg.eigvals(d.A)).max() < 1.0 and np.linalg.cond(d.D) < 2.0
