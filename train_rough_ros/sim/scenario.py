"""Simulation scenarios: YAML files in ``config/scenarios/``, validated into dataclasses.

A scenario says which vehicle runs how far, how fast, on what rails, and what its sensors
and odometry are like. Unknown keys and bad values are one-line ``UserError``s.
"""
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

from ..errors import UserError
from ..paths import config_path
from ..io.yamlio import load_yaml
from .track import Defect, RAILS
from .truth import FlexibleTrack

SPEED_PROFILES = ('constant', 'ramp', 'sinusoidal', 'stop_and_go')


@dataclass(frozen=True)
class SpeedProfile:
    """Speed versus time. ``kind`` is one of :data:`SPEED_PROFILES`.

    constant: ``speed_mps``. ramp: linear in time from ``speed_mps`` to ``end_speed_mps``
    over the run. sinusoidal: ``speed_mps + amplitude_mps sin(2 pi t / period_s)``.
    stop_and_go: ``speed_mps``, braking at ``accel_mps2`` to stand still at distance
    ``stop_at_m`` for ``stop_duration_s``, then accelerating back at ``accel_mps2``.
    """

    kind: str = 'constant'
    speed_mps: float = 20.0
    end_speed_mps: float = 20.0
    amplitude_mps: float = 0.0
    period_s: float = 20.0
    stop_at_m: float = 0.0
    stop_duration_s: float = 10.0
    accel_mps2: float = 1.0

    def speed_at(self, t_s: np.ndarray, duration_s: float) -> np.ndarray:
        """Speed (m/s) at times ``t_s``, for a run lasting ``duration_s``."""
        t = np.asarray(t_s, dtype=float)
        v0 = self.speed_mps
        if self.kind == 'constant':
            return np.full_like(t, v0)
        if self.kind == 'ramp':
            return v0 + (self.end_speed_mps - v0) * np.clip(t / duration_s, 0.0, 1.0)
        if self.kind == 'sinusoidal':
            return v0 + self.amplitude_mps * np.sin(2 * np.pi * t / self.period_s)
        a = self.accel_mps2
        t1 = (self.stop_at_m - v0 ** 2 / (2 * a)) / v0
        t2 = t1 + v0 / a
        t3 = t2 + self.stop_duration_s
        t4 = t3 + v0 / a
        return np.select([t < t1, t < t2, t < t3, t < t4],
                         [v0, v0 - a * (t - t1), 0.0, a * (t - t3)], v0)

    def duration_for(self, length_m: float) -> float:
        """Time (s) to cover ``length_m``."""
        if self.kind == 'constant':
            return length_m / self.speed_mps
        if self.kind == 'ramp':
            return 2 * length_m / (self.speed_mps + self.end_speed_mps)
        if self.kind == 'sinusoidal':
            # The mean speed over whole periods is speed_mps; solve d(T) = L on a fine grid.
            t = np.linspace(0.0, 2 * length_m / self.speed_mps, 200001)
        else:
            t = np.linspace(0.0, length_m / self.speed_mps + self.stop_duration_s
                            + 4 * self.speed_mps / self.accel_mps2, 200001)
        d = np.concatenate([[0.0], np.cumsum(0.5 * (self.speed_at(t[1:], 1) + self.speed_at(
            t[:-1], 1)) * np.diff(t))])
        return float(np.interp(length_m, d, t))


@dataclass(frozen=True)
class Sensors:
    """Axle-box accelerometers: sampling, anti-alias filter, errors (REP 145 sign)."""

    rate_hz: float = 1000.0
    aa_cutoff_hz: Optional[float] = None        # default 0.4 * rate_hz
    aa_order: int = 4
    noise_std_mps2: float = 0.05
    bias_std_mps2: float = 0.2                  # each sensor gets one constant bias
    gain_error_std: float = 0.0                 # relative, one per sensor

    @property
    def cutoff_hz(self) -> float:
        """Anti-alias filter cut-off (Hz)."""
        return self.aa_cutoff_hz if self.aa_cutoff_hz else 0.4 * self.rate_hz


@dataclass(frozen=True)
class Odometry:
    """Tachometer odometry: distance and speed with a scale error."""

    rate_hz: float = 100.0
    scale_error: float = 0.0                    # e.g. 0.005 = reads 0.5 % long


@dataclass(frozen=True)
class Scenario:
    """Everything a simulation run needs besides the vehicle file itself."""

    name: str
    description: str
    vehicle: str
    length_m: float
    speed: SpeedProfile
    start_chainage_m: float = 0.0
    level_offset_db: float = -6.0
    random_roughness: bool = True               # false: a smooth rail (defects only)
    roughness_seed: int = 1
    run_in_m: float = 20.0
    longest_wavelength_m: float = 3.0
    shortest_wavelength_m: float = 0.01
    defects: Tuple[Defect, ...] = ()
    track: Optional[FlexibleTrack] = None
    sensors: Sensors = field(default_factory=Sensors)
    odometry: Odometry = field(default_factory=Odometry)
    internal_rate_hz: float = 20000.0
    wheel_envelope: bool = True
    profile_dx_m: float = 0.001
    truth_dx_m: float = 0.002
    noise_seed: int = 2
    start_time_unix_s: float = 1.7e9
    source: str = '<memory>'

    def vehicle_path(self) -> Path:
        """Return the vehicle file: a path, or a name in ``config/vehicles/``."""
        path = Path(self.vehicle)
        if path.is_file():
            return path
        if self.source not in ('<memory>', '') and (Path(self.source).parent / path).is_file():
            return Path(self.source).parent / path
        return config_path('vehicles', path.name if path.suffix else path.name + '.yaml')

    def to_dict(self) -> dict:
        """Plain-data form (written to ``truth/scenario.yaml``)."""
        data = asdict(self)
        data['defects'] = [asdict(d) for d in self.defects]
        data.pop('source')
        return data


_SIMPLE = {
    'name': str, 'description': str, 'vehicle': str, 'length_m': float,
    'start_chainage_m': float, 'level_offset_db': float, 'random_roughness': bool,
    'roughness_seed': int,
    'run_in_m': float, 'longest_wavelength_m': float, 'shortest_wavelength_m': float,
    'internal_rate_hz': float, 'wheel_envelope': bool, 'profile_dx_m': float,
    'truth_dx_m': float, 'noise_seed': int, 'start_time_unix_s': float,
}
_NONNEGATIVE = {'start_chainage_m', 'run_in_m', 'start_time_unix_s', 'roughness_seed',
                'noise_seed'}
_SIGNED = {'level_offset_db', 'start_chainage_m'}
_POSITIVE = {'rate_hz', 'speed_mps', 'period_s', 'accel_mps2', 'aa_order'}


def _value(source: str, key: str, value, kind):
    if kind is bool:
        if not isinstance(value, bool):
            raise UserError(f'{source}: {key}: must be true or false, got {value!r}')
        return value
    if kind is str:
        return str(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise UserError(f'{source}: {key}: must be a number, got {value!r}')
    return kind(value)


def _section(source: str, key: str, data, cls):
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise UserError(f'{source}: {key}: expected a mapping')
    known = cls.__dataclass_fields__
    values = {}
    for name, value in data.items():
        if name not in known:
            raise UserError(f'{source}: {key}.{name}: unknown key')
        kind = known[name].type
        if name == 'kind':
            if value not in SPEED_PROFILES:
                raise UserError(f'{source}: {key}.kind: must be one of {SPEED_PROFILES}')
            values[name] = value
            continue
        if value is None:
            values[name] = None
            continue
        number = _value(source, f'{key}.{name}', value, int if kind is int else float)
        if name != 'scale_error' and number < 0:
            raise UserError(f'{source}: {key}.{name}: must be >= 0, got {number:g}')
        if number == 0 and (name in _POSITIVE or name.endswith(('_kg', '_n_per_m'))):
            raise UserError(f'{source}: {key}.{name}: must be > 0')
        values[name] = number
    return cls(**values)


def _defects(source: str, entries) -> Tuple[Defect, ...]:
    if entries is None:
        return ()
    if not isinstance(entries, list):
        raise UserError(f'{source}: defects: expected a list')
    defects = []
    for i, entry in enumerate(entries):
        key = f'defects[{i}]'
        if not isinstance(entry, dict):
            raise UserError(f'{source}: {key}: expected a mapping')
        unknown = set(entry) - {'chainage_m', 'rail', 'kind', 'depth_m', 'length_m', 'peak'}
        if unknown:
            raise UserError(f'{source}: {key}.{sorted(unknown)[0]}: unknown key')
        for name in ('chainage_m', 'rail', 'kind', 'depth_m', 'length_m'):
            if name not in entry:
                raise UserError(f'{source}: {key}.{name}: missing')
        if entry['rail'] not in RAILS:
            raise UserError(f"{source}: {key}.rail: must be 'left' or 'right'")
        if entry['kind'] not in ('weld', 'squat'):
            raise UserError(f"{source}: {key}.kind: must be 'weld' or 'squat'")
        depth = _value(source, f'{key}.depth_m', entry['depth_m'], float)
        length = _value(source, f'{key}.length_m', entry['length_m'], float)
        if depth <= 0 or length <= 0:
            raise UserError(f'{source}: {key}: depth_m and length_m must be > 0')
        defects.append(Defect(chainage_m=_value(source, f'{key}.chainage_m',
                                                entry['chainage_m'], float),
                              rail=entry['rail'], kind=entry['kind'], depth_m=depth,
                              length_m=length, peak=bool(entry.get('peak', False))))
    return tuple(sorted(defects, key=lambda d: d.chainage_m))


def scenario_from_dict(data: dict, source: str = '<memory>') -> Scenario:
    """Validate a parsed scenario file."""
    allowed = set(_SIMPLE) | {'speed', 'defects', 'track', 'sensors', 'odometry'}
    for key in data:
        if key not in allowed:
            raise UserError(f'{source}: {key}: unknown key')
    for key in ('name', 'vehicle', 'length_m', 'speed'):
        if key not in data:
            raise UserError(f'{source}: {key}: missing')
    values = {}
    for key, kind in _SIMPLE.items():
        if key in data:
            values[key] = _value(source, key, data[key], kind)
            if kind in (int, float) and key not in _SIGNED and values[key] < 0:
                raise UserError(f'{source}: {key}: must be >= 0, got {values[key]:g}')
            if kind in (int, float) and key not in _NONNEGATIVE | _SIGNED and values[key] == 0:
                raise UserError(f'{source}: {key}: must be > 0')
    values.setdefault('description', '')
    track = data.get('track')
    if track is not None and track is not False:
        track = _section(source, 'track', track if isinstance(track, dict) else {},
                         FlexibleTrack)
    else:
        track = None
    scenario = Scenario(
        **values, speed=_section(source, 'speed', data['speed'], SpeedProfile),
        defects=_defects(source, data.get('defects')), track=track,
        sensors=_section(source, 'sensors', data.get('sensors'), Sensors),
        odometry=_section(source, 'odometry', data.get('odometry'), Odometry), source=source)
    if scenario.internal_rate_hz < 10000:
        raise UserError(f'{source}: internal_rate_hz: must be >= 10000 (stiff contact)')
    if not 500 <= scenario.sensors.rate_hz <= 10000:
        raise UserError(f'{source}: sensors.rate_hz: must be within 500..10000 Hz')
    if scenario.sensors.cutoff_hz >= 0.5 * scenario.sensors.rate_hz:
        raise UserError(f'{source}: sensors.aa_cutoff_hz: must be below Nyquist')
    return scenario


def list_scenarios() -> List[str]:
    """Names of the scenarios shipped in ``config/scenarios/``."""
    return sorted(p.stem for p in config_path('scenarios').glob('*.yaml'))


def load_scenario(name_or_file: str) -> Scenario:
    """Load a scenario by name (``default``) or by path; unknown names list the known ones."""
    path = Path(name_or_file)
    if not path.is_file():
        candidate = config_path('scenarios', f'{name_or_file}.yaml')
        if not candidate.is_file():
            raise UserError(f"unknown scenario {name_or_file!r}: not a file, and not one of "
                            f"{', '.join(list_scenarios())}")
        path = candidate
    return scenario_from_dict(load_yaml(path), source=str(path))
