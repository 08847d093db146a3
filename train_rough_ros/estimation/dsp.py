"""The few signal-processing primitives the estimator needs, on numpy (and numba).

``scipy.signal`` costs ~1 s to import here (its alternative-backend layer parses every
docstring), a third of what a short ``process`` run may take in all, for five functions; these
are those five, each checked against ``scipy.signal`` in ``test/test_dsp.py``:

- :func:`butter2_highpass_sos`: the 2nd-order Butterworth high-pass by the bilinear transform
  with prewarping, ``H(s) = s^2 / (s^2 + sqrt(2) w s + w^2)``, ``w = 2 fs tan(pi fc / fs)``;
- :func:`sosfilt`: a cascade of biquads (direct form II transposed) with its state, per column;
- :func:`first_order_lowpass`: ``y_k = a x_k + (1 - a) y_{k-1}``;
- :func:`firwin_bandpass`: a windowed-sinc band-pass, ``h_n = w_n (2 f_2 sinc(2 f_2 m) -
  2 f_1 sinc(2 f_1 m))``, ``m = n - (N - 1)/2``, Kaiser window, not normalised;
- :func:`fft_convolve`: linear convolution by FFT (``'full'``, ``'same'``, ``'valid'``).
"""
from typing import Tuple

import numpy as np

from ..jit import njit


def butter2_highpass_sos(cutoff_hz: float, fs_hz: float) -> np.ndarray:
    """Second-order sections (1, 6) of the 2nd-order Butterworth high-pass at ``cutoff_hz``."""
    if not 0 < cutoff_hz < fs_hz / 2:
        raise ValueError('need 0 < cutoff_hz < fs_hz / 2')
    k = np.tan(np.pi * cutoff_hz / fs_hz)          # prewarped, in units of 2 fs
    norm = 1.0 + np.sqrt(2.0) * k + k * k
    b = np.array([1.0, -2.0, 1.0]) / norm
    a = np.array([1.0, 2.0 * (k * k - 1.0) / norm, (1.0 - np.sqrt(2.0) * k + k * k) / norm])
    return np.concatenate([b, a])[None, :]


@njit(cache=True)
def _sos_run(sos, x, zi):
    y = np.empty_like(x)
    for j in range(x.shape[1]):
        for k in range(x.shape[0]):
            value = x[k, j]
            for s in range(sos.shape[0]):
                b0, b1, b2, a1, a2 = sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4], sos[s, 5]
                out = b0 * value + zi[s, 0, j]
                zi[s, 0, j] = b1 * value - a1 * out + zi[s, 1, j]
                zi[s, 1, j] = b2 * value - a2 * out
                value = out
            y[k, j] = value
    return y


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Filter the columns of ``x`` (n, m) with ``sos``; ``zi`` (sections, 2, m) its state.

    Returns the output and the new state, as ``scipy.signal.sosfilt(sos, x, axis=0, zi=zi)``.
    """
    state = np.array(zi, dtype=float)
    y = _sos_run(np.ascontiguousarray(sos, dtype=float), np.ascontiguousarray(x, dtype=float),
                 state)
    return y, state


@njit(cache=True)
def _first_order(a, x, y0):
    y = np.empty_like(x)
    previous = y0
    for k in range(len(x)):
        previous = a * x[k] + (1.0 - a) * previous
        y[k] = previous
    return y


def first_order_lowpass(a: float, x: np.ndarray, y_previous: float) -> np.ndarray:
    """``y_k = a x_k + (1 - a) y_{k-1}`` from ``y_{-1} = y_previous``."""
    return _first_order(float(a), np.ascontiguousarray(x, dtype=float), float(y_previous))


def firwin_bandpass(n_taps: int, low_hz: float, high_hz: float, fs_hz: float,
                    beta: float = 6.0) -> np.ndarray:
    """Windowed-sinc band-pass taps (odd ``n_taps``), Kaiser window, unnormalised."""
    if n_taps % 2 == 0:
        raise ValueError('a band-pass needs an odd number of taps')
    nyquist = fs_hz / 2.0
    f1, f2 = low_hz / nyquist / 2.0, high_hz / nyquist / 2.0   # cycles per sample
    m = np.arange(n_taps) - (n_taps - 1) / 2.0
    ideal = 2.0 * f2 * np.sinc(2.0 * f2 * m) - 2.0 * f1 * np.sinc(2.0 * f1 * m)
    return ideal * np.kaiser(n_taps, beta)


def _fast_length(n: int) -> int:
    """Return the smallest 2^a 3^b >= n (sizes the FFT does quickly)."""
    best = 1 << int(np.ceil(np.log2(max(n, 1))))
    power3 = 1
    while power3 < best:
        size = power3 << max(0, int(np.ceil(np.log2(n / power3))))
        best = min(best, size)
        power3 *= 3
    return best


def fft_convolve(x: np.ndarray, taps: np.ndarray, mode: str = 'full') -> np.ndarray:
    """Convolve the last axis of ``x`` with ``taps`` (1-D) by FFT, as ``np.convolve``'s modes."""
    return fft_convolve_many(x, [taps], mode)[0]


def fft_convolve_many(x: np.ndarray, kernels, mode: str = 'full') -> list:
    """Convolve ``x`` with each of ``kernels``: one transform of ``x`` for all of them."""
    if mode not in ('full', 'same', 'valid'):
        raise ValueError(f'unknown mode {mode!r}')
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    size = _fast_length(n + max(len(k) for k in kernels) - 1)
    spectrum = np.fft.rfft(x, size, axis=-1)
    out = []
    for taps in kernels:
        k = len(taps)
        full = np.fft.irfft(spectrum * np.fft.rfft(taps, size), size, axis=-1)[..., :n + k - 1]
        if mode == 'same':
            full = full[..., (k - 1) // 2:(k - 1) // 2 + n]
        elif mode == 'valid':
            full = full[..., k - 1:n]
        out.append(full)
    return out
