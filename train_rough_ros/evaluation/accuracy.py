"""Accuracy against a simulated bag's truth: correlation and 1/3-octave levels per rail.

Truth and estimate are compared on the estimate's grid, both band-limited by the same FIR
band-pass (the identifiable band), away from the ends of the run (``edge_m``). On numpy
alone: ``scipy.signal`` (for ``welch``) would cost the evaluation ~0.5-1 s of import;
:func:`median_welch_psd` is the one estimate it needed, checked against ``scipy.signal.welch``
in ``test/test_evaluation.py``.
"""
from dataclasses import replace
from typing import Dict, Optional, Sequence

import numpy as np

from ..analysis.spectra import section_bands_m, third_octave_levels_db
from ..estimation.binning import apply_bandpass, bandpass_taps
from ..io.csvio import read_columns
from ..sim.rails import Defect

PROFILE_COLUMNS = ('chainage_m', 'left_m', 'right_m')


def load_profile_csv(path) -> Dict[str, np.ndarray]:
    """Read a profile (``roughness.csv``, ``truth/contact_roughness.csv``): empty cells NaN."""
    return read_columns(path, required=PROFILE_COLUMNS)


def truth_on_grid(truth: Dict[str, np.ndarray], chainage_m: np.ndarray, rail: str) -> np.ndarray:
    """Average the truth profile to the estimate's bins (box mean over one bin width)."""
    x = truth['chainage_m']
    values = truth[f'{rail}_m']
    dx = float(np.median(np.diff(chainage_m)))
    fine = float(np.median(np.diff(x)))
    n = max(1, int(round(dx / fine)))
    if n > 1:
        kernel = np.ones(n) / n
        values = np.convolve(values, kernel, mode='same')
    return np.interp(chainage_m, x, values, left=np.nan, right=np.nan)


def band_limited_truth(truth: Dict[str, np.ndarray], chainage_m: np.ndarray, rail: str,
                       taps: np.ndarray) -> np.ndarray:
    """Put the truth on the estimate's grid through the estimate's own band-pass ``taps``."""
    return apply_bandpass(truth_on_grid(truth, chainage_m, rail), taps)


def compare(estimate: Dict[str, np.ndarray], truth: Dict[str, np.ndarray], shortest_m: float,
            longest_m: float, edge_m: float = 30.0,
            exclude: Optional[np.ndarray] = None) -> Dict[str, Dict]:
    """Per rail: correlation, rms ratio and 1/3-octave level differences (dB) vs the truth.

    ``exclude`` (n,) marks the isolated-defect zones. ``correlation`` is over all bins;
    ``correlation_outside_defects`` without the zones. The 1/3-octave levels of the random
    roughness are computed, as EN 15610 asks, with the zones bridged (set to zero in both
    estimate and truth); ``level_error_all_db`` keeps them.
    """
    x = estimate['chainage_m']
    dx = float(np.median(np.diff(x)))
    taps = bandpass_taps(dx, longest_m, shortest_m)
    bands = section_bands_m(shortest_m)
    results = {}
    for rail in ('left', 'right'):
        est = estimate[f'{rail}_m']
        if not np.any(np.isfinite(est)):
            continue
        ref = band_limited_truth(truth, x, rail, taps)
        ok = np.isfinite(est) & np.isfinite(ref)
        ok &= (x >= x[ok].min() + edge_m) & (x <= x[ok].max() - edge_m) if ok.any() else ok
        inner = ok & ~exclude if exclude is not None else ok
        e, r = est[ok], ref[ok]
        lev_e_all = third_octave_levels_db(e, dx, bands)
        lev_r_all = third_octave_levels_db(r, dx, bands)
        bridge = exclude[ok] if exclude is not None else np.zeros(len(e), dtype=bool)
        lev_e = third_octave_levels_db(np.where(bridge, 0.0, e), dx, bands)
        lev_r = third_octave_levels_db(np.where(bridge, 0.0, r), dx, bands)
        results[rail] = {
            'correlation': float(np.corrcoef(e, r)[0, 1]),
            'correlation_outside_defects': float(np.corrcoef(est[inner], ref[inner])[0, 1]),
            'rms_ratio': float(e.std() / r.std()),
            'bins': int(ok.sum()),
            'bands_m': [float(b) for b in bands],
            'level_truth_db': [round(float(v), 2) for v in lev_r],
            'level_estimate_db': [round(float(v), 2) for v in lev_e],
            'level_error_db': [round(float(a - b), 2) for a, b in zip(lev_e, lev_r)],
            'max_abs_level_error_db': float(np.max(np.abs(lev_e - lev_r))),
            'level_error_all_db': [round(float(a - b), 2) for a, b in zip(lev_e_all, lev_r_all)],
        }
    return results


def median_bias(segments: int) -> float:
    """Return the median's bias relative to the mean of ``segments`` periodograms.

    ``b(K) = 1 + sum_{i=1}^{(K-1)//2} (1/(2i+1) - 1/(2i))`` (Allen et al. 2012, FINDCHIRP,
    appendix B): the median of K exponentially distributed values over their mean.
    """
    i2 = 2.0 * np.arange(1, (segments - 1) // 2 + 1)
    return float(1.0 + np.sum(1.0 / (i2 + 1.0) - 1.0 / i2))


def median_welch_psd(x: np.ndarray, fs_hz: float, nperseg: int) -> np.ndarray:
    """Estimate the one-sided PSD of ``x`` by Welch's method, the median over the segments.

    Segments of ``N = nperseg`` samples overlapping by ``N // 2`` (as many as fit, the rest
    dropped), each with its least-squares line removed, then windowed by the periodic Hann
    window ``w_n = (1 - cos(2 pi n / N)) / 2``; periodogram
    ``P_k = c_k |sum_n w_n x_n exp(-2 pi i k n / N)|^2 / (fs sum_n w_n^2)`` with ``c_k = 2``
    except at 0 and, for even N, N/2 (``c_k = 1``); the median over the segments divided by
    :func:`median_bias`. Equals ``scipy.signal.welch(x, fs_hz, 'hann', nperseg,
    detrend='linear', average='median')[1]``, a record shorter than ``nperseg`` likewise
    analysed as one segment of its own length.
    """
    x = np.asarray(x, dtype=float)
    n = min(int(nperseg), len(x))
    if n < 1:
        raise ValueError('median_welch_psd needs at least one sample')
    step = n - n // 2
    segments = np.lib.stride_tricks.sliding_window_view(x, n)[::step]
    t = np.arange(n) - (n - 1) / 2.0
    slope = segments @ t / (t @ t) if n > 1 else np.zeros(len(segments))
    detrended = segments - segments.mean(axis=1, keepdims=True) - slope[:, None] * t
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)
    power = np.abs(np.fft.rfft(detrended * window, axis=1)) ** 2 / (fs_hz * np.sum(window ** 2))
    power[:, 1:None if n % 2 else -1] *= 2.0
    return np.median(power, axis=0) / median_bias(len(segments))


def weld_separability(truth: Dict[str, np.ndarray], welds: Sequence[Defect], shortest_m: float,
                      longest_m: float, dx_m: float = 0.01, segment_m: float = 20.48,
                      skip_m: float = 40.0) -> list:
    """Best achievable significance of each true weld against its rail's random roughness.

    The optimal (whitened matched-filter) detector of a known shape ``s`` in Gaussian noise of
    one-sided PSD ``P(kappa)`` reaches ``d'^2 = 4 int |S(kappa)|^2 / P(kappa) dkappa``
    (``S`` the Fourier transform of ``s``), here over the identifiable band only, which is all
    an estimate can carry. ``P`` is the truth profile's median-averaged Welch PSD (the median
    ignores the few segments that hold a defect); ``s`` the weld's cos^2 shape. No detector
    separates a weld whose ``d'`` stays below what the background's own maximum reaches over
    a km of rail (~5 on these rails), whatever the estimate: the counterpart, for welds, of
    the ``2 v / fs`` limit on squat length. Returns ``d'`` per weld, in the order given.
    """
    x = np.arange(truth['chainage_m'][0] + skip_m, truth['chainage_m'][-1] - 5.0, dx_m)
    # A truth shorter than one segment: one segment of its length (as scipy.signal.welch).
    n_seg = max(1, min(int(round(segment_m / dx_m)), len(x)))
    kappa = np.fft.rfftfreq(n_seg, d=dx_m)
    band = (kappa >= 1.0 / longest_m) & (kappa <= 1.0 / shortest_m)
    psd = {}
    out = []
    for weld in welds:
        rail = weld.rail
        if rail not in psd:
            profile = truth_on_grid(truth, x, rail)
            psd[rail] = median_welch_psd(profile, 1.0 / dx_m, n_seg)
        shape = replace(weld, chainage_m=0.0).shape_m((np.arange(n_seg) - n_seg // 2) * dx_m)
        spectrum = np.abs(np.fft.rfft(shape)) ** 2
        out.append(float(np.sqrt(4.0 * dx_m / n_seg * np.sum(spectrum[band] / psd[rail][band]))))
    return out
