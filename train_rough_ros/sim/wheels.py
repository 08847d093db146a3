"""Out-of-round wheels for the simulator: tread roughness, polygons, flats, radii (issue #16).

Each of the 8 wheels (wheel order ``w1_left, w1_right, w2_left, ...``,
:func:`~train_rough_ros.model.vehicle.rail_of_wheel`) has its own radius
``R_w = R_0 + dR_w`` (the vehicle's ``contact.wheel_radius_m`` plus an offset), circumference
``C_w = 2 pi R_w``, and a radial deviation ``p_w(s)`` (m, positive: a larger radius) around it,
``s`` in ``[0, C_w)`` the arc length, on a grid of ``N_w = round(C_w / dx)`` points
(``dx`` = the scenario's ``profile_dx_m``, 1 mm), so that the grid closes exactly on ``C_w``.

``p_w = q_w`` cut by the wheel's flats, where ``q_w`` is

- **tread roughness**: :func:`~train_rough_ros.sim.rails.synthesize_profile` (ISO 3095 +
  ``level_offset_db`` per 1/3 octave, wavelengths ``shortest_m`` .. ``longest_m``, default
  ``C_w``) on exactly one circumference: its inverse FFT of ``N_w`` points is periodic in
  ``C_w``, so it wraps without a seam, and its wavelengths are ``C_w / n`` (whole orders);
- **polygons**: ``sum_n A_n cos(2 pi n s / C_w + phi_n)``, explicit orders per wheel plus an
  optional random set (every order ``min_order .. max_order`` on every wheel, ``A_n``
  log-uniform in ``[min_amplitude_m, max_amplitude_m]`` times ``(n / min_order)^-e``,
  ``e = order_exponent`` (0: flat; measured wheels' amplitudes fall with order), ``phi_n``
  uniform); an order given explicitly for a wheel replaces that wheel's random one (the tread
  roughness still adds).

**Flats.** A fresh flat of chord length ``L`` is a plane cut of the wheel at ``R - d`` from
its centre, ``d = R - sqrt(R^2 - (L/2)^2) ~= L^2 / (8 R)`` (0.68 mm for 50 mm on a 460 mm
wheel). Its radial deviation is ``(R - d) / cos((s - s_f) / R) - R ~= -((L/2)^2 - u^2) / (2R)``
(``u = s - s_f``), taken as ``p = min(q, chord)``. (The often quoted ``d = L^2 / (16 R)``
belongs to the *rounded* flat of Wu & Thompson, J. Sound Vib. 251 (2002), whose worn length
``L`` is longer than the chord for the same depth; the simulator makes the fresh, sharp one.)

**What the contact sees.** A rigid wheel on a flat rail touches it at its lowest point; for a
wheel whose flat is turned by ``u / R`` that is the flat's corner, not the chord's middle: the
centre height follows ``-(L/2 - |u|)^2 / (2 R)`` (the wheel pivots on the corner, falls and
lands on the other, the classical flat impact; the velocity jumps by ``v L / R`` at ``u = 0``),
not the chord's ``-((L/2)^2 - u^2) / (2R)``; both are ``-d`` at ``u = 0``. This is the wheel
envelope of the wheel's own profile, ``c_w(s) = max_sigma [p_w(sigma) - (sigma - s)^2 / 2R_w]``
(:func:`periodic_envelope`, the rail's :func:`~train_rough_ros.sim.rails.wheel_envelope` on a
circle), taken when the scenario's ``wheel_envelope`` is on (else ``c_w = p_w``). The contact
input is ``r_rail(x_w) + c_w(s_w)``: the combined roughness, rail envelope + wheel envelope
(exact where either is locally smooth at the wheel's curvature, as a flat on a rough rail is).

**Rolling.** Pure rolling: wheel ``w`` has rolled the distance its chainage moved,
``s_w(t) = (x_w(t) - x_w(0)) mod C_w`` (``s = 0`` touches the rail at the start). So each
wheel's profile repeats at its own period ``C_w / v``: the radii differ, so do the periods.
(A real wheelset's two wheels share one axle; a radius difference makes it steer instead.)
The rate fed with it is ``v dc_w/ds``. The roughness and polygons (not the flats) are faded
in over the scenario's ``run_in_m`` of travel, as the rail's are: the start stays in its
static equilibrium.
"""
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..errors import UserError
from ..io.csvio import read_columns, read_rows
from ..model.vehicle import rail_of_wheel
from .rails import run_in_window, synthesize_profile

N_WHEELS = 8
DOMINANT_ORDERS = 30         # the dominant polygon order is sought among orders 1..30
ENVELOPE_REACH_M = 0.05      # as the rail's: exact for flats up to 100 mm


@dataclass(frozen=True)
class TreadRoughness:
    """Random tread roughness: ISO 3095 + ``level_offset_db``, ``shortest_m``..``longest_m``."""

    level_offset_db: float = -6.0
    longest_m: Optional[float] = None       # None: the wheel's circumference
    shortest_m: float = 0.01


@dataclass(frozen=True)
class RandomPolygons:
    """Orders ``min_order..max_order`` on every wheel: amplitude log-uniform, phase uniform."""

    min_order: int = 1
    max_order: int = 20
    min_amplitude_m: float = 5e-6
    max_amplitude_m: float = 40e-6
    order_exponent: float = 0.0         # amplitude x (order / min_order)^-exponent


@dataclass(frozen=True)
class Polygon:
    """``amplitude_m cos(2 pi order s / C + phase_rad)`` on wheel ``wheel`` (0..7)."""

    wheel: int
    order: int
    amplitude_m: float
    phase_rad: float = 0.0


@dataclass(frozen=True)
class WheelFlat:
    """A fresh flat of chord ``length_m`` centred at ``position_m`` around wheel ``wheel``."""

    wheel: int
    length_m: float
    position_m: float = 0.0


@dataclass(frozen=True)
class WheelsSpec:
    """A scenario's ``wheels:`` section (the module docstring gives the model).

    Radii: ``radius_offsets_m`` (8 values, m) if given, else offsets uniform in
    ``[-radius_spread_m, radius_spread_m]`` drawn from ``seed``.
    """

    seed: int = 3
    roughness: Optional[TreadRoughness] = None          # None: a smooth tread
    random_polygons: Optional[RandomPolygons] = None
    polygons: Tuple[Polygon, ...] = ()
    flats: Tuple[WheelFlat, ...] = ()
    radius_offsets_m: Optional[Tuple[float, ...]] = None
    radius_spread_m: float = 0.0


@dataclass(frozen=True)
class FlatTruth:
    """A flat as made: centre ``s_m``, chord ``length_m``, depth ``depth_m`` (positive)."""

    s_m: float
    length_m: float
    depth_m: float


@dataclass
class WheelProfile:
    """One wheel as simulated: radius, and on its grid ``s_m`` (N,) the profiles.

    ``profile_m`` the radial deviation ``p_w``; ``contact_m`` what the contact sees
    (``c_w``); ``smooth_m`` roughness + polygons ``q_w`` (what the run-in fades);
    ``start_chainage_m`` the wheel's chainage at the start (``x_w(0)``).
    """

    wheel: int
    radius_m: float
    s_m: np.ndarray
    profile_m: np.ndarray
    contact_m: np.ndarray
    smooth_m: np.ndarray
    flats: List[FlatTruth] = field(default_factory=list)
    start_chainage_m: float = 0.0

    @property
    def circumference_m(self) -> float:
        """``C_w = 2 pi R_w`` (m)."""
        return 2 * np.pi * self.radius_m

    @property
    def rail(self) -> str:
        """The rail under this wheel."""
        return rail_of_wheel(self.wheel)

    def harmonics_m(self, max_order: int = DOMINANT_ORDERS) -> np.ndarray:
        """Amplitude (m) of orders ``0..max_order`` of ``profile_m``: ``2 |X_n| / N``."""
        return harmonic_amplitudes_m(self.profile_m, max_order)

    def dominant_order(self, max_order: int = DOMINANT_ORDERS,
                       min_order: int = 1) -> Tuple[int, float]:
        """Return the largest harmonic among orders ``min_order..max_order``: (n, A_n)."""
        return dominant_order(self.profile_m, max_order, min_order)

    def first_strike_chainage_m(self, flat: FlatTruth) -> float:
        """Chainage of the contact when the flat's centre first meets the rail (then every C)."""
        return self.start_chainage_m + flat.s_m


def harmonic_amplitudes_m(profile_m: np.ndarray, max_order: int) -> np.ndarray:
    """Amplitudes (m) of orders ``0..max_order`` of one period ``profile_m`` (order 0: mean)."""
    spectrum = np.abs(np.fft.rfft(profile_m)) / len(profile_m)
    spectrum[1:] *= 2.0
    return spectrum[:max_order + 1]


def dominant_order(profile_m: np.ndarray, max_order: int = DOMINANT_ORDERS,
                   min_order: int = 1) -> Tuple[int, float]:
    """Return the largest harmonic of one period among orders ``min_order..max_order``."""
    amplitude = harmonic_amplitudes_m(profile_m, max_order)
    order = int(np.argmax(amplitude[min_order:]) + min_order)
    return order, float(amplitude[order])


def flat_depth_m(length_m: float, radius_m: float) -> float:
    """Depth of a fresh flat of chord ``length_m``: ``R - sqrt(R^2 - (L/2)^2)`` (~L^2/8R)."""
    return radius_m - np.sqrt(radius_m ** 2 - (0.5 * length_m) ** 2)


def flat_chord_m(s_m: np.ndarray, circumference_m: float, radius_m: float,
                 flat: WheelFlat) -> np.ndarray:
    """Radial deviation of the flat's plane, ``(R - d) / cos(u / R) - R`` (+inf far from it)."""
    u = (s_m - flat.position_m + 0.5 * circumference_m) % circumference_m \
        - 0.5 * circumference_m
    theta = u / radius_m
    near = np.abs(theta) < 4 * np.arcsin(0.5 * flat.length_m / radius_m)
    depth = flat_depth_m(flat.length_m, radius_m)
    with np.errstate(divide='ignore'):
        chord = (radius_m - depth) / np.cos(np.where(near, theta, 0.0)) - radius_m
    return np.where(near, chord, np.inf)


def periodic_envelope(profile_m: np.ndarray, ds_m: float, radius_m: float,
                      reach_m: float = ENVELOPE_REACH_M) -> np.ndarray:
    """``c(s) = max_sigma [p(sigma) - (sigma - s)^2 / 2R]`` on a closed circle of ``N ds``."""
    n_reach = min(int(round(reach_m / ds_m)), len(profile_m) // 2)
    padded = np.pad(profile_m, n_reach, mode='wrap')
    out = profile_m.copy()
    n = len(profile_m)
    for shift in range(-n_reach, n_reach + 1):
        if shift:
            drop = (shift * ds_m) ** 2 / (2.0 * radius_m)
            np.maximum(out, padded[n_reach + shift:n_reach + shift + n] - drop, out=out)
    return out


def wheel_radii_m(spec: WheelsSpec, nominal_radius_m: float) -> np.ndarray:
    """Return the 8 radii (m): nominal + explicit offsets, or + uniform offsets of the spread."""
    if spec.radius_offsets_m is not None:
        offsets = np.asarray(spec.radius_offsets_m, dtype=float)
    else:
        rng = np.random.default_rng([spec.seed, 0])
        offsets = rng.uniform(-spec.radius_spread_m, spec.radius_spread_m, N_WHEELS)
    return nominal_radius_m + offsets


def _smooth_profile(spec: WheelsSpec, wheel: int, s_m: np.ndarray,
                    circumference_m: float) -> np.ndarray:
    """``q_w``: tread roughness + random and explicit polygons (each from its own stream)."""
    n = len(s_m)
    q = np.zeros(n)
    if spec.roughness is not None:
        rough = spec.roughness
        rng = np.random.default_rng([spec.seed, 1, wheel])
        q += synthesize_profile(n, circumference_m / n, rough.level_offset_db, rng,
                                longest_m=rough.longest_m or circumference_m,
                                shortest_m=rough.shortest_m)
    angle = 2 * np.pi * s_m / circumference_m
    if spec.random_polygons is not None:
        rp = spec.random_polygons
        rng = np.random.default_rng([spec.seed, 2, wheel])
        orders = np.arange(rp.min_order, rp.max_order + 1)
        drawn = np.exp(rng.uniform(np.log(rp.min_amplitude_m), np.log(rp.max_amplitude_m),
                                   len(orders)))
        amplitude = drawn * (orders / rp.min_order) ** -rp.order_exponent
        phase = rng.uniform(0.0, 2 * np.pi, len(orders))
        explicit = {p.order for p in spec.polygons if p.wheel == wheel}
        for order, a, phi in zip(orders, amplitude, phase):
            if order not in explicit:        # a given order replaces the random one
                q += a * np.cos(order * angle + phi)
    for polygon in spec.polygons:
        if polygon.wheel == wheel:
            q += polygon.amplitude_m * np.cos(polygon.order * angle + polygon.phase_rad)
    return q


def make_wheel(spec: WheelsSpec, wheel: int, radius_m: float, dx_m: float,
               envelope: bool = True) -> WheelProfile:
    """Synthesise wheel ``wheel`` (0..7) of radius ``radius_m`` on a grid of about ``dx_m``."""
    circumference = 2 * np.pi * radius_m
    n = int(round(circumference / dx_m))
    ds = circumference / n
    s = ds * np.arange(n)
    smooth = _smooth_profile(spec, wheel, s, circumference)
    profile = smooth.copy()
    flats = []
    for flat in spec.flats:
        if flat.wheel == wheel:
            np.minimum(profile, flat_chord_m(s, circumference, radius_m, flat), out=profile)
            flats.append(FlatTruth(flat.position_m % circumference, flat.length_m,
                                   flat_depth_m(flat.length_m, radius_m)))
    contact = periodic_envelope(profile, ds, radius_m) if envelope else profile.copy()
    return WheelProfile(wheel=wheel, radius_m=radius_m, s_m=s, profile_m=profile,
                        contact_m=contact, smooth_m=smooth, flats=flats)


def make_wheels(spec: WheelsSpec, nominal_radius_m: float, dx_m: float, envelope: bool = True,
                start_chainage_m: Optional[Sequence[float]] = None) -> List[WheelProfile]:
    """All 8 wheels; ``start_chainage_m`` (8,) their chainages at the start (default 0)."""
    radii = wheel_radii_m(spec, nominal_radius_m)
    starts = np.zeros(N_WHEELS) if start_chainage_m is None else start_chainage_m
    return [replace(make_wheel(spec, w, float(radii[w]), dx_m, envelope),
                    start_chainage_m=float(starts[w])) for w in range(N_WHEELS)]


class WheelContact:
    """What each wheel adds to the contact input at its rolled distance (module docstring)."""

    def __init__(self, wheels: Sequence[WheelProfile], run_in_m: float):
        self.wheels = list(wheels)
        self.run_in_m = run_in_m
        self._tables = []
        for wheel in self.wheels:
            ds = wheel.circumference_m / len(wheel.s_m)

            def closed(y):      # one point more, at s = C, for interpolation across the seam
                return np.append(y, y[0])

            def slope(y):       # the periodic central difference
                return (np.roll(y, -1) - np.roll(y, 1)) / (2 * ds)

            self._tables.append((np.append(wheel.s_m, wheel.circumference_m),
                                 closed(wheel.contact_m), closed(slope(wheel.contact_m)),
                                 closed(wheel.smooth_m), closed(slope(wheel.smooth_m))))

    def _fade(self, rolled_m: np.ndarray):
        """Run-in gain ``g(d)`` of the roughness and polygons, and ``dg/dd``."""
        if self.run_in_m <= 0:
            return np.ones_like(rolled_m), np.zeros_like(rolled_m)
        gain = run_in_window(rolled_m, 0.0, self.run_in_m)
        inside = (rolled_m > 0) & (rolled_m < self.run_in_m)
        rate = np.where(inside, 0.5 * np.pi / self.run_in_m
                        * np.sin(np.pi * rolled_m / self.run_in_m), 0.0)
        return gain, rate

    def add_to(self, rolled_m: np.ndarray, v_mps: np.ndarray, r_m: np.ndarray,
               rd_mps: np.ndarray) -> None:
        """Add each wheel's ``c_w(s_w)`` to ``r_m`` and its rate to ``rd_mps`` (n, 8) in place.

        ``rolled_m`` (n,): the distance rolled, ``x_w(t) - x_w(0)``, the same for all wheels.
        Before the run-in ends: ``c_w - (1 - g) q_w``, rate ``v (c_w' - (1 - g) q_w' + g' q_w)``.
        """
        gain, gain_rate = self._fade(rolled_m)
        for w, (grid, contact, contact_slope, smooth, smooth_slope) in enumerate(self._tables):
            s = np.mod(rolled_m, self.wheels[w].circumference_m)
            q = np.interp(s, grid, smooth)
            r_m[:, w] += np.interp(s, grid, contact) - (1.0 - gain) * q
            rd_mps[:, w] += v_mps * (np.interp(s, grid, contact_slope)
                                     - (1.0 - gain) * np.interp(s, grid, smooth_slope)
                                     + gain_rate * q)


@dataclass
class WheelTruth:
    """One wheel as read back from ``truth/``: radius, profile and flats (dicts of the CSV)."""

    wheel: int
    rail: str
    radius_m: float
    circumference_m: float
    dominant_order: int
    dominant_amplitude_m: float
    s_m: np.ndarray
    profile_m: np.ndarray
    contact_m: np.ndarray
    flats: List[dict]

    def dominant_harmonic(self, max_order: int = DOMINANT_ORDERS,
                          min_order: int = 1) -> Tuple[int, float]:
        """Return the profile's largest harmonic among ``min_order..max_order``: (n, A_n).

        E.g. from order 6 up: the orders an axle box resolves (order 1, the eccentricity, is
        often the largest, and at 20 m/s a 7 Hz line).
        """
        return dominant_order(self.profile_m, max_order, min_order)


def read_wheel_truth(truth_dir) -> List[WheelTruth]:
    """Read ``truth/wheels.csv``, ``wheel_profiles.csv``, ``wheel_flats.csv``: the 8 wheels.

    A bag simulated without ``wheels:`` has none of them: an empty list.
    """
    truth_dir = Path(truth_dir)
    if not (truth_dir / 'wheels.csv').is_file():
        return []
    numeric = ('wheel', 'radius_m', 'circumference_m', 'dominant_order', 'dominant_amplitude_m',
               'flats')
    rows = read_rows(truth_dir / 'wheels.csv', required=('rail',), numeric=numeric)
    profiles = read_columns(truth_dir / 'wheel_profiles.csv',
                            required=('wheel', 's_m', 'profile_m', 'contact_m'))
    flats = read_rows(truth_dir / 'wheel_flats.csv', required=('rail',),
                      numeric=('wheel', 's_m', 'length_m', 'depth_m', 'first_strike_chainage_m'))
    out = []
    for number, row in enumerate(rows, start=2):
        wheel = int(row['wheel'])
        mine = profiles['wheel'] == wheel
        if not mine.any():
            raise UserError(f'{truth_dir / "wheel_profiles.csv"}: no rows of wheel {wheel} '
                            f'(wheels.csv line {number})')
        out.append(WheelTruth(
            wheel=wheel, rail=str(row['rail']), radius_m=float(row['radius_m']),
            circumference_m=float(row['circumference_m']),
            dominant_order=int(row['dominant_order']),
            dominant_amplitude_m=float(row['dominant_amplitude_m']),
            s_m=profiles['s_m'][mine], profile_m=profiles['profile_m'][mine],
            contact_m=profiles['contact_m'][mine],
            flats=[f for f in flats if int(f['wheel']) == wheel]))
    return out
