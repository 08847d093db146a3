"""Synthetic bins for the support stage's tests: a broadband rail profile on the bin grid."""
import numpy as np

from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps

BIN_M, SHORTEST_M, LONGEST_M = 0.01, 0.0625, 3.0
START_M = 10.79                 # a run's first bin is not on a section boundary


def broadband_profile(length_m, seed, rms_m):
    """Return chainage and a profile (amplitude spectrum ~ k^-1.5), band-passed like bins."""
    n = int(round(length_m / BIN_M))
    rng = np.random.default_rng(seed)
    k = np.fft.rfftfreq(n, BIN_M)
    amplitude = np.where(k > 0, np.maximum(k, 0.2) ** -1.5, 0.0)
    spectrum = amplitude * (rng.standard_normal(len(k)) + 1j * rng.standard_normal(len(k)))
    profile = apply_bandpass(np.fft.irfft(spectrum, n),
                             bandpass_taps(BIN_M, LONGEST_M, SHORTEST_M))
    return START_M + BIN_M * np.arange(n), profile * rms_m / profile.std()
