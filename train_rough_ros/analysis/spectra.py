"""Roughness spectra: 1/3-octave wavelength bands, levels in dB re 1 um, the ISO 3095 limit.

A roughness level in one band is ``L_r = 10 lg(r_rms^2 / r_0^2)``, ``r_0 = 1 um`` (EN 15610),
with ``r_rms^2`` the profile's variance in that band, computed here by Parseval from the FFT
of the (detrended, Hann-tapered and power-corrected) profile.
"""
from functools import lru_cache
from typing import Optional, Sequence

import numpy as np

R0_M = 1e-6

# ISO 3095:2013 limit curve: centre wavelength (m) -> level (dB re 1 um per 1/3 octave).
ISO3095_WAVELENGTH_M = np.array([0.40, 0.315, 0.25, 0.20, 0.16, 0.125, 0.10, 0.08, 0.063,
                                 0.05, 0.04, 0.0315, 0.025, 0.02])
ISO3095_LEVEL_DB = np.array([17.1, 15.0, 13.0, 11.0, 9.0, 7.0, 4.9, 2.9, 0.9, -1.1, -3.2,
                             -5.0, -5.6, -6.2])
# A section has levels if its bins cover this fraction of it, and at most this fraction
# of them is NaN.
MIN_COVERED_FRACTION = 0.9
MAX_UNKNOWN_FRACTION = 0.1


def third_octave_centres_m(longest_m: float, shortest_m: float) -> np.ndarray:
    """Nominal 1/3-octave centre wavelengths (the ISO series ..., 1, 0.8, 0.63, ...) in range.

    Exact centres are ``10^(-n/10)`` m; only the printed labels are rounded.
    """
    n_lo = int(np.floor(-10 * np.log10(longest_m) + 1e-9))
    n_hi = int(np.ceil(-10 * np.log10(shortest_m) - 1e-9))
    centres = 10.0 ** (-np.arange(n_lo, n_hi + 1) / 10.0)
    # Nominal labels differ from exact centres by up to 2.6 % (4 cm is 0.0398 m).
    return centres[(centres <= longest_m * 1.03) & (centres >= shortest_m / 1.03)]


def band_edges_m(centre_m):
    """Long and short edge wavelengths of the 1/3-octave band(s) around ``centre_m``."""
    centre_m = np.asarray(centre_m, dtype=float)
    return centre_m * 2 ** (1 / 6), centre_m * 2 ** (-1 / 6)


def section_bands_m(shortest_m: float, longest_m: float = 1.0) -> np.ndarray:
    """1/3-octave centres whose whole band lies inside [shortest_m, longest_m].

    The bands of the section spectra, the plausibility check and the accuracy figures.
    """
    centres = third_octave_centres_m(longest_m, shortest_m)
    long_edge, short_edge = band_edges_m(centres)
    return centres[(short_edge >= shortest_m * 0.999) & (long_edge <= longest_m * 1.13)]


def iso3095_level_db(wavelength_m, extend_to_m: float = 3.0) -> np.ndarray:
    """ISO 3095 limit level (dB re 1 um per 1/3 octave), interpolated in log wavelength.

    Beyond 40 cm (up to ``extend_to_m``) the curve goes on along the trend of its four longest
    bands; below 2 cm along the trend of its four shortest. Outside, NaN.
    """
    lam = np.asarray(wavelength_m, dtype=float)
    x = np.log10(ISO3095_WAVELENGTH_M[::-1])
    y = ISO3095_LEVEL_DB[::-1]
    out = np.interp(np.log10(lam), x, y)
    long_slope = np.polyfit(x[-4:], y[-4:], 1)[0]
    short_slope = np.polyfit(x[:4], y[:4], 1)[0]
    longer = lam > ISO3095_WAVELENGTH_M[0]
    shorter = lam < ISO3095_WAVELENGTH_M[-1]
    out = np.where(longer, y[-1] + long_slope * (np.log10(lam) - x[-1]), out)
    out = np.where(shorter, y[0] + short_slope * (np.log10(lam) - x[0]), out)
    return np.where(lam > extend_to_m * 1.0001, np.nan, out)


@lru_cache(maxsize=4)
def _cached_power_hann(n: int) -> np.ndarray:
    window = np.hanning(n)
    window = window / np.sqrt(np.mean(window ** 2))
    window.flags.writeable = False
    return window


def _power_hann(n: int) -> np.ndarray:
    """Hann window of ``n`` points scaled to unit mean power (a section's length: cached)."""
    if n > 100_000:
        window = np.hanning(n)
        return window / np.sqrt(np.mean(window ** 2))
    return _cached_power_hann(n)


def third_octave_levels_db(profile_m: np.ndarray, dx_m: float, centres_m: np.ndarray,
                           taper: bool = True) -> np.ndarray:
    """Roughness level per 1/3-octave band (dB re 1 um) of a uniformly sampled profile.

    ``profile_m`` (n,) on a grid of spacing ``dx_m``; NaNs are not allowed (bridge them first).
    The profile is detrended (linear) and, with ``taper``, Hann-windowed with the window's
    power loss corrected, so that a band's variance is ``sum |X_k|^2`` over the bins inside.
    """
    r = np.asarray(profile_m, dtype=float)
    if r.ndim != 1 or len(r) < 16:
        raise ValueError('profile must be 1-D with at least 16 samples')
    if not np.all(np.isfinite(r)):
        raise ValueError('profile contains NaN or inf')
    n = len(r)
    # The least-squares line, in closed form about the centre (polyfit's, 10x faster: a
    # run has a section every 100 m).
    x = np.arange(n) - (n - 1) / 2.0
    r = r - r.mean() - x * (np.dot(x, r) / np.dot(x, x))
    if taper:
        r = r * _power_hann(n)
    spectrum = np.fft.rfft(r)
    power = np.abs(spectrum) ** 2 / n ** 2
    power[1:] *= 2.0
    if n % 2 == 0:
        power[-1] /= 2.0
    wavenumber = np.fft.rfftfreq(n, d=dx_m)                    # cycles per metre
    long_edge, short_edge = band_edges_m(centres_m)
    levels = np.empty(len(centres_m))
    # The bins with lo_k <= wavenumber < hi_k (wavenumber increases).
    starts = np.searchsorted(wavenumber, 1.0 / long_edge, side='left')
    stops = np.searchsorted(wavenumber, 1.0 / short_edge, side='left')
    for i, (start, stop) in enumerate(zip(starts, stops)):
        variance = power[start:stop].sum()
        levels[i] = 10 * np.log10(variance / R0_M ** 2) if variance > 0 else -np.inf
    return levels


def format_wavelength(wavelength_m: float) -> str:
    """Label a band's centre wavelength as ISO 3095 prints it (``31.5 cm``, ``1 m``)."""
    cm = wavelength_m * 100
    nominal = [1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63,
               80, 100, 125, 160, 200, 250, 315]
    best = min(nominal, key=lambda v: abs(np.log(v / cm)))
    return f'{best / 100:g} m' if best >= 100 else f'{best:g} cm'


def format_length(length_m: float) -> str:
    """Print a band edge in three digits, in cm below 1 m (``3.13 cm``, ``3 m``)."""
    return f'{length_m * 100:.3g} cm' if length_m < 1.0 else f'{length_m:.3g} m'


def format_band(band_m: Sequence[float]) -> str:
    """Print the identifiable band as every output does: ``3.13 cm to 3 m``.

    From ``summary.json → identifiable_band_m`` (console, figures, report and node log alike),
    so one band is printed one way; the section levels are its 1/3-octave bands whose whole
    width lies inside (:func:`format_section_bands`).
    """
    return f'{format_length(band_m[0])} to {format_length(band_m[1])}'


def format_section_bands(bands_m: Sequence[float]) -> str:
    """Print the 1/3-octave bands of the sections by their centres: ``4 cm to 2.5 m``."""
    if not len(bands_m):
        return 'none'
    return f'{format_wavelength(min(bands_m))} to {format_wavelength(max(bands_m))}'


def bridged(profile_m: np.ndarray, bridge: Optional[np.ndarray] = None) -> np.ndarray:
    """Return the profile with unknown bins NaN and the known ``bridge`` bins set to zero."""
    values = np.where(np.isfinite(profile_m), profile_m, np.nan)
    if bridge is not None:
        values = np.where(bridge & np.isfinite(values), 0.0, values)
    return values


def one_section_levels_db(values_m: np.ndarray, dx_m: float, section_m: float,
                          centres_m: np.ndarray) -> np.ndarray:
    """``L_r`` per band of one section's bins (:func:`bridged`); NaN if too few are known.

    Too few: the bins cover less than ``MIN_COVERED_FRACTION`` of ``section_m``, or more than
    ``MAX_UNKNOWN_FRACTION`` of them are NaN. The NaN bins count as zero in the spectrum.
    """
    if len(values_m) * dx_m < MIN_COVERED_FRACTION * section_m or \
            np.isnan(values_m).mean() > MAX_UNKNOWN_FRACTION:
        return np.full(len(centres_m), np.nan)
    return third_octave_levels_db(np.where(np.isnan(values_m), 0.0, values_m), dx_m, centres_m)


def section_levels_db(chainage_m: np.ndarray, profile_m: np.ndarray, section_m: float,
                      centres_m: np.ndarray, bridge: np.ndarray = None):
    """EN 15610-style levels per track section: ``L_r`` per 1/3-octave band for each section.

    ``profile_m`` (n,) on a uniform grid; sections of ``section_m`` start at multiples of it.
    ``bridge`` (n,) marks bins to exclude (isolated defects), set to zero before the
    analysis as EN 15610 asks. Returns the section starts (k,) and levels (k, n_bands); a
    section with less than 90 % of its bins known is NaN. The streaming counterpart is
    :class:`~train_rough_ros.analysis.sections.SectionLevels`.
    """
    dx = float(np.median(np.diff(chainage_m)))
    values = bridged(profile_m, bridge)
    first = np.floor(chainage_m[0] / section_m) * section_m
    starts = np.arange(first, chainage_m[-1], section_m)
    levels = np.full((len(starts), len(centres_m)), np.nan)
    for k, x0 in enumerate(starts):
        inside = (chainage_m >= x0) & (chainage_m < x0 + section_m)
        levels[k] = one_section_levels_db(values[inside], dx, section_m, centres_m)
    return starts, levels
