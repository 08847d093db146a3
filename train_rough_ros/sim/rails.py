"""Rough rails for the simulator: random profiles, isolated defects, wheel envelopes.

The rail surface of the simulated line; the track structure under it (pads, sleepers,
ballast) is :class:`train_rough_ros.model.linear.Track`, read by ``model/track_file.py``.

Random profiles follow a 1/3-octave spectrum; the wheel envelope is the profile a wheel of
finite radius can ride on.

Profile synthesis: on a grid of ``dx_m`` (1 mm), every FFT bin ``k`` of wavenumber
``kappa_k`` gets the amplitude ``a_k = sqrt(2 S(kappa_k) dkappa)`` and a random phase, with the
one-sided PSD ``S(kappa) = sigma_b^2 / (kappa (2^(1/6) - 2^(-1/6)))`` spreading a band's
variance ``sigma_b^2 = r_0^2 10^(L(lambda)/10)`` evenly over it; so a band's level equals the
target by construction, up to the bins' placement at the band edges.

Roughness zones (a freshly ground stretch, a rougher one): the random profile, and only it
(not the defects), is scaled by ``g(x) = 10^(D(x) / 20)``, ``D(x) = sum_z d_z w_z(x)`` with
``d_z`` a zone's ``level_offset_db`` and ``w_z`` its window, 1 over ``[from_m, to_m]`` and
falling to 0 by a raised cosine over ``transition_m`` outside each end
(:func:`~train_rough_ros.sim.track_line.zone_window`, the track zones' shape): inside a zone
every band's level is ``level_offset_db + d_z``; overlapping zones add in dB.
"""
from dataclasses import dataclass
from typing import List, Sequence

import numpy as np

from ..analysis.spectra import R0_M, iso3095_level_db
from ..model.vehicle import SIDES
from .track_line import zone_window

_BAND_WIDTH = 2 ** (1 / 6) - 2 ** (-1 / 6)      # 1/3-octave bandwidth / centre wavenumber
RAILS = SIDES                  # rail i lies under the wheels on side i (rows of rail_m)
DEFECT_KINDS = ('weld', 'squat')


@dataclass(frozen=True)
class Defect:
    """An isolated defect on one rail: ``kind`` ``weld`` (dip or peak) or ``squat`` (dip)."""

    chainage_m: float
    rail: str
    kind: str
    depth_m: float
    length_m: float
    peak: bool = False

    def shape_m(self, x_m: np.ndarray) -> np.ndarray:
        """Height change of the rail (m) at ``x_m``: a cos^2 dip (or peak) of the length."""
        xi = (x_m - self.chainage_m) / self.length_m
        inside = np.abs(xi) < 0.5
        bump = np.where(inside, np.cos(np.pi * xi) ** 2, 0.0)
        return (1.0 if self.peak else -1.0) * self.depth_m * bump


@dataclass(frozen=True)
class RoughnessZone:
    """A stretch whose random roughness lies ``level_offset_db`` off the scenario's level."""

    from_m: float
    to_m: float
    level_offset_db: float
    transition_m: float = 5.0        # raised-cosine ramp outside each end


def roughness_gain(x_m: np.ndarray, zones: Sequence[RoughnessZone]) -> np.ndarray:
    """Return ``g(x) = 10^(D(x) / 20)``, the random profile's scale (module docstring)."""
    offset_db = np.zeros_like(np.asarray(x_m, dtype=float))
    for zone in zones:
        offset_db += zone.level_offset_db * zone_window(x_m, zone)
    return 10.0 ** (offset_db / 20.0)


def target_level_db(wavelength_m, level_offset_db: float, longest_m: float,
                    shortest_m: float) -> np.ndarray:
    """Target level (dB re 1 um per 1/3 octave): ISO 3095 + offset inside the synthesis band."""
    lam = np.asarray(wavelength_m, dtype=float)
    level = iso3095_level_db(np.clip(lam, shortest_m, longest_m), extend_to_m=longest_m)
    return np.where((lam <= longest_m) & (lam >= shortest_m), level + level_offset_db, -np.inf)


def synthesize_profile(n_points: int, dx_m: float, level_offset_db: float,
                       rng: np.random.Generator, longest_m: float = 3.0,
                       shortest_m: float = 0.01) -> np.ndarray:
    """Random rail profile (m), ``n_points`` on a grid of ``dx_m``, ISO 3095 + offset spectrum."""
    kappa = np.fft.rfftfreq(n_points, d=dx_m)
    d_kappa = 1.0 / (n_points * dx_m)
    with np.errstate(divide='ignore'):
        level = target_level_db(1.0 / np.maximum(kappa, 1e-12), level_offset_db, longest_m,
                                shortest_m)
    variance_per_band = R0_M ** 2 * 10.0 ** (level / 10.0)
    psd = np.where(kappa > 0, variance_per_band / (np.maximum(kappa, 1e-12) * _BAND_WIDTH), 0.0)
    amplitude = np.sqrt(2.0 * psd * d_kappa)
    phase = rng.uniform(0.0, 2 * np.pi, len(kappa))
    spectrum = 0.5 * n_points * amplitude * np.exp(1j * phase)
    return np.fft.irfft(spectrum, n=n_points)


def run_in_window(x_m: np.ndarray, start_m: float, length_m: float) -> np.ndarray:
    """0 before ``start_m``, a raised-cosine rise over ``length_m``, then 1 (a smooth start)."""
    if length_m <= 0:
        return (x_m >= start_m).astype(float)
    s = np.clip((x_m - start_m) / length_m, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def wheel_envelope(profile_m: np.ndarray, dx_m: float, wheel_radius_m: float,
                   reach_m: float = 0.05) -> np.ndarray:
    """Return the profile a wheel of radius ``R`` rides on.

    ``c(x) = max_xi [r(xi) - (xi - x)^2 / 2R]``.

    The search reaches ``reach_m`` either side (a 50 mm reach spans dips up to 2.7 mm deep for
    a 0.46 m wheel); it is exact for any dip the wheel can bridge within it.
    """
    n_reach = int(round(reach_m / dx_m))
    padded = np.pad(profile_m, n_reach, mode='edge')
    out = profile_m.copy()
    n = len(profile_m)
    for shift in range(-n_reach, n_reach + 1):
        if shift == 0:
            continue
        drop = (shift * dx_m) ** 2 / (2.0 * wheel_radius_m)
        np.maximum(out, padded[n_reach + shift:n_reach + shift + n] - drop, out=out)
    return out


@dataclass
class RailProfiles:
    """Both rails on one chainage grid: ``x_m`` (n,), ``rail_m`` and ``contact_m`` (2, n).

    ``rail_m`` is the rail surface (random roughness + defects), ``contact_m`` what the wheel
    rides on (its envelope, or the rail itself when the envelope is switched off).
    """

    x_m: np.ndarray
    rail_m: np.ndarray
    contact_m: np.ndarray
    defects: List[Defect]

    @property
    def dx_m(self) -> float:
        """Grid spacing (m)."""
        return float(self.x_m[1] - self.x_m[0])


def make_rails(x0_m: float, x1_m: float, dx_m: float, level_offset_db: float,
               defects: Sequence[Defect], seed: int, run_in_start_m: float,
               run_in_length_m: float, wheel_radius_m: float, envelope: bool = True,
               longest_m: float = 3.0, shortest_m: float = 0.01,
               random: bool = True,
               zones: Sequence[RoughnessZone] = ()) -> RailProfiles:
    """Synthesise both rails on ``[x0_m, x1_m]``: independent random profiles + defects.

    ``zones`` scale the random profiles only (:func:`roughness_gain`), not the defects.
    """
    n = int(np.ceil((x1_m - x0_m) / dx_m)) + 1
    x = x0_m + dx_m * np.arange(n)
    rng = np.random.default_rng(seed)
    window = run_in_window(x, run_in_start_m, run_in_length_m)
    if zones:
        window = window * roughness_gain(x, zones)
    rails = np.empty((2, n))
    for i, rail in enumerate(RAILS):
        profile = synthesize_profile(n, dx_m, level_offset_db, rng, longest_m, shortest_m)
        rails[i] = window * profile if random else 0.0
        for defect in defects:
            if defect.rail == rail:
                rails[i] += defect.shape_m(x)
    if envelope:
        contact = np.vstack([wheel_envelope(r, dx_m, wheel_radius_m) for r in rails])
    else:
        contact = rails.copy()
    return RailProfiles(x_m=x, rail_m=rails, contact_m=contact, defects=list(defects))
