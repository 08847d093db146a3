"""A wheel's flats from what its tracker learned: the profile's dips and periodic flights.

Issue #16. Here, in the estimation layer, because a wheel's tracker
(:class:`~.wheels.WheelProfileTracker`) uses what it finds while it runs: the bins around a
found flat's strikes are left out of the rail's fusion (the rail there comes from the rail's
other wheels). :mod:`~train_rough_ros.analysis.wheel_condition` reports them.

From a :class:`~.wheels.WheelEstimate` (harmonics ``k`` of the circumference ``C``,
wavelength ``C / k``, sinusoid amplitude ``a_k`` with noise ``s_k``):

- **Profile dips.** A fresh flat of chord ``L`` on radius ``R = C / 2 pi`` is met, by the
  contact, as the dip ``-d (1 - 2 |u| / L)^2`` (``|u| < L / 2``, ``d = L^2 / 8 R``: the wheel
  pivots on the flat's corners; :mod:`train_rough_ros.sim.wheels`). The estimate sees it
  band-limited: the shrunk profile's harmonics up to ``C / shortest_m``, without those longer
  than ``flat_longest_m`` (0.2 m: the tread roughness is the flat's noise and lies mostly
  at long wavelengths, a flat's dip mostly at short ones: a 3 cm flat stands 25-32 robust
  standard deviations out with it, 6-8 with 1 m) and without polygon lines (prominence
  above ``line_factor``, :func:`prominences`: a flat's spectrum is smooth). A flat is the
  profile's deepest dip where it exceeds both ``min_depth_m`` and ``k_sigma`` robust
  standard deviations of the rest of the profile. Its impact size is the dip's depth in
  that profile; its depth ``d`` solves ``D = rho(sqrt(8 R d)) d``, ``rho(L)`` the same
  processing's depth ratio for a flat of chord ``L`` (computed, not fitted); its length is
  ``sqrt(8 R d)``. A dip within ``STRIKE_AFTER_M`` after another is that flat's landing
  (:func:`strikes_only`).
- **Periodic flights.** A flat deep enough to throw the wheel does so every revolution at
  the same phase; the linear estimate does not hold in flight (its bins are flagged, not
  learned), so the dip under-reads the flat (a 50 mm flat of 0.68 mm at 20 m/s on rigid track
  reads 0.24 mm) or is lost in the tread roughness (a 35 mm flat). The tracker keeps, per
  phase point, the fraction of its window's revolutions with the wheel in flight there:
  a phase where ``flight_fraction`` of them or more (0.3) lift off is a flat's. Measured on
  the simulator's scenarios (20 and 30 m/s, rigid track, windows of 64 revolutions), a wheel
  without a flat reaches 0.20 at most (a flat wheelset's other wheel, a strong polygon
  0.18), the 35 mm flat 0.45-0.59, the 50 mm one 1.0. Such a flat is placed at the profile's
  deepest dip within ``FLIGHT_SEARCH_M`` before the flights begin (the wheel is thrown at
  the flat's far corner; the flight begins 8-11 cm after the flat's centre); its depth and
  impact are that dip's, read as above: a lower bound (the flight's part of it not seen).

What the impact size means: the depth of the flat's dip in the band-limited profile that
the estimate learned, in metres; for a flat that throws the wheel, what the linear contact
saw of it outside the flight (less than the geometry's depth), not a force.
"""
from dataclasses import dataclass
from typing import List, Optional

import numpy as np

FINE = 8                     # profile points per harmonic-grid point for the dip search
CONTINUUM_ORDERS = 3         # the continuum is fitted over 3x the polygon orders
FLAT_EXCLUDE_M = 0.10        # the dip's neighbourhood left out of the noise estimate
MAX_FLATS = 3
# A flat throws the wheel and it lands again a few decimetres on, every revolution (its
# landing: a second dip): rail alerts at a 50 mm flat's strikes (20 m/s, rigid track, the
# simulator's wheel_flats) lay 0 .. +0.72 m after it, its landing's dip +0.45 m after it.
STRIKE_BEFORE_M, STRIKE_AFTER_M = 0.15, 0.75
# The flat wheel's estimate is off for longer than the alerts show: on wheel_flats its error
# against the rail truth is 3-7x the rail's other wheels' from 0 to +0.5 m after the strike,
# 2-3x to +1.0 m, under 1.7x from +1.2 m (the filter settling after the landing). Its bins
# are left out of the fusion this far after each strike.
MASK_AFTER_M = 1.25
FLIGHT_SEARCH_M = 0.25       # a flight flat's dip sought this far before its flights begin
SAME_FLAT_M = 0.10           # two flats of one wheel closer than this are one


@dataclass(frozen=True)
class FlatParams:
    """Thresholds of the flat search (module docstring)."""

    max_order: int = 20
    line_factor: float = 4.0
    flat_longest_m: float = 0.2
    min_depth_m: float = 20e-6
    k_sigma: float = 6.0
    flight_fraction: float = 0.3
    min_flight_revolutions: int = 32


@dataclass(frozen=True)
class Flat:
    """A flat: where along the circumference, its depth, length and impact size (m).

    ``found_by``: 'profile' (its dip), 'flights' (periodic flights) or both;
    ``flight_fraction`` the share of revolutions thrown at it (NaN: not known);
    ``masked_from_m``: from this chainage on its wheel's bins at its strikes were left out
    of the rail's fusion (NaN: never).
    """

    position_m: float            # from the profile's phase 0 along the circumference
    chainage_m: float            # a chainage where it strikes (then every circumference)
    depth_m: float
    length_m: float
    impact_m: float              # the dip's depth in the band-limited profile
    significance: float          # impact over the robust standard deviation of the rest
    found_by: str = 'profile'
    flight_fraction: float = float('nan')
    masked_from_m: float = float('nan')


def harmonic_power_m2(estimate) -> np.ndarray:
    """Noise-corrected variance of each harmonic's sinusoid (m^2), 0 at least."""
    a = np.nan_to_num(estimate.harmonic_amplitude_m)
    s = np.nan_to_num(estimate.harmonic_std_m, nan=np.inf, posinf=np.inf)
    return np.where(np.isfinite(s), np.maximum(a ** 2 - s ** 2, 0.0) / 2.0, 0.0)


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
    log_k = np.log(k)
    for _ in range(4):
        beta, alpha = _line(log_k[use], a[use])
        resid = a - (alpha + beta * log_k)
        use = resid < np.log(np.sqrt(2.0))
        if use.sum() < 3:
            break
    fit = np.exp(alpha + beta * np.log(np.arange(max_order + 1).clip(1)))
    std_all = np.nan_to_num(std_m[:max_order + 1], nan=0.0, posinf=0.0)
    return np.maximum(fit, std_all)


def _line(x: np.ndarray, y: np.ndarray):
    """Return (slope, intercept) of the least-squares line, as ``np.polyfit(x, y, 1)``.

    In closed form: a tenth of its cost (each wheel's tracker looks every few revolutions).
    """
    xm, ym = x.mean(), y.mean()
    dx = x - xm
    slope = float(np.dot(dx, y - ym) / np.dot(dx, dx))
    return slope, float(ym - slope * xm)


def prominences(estimate, max_order: int) -> np.ndarray:
    """Each order's noise-corrected amplitude over the continuum (:func:`continuum_m`)."""
    amp = np.sqrt(2.0 * harmonic_power_m2(estimate))
    top = min(max_order, len(amp) - 1)
    cont = continuum_m(amp, estimate.harmonic_std_m, top)
    out = amp[:top + 1] / np.maximum(cont, 1e-15)
    out[0] = 0.0
    return out


def flat_mask(estimate, shortest_m: float, params: FlatParams) -> np.ndarray:
    """Harmonics kept for the flat search (module docstring)."""
    c = estimate.circumference_m
    k = np.arange(len(estimate.harmonic_amplitude_m))
    keep = (k >= c / params.flat_longest_m) & (k <= c / shortest_m)
    prom = prominences(estimate, params.max_order)
    keep[:len(prom)] &= ~(prom > params.line_factor)
    return keep


def band_limited(spectrum: np.ndarray, keep: np.ndarray, n_fine: int) -> np.ndarray:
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
    return band_limited(np.fft.rfft(shape) / n_fine, keep, n_fine)


def flat_depth_ratio(length_m: float, circumference_m: float, keep: np.ndarray,
                     n_fine: int) -> float:
    """``rho(L)``: the dip of a flat of chord ``L`` after the flat search's filter, over d."""
    depth = length_m ** 2 / (8 * circumference_m / (2 * np.pi))
    return float(-flat_seen_m(depth, 0.0, circumference_m, keep, n_fine).min() / depth)


def _circular_m(phase: np.ndarray, at: float, c_m: float) -> np.ndarray:
    """Distance (m) along the circumference from phase ``at`` (revolutions)."""
    return np.abs((phase - at + 0.5) % 1.0 - 0.5) * c_m


def _noise(profile: np.ndarray, free: np.ndarray, i: int, c_m: float):
    """(median, robust sigma) of ``profile`` over ``free`` away from point ``i``, or None."""
    n_fine = len(profile)
    rest = free & (_circular_m(np.arange(n_fine) / n_fine, i / n_fine, c_m) > FLAT_EXCLUDE_M)
    if rest.sum() < n_fine // 4:
        return None
    med = np.median(profile[rest])
    return med, 1.4826 * np.median(np.abs(profile[rest] - med))


def _dip(profile: np.ndarray, free: np.ndarray, c_m: float, params: FlatParams):
    """(index, impact, sigma) of the deepest dip among ``free``, or None if not a flat."""
    i = int(np.argmin(np.where(free, profile, np.inf)))
    noise = _noise(profile, free, i, c_m)
    if noise is None:
        return None
    med, sigma = noise
    impact = float(med - profile[i])
    if impact < params.min_depth_m or impact < params.k_sigma * sigma:
        return None
    return i, impact, float(sigma)


def _sized(estimate, i: int, impact: float, sigma: float, keep: np.ndarray, n_fine: int,
           **extra) -> Flat:
    """Return the flat at fine point ``i`` whose dip is ``impact`` deep (depth: fixed point)."""
    c = estimate.circumference_m
    radius = c / (2 * np.pi)
    depth = impact
    for _ in range(8):          # fixed point of D = rho(sqrt(8 R d)) d
        rho = flat_depth_ratio(np.sqrt(8 * radius * depth), c, keep, n_fine)
        depth, before = impact / max(rho, 1e-3), depth
        if abs(depth - before) <= 1e-4 * depth:     # converged (two FFTs a step)
            break
    at = i / n_fine
    return Flat(position_m=float(at * c), chainage_m=float(estimate.phase_origin_m + at * c),
                depth_m=float(depth), length_m=float(np.sqrt(8 * radius * depth)),
                impact_m=float(impact), significance=float(impact / max(sigma, 1e-30)),
                **extra)


def _search_profile(estimate, shortest_m: float, params: FlatParams):
    """(band-limited profile on the fine grid, kept harmonics) of the flat search."""
    n_fine = len(estimate.profile_m) * FINE
    keep = flat_mask(estimate, shortest_m, params)
    profile = band_limited(np.fft.rfft(estimate.profile_m) / len(estimate.profile_m), keep,
                           n_fine)
    return profile, keep


def find_flats(estimate, shortest_m: float, params: Optional[FlatParams] = None,
               search=None) -> List[Flat]:
    """Find the flats of a wheel's profile by their dips (module docstring), deepest first.

    Each flat found is taken out of the profile (its band-limited shape at the depth found)
    before the next is sought: the band limit rings around a deep flat. ``search``: the
    search profile and its harmonics (:func:`_search_profile`) if already made.
    """
    params = params or FlatParams()
    c = estimate.circumference_m
    profile, keep = search or _search_profile(estimate, shortest_m, params)
    n_fine = len(profile)
    free = np.ones(n_fine, bool)
    flats: List[Flat] = []
    for _ in range(MAX_FLATS):
        dip = _dip(profile, free, c, params)
        if dip is None:
            break
        flat = _sized(estimate, *dip, keep, n_fine)
        flats.append(flat)
        at = flat.position_m / c
        profile = profile - flat_seen_m(flat.depth_m, at, c, keep, n_fine)
        free &= _circular_m(np.arange(n_fine) / n_fine, at, c) > FLAT_EXCLUDE_M
    return flats


def strikes_only(flats: List[Flat], circumference_m: float) -> List[Flat]:
    """Drop the dips that are a flat's landing: within ``STRIKE_AFTER_M`` after another dip.

    A flat throws the wheel and it lands again a few decimetres on, every revolution: a
    second periodic dip of the same wheel, not a second flat.
    """
    kept = []
    for flat in flats:
        landing = any(0.0 < (flat.chainage_m - other.chainage_m) % circumference_m
                      <= STRIKE_AFTER_M for other in flats if other is not flat)
        if not landing:
            kept.append(flat)
    return kept or flats[:1]


def flight_runs(fraction: np.ndarray, count: np.ndarray, params: FlatParams):
    """(first point, peak fraction) of each run of phase points thrown often enough.

    ``fraction`` (n_phase,) the share of the counted revolutions with the wheel in flight
    at each phase point, ``count`` how many were counted there; runs wrap around.
    """
    above = (fraction >= params.flight_fraction) & (count >= params.min_flight_revolutions)
    if not above.any():
        return []
    if above.all():             # thrown all round: no one phase is a flat's
        return []
    shift = int(np.flatnonzero(~above)[0])      # start the scan outside a run
    rolled = np.roll(above, -shift)
    edges = np.diff(np.concatenate([[0], rolled.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    n = len(fraction)
    return [((a + shift) % n, float(np.roll(fraction, -shift)[a:b].max()))
            for a, b in zip(starts, stops)]


def flight_flats(estimate, fraction: np.ndarray, count: np.ndarray, shortest_m: float,
                 params: Optional[FlatParams] = None, search=None) -> List[Flat]:
    """Return the flats that throw the wheel every revolution (module doc, periodic flights)."""
    params = params or FlatParams()
    c = estimate.circumference_m
    runs = flight_runs(fraction, count, params)
    starts_m = [first / len(fraction) * c for first, _ in runs]
    # A run beginning within STRIKE_AFTER_M after another is the same flight, broken up.
    runs = [run for run, x in zip(runs, starts_m)
            if not any(0.0 < (x - y) % c <= STRIKE_AFTER_M for y in starts_m)]
    if not runs:
        return []
    profile, keep = search or _search_profile(estimate, shortest_m, params)
    n_fine = len(profile)
    n_phase = len(fraction)
    flats = []
    for first, peak in runs:
        start = first / n_phase
        before = ((start - np.arange(n_fine) / n_fine) % 1.0) * c
        window = before <= FLIGHT_SEARCH_M
        i = int(np.argmin(np.where(window, profile, np.inf)))
        noise = _noise(profile, np.ones(n_fine, bool), i, c)
        med, sigma = noise if noise is not None else (0.0, 0.0)
        impact = max(float(med - profile[i]), 0.0)
        flats.append(_sized(estimate, i, max(impact, 1e-9), sigma, keep, n_fine,
                            found_by='flights', flight_fraction=peak))
    return flats


def wheel_flats(estimate, shortest_m: float, params: Optional[FlatParams] = None,
                flight_fraction: Optional[np.ndarray] = None,
                flight_count: Optional[np.ndarray] = None) -> List[Flat]:
    """Return a wheel's flats: its profile's dips and periodic flights, landings dropped.

    A flight flat within ``SAME_FLAT_M`` of a dip is that flat, found by both; a dip or a run
    of flights within ``STRIKE_AFTER_M`` after another flat is that flat's flight or landing
    (:func:`strikes_only` over both).
    """
    params = params or FlatParams()
    c = estimate.circumference_m
    search = _search_profile(estimate, shortest_m, params)
    flats = strikes_only(find_flats(estimate, shortest_m, params, search), c)
    if flight_fraction is None:
        return flats
    out = list(flats)
    for extra in flight_flats(estimate, flight_fraction, flight_count, shortest_m, params,
                              search):
        same = [k for k, f in enumerate(out)
                if circular_distance_m(f.chainage_m, extra.chainage_m, c) < SAME_FLAT_M]
        if same:
            f = out[same[0]]
            out[same[0]] = Flat(**{**f.__dict__, 'found_by': 'profile+flights',
                                   'flight_fraction': extra.flight_fraction})
        else:
            out.append(extra)
    return strikes_only(out, c)


def circular_distance_m(a_m: float, b_m: float, circumference_m: float) -> float:
    """Distance between two chainages modulo the circumference."""
    d = abs(a_m - b_m) % circumference_m
    return min(d, circumference_m - d)
