"""A simulated fleet: one line, many passes over a year (issue #14, item 6).

A fleet file (``config/fleets/*.yaml``) describes one **line** -- one random rail pair of a
fixed seed, the same for every pass -- and the **passes** of one or more vehicles over it, in
both directions, each with its own date, speed, start offset, odometry scale error and noise.
The line changes with time as stated in the file, and only so:

- ``growth``: a section whose roughness in a wavelength band grows, e.g. corrugation at
  5-10 cm rising 3 dB a year over 200 m: inside the section's window ``w(x)`` (1 over
  ``[from_m, to_m]``, raised-cosine ramps of ``transition_m`` outside) the line's random
  roughness in the band ``[shortest_m, longest_m]`` (its Fourier bins there) is replaced by a
  narrow-band random component of its own seed (:func:`~.rails.synthesize_profile`: ISO 3095
  + ``level_db`` in the band) scaled by ``10^(db_per_year * years / 20)``, ``years`` since
  the fleet's ``start_date``: a 1/3-octave band wholly inside the band is at ISO 3095 +
  ``level_db + db_per_year * years`` exactly, whatever the line's level there;
- ``grinding``: from its date on, the random roughness (the line's and the growing
  components') inside ``[from_m, to_m]`` scaled by ``10^(db / 20)`` (raised-cosine ramps of
  ``transition_m`` outside either end, as :class:`~.rails.RoughnessZone`);
- ``defects``: welds and squats (:class:`~.rails.Defect`) of the line; one with ``appears``
  is absent before that date and then ``depth_m + depth_per_year_m * years_since_appearing``
  deep.

The line is smoother over its first and last ``smooth_ends_m`` (a station at either end: its
random roughness ``smooth_db`` lower, -10 dB), then rises by a raised cosine over
``run_in_m``: every pass starts and ends on smooth rail, the simulator's truth model starting
at rest, and the rails are the line's everywhere. Not perfectly smooth: on a rail without
roughness the detector's background is nil and the end of a run's data an alarm.

**Direction.** A pass in the decreasing direction drives over the same rails the other way:
it is simulated, unchanged, over the line's rails reflected about its start ``S`` (pass
chainage ``c = 2 S - x``) with the left and right rails swapped (the train's left is the
line's right). Its odometry measures the distance travelled, so its chainage is ``S + d``
(what the estimator reports, told ``S`` as its start): the line chainage ``x = 2 S - c``,
which is what ``train-rough batch`` and :mod:`train_rough_ros.fleet.align` apply to a
decreasing run. Every pass's truth is in its own frame; ``truth/pass.yaml`` gives the map.

**Start offset.** A pass is told its nominal start (0 increasing, ``length_m`` decreasing,
the ``start_chainage_m`` of ``batch.csv``); it really starts at ``nominal + offset_m`` (line
chainage, ``start_chainage_m`` of ``truth/passes.csv``): what the fleet's alignment corrects.

Output of :func:`simulate_fleet` (``DIR``): ``passes/<pass_id>/`` a bag with its own
``truth/`` each (as ``train-rough simulate`` writes it, plus ``pass.yaml``); ``truth/``
``passes.csv``, ``growth.csv``, ``events.csv``, ``pass_defects.csv`` and ``fleet.yaml``;
``vehicles/`` (copies of the vehicle files); ``batch.csv``, the list ``train-rough batch
--from`` reads.
"""
import csv
from dataclasses import asdict, dataclass, replace
from datetime import date as Date, datetime, timedelta, timezone
from pathlib import Path
import shutil
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..checks import check_bool, check_choice, check_keys, check_number, fail
from ..errors import UserError
from ..io.yamlio import dump_yaml, load_yaml
from ..model.vehicle import load_vehicle, Vehicle
from ..paths import config_path
from .rails import DEFECT_KINDS, Defect, RAILS, RailProfiles, run_in_window, \
    synthesize_profile, wheel_envelope
from .scenario import Scenario, scenario_from_dict
from .track_line import zone_window

DIRECTIONS = ('increasing', 'decreasing')
SECONDS_PER_YEAR = 365.25 * 86400.0
PASS_FILE = 'pass.yaml'

_POSITIVE = dict(low=0.0, low_open=True)
_NONNEGATIVE = dict(low=0.0)
_SEED = dict(low=0, integer=True)
_LINE = {'length_m': dict(low=50.0), 'level_offset_db': dict(low=-60.0, high=6.0),
         'roughness_seed': _SEED, 'smooth_ends_m': _NONNEGATIVE, 'run_in_m': _NONNEGATIVE,
         'smooth_db': dict(low=-80.0, high=0.0),
         'longest_wavelength_m': _POSITIVE, 'shortest_wavelength_m': _POSITIVE,
         'profile_dx_m': dict(low=0.0002, high=0.005)}
_GROWTH = {'from_m': {}, 'to_m': {}, 'shortest_m': dict(low=0.005), 'longest_m': _POSITIVE,
           'level_db': dict(low=-60.0, high=20.0), 'db_per_year': dict(low=-20.0, high=20.0),
           'transition_m': _NONNEGATIVE, 'seed': _SEED}
_GRINDING = {'from_m': {}, 'to_m': {}, 'db': dict(low=-40.0, high=0.0),
             'transition_m': _NONNEGATIVE}
_DEFECT = {'chainage_m': {}, 'depth_m': _POSITIVE, 'length_m': _POSITIVE,
           'depth_per_year_m': dict(low=-0.01, high=0.01)}
_VEHICLE = {'speed_mps': dict(low=1.0, high=60.0)}
_SCHEDULE = {'passes': dict(low=1, high=10000, integer=True),
             'interval_days': dict(low=0.0, low_open=True), 'max_offset_m': dict(low=0.0),
             'max_scale_error': dict(low=0.0, high=0.05),
             'speed_spread_mps': _NONNEGATIVE, 'seed': _SEED}
_PASS = {'speed_mps': dict(low=1.0, high=60.0), 'offset_m': {},
         'scale_error': dict(low=-0.05, high=0.05), 'noise_seed': _SEED}
_TOP = {'odometry_rate_hz': dict(low=10.0, high=1000.0),
        'internal_rate_hz': dict(low=10000.0), 'truth_dx_m': _POSITIVE}


@dataclass(frozen=True)
class FleetVehicle:
    """A vehicle of the fleet: its name (in pass ids and tables), file and usual speed."""

    name: str
    file: str                      # resolved path of the vehicle YAML
    speed_mps: float


@dataclass(frozen=True)
class GrowingSection:
    """Roughness in ``[shortest_m, longest_m]`` over ``[from_m, to_m]`` growing in time.

    Its own random component is ISO 3095 + ``level_db`` in the band at the fleet's start
    date, its level rising ``db_per_year`` (module docstring).
    """

    from_m: float
    to_m: float
    shortest_m: float
    longest_m: float
    level_db: float
    db_per_year: float
    transition_m: float = 5.0
    seed: int = 0

    def level_at_db(self, years: float) -> float:
        """Return the component's band level (dB re ISO 3095) ``years`` after the start."""
        return self.level_db + self.db_per_year * years


@dataclass(frozen=True)
class Grinding:
    """From ``date`` on, the random roughness over ``[from_m, to_m]`` lies ``db`` lower."""

    date: datetime
    from_m: float
    to_m: float
    db: float = -10.0
    transition_m: float = 3.0


@dataclass(frozen=True)
class LineDefect(Defect):
    """A defect of the line; with ``appears``, absent before it and then deepening."""

    appears: Optional[datetime] = None
    depth_per_year_m: float = 0.0

    def depth_at_m(self, when: datetime) -> Optional[float]:
        """Depth (m) on ``when``; None: not there (yet, or grown to nothing)."""
        if self.appears is None:
            return self.depth_m
        if when < self.appears:
            return None
        depth = self.depth_m + self.depth_per_year_m * _years(when, self.appears)
        return depth if depth > 0 else None


@dataclass(frozen=True)
class FleetPass:
    """One pass: when, which vehicle, which way, how fast, and its errors.

    ``offset_m``: the true start minus the nominal one (line chainage); ``scale_error``: the
    odometry reads ``(1 + scale_error)`` times the distance.
    """

    pass_id: str
    date: datetime
    vehicle: str
    direction: str
    speed_mps: float
    offset_m: float
    scale_error: float
    noise_seed: int


@dataclass(frozen=True)
class Fleet:
    """A validated fleet file: the line, how it changes, the vehicles and their passes."""

    name: str
    description: str
    line: str
    length_m: float
    start_date: datetime
    vehicles: Tuple[FleetVehicle, ...]
    passes: Tuple[FleetPass, ...]
    level_offset_db: float = -6.0
    roughness_seed: int = 1
    smooth_ends_m: float = 35.0
    run_in_m: float = 20.0
    smooth_db: float = -10.0
    longest_wavelength_m: float = 3.0
    shortest_wavelength_m: float = 0.01
    profile_dx_m: float = 0.001
    growth: Tuple[GrowingSection, ...] = ()
    grinding: Tuple[Grinding, ...] = ()
    defects: Tuple[LineDefect, ...] = ()
    sensors: Optional[dict] = None             # a scenario's sensors: section, as given
    odometry_rate_hz: float = 100.0
    internal_rate_hz: float = 20000.0
    truth_dx_m: float = 0.005
    source: str = '<memory>'

    def vehicle(self, name: str) -> FleetVehicle:
        """Return the vehicle called ``name``."""
        return next(v for v in self.vehicles if v.name == name)

    def nominal_start_m(self, direction: str) -> float:
        """Return where a pass is told it starts: 0 increasing, ``length_m`` decreasing."""
        return 0.0 if direction == 'increasing' else self.length_m

    def start_chainage_m(self, fleet_pass: FleetPass) -> float:
        """Return the line chainage a pass really starts at (nominal + offset)."""
        return self.nominal_start_m(fleet_pass.direction) + fleet_pass.offset_m


def _years(later: datetime, earlier: datetime) -> float:
    return (later - earlier).total_seconds() / SECONDS_PER_YEAR


# -- validation ------------------------------------------------------------------------------

def parse_date(value, key: str, source: str) -> datetime:
    """Return a YAML date or date-time (or ISO text) as an aware UTC ``datetime``."""
    if isinstance(value, datetime):
        when = value
    elif isinstance(value, Date):
        when = datetime(value.year, value.month, value.day)
    elif isinstance(value, str):
        try:
            when = datetime.fromisoformat(value.strip().replace('Z', '+00:00'))
        except ValueError:
            fail(source, key, f'must be a date (2025-01-06) or date-time '
                 f'(2025-01-06T08:00:00Z), got {value!r}')
    else:
        fail(source, key, f'must be a date (2025-01-06) or date-time, got {value!r}')
    return when.replace(tzinfo=timezone.utc) if when.tzinfo is None else \
        when.astimezone(timezone.utc)


def _numbers(data: dict, ranges: dict, key: str, source: str) -> dict:
    return {name: check_number(value, key=f'{key}.{name}' if key else name, source=source,
                               **ranges[name])
            for name, value in data.items() if name in ranges}


def _list(data, key: str, source: str) -> list:
    if data is None:
        return []
    if not isinstance(data, list) or not all(isinstance(e, dict) for e in data):
        fail(source, key, f'must be a list of mappings, got {data!r}')
    return data


def _span_check(entry, key: str, source: str, length_m: float) -> None:
    if entry.to_m <= entry.from_m:
        fail(source, f'{key}.to_m', f'must be > from_m ({entry.from_m:g}), got {entry.to_m:g}')
    if entry.from_m < 0 or entry.to_m > length_m:
        fail(source, key, f'{entry.from_m:g}..{entry.to_m:g} m is not on the line '
             f'(0..{length_m:g} m)')


def _resolve_vehicle(file: str, source: str) -> str:
    path = Path(file)
    if not path.is_absolute() and source not in ('<memory>', ''):
        beside = Path(source).parent / path
        if beside.is_file():
            return str(beside)
    if path.is_file():
        return str(path)
    return str(config_path('vehicles', path.name if path.suffix else path.name + '.yaml'))


def _vehicles(data, source: str) -> Tuple[FleetVehicle, ...]:
    entries = _list(data, 'vehicles', source)
    if not entries:
        fail(source, 'vehicles', 'missing: give at least one {name, file, speed_mps}')
    out = []
    for i, entry in enumerate(entries):
        key = f'vehicles[{i}]'
        check_keys(entry, allowed=('name', 'file', 'speed_mps'), required=('name', 'file',
                   'speed_mps'), source=source, section=key)
        name = str(entry['name'])
        if not name.replace('_', '').replace('-', '').isalnum():
            fail(source, f'{key}.name', f'letters, digits, _ and - only, got {name!r}')
        if name in (v.name for v in out):
            fail(source, f'{key}.name', f'{name!r} is given twice')
        file = _resolve_vehicle(str(entry['file']), source)
        try:
            load_vehicle(file)
        except UserError as exc:
            raise UserError(f'{source}: {key}.file: {exc}') from None
        out.append(FleetVehicle(name, file, **_numbers(entry, _VEHICLE, key, source)))
    return tuple(out)


def _growth(data, source: str, length_m: float) -> Tuple[GrowingSection, ...]:
    out = []
    for i, entry in enumerate(_list(data, 'growth', source)):
        key = f'growth[{i}]'
        check_keys(entry, allowed=tuple(_GROWTH), required=('from_m', 'to_m', 'shortest_m',
                   'longest_m', 'level_db', 'db_per_year'), source=source, section=key)
        section = GrowingSection(**dict({'seed': 100 + i}, **_numbers(entry, _GROWTH, key,
                                                                      source)))
        _span_check(section, key, source, length_m)
        if section.shortest_m >= section.longest_m:
            fail(source, f'{key}.shortest_m', f'must be < longest_m ({section.longest_m:g})')
        out.append(section)
    return tuple(out)


def _grinding(data, source: str, length_m: float) -> Tuple[Grinding, ...]:
    out = []
    for i, entry in enumerate(_list(data, 'grinding', source)):
        key = f'grinding[{i}]'
        check_keys(entry, allowed=('date',) + tuple(_GRINDING), required=('date', 'from_m',
                   'to_m'), source=source, section=key)
        grinding = Grinding(date=parse_date(entry['date'], f'{key}.date', source),
                            **_numbers(entry, _GRINDING, key, source))
        _span_check(grinding, key, source, length_m)
        out.append(grinding)
    return tuple(sorted(out, key=lambda g: g.date))


def _defects(data, source: str, length_m: float) -> Tuple[LineDefect, ...]:
    out = []
    allowed = ('chainage_m', 'rail', 'kind', 'depth_m', 'length_m', 'peak', 'appears',
               'depth_per_year_m')
    for i, entry in enumerate(_list(data, 'defects', source)):
        key = f'defects[{i}]'
        check_keys(entry, allowed=allowed, required=allowed[:5], source=source, section=key)
        defect = LineDefect(
            **_numbers(entry, _DEFECT, key, source),
            rail=check_choice(entry['rail'], key=f'{key}.rail', source=source, choices=RAILS),
            kind=check_choice(entry['kind'], key=f'{key}.kind', source=source,
                              choices=DEFECT_KINDS),
            peak=check_bool(entry.get('peak', False), key=f'{key}.peak', source=source),
            appears=(None if entry.get('appears') is None
                     else parse_date(entry['appears'], f'{key}.appears', source)))
        if not 0 <= defect.chainage_m <= length_m:
            fail(source, f'{key}.chainage_m', f'must be on the line (0..{length_m:g} m), '
                 f'got {defect.chainage_m:g}')
        if defect.depth_per_year_m and defect.appears is None:
            fail(source, f'{key}.depth_per_year_m', 'needs appears: (the date it grows from)')
        out.append(defect)
    return tuple(sorted(out, key=lambda d: d.chainage_m))


def _pass_id(number: int, when: datetime, vehicle: str, direction: str) -> str:
    return f'p{number:03d}_{when:%Y%m%d}_{vehicle}_{direction[:3]}'


def _schedule(data, source: str, start: datetime,
              vehicles: Sequence[FleetVehicle]) -> Tuple[FleetPass, ...]:
    """Generate passes: every ``interval_days``, vehicles in turn, both directions in turn.

    Pass ``i`` runs vehicle ``i mod n`` in direction ``(i div n) mod 2`` (so every vehicle
    runs both ways), its offset and scale error uniform within the maxima, its speed the
    vehicle's within ``speed_spread_mps``, its noise seed ``1000 seed + i``.
    """
    key = 'schedule'
    check_keys(data, allowed=tuple(_SCHEDULE), required=('passes', 'interval_days'),
               source=source, section=key)
    values = dict(dict(max_offset_m=20.0, max_scale_error=0.005, speed_spread_mps=0.0,
                       seed=1), **_numbers(data, _SCHEDULE, key, source))
    rng = np.random.default_rng(values['seed'])
    out = []
    for i in range(values['passes']):
        vehicle = vehicles[i % len(vehicles)]
        direction = DIRECTIONS[(i // len(vehicles)) % 2]
        when = start + timedelta(days=i * values['interval_days'])
        offset, scale, speed = rng.uniform(-1.0, 1.0, 3)
        out.append(FleetPass(
            _pass_id(i, when, vehicle.name, direction), when, vehicle.name, direction,
            speed_mps=round(float(vehicle.speed_mps + speed * values['speed_spread_mps']), 3),
            offset_m=round(float(offset) * values['max_offset_m'], 4),
            scale_error=round(float(scale) * values['max_scale_error'], 6),
            noise_seed=1000 * values['seed'] + i))
    return tuple(out)


def _passes(data, source: str, vehicles: Sequence[FleetVehicle]) -> Tuple[FleetPass, ...]:
    """Read an explicit ``passes:`` list (each: date, vehicle, direction, and the rest)."""
    out = []
    names = [v.name for v in vehicles]
    for i, entry in enumerate(_list(data, 'passes', source)):
        key = f'passes[{i}]'
        check_keys(entry, allowed=('date', 'vehicle', 'direction') + tuple(_PASS),
                   required=('date', 'vehicle'), source=source, section=key)
        vehicle = check_choice(entry['vehicle'], key=f'{key}.vehicle', source=source,
                               choices=names)
        direction = check_choice(entry.get('direction', 'increasing'),
                                 key=f'{key}.direction', source=source, choices=DIRECTIONS)
        when = parse_date(entry['date'], f'{key}.date', source)
        values = dict(dict(speed_mps=vehicles[names.index(vehicle)].speed_mps, offset_m=0.0,
                           scale_error=0.0, noise_seed=i + 1),
                      **_numbers(entry, _PASS, key, source))
        out.append(FleetPass(_pass_id(i, when, vehicle, direction), when, vehicle, direction,
                             **values))
    if not out:
        fail(source, 'passes', 'an empty list: give at least one pass')
    return tuple(out)


def fleet_from_dict(data: dict, source: str = '<memory>') -> Fleet:
    """Validate a parsed fleet file: every mistake a one-line UserError naming file and key."""
    check_keys(data, allowed=('name', 'description', 'line', 'start_date', 'vehicles',
                              'schedule', 'passes', 'growth', 'grinding', 'defects', 'sensors')
               + tuple(_TOP), required=('name', 'line', 'start_date', 'vehicles'),
               source=source)
    line = check_keys(data['line'], allowed=('name',) + tuple(_LINE),
                      required=('name', 'length_m'), source=source, section='line')
    line_name = str(line['name'])
    if not line_name.replace('_', '').replace('-', '').replace('.', '').isalnum():
        fail(source, 'line.name', f'letters, digits, _, . and - only, got {line_name!r}')
    line_values = _numbers(line, _LINE, 'line', source)
    length_m = line_values['length_m']
    start = parse_date(data['start_date'], 'start_date', source)
    vehicles = _vehicles(data['vehicles'], source)
    if ('schedule' in data) == ('passes' in data):
        fail(source, 'passes', 'give schedule: (generated passes) or passes: (a list), '
             'one of them')
    passes = (_schedule(data['schedule'], source, start, vehicles) if 'schedule' in data
              else _passes(data['passes'], source, vehicles))
    sensors = data.get('sensors')
    if sensors is not None and not isinstance(sensors, dict):
        fail(source, 'sensors', f'must be a mapping (a scenario\'s sensors:), got {sensors!r}')
    fleet = Fleet(
        name=str(data['name']), description=str(data.get('description', '')), line=line_name,
        start_date=start, vehicles=vehicles, passes=passes, sensors=sensors,
        growth=_growth(data.get('growth'), source, length_m),
        grinding=_grinding(data.get('grinding'), source, length_m),
        defects=_defects(data.get('defects'), source, length_m), source=source,
        **line_values, **_numbers(data, _TOP, '', source))
    _check_passes(fleet, 'schedule.max_offset_m' if 'schedule' in data else None)
    # One pass's scenario checks the sensors (and everything a scenario checks) now.
    pass_scenario(fleet, fleet.passes[0])
    return fleet


def _check_passes(fleet: Fleet, schedule_key: Optional[str]) -> None:
    """Every pass must start and end at rest on the line's smooth ends."""
    source = fleet.source
    if fleet.shortest_wavelength_m >= fleet.longest_wavelength_m:
        fail(source, 'line.shortest_wavelength_m', 'must be < longest_wavelength_m')
    for i, fleet_pass in enumerate(fleet.passes):
        vehicle = load_vehicle(fleet.vehicle(fleet_pass.vehicle).file)
        reach = max(abs(o) for o in vehicle.wheelset_offsets_m)
        if abs(fleet_pass.offset_m) + reach > fleet.smooth_ends_m:
            fail(source, schedule_key or f'passes[{i}].offset_m',
                 f'{fleet_pass.offset_m:+g} m puts a wheel of {fleet_pass.vehicle} '
                 f'({reach:g} m from the reference) beyond the line\'s smooth end '
                 f'(line.smooth_ends_m {fleet.smooth_ends_m:g}): start on smooth rail')
    if 2 * (fleet.smooth_ends_m + fleet.run_in_m) >= fleet.length_m:
        fail(source, 'line.length_m', f'{fleet.length_m:g} m leaves no rough rail between '
             f'the smooth ends and run-ins (2 x {fleet.smooth_ends_m + fleet.run_in_m:g} m)')


def load_fleet(name_or_file: str) -> Fleet:
    """Load a fleet file by path or by name in ``config/fleets/``."""
    path = Path(name_or_file)
    if not path.is_file():
        candidate = config_path('fleets', f'{name_or_file}.yaml')
        if not candidate.is_file():
            known = sorted(p.stem for p in config_path('fleets').glob('*.yaml'))
            raise UserError(f'unknown fleet {name_or_file!r}: not a file, and not one of '
                            f"{', '.join(known)}")
        path = candidate
    return fleet_from_dict(load_yaml(path), source=str(path))


# -- the line's rails ------------------------------------------------------------------------

class LineRails:
    """The line's rails on one grid, at any date (module docstring).

    The random profiles (the line's and each growing section's) are synthesised once; a
    date only scales them and places the defects, so every pass meets the same rails.
    """

    def __init__(self, fleet: Fleet, margin_m: float):
        self.fleet = fleet
        dx = fleet.profile_dx_m
        n = int(np.ceil((fleet.length_m + 2 * margin_m) / dx)) + 1
        self.x_m = -margin_m + dx * np.arange(n)
        rng = np.random.default_rng(fleet.roughness_seed)
        self.base_m = np.vstack([synthesize_profile(n, dx, fleet.level_offset_db, rng,
                                                    fleet.longest_wavelength_m,
                                                    fleet.shortest_wavelength_m)
                                 for _ in RAILS])
        # Smooth ends: a station either end, a raised-cosine run-in towards the middle.
        floor = 10.0 ** (fleet.smooth_db / 20.0)
        self.ends = floor + (1.0 - floor) * (
            run_in_window(self.x_m, fleet.smooth_ends_m, fleet.run_in_m)
            * run_in_window(fleet.length_m - self.x_m, fleet.smooth_ends_m, fleet.run_in_m))
        self.growth_m = []
        for section in fleet.growth:
            grow_rng = np.random.default_rng(section.seed)
            component = np.vstack([synthesize_profile(n, dx, section.level_db, grow_rng,
                                                      section.longest_m, section.shortest_m)
                                   for _ in RAILS])
            window = zone_window(self.x_m, section)
            # The line's own roughness in the band gives way to the component there.
            self.base_m -= window * _band_part(self.base_m, dx, section.shortest_m,
                                               section.longest_m)
            self.growth_m.append(component * window)

    @property
    def dx_m(self) -> float:
        """Grid spacing (m)."""
        return self.fleet.profile_dx_m

    def defects_at(self, when: datetime) -> List[Defect]:
        """Return the defects on the line on ``when``, at their depths then."""
        out = []
        for d in self.fleet.defects:
            depth = d.depth_at_m(when)
            if depth is not None:
                out.append(Defect(d.chainage_m, d.rail, d.kind, depth, d.length_m, d.peak))
        return out

    def rail_m(self, when: datetime, i0: int = 0, i1: Optional[int] = None,
               defects: bool = True) -> np.ndarray:
        """Return both rails (2, n) on grid points ``i0:i1`` on ``when`` (with the defects)."""
        i1 = len(self.x_m) if i1 is None else i1
        x = self.x_m[i0:i1]
        years = _years(when, self.fleet.start_date)
        random = self.base_m[:, i0:i1].copy()
        for section, component in zip(self.fleet.growth, self.growth_m):
            random += 10.0 ** (section.db_per_year * years / 20.0) * component[:, i0:i1]
        gain_db = np.zeros_like(x)
        for grinding in self.fleet.grinding:
            if grinding.date <= when:
                gain_db += grinding.db * zone_window(x, grinding)
        rails = self.ends[i0:i1] * 10.0 ** (gain_db / 20.0) * random
        for defect in self.defects_at(when) if defects else ():
            rails[RAILS.index(defect.rail)] += defect.shape_m(x)
        return rails


def _band_part(profiles_m: np.ndarray, dx_m: float, shortest_m: float,
               longest_m: float) -> np.ndarray:
    """Return the profiles' (rows') content at wavelengths in ``[shortest_m, longest_m]``."""
    n = profiles_m.shape[1]
    kappa = np.fft.rfftfreq(n, d=dx_m)
    inside = (kappa >= 1.0 / longest_m) & (kappa <= 1.0 / shortest_m)
    return np.fft.irfft(np.fft.rfft(profiles_m, axis=1) * inside, n=n, axis=1)


def section_level_rows(line: LineRails, when: datetime, section_m: float = 100.0,
                       shortest_m: float = 0.02) -> Tuple[List[str], List[list]]:
    """Return the truth's levels per section and rail on ``when``: band names and rows.

    The line's random roughness (defects left out, as EN 15610 bridges them) in whole
    sections of ``section_m`` from 0 inside the rough part, 1/3-octave bands of
    :func:`~train_rough_ros.analysis.spectra.section_bands_m` as ``sections.csv`` has them.
    Rows: ``section_start_m, rail, L_<band>_db...`` (line chainage and rails).
    """
    from ..analysis.spectra import format_wavelength, section_bands_m, \
        third_octave_levels_db
    fleet = line.fleet
    bands = section_bands_m(shortest_m)
    names = [f"L_{format_wavelength(b).replace(' ', '')}_db" for b in bands]
    rough_from = fleet.smooth_ends_m + fleet.run_in_m
    rails = line.rail_m(when, defects=False)
    rows = []
    first = np.ceil(rough_from / section_m) * section_m
    for x0 in np.arange(first, fleet.length_m - rough_from - section_m + 1e-9, section_m):
        inside = (line.x_m >= x0) & (line.x_m < x0 + section_m)
        for i, rail in enumerate(RAILS):
            levels = third_octave_levels_db(rails[i, inside], line.dx_m, bands)
            rows.append([round(float(x0), 3), rail] + [round(float(v), 3) for v in levels])
    return names, rows


def _reflected(defect: Defect, start_m: float) -> Defect:
    """Return the defect as a decreasing pass starting at ``start_m`` meets it."""
    other = RAILS[1 - RAILS.index(defect.rail)]
    return replace(defect, chainage_m=2 * start_m - defect.chainage_m, rail=other)


def pass_rails(line: LineRails, fleet_pass: FleetPass, span_m: Tuple[float, float],
               wheel_radius_m: float, envelope: bool = True) -> RailProfiles:
    """Return the rails a pass meets over ``span_m`` (its own chainage), in its frame.

    Increasing: the line's rails as they are. Decreasing: reflected about the start ``S``
    (``c = 2 S - x``) with left and right swapped; the grid is the line's, reversed, so the
    pass meets the line's very samples.
    """
    start = line.fleet.start_chainage_m(fleet_pass)
    lo, hi = span_m
    if fleet_pass.direction == 'decreasing':
        lo, hi = 2 * start - hi, 2 * start - lo
    i0 = max(0, int(np.floor((lo - line.x_m[0]) / line.dx_m)) - 1)
    i1 = min(len(line.x_m), int(np.ceil((hi - line.x_m[0]) / line.dx_m)) + 2)
    if line.x_m[i0] > lo or line.x_m[i1 - 1] < hi:
        raise ValueError(f'pass {fleet_pass.pass_id}: needs {lo:g}..{hi:g} m, the line '
                         f'holds {line.x_m[0]:g}..{line.x_m[-1]:g} m')
    x = line.x_m[i0:i1]
    rails = line.rail_m(fleet_pass.date, i0, i1)
    defects = [d for d in line.defects_at(fleet_pass.date) if x[0] <= d.chainage_m <= x[-1]]
    if fleet_pass.direction == 'decreasing':
        x = 2 * start - x[::-1]
        rails = rails[::-1, ::-1].copy()           # rows swapped (left <-> right), reversed
        defects = [_reflected(d, start) for d in defects]
    contact = (np.vstack([wheel_envelope(r, line.dx_m, wheel_radius_m) for r in rails])
               if envelope else rails.copy())
    return RailProfiles(x_m=x, rail_m=rails, contact_m=contact,
                        defects=sorted(defects, key=lambda d: d.chainage_m))


def to_line_m(chainage_m, fleet_pass: FleetPass, fleet: Fleet):
    """Return the line chainage of a pass's own chainage (``2 S - c`` decreasing)."""
    if fleet_pass.direction == 'increasing':
        return chainage_m
    return 2 * fleet.start_chainage_m(fleet_pass) - np.asarray(chainage_m)


def to_line_rail(rail: str, fleet_pass: FleetPass) -> str:
    """Return the line's name of a pass's rail (swapped when decreasing)."""
    return rail if fleet_pass.direction == 'increasing' else RAILS[1 - RAILS.index(rail)]


# -- one pass --------------------------------------------------------------------------------

def pass_scenario(fleet: Fleet, fleet_pass: FleetPass) -> Scenario:
    """Return a pass's scenario: constant speed over the line, its date, errors and seed."""
    data = {
        'name': fleet_pass.pass_id,
        'description': f'{fleet.name} pass {fleet_pass.pass_id}: {fleet_pass.vehicle}, '
                       f'{fleet_pass.direction}, {fleet_pass.speed_mps:g} m/s',
        'vehicle': fleet.vehicle(fleet_pass.vehicle).file,
        'length_m': fleet.length_m,
        'start_chainage_m': fleet.start_chainage_m(fleet_pass),
        'speed': {'kind': 'constant', 'speed_mps': fleet_pass.speed_mps},
        'level_offset_db': fleet.level_offset_db, 'roughness_seed': fleet.roughness_seed,
        'run_in_m': fleet.run_in_m, 'longest_wavelength_m': fleet.longest_wavelength_m,
        'shortest_wavelength_m': fleet.shortest_wavelength_m,
        'odometry': {'rate_hz': fleet.odometry_rate_hz, 'scale_error': fleet_pass.scale_error},
        'internal_rate_hz': fleet.internal_rate_hz, 'profile_dx_m': fleet.profile_dx_m,
        'truth_dx_m': fleet.truth_dx_m, 'noise_seed': fleet_pass.noise_seed,
        'start_time_unix_s': fleet_pass.date.timestamp(),
    }
    if fleet.sensors is not None:
        data['sensors'] = fleet.sensors
    return scenario_from_dict(data, source=f'{fleet.source}: pass {fleet_pass.pass_id}')


def pass_record(fleet: Fleet, fleet_pass: FleetPass) -> Dict:
    """Return a pass's truth row (``truth/passes.csv``, ``pass.yaml``)."""
    return {
        'pass_id': fleet_pass.pass_id,
        'date': fleet_pass.date.isoformat().replace('+00:00', 'Z'),
        'start_time_unix_s': fleet_pass.date.timestamp(),
        'vehicle': fleet_pass.vehicle,
        'direction': fleet_pass.direction,
        'nominal_start_m': fleet.nominal_start_m(fleet_pass.direction),
        'start_chainage_m': round(fleet.start_chainage_m(fleet_pass), 6),
        'offset_m': fleet_pass.offset_m,
        'scale_error': fleet_pass.scale_error,
        'speed_mps': fleet_pass.speed_mps,
        'length_m': fleet.length_m,
        'noise_seed': fleet_pass.noise_seed,
        'bag': f'passes/{fleet_pass.pass_id}',
    }


def _margin_m(fleet: Fleet) -> float:
    """Line grid beyond either end: the largest offset, wheel reach and the 5 m spare."""
    reach = max(max(abs(o) for o in load_vehicle(v.file).wheelset_offsets_m)
                for v in fleet.vehicles)
    return max(abs(p.offset_m) for p in fleet.passes) + reach + 7.0


def simulate_pass(fleet: Fleet, line: LineRails, fleet_pass: FleetPass,
                  vehicle: Optional[Vehicle] = None, progress=None):
    """Simulate one pass over the line's rails (:func:`~.simulate.simulate` with ``rails``)."""
    from .simulate import rail_span_m, simulate
    scenario = pass_scenario(fleet, fleet_pass)
    vehicle = vehicle or load_vehicle(scenario.vehicle_path())
    rails = pass_rails(line, fleet_pass, rail_span_m(scenario, vehicle),
                       vehicle.contact.wheel_radius_m, scenario.wheel_envelope)
    return simulate(scenario, vehicle, progress=progress, rails=rails)


# -- the fleet -------------------------------------------------------------------------------

def _write_csv(path: Path, rows: List[Dict], columns: Sequence[str]) -> None:
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ('' if row.get(k) is None else row.get(k)) for k in columns})


def _iso(when: datetime) -> str:
    return when.isoformat().replace('+00:00', 'Z')


def _fleet_truth(fleet: Fleet, line: LineRails, truth: Path) -> None:
    """Write ``truth/``: passes, growth rates, events, each pass's defects, the fleet."""
    truth.mkdir(parents=True, exist_ok=True)
    records = [pass_record(fleet, p) for p in fleet.passes]
    _write_csv(truth / 'passes.csv', records, list(records[0]))
    _write_csv(truth / 'growth.csv', [dict(asdict(g), level_db_at_start=g.level_db)
                                      for g in fleet.growth],
               ('from_m', 'to_m', 'shortest_m', 'longest_m', 'db_per_year',
                'level_db_at_start', 'transition_m', 'seed'))
    events = [{'kind': 'grinding', 'date': _iso(g.date), 'from_m': g.from_m, 'to_m': g.to_m,
               'db': g.db, 'transition_m': g.transition_m} for g in fleet.grinding]
    events += [{'kind': d.kind, 'date': _iso(d.appears), 'chainage_m': d.chainage_m,
                'rail': d.rail, 'depth_m': d.depth_m, 'depth_per_year_m': d.depth_per_year_m,
                'length_m': d.length_m} for d in fleet.defects if d.appears is not None]
    _write_csv(truth / 'events.csv', sorted(events, key=lambda e: e['date']),
               ('kind', 'date', 'from_m', 'to_m', 'db', 'transition_m', 'chainage_m', 'rail',
                'depth_m', 'depth_per_year_m', 'length_m'))
    rows = [{'pass_id': p.pass_id, 'date': _iso(p.date), 'chainage_m': d.chainage_m,
             'rail': d.rail, 'kind': d.kind, 'depth_m': f'{d.depth_m:.6e}',
             'length_m': d.length_m, 'peak': d.peak}
            for p in fleet.passes for d in line.defects_at(p.date)]
    _write_csv(truth / 'pass_defects.csv', rows, ('pass_id', 'date', 'chainage_m', 'rail',
                                                  'kind', 'depth_m', 'length_m', 'peak'))
    levels, names = [], None
    for p in fleet.passes:
        names, rows = section_level_rows(line, p.date)
        levels += [[p.pass_id, _iso(p.date)] + row for row in rows]
    with open(truth / 'section_levels.csv', 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(['pass_id', 'date', 'section_start_m', 'rail'] + (names or []))
        writer.writerows(levels)
    data = load_yaml(fleet.source) if Path(fleet.source).is_file() else {'name': fleet.name}
    dump_yaml(_plain_dates(data), truth / 'fleet.yaml')


def _plain_dates(value):
    if isinstance(value, dict):
        return {k: _plain_dates(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain_dates(v) for v in value]
    if isinstance(value, (datetime, Date)):
        return value.isoformat()
    return value


def _write_batch_list(fleet: Fleet, out: Path, vehicle_files: Dict[str, str]) -> Path:
    """Write ``batch.csv``: a bag per pass with its vehicle, line, direction, nominal start."""
    rows = [{'bag': f'passes/{p.pass_id}', 'vehicle': vehicle_files[p.vehicle], 'params': '',
             'line': fleet.line, 'direction': p.direction,
             'start_chainage_m': fleet.nominal_start_m(p.direction)} for p in fleet.passes]
    path = out / 'batch.csv'
    _write_csv(path, rows, ('bag', 'vehicle', 'params', 'line', 'direction',
                            'start_chainage_m'))
    return path


@dataclass
class FleetOutcome:
    """What :func:`simulate_fleet` did: passes simulated, kept (already there), seconds."""

    simulated: List[str]
    kept: List[str]
    seconds: float
    batch_list: Path


def simulate_fleet(fleet: Fleet, out, report: Optional[Callable[[str], None]] = None,
                   progress_for: Optional[Callable[[str], Callable[[float], None]]] = None
                   ) -> FleetOutcome:
    """Simulate every pass of ``fleet`` into ``out`` (module docstring for the layout).

    A pass whose bag is already there with the same ``truth/pass.yaml`` is kept (an
    interrupted fleet resumes); a different pass there is a ``UserError``.
    """
    from .output import write_simulation
    start = time.perf_counter()
    out = Path(out)
    (out / 'passes').mkdir(parents=True, exist_ok=True)
    line = LineRails(fleet, _margin_m(fleet))
    (out / 'vehicles').mkdir(exist_ok=True)
    vehicle_files, vehicles = {}, {}
    for v in fleet.vehicles:
        shutil.copyfile(v.file, out / 'vehicles' / f'{v.name}.yaml')
        vehicle_files[v.name] = f'vehicles/{v.name}.yaml'
        vehicles[v.name] = load_vehicle(v.file)
    _fleet_truth(fleet, line, out / 'truth')
    simulated, kept = [], []
    for number, fleet_pass in enumerate(fleet.passes, start=1):
        bag = out / 'passes' / fleet_pass.pass_id
        record = pass_record(fleet, fleet_pass)
        if (bag / 'metadata.yaml').is_file():
            there = bag / 'truth' / PASS_FILE
            if there.is_file() and load_yaml(there) == record:
                kept.append(fleet_pass.pass_id)
                if report:
                    report(f'pass {number}/{len(fleet.passes)} {fleet_pass.pass_id}: '
                           'already there, kept')
                continue
            raise UserError(f'{bag}: another pass is there; remove {out} or choose another '
                            '--out')
        t0 = time.perf_counter()
        progress = progress_for(fleet_pass.pass_id) if progress_for else None
        result = simulate_pass(fleet, line, fleet_pass, vehicles[fleet_pass.vehicle],
                               progress=progress)
        write_simulation(result, bag)
        dump_yaml(record, bag / 'truth' / PASS_FILE)
        simulated.append(fleet_pass.pass_id)
        if report:
            lost = result.contact_loss_fraction
            report(f'pass {number}/{len(fleet.passes)} {fleet_pass.pass_id}: '
                   f'{fleet_pass.vehicle}, {fleet_pass.direction}, '
                   f'{fleet_pass.speed_mps:g} m/s, offset {fleet_pass.offset_m:+.2f} m, '
                   f'odometry {100 * fleet_pass.scale_error:+.3f} %, '
                   f'{len(result.rails.defects)} defects'
                   + (f', contact lost {100 * lost:.3f} %' if lost else '')
                   + f' ({time.perf_counter() - t0:.1f} s)')
    batch_list = _write_batch_list(fleet, out, vehicle_files)
    return FleetOutcome(simulated, kept, time.perf_counter() - start, batch_list)
