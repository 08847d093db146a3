"""The import mapping file: which columns of the campaign files are what, in which unit.

A YAML file (``config/import/mapping_example.yaml`` is the commented example; the contract is
docs/interfaces.md, "Import mapping file") read by ``train-rough import``. Every value is
checked with :mod:`train_rough_ros.checks`, so a mistake is one line naming the file and the
key: ``m.yaml: sensors[2].unit: must be 'm/s2' or 'g', got 'G'``.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple

from ..checks import check_bool, check_choice, check_keys, check_number, fail
from ..io.yamlio import load_yaml
from ..model.vehicle import N_WHEELSETS, SIDES, Vehicle
from .campaign_files import FORMATS, ReadOptions

STANDARD_GRAVITY_MPS2 = 9.80665        # 1 g (CGPM 1901): the unit g and the gravity added
TIME_UNITS = {'s': 1e9, 'ms': 1e6, 'us': 1e3, 'ns': 1.0}      # -> nanoseconds
DISTANCE_UNITS = {'m': 1.0, 'km': 1000.0}                      # -> metres
SPEED_UNITS = {'m/s': 1.0, 'km/h': 1 / 3.6}                    # -> metres per second
ACCEL_UNITS = {'m/s2': 1.0, 'g': STANDARD_GRAVITY_MPS2}        # -> metres per second squared
DEFAULT_ODOMETRY_RATE_HZ = 100.0

_TOP = ('description', 'format', 'group', 'csv', 'time', 'sampling_rate_hz',
        'start_time_unix_s', 'distance', 'speed', 'distance_restarts', 'gravity_included',
        'odometry_rate_hz', 'sensor', 'sensors')
_CSV = ('delimiter', 'skip_rows', 'decimal')
_COLUMN = ('column', 'unit')
_SENSOR = ('delay_s', 'noise_std_mps2', 'cutoff_hz', 'anti_alias')
_SENSORS = ('column', 'unit', 'wheelset', 'side', 'name', 'scale', 'sign')


@dataclass(frozen=True)
class ColumnMap:
    """One column and the factor from its unit to SI (ns for time)."""

    column: str
    unit: str
    factor: float


@dataclass(frozen=True)
class SensorMap:
    """One accelerometer column: the bag's sensor name and ``value * factor`` in m/s^2.

    ``factor`` is ``sign * scale * unit``, the unit ``g`` being 9.80665 m/s^2.
    """

    name: str
    column: str
    unit: str
    scale: float
    sign: int
    factor: float


@dataclass(frozen=True)
class SensorInfo:
    """What the mapping says of the sensors (``sensor:``); None: not said."""

    delay_s: Optional[float] = None
    noise_std_mps2: Optional[float] = None
    cutoff_hz: Optional[float] = None
    anti_alias: str = ''


@dataclass(frozen=True)
class Mapping:
    """A validated import mapping (see the module docstring)."""

    source: str
    read: ReadOptions
    format: Optional[str]
    time: Optional[ColumnMap]
    sampling_rate_hz: Optional[float]
    start_time_unix_s: float
    distance: Optional[ColumnMap]
    speed: Optional[ColumnMap]
    distance_restarts: bool
    gravity_included: bool
    odometry_rate_hz: float
    sensor: SensorInfo
    sensors: Tuple[SensorMap, ...]
    description: str = ''
    warnings: Tuple[str, ...] = ()

    def columns(self) -> dict:
        """Every column the mapping reads -> the key that names it (for messages)."""
        named = {}
        for key in ('time', 'distance', 'speed'):
            part = getattr(self, key)
            if part is not None:
                named.setdefault(part.column, f'{key}.column')
        for i, s in enumerate(self.sensors):
            named.setdefault(s.column, f'sensors[{i}].column')
        return named


def _text(value, key: str, source: str) -> str:
    if not isinstance(value, str) or not value:
        fail(source, key, f'must be a non-empty text, got {value!r}')
    return value


def _column_name(value, key: str, source: str) -> str:
    # A header may be a number (YAML reads `column: 3` as an int): the name is its text.
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)
    return _text(value, key, source)


def _column(data, key: str, source: str, units: dict) -> Optional[ColumnMap]:
    if data is None:
        return None
    check_keys(data, allowed=_COLUMN, required=_COLUMN, source=source, section=key)
    unit = check_choice(data['unit'], key=f'{key}.unit', source=source, choices=tuple(units))
    return ColumnMap(_column_name(data['column'], f'{key}.column', source), unit, units[unit])


def _read_options(data, group, source: str) -> ReadOptions:
    data = {} if data is None else data
    check_keys(data, allowed=_CSV, source=source, section='csv')
    delimiter = data.get('delimiter', ',')
    delimiter = '\t' if delimiter == 'tab' else delimiter
    if not isinstance(delimiter, str) or len(delimiter) != 1 or delimiter in '\r\n"':
        fail(source, 'csv.delimiter', f'must be one character (or tab), got {delimiter!r}')
    decimal = check_choice(data.get('decimal', '.'), key='csv.decimal', source=source,
                           choices=('.', ','))
    if decimal == delimiter:
        fail(source, 'csv.decimal', f'is the delimiter {delimiter!r} too')
    skip = check_number(data.get('skip_rows', 0), key='csv.skip_rows', source=source, low=0,
                        integer=True)
    return ReadOptions(delimiter=delimiter, skip_rows=skip, decimal=decimal,
                       group=None if group is None else _text(group, 'group', source))


def _sensor_info(data, source: str) -> SensorInfo:
    if data is None:
        return SensorInfo()
    check_keys(data, allowed=_SENSOR, source=source, section='sensor')
    numbers = {k: None if data.get(k) is None else check_number(
        data[k], key=f'sensor.{k}', source=source, low=0.0) for k in _SENSOR[:3]}
    anti_alias = data.get('anti_alias') or ''
    if not isinstance(anti_alias, str):
        fail(source, 'sensor.anti_alias', f'must be a text, got {anti_alias!r}')
    return SensorInfo(anti_alias=anti_alias, **numbers)


def _vehicle_name(entry: dict, key: str, source: str, vehicle: Vehicle, warnings: List[str]):
    """Return the bag name of a mapped sensor: ``name``, or the vehicle's at wheelset/side."""
    by_box = {(s.wheelset, s.side): s.name for s in vehicle.sensors}
    listed = ', '.join(f'{s.name} (wheelset {s.wheelset} {s.side})' for s in vehicle.sensors)
    box = None
    if 'wheelset' in entry or 'side' in entry:
        if 'wheelset' not in entry or 'side' not in entry:
            fail(source, key, 'give wheelset and side together')
        box = (check_number(entry['wheelset'], key=f'{key}.wheelset', source=source, low=1,
                            high=N_WHEELSETS, integer=True),
               check_choice(entry['side'], key=f'{key}.side', source=source, choices=SIDES))
    name = entry.get('name')
    if name is None:
        if box is None:
            fail(source, key, 'give wheelset and side (or name)')
        if box not in by_box:
            fail(source, key, f'the vehicle file {vehicle.source} has no sensor on wheelset '
                 f'{box[0]} {box[1]} (it has: {listed})')
        return by_box[box]
    if not isinstance(name, str) or not name.replace('_', '').isalnum():
        fail(source, f'{key}.name', f'must be letters, digits and _, got {name!r}')
    if box is not None and by_box.get(box, name) != name:
        fail(source, f'{key}.name', f'{name!r}, but the vehicle file {vehicle.source} names '
             f'the sensor on wheelset {box[0]} {box[1]} {by_box[box]!r}')
    if name not in by_box.values():
        warnings.append(f'{source}: {key}.name: {name!r} is not a sensor of the vehicle file '
                        f'{vehicle.source}; process it with a vehicle file that lists it')
    return name


def _sensors(entries, source: str, vehicle: Vehicle, warnings: List[str]):
    if not isinstance(entries, list) or not entries:
        fail(source, 'sensors', 'expected a list of sensors ({column, unit, wheelset, side})')
    out, names = [], set()
    for i, entry in enumerate(entries):
        key = f'sensors[{i}]'
        check_keys(entry, allowed=_SENSORS, required=('column', 'unit'), source=source,
                   section=key)
        name = _vehicle_name(entry, key, source, vehicle, warnings)
        if name in names:
            fail(source, key, f'a second column for sensor {name!r}')
        names.add(name)
        unit = check_choice(entry['unit'], key=f'{key}.unit', source=source,
                            choices=tuple(ACCEL_UNITS))
        scale = check_number(entry.get('scale', 1.0), key=f'{key}.scale', source=source,
                             low=0.0, low_open=True)
        sign = check_number(entry.get('sign', 1), key=f'{key}.sign', source=source,
                            integer=True)
        if sign not in (1, -1):
            fail(source, f'{key}.sign', f'must be 1 or -1 (-1: the axis points down), got {sign}')
        column = _column_name(entry['column'], f'{key}.column', source)
        out.append(SensorMap(name, column, unit, scale, sign, sign * scale * ACCEL_UNITS[unit]))
    missing = [s.name for s in vehicle.sensors if s.name not in names]
    if missing:
        warnings.append(f'{source}: the vehicle file {vehicle.source} has sensors without a '
                        f"column: {', '.join(missing)}; process the bag with a vehicle file "
                        'that lists only the imported ones')
    return tuple(out)


def _timing(data: dict, source: str):
    """``time`` or ``sampling_rate_hz`` (exactly one)."""
    time = _column(data.get('time'), 'time', source, TIME_UNITS)
    rate = data.get('sampling_rate_hz')
    if time is None and rate is None:
        fail(source, 'sampling_rate_hz', 'missing: the files need a time column '
             '(time: {column, unit}) or a sampling rate (sampling_rate_hz)')
    if time is not None and rate is not None:
        fail(source, 'sampling_rate_hz', 'give a time column or a sampling rate, not both')
    if rate is not None:
        rate = check_number(rate, key='sampling_rate_hz', source=source, low=0.0,
                            low_open=True)
    return time, rate


def mapping_from_dict(data: dict, vehicle: Vehicle, source: str = '<memory>') -> Mapping:
    """Validate a parsed mapping file against ``vehicle`` (whose sensors name the columns)."""
    check_keys(data, allowed=_TOP, required=('gravity_included', 'sensors'), source=source)
    fmt = data.get('format')
    if fmt is not None:
        fmt = check_choice(fmt, key='format', source=source, choices=FORMATS)
    time, rate = _timing(data, source)
    distance = _column(data.get('distance'), 'distance', source, DISTANCE_UNITS)
    speed = _column(data.get('speed'), 'speed', source, SPEED_UNITS)
    if distance is None and speed is None:
        fail(source, 'distance', 'missing: give a distance column, a speed column or both')
    warnings: List[str] = []
    description = data.get('description') or ''
    return Mapping(
        source=source, read=_read_options(data.get('csv'), data.get('group'), source),
        format=fmt, time=time, sampling_rate_hz=rate,
        start_time_unix_s=check_number(data.get('start_time_unix_s', 0.0),
                                       key='start_time_unix_s', source=source, low=0.0),
        distance=distance, speed=speed,
        distance_restarts=check_bool(data.get('distance_restarts', False),
                                     key='distance_restarts', source=source),
        gravity_included=check_bool(data['gravity_included'], key='gravity_included',
                                    source=source),
        odometry_rate_hz=check_number(data.get('odometry_rate_hz', DEFAULT_ODOMETRY_RATE_HZ),
                                      key='odometry_rate_hz', source=source, low=50.0,
                                      high=200.0),
        sensor=_sensor_info(data.get('sensor'), source),
        sensors=_sensors(data['sensors'], source, vehicle, warnings),
        description=str(description), warnings=tuple(warnings))


def load_mapping(path, vehicle: Vehicle) -> Mapping:
    """Load and validate the mapping file ``path``."""
    return mapping_from_dict(load_yaml(path), vehicle, source=str(Path(path)))
