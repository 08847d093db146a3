"""Simulation scenarios: YAML files in ``config/scenarios/``, validated into dataclasses.

A scenario says which vehicle runs how far, how fast, on what rails and track (``track:``,
the filter's track description; ``track_variation:``, the simulator's own stiffness variation
along the line, :mod:`.track_line`; ``roughness_zones:``, stretches of rougher or smoother
random roughness, :class:`.rails.RoughnessZone`), the wheels' out-of-roundness (``wheels:``,
:class:`.wheels.WheelsSpec`), and what its sensors and odometry are like.
Unknown keys and bad values are one-line ``UserError``s.
"""
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

from ..checks import check_bool, check_choice, check_keys, check_number, fail
from ..errors import UserError
from ..io.yamlio import load_yaml
from ..model.linear import Track
from ..model.track_file import load_track, track_from_dict
from ..paths import config_path
from .rails import DEFECT_KINDS, Defect, RAILS, RoughnessZone
from .track_line import TrackVariation, Void, Zone
from .wheels import N_WHEELS, Polygon, RandomPolygons, TreadRoughness, WheelFlat, WheelsSpec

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
    roughness_zones: Tuple[RoughnessZone, ...] = ()   # e.g. a freshly ground stretch
    track: Optional[Track] = None
    track_variation: Optional[TrackVariation] = None   # only with a track
    sensors: Sensors = field(default_factory=Sensors)
    odometry: Odometry = field(default_factory=Odometry)
    wheels: Optional[WheelsSpec] = None         # None: round wheels of the nominal radius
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
        if self.roughness_zones:
            data['roughness_zones'] = [asdict(z) for z in self.roughness_zones]
        else:
            # Left out when empty: the truth of a run without zones reads as before them.
            data.pop('roughness_zones')
        if self.wheels is None:
            data.pop('wheels')                 # as roughness_zones: a run without reads as before
        else:
            data['wheels'] = _plain(data['wheels'])
        data.pop('source')
        return data


_POSITIVE = dict(low=0.0, low_open=True)
_NONNEGATIVE = dict(low=0.0)
_SIGNED: dict = {}
_SEED = dict(low=0, integer=True)
_TEXT = ('name', 'description', 'vehicle')
_FLAGS = ('random_roughness', 'wheel_envelope')
# The range of every number of a scenario, by section ('' is the top level).
_NUMBERS = {
    '': {'length_m': _POSITIVE, 'start_chainage_m': _SIGNED, 'level_offset_db': _SIGNED,
         'roughness_seed': _SEED, 'run_in_m': _NONNEGATIVE, 'longest_wavelength_m': _POSITIVE,
         'shortest_wavelength_m': _POSITIVE,
         'internal_rate_hz': dict(low=10000.0),        # the stiff contact needs a fine step
         'profile_dx_m': _POSITIVE, 'truth_dx_m': _POSITIVE, 'noise_seed': _SEED,
         'start_time_unix_s': _NONNEGATIVE},
    'speed': {'speed_mps': _POSITIVE, 'end_speed_mps': _NONNEGATIVE,
              'amplitude_mps': _NONNEGATIVE, 'period_s': _POSITIVE, 'stop_at_m': _NONNEGATIVE,
              'stop_duration_s': _NONNEGATIVE, 'accel_mps2': _POSITIVE},
    'sensors': {'rate_hz': dict(low=500.0, high=10000.0), 'aa_cutoff_hz': _POSITIVE,
                'aa_order': dict(low=1, integer=True), 'noise_std_mps2': _NONNEGATIVE,
                'bias_std_mps2': _NONNEGATIVE, 'gain_error_std': _NONNEGATIVE},
    'odometry': {'rate_hz': _POSITIVE, 'scale_error': dict(low=-1.0, low_open=True)},
    'defects': {'chainage_m': _SIGNED, 'depth_m': _POSITIVE, 'length_m': _POSITIVE},
    'track_variation': {'sleeper_spacing_m': dict(low=0.2, high=2.0), 'sleeper_phase_m': _SIGNED,
                        'pad_modulation': dict(low=0.0, high=0.9),
                        'ballast_variation': dict(low=0.0, high=0.5),
                        'ballast_correlation_m': dict(low=0.1), 'variation_seed': _SEED},
    'zones': {'from_m': _SIGNED, 'to_m': _SIGNED, 'pad_factor': _POSITIVE,
              'ballast_factor': _POSITIVE, 'transition_m': _NONNEGATIVE},
    'roughness_zones': {'from_m': _SIGNED, 'to_m': _SIGNED,
                        'level_offset_db': dict(low=-60.0, high=20.0),
                        'transition_m': _NONNEGATIVE},
    'voids': {'chainage_m': _SIGNED, 'sleepers': dict(low=1, integer=True),
              'factor': dict(low=0.0, high=1.0, low_open=True)},
}
_WHEEL = dict(low=0, high=N_WHEELS - 1, integer=True)
_NUMBERS.update({
    'wheels': {'seed': _SEED, 'radius_spread_m': dict(low=0.0, high=0.02),
               'radius_offsets_m': dict(low=-0.05, high=0.05)},
    'wheels.roughness': {'level_offset_db': dict(low=-60.0, high=20.0),
                         'longest_m': _POSITIVE, 'shortest_m': dict(low=0.002)},
    'wheels.random_polygons': {'min_order': dict(low=1, high=200, integer=True),
                               'max_order': dict(low=1, high=200, integer=True),
                               'min_amplitude_m': dict(low=0.0, low_open=True, high=1e-3),
                               'max_amplitude_m': dict(low=0.0, low_open=True, high=1e-3),
                               'order_exponent': dict(low=0.0, high=4.0)},
    'polygons': {'wheel': _WHEEL, 'order': dict(low=1, high=200, integer=True),
                 'amplitude_m': dict(low=0.0, high=1e-3), 'phase_rad': _SIGNED},
    # A flat up to 100 mm: the envelope's 50 mm reach either side spans it.
    'flats': {'wheel': _WHEEL, 'length_m': dict(low=0.0, low_open=True, high=0.1),
              'position_m': _NONNEGATIVE},
})
_SECTIONS = {'speed': SpeedProfile, 'sensors': Sensors, 'odometry': Odometry}
_DEFECT_KEYS = ('chainage_m', 'rail', 'kind', 'depth_m', 'length_m', 'peak')


def _number(value, key: str, source: str, section: str = ''):
    name = key.rsplit('.', 1)[-1]
    return check_number(value, key=key, source=source, **_NUMBERS[section][name])


def _section(source: str, key: str, data, cls):
    """Validate the mapping of one section (``speed``, ``sensors``, ``odometry``)."""
    if data is None:
        return cls()
    fields = cls.__dataclass_fields__
    check_keys(data, allowed=tuple(fields), source=source, section=key)
    values = {}
    for name, value in data.items():
        if name == 'kind':
            values[name] = check_choice(value, key=f'{key}.kind', source=source,
                                        choices=SPEED_PROFILES)
        elif value is None and fields[name].default is None:
            values[name] = None                        # optional: its default rule applies
        else:
            values[name] = _number(value, f'{key}.{name}', source, key)
    return cls(**values)


def _defects(source: str, entries) -> Tuple[Defect, ...]:
    if entries is None:
        return ()
    if not isinstance(entries, list):
        fail(source, 'defects', 'expected a list')
    defects = []
    for i, entry in enumerate(entries):
        key = f'defects[{i}]'
        check_keys(entry, allowed=_DEFECT_KEYS, required=_DEFECT_KEYS[:-1], source=source,
                   section=key)
        numbers = {name: _number(entry[name], f'{key}.{name}', source, 'defects')
                   for name in _NUMBERS['defects']}
        defects.append(Defect(
            **numbers, rail=check_choice(entry['rail'], key=f'{key}.rail', source=source,
                                         choices=RAILS),
            kind=check_choice(entry['kind'], key=f'{key}.kind', source=source,
                              choices=DEFECT_KINDS),
            peak=check_bool(entry.get('peak', False), key=f'{key}.peak', source=source)))
    return tuple(sorted(defects, key=lambda d: d.chainage_m))


def _track(source: str, value) -> Optional[Track]:
    """Read ``track:``: false or absent (rigid), true (the default track), a mapping, a name."""
    if value is None or value is False:
        return None
    if value is True:
        return Track()
    if isinstance(value, str):
        return load_track(value)
    return track_from_dict(value, source)


def _entries(source: str, key: str, entries, cls, required: Tuple[str, ...]) -> tuple:
    """Validate a list of mappings (``zones``, ``voids``) into ``cls`` instances."""
    if entries is None:
        return ()
    if not isinstance(entries, list):
        fail(source, key, 'expected a list')
    section = key.rsplit('.', 1)[-1]
    out = []
    for i, entry in enumerate(entries):
        name = f'{key}[{i}]'
        check_keys(entry, allowed=tuple(_NUMBERS[section]), required=required, source=source,
                   section=name)
        out.append(cls(**{field_name: _number(value, f'{name}.{field_name}', source, section)
                          for field_name, value in entry.items()}))
    return tuple(out)


def _roughness_zones(source: str, entries) -> Tuple[RoughnessZone, ...]:
    """Read ``roughness_zones:`` (:class:`.rails.RoughnessZone`): each needs ``to_m > from_m``."""
    key = 'roughness_zones'
    if entries is not None and (not isinstance(entries, list)
                                or not all(isinstance(e, dict) for e in entries)):
        fail(source, key, 'must be a list of {from_m, to_m, level_offset_db, transition_m} '
             f'mappings, got {entries!r}')
    zones = _entries(source, key, entries, RoughnessZone, ('from_m', 'to_m', 'level_offset_db'))
    for i, zone in enumerate(zones):
        if zone.to_m <= zone.from_m:
            fail(source, f'{key}[{i}].to_m', f'must be > from_m ({zone.from_m:g}), '
                 f'got {zone.to_m:g}')
    return zones


def _track_variation(source: str, data, track: Optional[Track]) -> Optional[TrackVariation]:
    """Read ``track_variation:`` (:mod:`.track_line`); it needs a flexible ``track:``."""
    if data is None:
        return None
    key = 'track_variation'
    check_keys(data, allowed=tuple(_NUMBERS[key]) + ('zones', 'voids'), source=source,
               section=key)
    if track is None:
        fail(source, key, 'needs a flexible track (a track: section, not rigid)')
    zones = _entries(source, f'{key}.zones', data.get('zones'), Zone, ('from_m', 'to_m'))
    for i, zone in enumerate(zones):
        if zone.to_m <= zone.from_m:
            fail(source, f'{key}.zones[{i}].to_m', f'must be > from_m ({zone.from_m:g}), '
                 f'got {zone.to_m:g}')
    voids = _entries(source, f'{key}.voids', data.get('voids'), Void, ('chainage_m', 'sleepers'))
    numbers = {name: _number(value, f'{key}.{name}', source, key)
               for name, value in data.items() if name not in ('zones', 'voids')}
    return TrackVariation(**numbers, zones=zones, voids=voids)


def _plain(value):
    """Tuples (of ``asdict``) as lists, so ``truth/scenario.yaml`` reads as a scenario does."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    return value


def _wheel_part(source: str, key: str, data, cls):
    """``wheels.roughness`` or ``wheels.random_polygons``: absent/false (none), true, a mapping."""
    if data is None or data is False:
        return None
    if data is True:
        return cls()
    section = f'wheels.{key}'
    check_keys(data, allowed=tuple(_NUMBERS[section]), source=source, section=section)
    values = {name: (None if value is None and name == 'longest_m'
                     else _number(value, f'{section}.{name}', source, section))
              for name, value in data.items()}
    part = cls(**values)
    pairs = ((('shortest_m', 'longest_m'),) if cls is TreadRoughness
             else (('min_order', 'max_order'), ('min_amplitude_m', 'max_amplitude_m')))
    for low, high in pairs:
        # A wavelength band must be open; an order or amplitude range may be one value.
        bad = (getattr(part, low) >= getattr(part, high) if cls is TreadRoughness
               else getattr(part, low) > getattr(part, high))
        if getattr(part, high) is not None and bad:
            fail(source, f'{section}.{low}', f"must be {'<' if cls is TreadRoughness else '<='} "
                 f'{high} ({getattr(part, high):g})')
    return part


def _radius_offsets(source: str, value) -> Optional[Tuple[float, ...]]:
    """``wheels.radius_offsets_m``: absent, or one offset (m) per wheel, 8 in wheel order."""
    key = 'wheels.radius_offsets_m'
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != N_WHEELS:
        fail(source, key, f'must be a list of {N_WHEELS} offsets (m) in wheel order '
             f'(w1_left, w1_right, w2_left, ...), got {value!r}')
    return tuple(_number(v, f'{key}[{i}]', source, 'wheels') for i, v in enumerate(value))


def _wheels(source: str, data) -> Optional[WheelsSpec]:
    """Read ``wheels:`` (:class:`.wheels.WheelsSpec`); absent: round wheels, as before it."""
    if data is None:
        return None
    key = 'wheels'
    if not isinstance(data, dict):
        fail(source, key, 'must be a mapping of seed, roughness, random_polygons, polygons, '
             f'flats, radius_offsets_m, radius_spread_m; got {data!r}')
    check_keys(data, allowed=tuple(WheelsSpec.__dataclass_fields__), source=source,
               section=key)
    if data.get('radius_offsets_m') is not None and data.get('radius_spread_m'):
        fail(source, f'{key}.radius_spread_m', 'give radius_offsets_m or radius_spread_m, '
             'not both')
    polygons = _entries(source, f'{key}.polygons', data.get('polygons'), Polygon,
                        ('wheel', 'order', 'amplitude_m'))
    flats = _entries(source, f'{key}.flats', data.get('flats'), WheelFlat,
                     ('wheel', 'length_m'))
    numbers = {name: _number(data[name], f'{key}.{name}', source, key)
               for name in ('seed', 'radius_spread_m') if name in data}
    return WheelsSpec(
        **numbers, polygons=polygons, flats=flats,
        roughness=_wheel_part(source, 'roughness', data.get('roughness'), TreadRoughness),
        random_polygons=_wheel_part(source, 'random_polygons', data.get('random_polygons'),
                                    RandomPolygons),
        radius_offsets_m=_radius_offsets(source, data.get('radius_offsets_m')))


def _top_level(source: str, data: dict) -> dict:
    """Validate the top-level scalars of a scenario (text, flags, numbers)."""
    values = {}
    for key, value in data.items():
        if key in _TEXT:
            values[key] = str(value)
        elif key in _FLAGS:
            values[key] = check_bool(value, key=key, source=source)
        elif key in _NUMBERS['']:
            values[key] = _number(value, key, source)
    values.setdefault('description', '')
    return values


def scenario_from_dict(data: dict, source: str = '<memory>') -> Scenario:
    """Validate a parsed scenario file."""
    check_keys(data, allowed=_TEXT + _FLAGS + tuple(_NUMBERS['']) + tuple(_SECTIONS)
               + ('defects', 'roughness_zones', 'track', 'track_variation', 'wheels'),
               required=('name', 'vehicle', 'length_m', 'speed'), source=source)
    track = _track(source, data.get('track'))
    scenario = Scenario(
        **_top_level(source, data), defects=_defects(source, data.get('defects')), track=track,
        roughness_zones=_roughness_zones(source, data.get('roughness_zones')),
        track_variation=_track_variation(source, data.get('track_variation'), track),
        wheels=_wheels(source, data.get('wheels')), source=source,
        **{key: _section(source, key, data.get(key), cls) for key, cls in _SECTIONS.items()})
    speed = scenario.speed
    if speed.kind == 'sinusoidal' and speed.amplitude_mps >= speed.speed_mps:
        fail(source, 'speed.amplitude_mps', 'must be < speed.speed_mps (the train would stop), '
             f'got {speed.amplitude_mps:g}')
    if scenario.shortest_wavelength_m >= scenario.longest_wavelength_m:
        fail(source, 'shortest_wavelength_m', 'must be < longest_wavelength_m')
    if scenario.sensors.cutoff_hz >= 0.5 * scenario.sensors.rate_hz:
        fail(source, 'sensors.aa_cutoff_hz', 'must be below Nyquist '
             f'({0.5 * scenario.sensors.rate_hz:g} Hz), got {scenario.sensors.cutoff_hz:g}')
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
