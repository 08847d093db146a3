"""Accuracy against a simulated bag's truth: correlation and 1/3-octave levels per rail.

Truth and estimate are compared on the estimate's grid, both band-limited by the same FIR
band-pass (the identifiable band), away from the ends of the run (``edge_m``).
"""
from dataclasses import replace
from typing import Dict, Optional, Sequence

import numpy as np
from scipy import signal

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
    n_seg = int(round(segment_m / dx_m))
    kappa = np.fft.rfftfreq(n_seg, d=dx_m)
    band = (kappa >= 1.0 / longest_m) & (kappa <= 1.0 / shortest_m)
    psd = {}
    out = []
    for weld in welds:
        rail = weld.rail
        if rail not in psd:
            profile = truth_on_grid(truth, x, rail)
            _, psd[rail] = signal.welch(profile, fs=1.0 / dx_m, window='hann', nperseg=n_seg,
                                        detrend='linear', average='median')
        shape = replace(weld, chainage_m=0.0).shape_m((np.arange(n_seg) - n_seg // 2) * dx_m)
        spectrum = np.abs(np.fft.rfft(shape)) ** 2
        out.append(float(np.sqrt(4.0 * dx_m / n_seg * np.sum(spectrum[band] / psd[rail][band]))))
    return out
