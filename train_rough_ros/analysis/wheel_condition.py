"""A wheel's condition from its learned profile (issue #16 item 3): spectrum, polygon, flats.

From a :class:`~train_rough_ros.estimation.wheels.WheelEstimate` (harmonics ``k`` of the
circumference ``C``, wavelength ``C / k``, sinusoid amplitude ``a_k`` with noise ``s_k``):

- **Spectrum.** A harmonic's variance is ``(a_k^2 - s_k^2) / 2`` (the noise's share
  removed, at least 0); a 1/3-octave band's level is ``10 lg(sum / r_0^2)`` (dB re 1 um, as
  the rail's, :mod:`.spectra`) over the harmonics inside it, against the ISO 3095 reference
  as the wheel limit. Resolved: bands between ``shortest_m`` (the estimate's short end,
  ``2 v / fs``) and ``longest_m`` (default ``C``) that hold a harmonic and stand at least
  :data:`MIN_BAND_SNR_DB` above the noise on their harmonics; NaN elsewhere. A harmonic of
  amplitude ``a`` under noise ``s`` reads its power ``a^2`` with a relative spread of about
  ``sqrt(2) s / a``, ``6.1 s / a`` dB: at 12 dB (``s / a = 0.25``) 1.5 dB, so that a band's
  level is good to ~3 dB at two spreads; a weaker band is the noise's, not the wheel's
  (measured at 30 m/s: single weak orders off by 4-7 dB either way).
- **Polygon.** The order ``1..max_order`` standing out most from the tread roughness's
  continuum: the largest prominence, the noise-corrected amplitude over a power law fitted
  to the orders' amplitudes (the continuum itself rises to the low orders, so the largest
  amplitude is order 1 or 2 on any wheel); its amplitude and prominence (``polygon_found``:
  a prominence of ``line_factor`` or more).
- **Flats.** :mod:`train_rough_ros.estimation.wheel_flats` (the wheel's tracker finds them
  as it runs and leaves their strikes out of the rail's fusion): the tracker's, where the
  estimate has them (``estimate.flats``), else its profile's dips
  (:func:`~train_rough_ros.estimation.wheel_flats.wheel_flats`, with the same
  :class:`~train_rough_ros.estimation.wheel_flats.FlatParams`).
"""
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from .spectra import R0_M, band_edges_m, iso3095_level_db, third_octave_centres_m
from ..estimation.wheel_flats import (Flat, FlatParams, harmonic_power_m2, prominences,
                                      wheel_flats)


MIN_BAND_SNR_DB = 12.0        # a band's harmonics this far above their noise: resolved


@dataclass
class WheelCondition:
    """One wheel's condition: spectrum vs the ISO 3095 limit, polygon, flats."""

    circumference_m: float
    band_centres_m: np.ndarray
    band_levels_db: np.ndarray       # NaN where not resolved
    band_noise_db: np.ndarray        # the level of the estimate's noise in the band
    limit_db: np.ndarray             # ISO 3095 reference at the band centres
    resolved: np.ndarray
    polygon_order: int
    polygon_amplitude_m: float
    polygon_prominence: float
    polygon_found: bool
    order_amplitudes_m: np.ndarray   # orders 0..max_order (noise-corrected)
    flats: List[Flat] = field(default_factory=list)


def band_levels(estimate, shortest_m: float, longest_m: Optional[float] = None):
    """(centres, levels dB, noise dB, resolved) of the wheel's 1/3-octave spectrum."""
    c = estimate.circumference_m
    longest_m = longest_m or c
    centres = third_octave_centres_m(c, shortest_m)
    long_edge, short_edge = band_edges_m(centres)
    k = np.arange(len(estimate.harmonic_amplitude_m))
    wavelength = np.where(k > 0, c / np.maximum(k, 1), np.inf)
    power = harmonic_power_m2(estimate)
    noise = np.nan_to_num(estimate.harmonic_std_m, nan=0.0, posinf=0.0) ** 2 / 2.0
    levels, noise_db = np.full(len(centres), np.nan), np.full(len(centres), np.nan)
    resolved = np.zeros(len(centres), bool)
    for i, (lo, hi) in enumerate(zip(short_edge, long_edge)):
        inside = (k > 0) & (wavelength >= lo) & (wavelength < hi)
        if not (inside.any() and lo >= shortest_m * 0.999 and centres[i] <= longest_m):
            continue
        total, spread = power[inside].sum(), noise[inside].sum()
        noise_db[i] = 10 * np.log10(max(spread, 1e-30) / R0_M ** 2)
        resolved[i] = total > 0 and total >= 10 ** (MIN_BAND_SNR_DB / 10) * spread
        if resolved[i]:
            levels[i] = 10 * np.log10(total / R0_M ** 2)
    return centres, levels, noise_db, resolved


def order_amplitudes_m(estimate, max_order: int = 20) -> np.ndarray:
    """Noise-corrected amplitudes (m) of orders ``0..max_order`` (order 0: 0)."""
    amp = np.sqrt(2.0 * harmonic_power_m2(estimate))[:max_order + 1]
    return np.concatenate([[0.0], amp[1:]])


def dominant_polygon(estimate, max_order: int = 20):
    """(order, amplitude m, prominence): the order ``1..max_order`` standing out most.

    A polygon is a line above the tread roughness's continuum, whose low orders are large
    on any wheel (the roughness rises with wavelength): so the order of the largest
    prominence (:func:`prominences`), not of the largest amplitude.
    """
    prom = prominences(estimate, max_order)
    if len(prom) < 2 or not np.any(prom[1:] > 0):
        return 0, 0.0, float('nan')
    order = int(np.argmax(prom[1:]) + 1)
    amp = np.sqrt(2.0 * harmonic_power_m2(estimate))
    return order, float(amp[order]), float(prom[order])


def wheel_condition(estimate, shortest_m: float, longest_m: Optional[float] = None,
                    params: Optional[FlatParams] = None) -> WheelCondition:
    """Return a wheel's condition from its estimate (``shortest_m``: the shortest resolved)."""
    params = params or FlatParams()
    centres, levels, noise_db, resolved = band_levels(estimate, shortest_m, longest_m)
    order, amplitude, prominence = dominant_polygon(estimate, params.max_order)
    return WheelCondition(
        circumference_m=float(estimate.circumference_m), band_centres_m=centres,
        band_levels_db=levels, band_noise_db=noise_db,
        limit_db=iso3095_level_db(centres, extend_to_m=max(3.0, float(centres.max()))),
        resolved=resolved, polygon_order=order, polygon_amplitude_m=amplitude,
        polygon_prominence=prominence, polygon_found=bool(prominence >= params.line_factor),
        order_amplitudes_m=order_amplitudes_m(estimate, params.max_order),
        flats=_flats(estimate, shortest_m, params))


def _flats(estimate, shortest_m: float, params: FlatParams) -> List[Flat]:
    """Return the tracker's flats where the estimate carries them, else the profile's dips."""
    found = getattr(estimate, 'flats', None)
    return list(found) if found is not None else wheel_flats(estimate, shortest_m, params)
