"""The simulated track's support stiffness along the line: sleepers, ballast, zones, voids.

The truth's lumped track (:class:`~train_rough_ros.model.linear.Track`: a rail mass on a pad on
a half sleeper on the ballast, under each wheel) travels with its wheel; here its two springs
become functions of the wheel's chainage ``x``:

    k_pad(x)     = k_pad0     z_pad(x)     (1 + a_s cos(2 pi (x - x_s0) / d_s)) v(x)      (1)
    k_ballast(x) = k_ballast0 z_ballast(x) max(1 + b(x), B_FLOOR)               v(x)      (2)

- Sleeper passing: sleeper ``n`` lies at ``x_n = x_s0 + n d_s`` (``sleeper_phase_m``,
  ``sleeper_spacing_m``); the pad is stiffest over a sleeper, softest mid-bay, by ``a_s``
  (``pad_modulation``).
- Random ballast ``b(x)``: white noise on a grid of ``min(0.1 m, L_b / 20)`` smoothed by a
  Gaussian kernel of standard deviation ``L_b / 2``, scaled to the standard deviation
  ``sigma_b`` (``ballast_variation``): zero mean, autocorrelation ``exp(-(tau / L_b)^2)``,
  so ``L_b`` (``ballast_correlation_m``) is the lag where it falls to 1/e. Seeded
  (``variation_seed``); ``B_FLOOR`` keeps the ballast stiffness positive (reached with
  probability 2e-4 per independent value at ``sigma_b = 0.25``).
- Zones ``z(x) = 1 + (f - 1) w(x)`` (a bridge, slab track): ``w`` is 1 over ``[from_m, to_m]``
  and falls to 0 by a raised cosine over ``transition_m`` outside each end; overlapping
  zones multiply.
- Voided (hanging) sleepers ``v(x) = 1 - (1 - f) w_v(x)``: the sleepers ``n0 .. n0 + N - 1``,
  ``n0`` the sleeper nearest ``chainage_m``, carry ``f`` (``factor``) of their support (pad
  and ballast). Their spans (half a spacing either side of each) make
  ``[x_n0 - d_s/2, x_(n0+N-1) + d_s/2]``; ``w_v`` is 1 inside, 0 outside, with raised-cosine
  edges of ``d_s / 2`` centred on the span's ends (0.5 there), so ``w_v`` has the area
  ``N d_s`` of the sharp span without a step in the force.

The dampings stay constant (the track file's values): the stiffness carries the static
deflection, which is what the wheel rides on.
"""
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from ..model.linear import Track

B_FLOOR = 0.1            # smallest relative ballast stiffness 1 + b(x), eq. (2)


@dataclass(frozen=True)
class Zone:
    """A stretch of different support (eq. 1-2 ``z``): full factors over ``[from_m, to_m]``."""

    from_m: float
    to_m: float
    pad_factor: float = 1.0
    ballast_factor: float = 1.0
    transition_m: float = 0.0           # raised-cosine ramp outside each end


@dataclass(frozen=True)
class Void:
    """``sleepers`` voided sleepers from the one nearest ``chainage_m``: support x ``factor``."""

    chainage_m: float
    sleepers: int = 1
    factor: float = 0.1


@dataclass(frozen=True)
class TrackVariation:
    """How the track's support stiffness varies along the line (eqs. 1-2 of the module)."""

    sleeper_spacing_m: float = 0.6
    sleeper_phase_m: float = 0.0        # chainage of a sleeper
    pad_modulation: float = 0.0         # a_s, relative amplitude; 0: none
    ballast_variation: float = 0.0      # sigma_b, relative standard deviation; 0: none
    ballast_correlation_m: float = 10.0
    variation_seed: int = 1
    zones: Tuple[Zone, ...] = ()
    voids: Tuple[Void, ...] = ()


def raised_cosine_step(x_m: np.ndarray, start_m: float, length_m: float) -> np.ndarray:
    """0 before ``start_m``, ``(1 - cos(pi s)) / 2`` over ``length_m``, then 1 (a step if 0)."""
    if length_m <= 0:
        return (np.asarray(x_m) >= start_m).astype(float)
    s = np.clip((np.asarray(x_m) - start_m) / length_m, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def zone_window(x_m: np.ndarray, zone: Zone) -> np.ndarray:
    """Return ``w(x)`` of a zone: 1 over ``[from_m, to_m]``, raised-cosine ramps outside."""
    t = zone.transition_m
    rise = raised_cosine_step(x_m, zone.from_m - t, t)
    fall = 1.0 - raised_cosine_step(x_m, zone.to_m, t) if t > 0 else (
        np.asarray(x_m) <= zone.to_m).astype(float)
    return rise * fall


def zone_factor(x_m: np.ndarray, zones, which: str) -> np.ndarray:
    """Return ``z_pad(x)`` (``which='pad'``) or ``z_ballast(x)``: the product over the zones."""
    out = np.ones_like(np.asarray(x_m, dtype=float))
    for zone in zones:
        factor = getattr(zone, f'{which}_factor')
        if factor != 1.0:
            out *= 1.0 + (factor - 1.0) * zone_window(x_m, zone)
    return out


def void_span_m(void: Void, spacing_m: float, phase_m: float) -> Tuple[float, float]:
    """Return the chainages where the voided sleepers' spans begin and end."""
    first = np.round((void.chainage_m - phase_m) / spacing_m)
    start = phase_m + first * spacing_m - 0.5 * spacing_m
    return float(start), float(start + void.sleepers * spacing_m)


def void_factor(x_m: np.ndarray, variation: TrackVariation) -> np.ndarray:
    """Return ``v(x)``: each void's factor over its sleepers' spans, raised-cosine edges."""
    out = np.ones_like(np.asarray(x_m, dtype=float))
    d = variation.sleeper_spacing_m
    for void in variation.voids:
        start, end = void_span_m(void, d, variation.sleeper_phase_m)
        edge = 0.5 * d
        w = raised_cosine_step(x_m, start - 0.5 * edge, edge) * (
            1.0 - raised_cosine_step(x_m, end - 0.5 * edge, edge))
        out *= 1.0 - (1.0 - void.factor) * w
    return out


def sleeper_modulation(x_m: np.ndarray, variation: TrackVariation) -> np.ndarray:
    """Return ``1 + a_s cos(2 pi (x - x_s0) / d_s)`` (eq. 1): stiffest over each sleeper."""
    phase = 2 * np.pi * (np.asarray(x_m) - variation.sleeper_phase_m) / \
        variation.sleeper_spacing_m
    return 1.0 + variation.pad_modulation * np.cos(phase)


def random_ballast(x0_m: float, x1_m: float, sigma: float, correlation_m: float,
                   seed: int) -> Tuple[np.ndarray, np.ndarray]:
    """Return a grid over ``[x0_m, x1_m]`` and ``b`` on it: smoothed white noise (eq. 2).

    The Gaussian kernel ``exp(-x^2 / 2 s^2)``, ``s = L_b / 2``, gives the autocorrelation
    ``exp(-tau^2 / 4 s^2) = exp(-(tau / L_b)^2)``; dividing by the kernel's root sum of
    squares makes the standard deviation ``sigma`` (of the process, not of one draw).
    """
    dx = min(0.1, correlation_m / 20.0)
    s = 0.5 * correlation_m
    half = int(np.ceil(4 * s / dx))
    kernel = np.exp(-0.5 * (dx * np.arange(-half, half + 1) / s) ** 2)
    kernel /= np.sqrt(np.sum(kernel ** 2))
    n = int(np.ceil((x1_m - x0_m) / dx)) + 1
    noise = np.random.default_rng(seed).standard_normal(n + 2 * half)
    return x0_m + dx * np.arange(n), sigma * np.convolve(noise, kernel, mode='valid')


class TrackLine:
    """The support stiffness of ``track`` along ``[x0_m, x1_m]`` (eqs. 1-2 of the module).

    ``variation`` None keeps the track file's constant values.
    """

    def __init__(self, track: Track, variation: Optional[TrackVariation], x0_m: float,
                 x1_m: float):
        self.track = track
        self.variation = variation
        self._ballast_x_m = self._ballast_b = None
        if variation is not None and variation.ballast_variation > 0:
            self._ballast_x_m, self._ballast_b = random_ballast(
                x0_m, x1_m, variation.ballast_variation, variation.ballast_correlation_m,
                variation.variation_seed)

    def pad_stiffness_n_per_m(self, x_m: np.ndarray) -> np.ndarray:
        """Pad stiffness (N/m) at chainages ``x_m``, eq. (1)."""
        k = np.full(np.shape(x_m), self.track.pad_stiffness_n_per_m)
        var = self.variation
        if var is None:
            return k
        return k * zone_factor(x_m, var.zones, 'pad') * sleeper_modulation(x_m, var) * \
            void_factor(x_m, var)

    def ballast_stiffness_n_per_m(self, x_m: np.ndarray) -> np.ndarray:
        """Ballast stiffness (N/m) at chainages ``x_m``, eq. (2)."""
        k = np.full(np.shape(x_m), self.track.ballast_stiffness_n_per_m)
        var = self.variation
        if var is None:
            return k
        k = k * zone_factor(x_m, var.zones, 'ballast') * void_factor(x_m, var)
        if self._ballast_b is not None:
            b = np.interp(x_m, self._ballast_x_m, self._ballast_b)
            k = k * np.maximum(1.0 + b, B_FLOOR)
        return k
