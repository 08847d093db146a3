"""Run a scenario: rails (+ wheels) -> truth model -> sensors and odometry, in chunks.

The contact input of wheel ``w`` is its rail's contact profile at the wheel's chainage plus,
with a ``wheels:`` section, the wheel's own contact profile at its rolled distance
(:mod:`.wheels`); without one, exactly the rail's, as before wheels existed.

Sensor chain per axle box (REP 145): specific force ``a_z + g`` at the internal rate, a causal
Butterworth anti-alias filter (order ``aa_order``, cut-off ``aa_cutoff_hz``), decimation to
``rate_hz``, then a constant bias, a gain error and white noise. Sample ``k`` is stamped at
``k / rate_hz``: the filter's delay (~1 ms at 400 Hz) is in the data, as with a real sensor.
"""
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from scipy import signal

from ..model.vehicle import GRAVITY_MPS2, Vehicle, load_vehicle, rail_of_wheel
from .scenario import Scenario
from .rails import RAILS, RailProfiles, make_rails
from .track_line import TrackLine
from .truth import TruthIntegrator, build_truth_system
from .wheels import WheelContact, WheelProfile, make_wheels

CHUNK_S = 1.0


@dataclass
class SimulationResult:
    """What a run produces: sensor data, odometry and the truth.

    ``imu_time_s`` (n,), ``accel_mps2`` (n, n_sensors) specific force as the sensors report
    it; ``odom_time_s`` (m,), ``odom_distance_m`` and ``odom_speed_mps`` (m,) as odometry
    reports them (scale error included); ``true_distance_m`` (m,) without it;
    ``track_line`` the flexible track's support stiffness along the line (None: rigid track).
    """

    scenario: Scenario
    vehicle: Vehicle
    rails: RailProfiles
    imu_time_s: np.ndarray
    accel_mps2: np.ndarray
    noise_variance_mps2_sq: float
    bias_mps2: np.ndarray
    odom_time_s: np.ndarray
    odom_distance_m: np.ndarray
    odom_speed_mps: np.ndarray
    true_distance_m: np.ndarray
    contact_force_min_n: np.ndarray
    contact_loss_fraction: float
    contact_loss_per_wheel: np.ndarray
    sensor_names: List[str]
    # (wheel, first_chainage_m, last_chainage_m) of every stretch a wheel was off the rail.
    contact_loss_intervals: List[Tuple[int, float, float]] = field(default_factory=list)
    track_line: Optional[TrackLine] = None          # the support stiffness along the line
    wheels: Optional[List[WheelProfile]] = None     # the 8 wheels (None: round, nominal)

    @property
    def duration_s(self) -> float:
        """Length of the recorded data (s)."""
        return float(self.imu_time_s[-1] - self.imu_time_s[0])

    def summary(self) -> Dict:
        """Key numbers of the run, for logs and ``truth/scenario.yaml``."""
        return {
            'samples_per_sensor': int(len(self.imu_time_s)),
            'sensors': len(self.sensor_names),
            'duration_s': round(self.duration_s, 3),
            'distance_m': round(float(self.true_distance_m[-1]), 3),
            'contact_loss_fraction': float(self.contact_loss_fraction),
            'defects': len(self.rails.defects),
        }


def _anti_alias(sensors, internal_rate_hz: float):
    return signal.butter(sensors.aa_order, sensors.cutoff_hz, fs=internal_rate_hz,
                         output='sos')


def anti_alias_delay_s(scenario: Scenario) -> float:
    """Group delay (s) of the sensors' anti-alias filter at 20 Hz (flat below ~0.1 cut-off).

    What a sensor's data sheet gives as its delay, and what the estimator must be told: at
    1 kHz with the default 400 Hz cut-off it is 1.04 ms.
    """
    internal_hz = _decimation(scenario) * scenario.sensors.rate_hz
    b, a = signal.sos2tf(_anti_alias(scenario.sensors, internal_hz))
    _, delay = signal.group_delay((b, a), w=[20.0], fs=internal_hz)
    return float(delay[0]) / internal_hz


def _decimation(scenario: Scenario) -> int:
    """Return the internal steps per output sample (the internal rate: this x the sensors')."""
    return int(np.ceil(scenario.internal_rate_hz / scenario.sensors.rate_hz))


@dataclass
class _Motion:
    """The run on the integrator's half-step grid: time, speed and distance travelled."""

    decimation: int          # internal steps per output sample
    internal_hz: float
    n_out: int               # output samples
    t_half_s: np.ndarray
    v_half_mps: np.ndarray
    d_half_m: np.ndarray


def _motion(scenario: Scenario) -> _Motion:
    """Speed profile on the half-step grid; distance by trapezoidal integration."""
    fs = scenario.sensors.rate_hz
    decimation = _decimation(scenario)
    internal_hz = decimation * fs
    h = 1.0 / internal_hz
    duration = scenario.speed.duration_for(scenario.length_m)
    n_out = int(np.floor(duration * fs)) + 1
    t_half = np.arange(2 * decimation * n_out + 1) * (h / 2)
    v_half = scenario.speed.speed_at(t_half, duration)
    d_half = np.concatenate([[0.0], np.cumsum(0.5 * (v_half[1:] + v_half[:-1]) * (h / 2))])
    return _Motion(decimation, internal_hz, n_out, t_half, v_half, d_half)


def rail_span_m(scenario: Scenario, vehicle: Vehicle) -> Tuple[float, float]:
    """Return the chainage stretch ``(x0, x1)`` the rails of a run must cover.

    Every wheel's path from its start to its end, with 5 m to spare at either end: what
    :func:`_rails` synthesises, and what rails given to :func:`simulate` must span.
    """
    offsets = np.repeat(np.asarray(vehicle.wheelset_offsets_m), 2)
    return _span(scenario, offsets, _motion(scenario))


def _span(scenario: Scenario, offsets_m: np.ndarray, motion: _Motion) -> Tuple[float, float]:
    return (scenario.start_chainage_m + offsets_m.min() - 5.0,
            scenario.start_chainage_m + motion.d_half_m[-1] + offsets_m.max() + 5.0)


def _rails(scenario: Scenario, vehicle: Vehicle, offsets_m: np.ndarray,
           motion: _Motion) -> RailProfiles:
    """Both rails over the stretch every wheel covers, with 5 m to spare at either end."""
    x0, x1 = _span(scenario, offsets_m, motion)
    return make_rails(x0, x1, scenario.profile_dx_m, scenario.level_offset_db,
                      scenario.defects, scenario.roughness_seed,
                      run_in_start_m=scenario.start_chainage_m + offsets_m.max(),
                      run_in_length_m=scenario.run_in_m,
                      wheel_radius_m=vehicle.contact.wheel_radius_m,
                      envelope=scenario.wheel_envelope,
                      longest_m=scenario.longest_wavelength_m,
                      shortest_m=scenario.shortest_wavelength_m,
                      random=scenario.random_roughness, zones=scenario.roughness_zones)


class _WheelInputs:
    """What the wheels meet at their chainages: the contact profile, its rate, the track.

    A varying track's stiffness changes from nominal are sampled once on the rails' grid and
    interpolated per wheel, as the roughness is.
    """

    def __init__(self, rails: RailProfiles, line: Optional[TrackLine],
                 wheels: Optional[WheelContact] = None, origin_m: Optional[np.ndarray] = None):
        self.rails = rails
        self.wheels, self.origin_m = wheels, origin_m     # origin_m (8,): x_w(0)
        self.rail_row = [RAILS.index(rail_of_wheel(w)) for w in range(8)]  # of rails.contact_m
        self.slope = np.gradient(rails.contact_m, rails.dx_m, axis=1)
        self.delta_n_per_m = None
        if line is not None and line.variation is not None:
            track = line.track
            self.delta_n_per_m = (
                line.pad_stiffness_n_per_m(rails.x_m) - track.pad_stiffness_n_per_m,
                line.ballast_stiffness_n_per_m(rails.x_m) - track.ballast_stiffness_n_per_m)

    def roughness(self, x_w: np.ndarray, v_mps: np.ndarray):
        """Contact profile (m) and its rate (m/s) under the wheels at ``x_w`` (n, 8)."""
        rails = self.rails
        r_half, rd_half = np.empty_like(x_w), np.empty_like(x_w)
        for w in range(8):
            r_half[:, w] = np.interp(x_w[:, w], rails.x_m, rails.contact_m[self.rail_row[w]])
            rd_half[:, w] = np.interp(x_w[:, w], rails.x_m, self.slope[self.rail_row[w]]) * v_mps
        if self.wheels is not None:
            self.wheels.add_to(x_w[:, 0] - self.origin_m[0], v_mps, r_half, rd_half)
        return r_half, rd_half

    def stiffness_delta(self, x_w: np.ndarray):
        """Pad and ballast stiffness changes (N/m), (n, 8) each, at ``x_w``; None: constant."""
        if self.delta_n_per_m is None:
            return None
        return tuple(np.column_stack([np.interp(x_w[:, w], self.rails.x_m, delta)
                                      for w in range(8)]) for delta in self.delta_n_per_m)


def _run_truth(scenario: Scenario, vehicle: Vehicle, inputs: _WheelInputs, motion: _Motion,
               offsets_m: np.ndarray, progress):
    """Integrate the truth model chunk by chunk; sense the axle boxes through the AA filter.

    Returns the specific force (n_out, 8) at the sensor rate, each wheel's smallest contact
    force (8,), its count of steps off the rail (8,) and where they were.
    """
    fs, decimation = scenario.sensors.rate_hz, motion.decimation
    start_delta = inputs.stiffness_delta(scenario.start_chainage_m + offsets_m[None, :])
    integrator = TruthIntegrator(build_truth_system(vehicle, scenario.track), motion.internal_hz,
                                 None if start_delta is None else [d[0] for d in start_delta])
    sos = _anti_alias(scenario.sensors, motion.internal_hz)
    # Start the filter in its steady state at rest (reading +g), as a sensor long switched on.
    zi = np.repeat(signal.sosfilt_zi(sos)[:, :, None], 8, axis=2) * GRAVITY_MPS2
    accel = np.empty((motion.n_out, 8))
    force_min, lost = np.full(8, np.inf), np.zeros(8)
    lost_at_m: List[List[np.ndarray]] = [[] for _ in range(8)]
    chunk = int(CHUNK_S * fs)
    for start in range(0, motion.n_out, chunk):
        stop = min(start + chunk, motion.n_out)
        i0, i1 = 2 * decimation * start, 2 * decimation * stop
        x_w = scenario.start_chainage_m + motion.d_half_m[i0:i1 + 1, None] + offsets_m[None, :]
        acc, lam, _ = integrator.run(*inputs.roughness(x_w, motion.v_half_mps[i0:i1 + 1]),
                                     *(inputs.stiffness_delta(x_w) or ()))
        off = lam <= 0.0
        lost += off.sum(axis=0)
        for w in np.flatnonzero(off.any(axis=0)):
            lost_at_m[w].append(x_w[0:-1:2, w][off[:, w]])   # chainage at each step's start
        force_min = np.minimum(force_min, lam.min(axis=0))
        specific_force, zi = signal.sosfilt(sos, acc + GRAVITY_MPS2, axis=0, zi=zi)
        accel[start:stop] = specific_force[::decimation]
        if progress:
            progress(stop / motion.n_out)
    return accel, force_min, lost, lost_at_m


def simulate(scenario: Scenario, vehicle: Optional[Vehicle] = None,
             progress: Optional[Callable[[float], None]] = None,
             rails: Optional[RailProfiles] = None) -> SimulationResult:
    """Simulate ``scenario`` (with its vehicle file unless ``vehicle`` is given).

    ``rails``: the rails to run on instead of the scenario's own (its level, seed, defects,
    run-in and zones are then not used): e.g. a fleet's line, one pass of many
    (:mod:`.fleet`). They must cover :func:`rail_span_m` on a uniform grid of the scenario's
    ``profile_dx_m`` or any other; the truth is written from them as they are.
    """
    vehicle = vehicle or load_vehicle(scenario.vehicle_path())
    fs = scenario.sensors.rate_hz
    motion = _motion(scenario)
    offsets = np.repeat(np.asarray(vehicle.wheelset_offsets_m), 2)        # wheel order
    if rails is None:
        rails = _rails(scenario, vehicle, offsets, motion)
    else:
        x0, x1 = _span(scenario, offsets, motion)
        if rails.x_m[0] > x0 + 1e-9 or rails.x_m[-1] < x1 - 1e-9:
            raise ValueError(f'simulate: the rails given span {rails.x_m[0]:g}..'
                             f'{rails.x_m[-1]:g} m, the run needs {x0:g}..{x1:g} m')
    line = None if scenario.track is None else TrackLine(
        scenario.track, scenario.track_variation, rails.x_m[0], rails.x_m[-1])
    origin = scenario.start_chainage_m + offsets
    wheels = None if scenario.wheels is None else make_wheels(
        scenario.wheels, vehicle.contact.wheel_radius_m, scenario.profile_dx_m,
        envelope=scenario.wheel_envelope, start_chainage_m=origin)
    inputs = _WheelInputs(rails, line, None if wheels is None else WheelContact(
        wheels, scenario.run_in_m), origin)
    accel, force_min, lost, lost_at_m = _run_truth(scenario, vehicle, inputs, motion, offsets,
                                                   progress)
    n_out = motion.n_out
    rng = np.random.default_rng(scenario.noise_seed)
    sensors = scenario.sensors
    boxes = [s.axle_box_index for s in vehicle.sensors]
    bias = rng.normal(0.0, sensors.bias_std_mps2, len(boxes))
    gain = 1.0 + rng.normal(0.0, sensors.gain_error_std, len(boxes))
    measured = accel[:, boxes] * gain + bias + rng.normal(0.0, sensors.noise_std_mps2,
                                                          (n_out, len(boxes)))

    odo = scenario.odometry
    t_odom = np.arange(0.0, (n_out - 1) / fs + 1e-9, 1.0 / odo.rate_hz)
    d_odom = np.interp(t_odom, motion.t_half_s, motion.d_half_m)
    v_odom = np.interp(t_odom, motion.t_half_s, motion.v_half_mps)
    steps = n_out * motion.decimation
    return SimulationResult(
        scenario=scenario, vehicle=vehicle, rails=rails, imu_time_s=np.arange(n_out) / fs,
        accel_mps2=measured, noise_variance_mps2_sq=sensors.noise_std_mps2 ** 2, bias_mps2=bias,
        odom_time_s=t_odom, odom_distance_m=d_odom * (1 + odo.scale_error),
        odom_speed_mps=v_odom * (1 + odo.scale_error), true_distance_m=d_odom,
        contact_force_min_n=force_min, contact_loss_fraction=float(lost.sum() / (8 * steps)),
        contact_loss_per_wheel=lost / steps, sensor_names=[s.name for s in vehicle.sensors],
        contact_loss_intervals=_intervals(lost_at_m, gap_m=0.01), track_line=line,
        wheels=wheels)


def _intervals(positions_m: List[List[np.ndarray]],
               gap_m: float) -> List[Tuple[int, float, float]]:
    """Merge each wheel's off-rail step positions into stretches (new one after ``gap_m``)."""
    out = []
    for wheel, parts in enumerate(positions_m):
        if not parts:
            continue
        x = np.concatenate(parts)
        breaks = np.flatnonzero(np.diff(x) > gap_m)
        starts = np.concatenate([[0], breaks + 1])
        stops = np.concatenate([breaks, [len(x) - 1]])
        out += [(wheel, float(x[a]), float(x[b])) for a, b in zip(starts, stops)]
    return sorted(out, key=lambda item: item[1])
