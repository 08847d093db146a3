"""A wheel's condition from its learned profile (issue #16 item 3): spectrum, polygon, flats.

From a :class:`~train_rough_ros.estimation.wheels.WheelEstimate` (harmonics ``k`` of the
circumference ``C``, wavelength ``C / k``, sinusoid amplitude ``a_k`` with noise ``s_k``):

- **Spectrum.** A harmonic's variance is ``(a_k^2 - s_k^2) / 2`` (the noise's share
  removed, at least 0); a 1/3-octave band's level is ``10 lg(sum / r_0^2)`` (dB re 1 um, as
  the rail's, :mod:`.spectra`) over the harmonics inside it, against the ISO 3095 reference
  as the wheel limit. Resolved: bands between ``shortest_m`` (the estimate's short end,
  ``2 v / fs``) and ``longest_m`` (default ``C``) that hold a harmonic; NaN elsewhere.
- **Polygon.** The order ``1..max_order`` standing out most from the tread roughness's
  continuum: the largest prominence, the noise-corrected amplitude over a power law fitted
  to the orders' amplitudes (the continuum itself rises to the low orders, so the largest
  amplitude is order 1 or 2 on any wheel); its amplitude and prominence (``polygon_found``:
  a prominence of ``line_factor`` or more).
- **Flats.** A fresh flat of chord ``L`` on radius ``R = C / 2 pi`` is met, by the
  contact, as the dip ``-d (1 - 2 |u| / L)^2`` (``|u| < L / 2``, ``d = L^2 / 8 R``: the wheel
  pivots on the flat's corners; :mod:`train_rough_ros.sim.wheels`). The estimate sees it
  band-limited: the shrunk profile's harmonics up to ``C / shortest_m``, without those longer
  than ``flat_longest_m`` (0.2 m: the tread roughness is the flat's noise and lies mostly
  at long wavelengths, a flat's dip mostly at short ones: a 3 cm flat stands 25-32 robust
  standard deviations out with it, 6-8 with 1 m) and without polygon lines (prominence
  above ``line_factor``: a flat's spectrum is smooth). A
  flat is the profile's deepest dip where it exceeds both ``min_depth_m`` and
  ``k_sigma`` robust standard deviations of the rest of the profile (the false rate on
  profiles without a flat is measured in ``test/test_wheel_separation.py`` and the report).
  Its impact size is the dip's depth in that profile; its depth ``d`` solves
  ``D = rho(sqrt(8 R d)) d``, ``rho(L)`` the same processing's depth ratio for a flat of
  chord ``L`` (computed, not fitted); its length is ``sqrt(8 R d)``.
"""
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from .spectra import R0_M, band_edges_m, iso3095_level_db, third_octave_centres_m

FINE = 8                     # profile points per harmonic-grid point for the dip search
CONTINUUM_ORDERS = 3         # the continuum is fitted over 3x the polygon orders
FLAT_EXCLUDE_M = 0.10        # the dip's neighbourhood left out of the noise estimate
MAX_FLATS = 3


@dataclass(frozen=True)
class FlatFound:
    """A flat: where along the circumference, its depth, length and impact size (m)."""

    position_m: float            # from the profile's phase 0 along the circumference
    chainage_m: float            # a chainage where it strikes (then every circumference)
    depth_m: float
    length_m: float
    impact_m: float              # the dip's depth in the band-limited profile
    significance: float          # impact over the robust standard deviation of the rest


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
    flats: List[FlatFound] = field(default_factory=list)

    @property
    def exceeds_limit(self) -> np.ndarray:
        """Bands above the limit (resolved ones only)."""
        return self.resolved & (np.nan_to_num(self.band_levels_db, nan=-np.inf)
                                > self.limit_db)


@dataclass(frozen=True)
class ConditionParams:
    """Thresholds of :func:`wheel_condition` (module docstring)."""

    max_order: int = 20
    line_factor: float = 4.0
    flat_longest_m: float = 0.2
    min_depth_m: float = 20e-6
    k_sigma: float = 6.0


def harmonic_power_m2(estimate) -> np.ndarray:
    """Noise-corrected variance of each harmonic's sinusoid (m^2), 0 at least."""
    a = np.nan_to_num(estimate.harmonic_amplitude_m)
    s = np.nan_to_num(estimate.harmonic_std_m, nan=np.inf, posinf=np.inf)
    return np.where(np.isfinite(s), np.maximum(a ** 2 - s ** 2, 0.0) / 2.0, 0.0)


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
        resolved[i] = inside.any() and lo >= shortest_m * 0.999 and centres[i] <= longest_m
        if resolved[i]:
            total = power[inside].sum()
            levels[i] = 10 * np.log10(total / R0_M ** 2) if total > 0 else np.nan
            noise_db[i] = 10 * np.log10(max(noise[inside].sum(), 1e-30) / R0_M ** 2)
    return centres, levels, noise_db, resolved


def order_amplitudes_m(estimate, max_order: int = 20) -> np.ndarray:
    """Noise-corrected amplitudes (m) of orders ``0..max_order`` (order 0: 0)."""
    amp = np.sqrt(2.0 * harmonic_power_m2(estimate))[:max_order + 1]
    return np.concatenate([[0.0], amp[1:]])


def continuum_m(amplitude_m: np.ndarray, std_m: np.ndarray, max_order: int) -> np.ndarray:
    """Return the tread roughness's continuum under orders ``0..max_order``: a power law.

    ``log a_k = alpha + beta log k`` fitted over orders ``1..CONTINUUM_ORDERS max_order``
    (``a_k`` at least its noise), refitted without the points more than 3 dB above (the
    lines); at least the noise, per order.
    """
    top = min(len(amplitude_m) - 1, CONTINUUM_ORDERS * max_order)
    k = np.arange(1, top + 1)
    std = np.nan_to_num(std_m[1:top + 1], nan=0.0, posinf=0.0)
    a = np.log(np.maximum(np.maximum(amplitude_m[1:top + 1], std), 1e-15))
    use = np.ones(len(k), bool)
    for _ in range(4):
        beta, alpha = np.polyfit(np.log(k[use]), a[use], 1)
        resid = a - (alpha + beta * np.log(k))
        use = resid < np.log(np.sqrt(2.0))
        if use.sum() < 3:
            break
    fit = np.exp(alpha + beta * np.log(np.arange(max_order + 1).clip(1)))
    std_all = np.nan_to_num(std_m[:max_order + 1], nan=0.0, posinf=0.0)
    return np.maximum(fit, std_all)


def prominences(estimate, max_order: int) -> np.ndarray:
    """Each order's noise-corrected amplitude over the continuum (:func:`continuum_m`)."""
    amp = np.sqrt(2.0 * harmonic_power_m2(estimate))
    top = min(max_order, len(amp) - 1)
    cont = continuum_m(amp, estimate.harmonic_std_m, top)
    out = amp[:top + 1] / np.maximum(cont, 1e-15)
    out[0] = 0.0
    return out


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


def _flat_mask(estimate, shortest_m: float, params: ConditionParams) -> np.ndarray:
    """Harmonics kept for the flat search (module docstring)."""
    c = estimate.circumference_m
    k = np.arange(len(estimate.harmonic_amplitude_m))
    keep = (k >= c / params.flat_longest_m) & (k <= c / shortest_m)
    prom = prominences(estimate, params.max_order)
    keep[:len(prom)] &= ~(prom > params.line_factor)
    return keep


def _band_limited(spectrum: np.ndarray, keep: np.ndarray, n_fine: int) -> np.ndarray:
    """Periodic profile from the kept harmonics (``spectrum`` as rfft / n) on n_fine points."""
    spec = np.zeros(n_fine // 2 + 1, complex)
    m = min(len(spectrum), len(spec), len(keep))
    spec[:m] = np.where(keep[:m], spectrum[:m], 0.0)
    return np.fft.irfft(spec, n_fine) * n_fine


def flat_seen_m(depth_m: float, at_phase: float, circumference_m: float, keep: np.ndarray,
                n_fine: int) -> np.ndarray:
    """Return a fresh flat of depth ``d`` at ``at_phase`` as the flat search sees it."""
    radius = circumference_m / (2 * np.pi)
    length_m = np.sqrt(8 * radius * depth_m)
    u_m = ((np.arange(n_fine) / n_fine - at_phase + 0.5) % 1.0 - 0.5) * circumference_m
    shape = np.where(np.abs(u_m) < length_m / 2,
                     -depth_m * (1 - 2 * np.abs(u_m) / length_m) ** 2, 0.0)
    return _band_limited(np.fft.rfft(shape) / n_fine, keep, n_fine)


def flat_depth_ratio(length_m: float, circumference_m: float, keep: np.ndarray,
                     n_fine: int) -> float:
    """``rho(L)``: the dip of a flat of chord ``L`` after the flat search's filter, over d."""
    depth = length_m ** 2 / (8 * circumference_m / (2 * np.pi))
    return float(-flat_seen_m(depth, 0.0, circumference_m, keep, n_fine).min() / depth)


def _dip(profile: np.ndarray, free: np.ndarray, c_m: float, params: ConditionParams):
    """(index, impact, sigma) of the deepest dip among ``free``, or None if not a flat."""
    n_fine = len(profile)
    i = int(np.argmin(np.where(free, profile, np.inf)))
    phase = np.arange(n_fine) / n_fine
    dist = np.abs((phase - phase[i] + 0.5) % 1.0 - 0.5) * c_m
    rest = free & (dist > FLAT_EXCLUDE_M)
    if rest.sum() < n_fine // 4:
        return None
    med = np.median(profile[rest])
    sigma = 1.4826 * np.median(np.abs(profile[rest] - med))
    impact = float(med - profile[i])
    if impact < params.min_depth_m or impact < params.k_sigma * sigma:
        return None
    return i, impact, float(sigma)


def find_flats(estimate, shortest_m: float, params: ConditionParams) -> List[FlatFound]:
    """Find the flats of a wheel's profile (module docstring), deepest first.

    Each flat found is taken out of the profile (its band-limited shape at the depth found)
    before the next is sought: the band limit rings around a deep flat.
    """
    c = estimate.circumference_m
    n_fine = len(estimate.profile_m) * FINE
    keep = _flat_mask(estimate, shortest_m, params)
    profile = _band_limited(np.fft.rfft(estimate.profile_m) / len(estimate.profile_m), keep,
                            n_fine)
    radius = c / (2 * np.pi)
    free = np.ones(n_fine, bool)
    flats = []
    for _ in range(MAX_FLATS):
        dip = _dip(profile, free, c, params)
        if dip is None:
            break
        i, impact, sigma = dip
        depth = impact
        for _ in range(8):          # fixed point of D = rho(sqrt(8 R d)) d
            rho = flat_depth_ratio(np.sqrt(8 * radius * depth), c, keep, n_fine)
            depth = impact / max(rho, 1e-3)
        at = i / n_fine
        flats.append(FlatFound(position_m=float(at * c),
                               chainage_m=float(estimate.phase_origin_m + at * c),
                               depth_m=float(depth),
                               length_m=float(np.sqrt(8 * radius * depth)),
                               impact_m=impact, significance=impact / max(sigma, 1e-30)))
        profile = profile - flat_seen_m(depth, at, c, keep, n_fine)
        free &= np.abs((np.arange(n_fine) / n_fine - at + 0.5) % 1.0 - 0.5) * c > \
            FLAT_EXCLUDE_M
    return flats


def wheel_condition(estimate, shortest_m: float, longest_m: Optional[float] = None,
                    params: Optional[ConditionParams] = None) -> WheelCondition:
    """Return a wheel's condition from its estimate (``shortest_m``: the shortest resolved)."""
    params = params or ConditionParams()
    centres, levels, noise_db, resolved = band_levels(estimate, shortest_m, longest_m)
    order, amplitude, prominence = dominant_polygon(estimate, params.max_order)
    return WheelCondition(
        circumference_m=float(estimate.circumference_m), band_centres_m=centres,
        band_levels_db=levels, band_noise_db=noise_db,
        limit_db=iso3095_level_db(centres, extend_to_m=max(3.0, float(centres.max()))),
        resolved=resolved, polygon_order=order, polygon_amplitude_m=amplitude,
        polygon_prominence=prominence, polygon_found=bool(prominence >= params.line_factor),
        order_amplitudes_m=order_amplitudes_m(estimate, params.max_order),
        flats=find_flats(estimate, shortest_m, params))
