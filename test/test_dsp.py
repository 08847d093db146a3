"""The estimator's own signal primitives equal scipy.signal's (which it no longer imports)."""
import numpy as np
import pytest
from scipy import signal

from train_rough_ros.estimation import dsp

RNG = np.random.default_rng(0)


@pytest.mark.parametrize('cutoff_hz, fs_hz', [(1.0, 1000.0), (2.0, 2000.0), (30.0, 500.0)])
def test_butterworth_high_pass_equals_scipy(cutoff_hz, fs_hz):
    expected = signal.butter(2, cutoff_hz, 'highpass', fs=fs_hz, output='sos')
    np.testing.assert_allclose(dsp.butter2_highpass_sos(cutoff_hz, fs_hz), expected,
                               rtol=1e-12, atol=1e-14)


def test_sosfilt_in_pieces_equals_scipy_in_one():
    sos = signal.butter(2, 1.0, 'highpass', fs=1000.0, output='sos')
    x = RNG.normal(size=(3000, 3))
    expected, _ = signal.sosfilt(sos, x, axis=0, zi=np.zeros((1, 2, 3)))
    state, parts = np.zeros((1, 2, 3)), []
    for piece in np.array_split(x, [7, 1000, 1001]):
        y, state = dsp.sosfilt(sos, piece, state)
        parts.append(y)
    np.testing.assert_allclose(np.vstack(parts), expected, rtol=0, atol=1e-11)


def test_first_order_low_pass_equals_lfilter():
    a, x = 1.0 / 5000, RNG.normal(size=4000)
    expected, _ = signal.lfilter([a], [1.0, a - 1.0], x, zi=[(1.0 - a) * 0.3])
    np.testing.assert_array_equal(dsp.first_order_lowpass(a, x, 0.3), expected)


@pytest.mark.parametrize('n, low, high', [(901, 1 / 3.0, 1 / 0.0625), (301, 0.5, 10.0)])
def test_band_pass_taps_equal_firwin(n, low, high):
    expected = signal.firwin(n, [low, high], pass_zero=False, window=('kaiser', 6.0), fs=100.0,
                             scale=False)
    np.testing.assert_allclose(dsp.firwin_bandpass(n, low, high, 100.0), expected, rtol=0,
                               atol=1e-15)
    with pytest.raises(ValueError):
        dsp.firwin_bandpass(n + 1, low, high, 100.0)


@pytest.mark.parametrize('mode', ['full', 'same', 'valid'])
def test_fft_convolution_equals_numpy(mode):
    x, taps = RNG.normal(size=2000), RNG.normal(size=301)
    np.testing.assert_allclose(dsp.fft_convolve(x, taps, mode), np.convolve(x, taps, mode),
                               rtol=0, atol=1e-11)
    rows = RNG.normal(size=(3, 500))
    np.testing.assert_allclose(dsp.fft_convolve(rows, taps, mode)[1],
                               np.convolve(rows[1], taps, mode), rtol=0, atol=1e-11)
