"""The vehicle description: dataclasses, loading from YAML and validation.

The file format is the one of ``shared/INTERFACES.md``: a bogie vehicle with a car body, two
bogies, four wheelsets and eight axle boxes. Every problem is reported as one ``UserError``
line naming the file and the key, e.g. ``coach.yaml: car_body.mass_kg: must be > 0, got -1``.
"""
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import List, Optional, Tuple

from ..errors import UserError
from ..io.yamlio import load_yaml

N_WHEELSETS = 4
N_BOGIES = 2
SIDES = ('left', 'right')
GRAVITY_MPS2 = 9.81
DEFAULT_WHEEL_RADIUS_M = 0.46


@dataclass(frozen=True)
class Body:
    """Inertia of a rigid body; inertias are about its centre of mass."""

    mass_kg: float
    pitch_inertia_kgm2: float = 0.0
    roll_inertia_kgm2: float = 0.0


@dataclass(frozen=True)
class Suspension:
    """A vertical spring-damper pair; ``half_lateral_spacing_m`` is 0 where not applicable."""

    stiffness_n_per_m: float
    damping_ns_per_m: float
    half_lateral_spacing_m: float = 0.0


@dataclass(frozen=True)
class Contact:
    """Wheel-rail contact: ``lambda = C_H * delta**1.5 + c * delta'`` while in contact.

    ``damping_ns_per_m`` (optional, default 0) lumps the damping of the contact zone and of the
    rail right under the wheel; the linear model uses it as a dashpot beside ``k_H``.
    """

    hertz_constant_n_per_m1p5: float
    half_gauge_m: float
    static_wheel_load_n: Optional[float] = None
    wheel_radius_m: float = DEFAULT_WHEEL_RADIUS_M
    damping_ns_per_m: float = 0.0


@dataclass(frozen=True)
class Sensor:
    """An accelerometer on the axle box at one end of a wheelset (wheelset counted from 1)."""

    name: str
    wheelset: int
    side: str

    @property
    def axle_box_index(self) -> int:
        """Index 0..7 of the axle box: wheelset 1 left, wheelset 1 right, wheelset 2 left, ..."""
        return 2 * (self.wheelset - 1) + SIDES.index(self.side)


@dataclass(frozen=True)
class Vehicle:
    """A four-axle bogie vehicle as described by one vehicle file."""

    name: str
    car_body: Body
    bogie: Body
    wheelset: Body
    axle_box: Body
    secondary: Suspension
    primary: Suspension
    bearing: Suspension
    contact: Contact
    wheelset_offsets_m: Tuple[float, ...]
    bogie_offsets_m: Tuple[float, ...]
    sensors: Tuple[Sensor, ...]
    source: str = field(default='<memory>', compare=False)

    @property
    def total_mass_kg(self) -> float:
        """Mass of the whole vehicle."""
        return (self.car_body.mass_kg + N_BOGIES * self.bogie.mass_kg
                + N_WHEELSETS * self.wheelset.mass_kg + 2 * N_WHEELSETS * self.axle_box.mass_kg)

    def bogie_of_wheelset(self, wheelset: int) -> int:
        """Return the bogie (1 or 2) carrying ``wheelset`` (1..4): the nearest bogie centre."""
        x = self.wheelset_offsets_m[wheelset - 1]
        distances = [abs(x - xb) for xb in self.bogie_offsets_m]
        return 1 + distances.index(min(distances))

    def wheel_names(self) -> List[str]:
        """Names of the 8 wheels in input order: ``w1_left, w1_right, w2_left, ...``."""
        return [f'w{j}_{s}' for j in range(1, N_WHEELSETS + 1) for s in SIDES]


_SCHEMA = {
    'car_body': ('mass_kg', 'pitch_inertia_kgm2', 'roll_inertia_kgm2'),
    'bogie': ('mass_kg', 'pitch_inertia_kgm2', 'roll_inertia_kgm2'),
    'wheelset': ('mass_kg', 'roll_inertia_kgm2'),
    'axle_box': ('mass_kg',),
    'secondary_suspension': ('stiffness_n_per_m', 'damping_ns_per_m', 'half_lateral_spacing_m'),
    'primary_suspension': ('stiffness_n_per_m', 'damping_ns_per_m', 'half_lateral_spacing_m'),
    'bearing': ('stiffness_n_per_m', 'damping_ns_per_m'),
}
_CONTACT_REQUIRED = ('hertz_constant_n_per_m1p5', 'half_gauge_m')
_CONTACT_OPTIONAL = ('static_wheel_load_n', 'wheel_radius_m', 'damping_ns_per_m')
_TOP_KEYS = set(_SCHEMA) | {'name', 'contact', 'geometry', 'sensors'}


class _Checker:
    """Collects the file name so that every message names file and key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, problem: str):
        raise UserError(f'{self.source}: {key}: {problem}')

    def mapping(self, data, key: str, required, optional=()) -> dict:
        if not isinstance(data, dict):
            self.fail(key, 'expected a mapping')
        unknown = sorted(set(data) - set(required) - set(optional))
        if unknown:
            self.fail(f'{key}.{unknown[0]}' if key else unknown[0], 'unknown key')
        for name in required:
            if name not in data:
                self.fail(f'{key}.{name}' if key else name, 'missing')
        return data

    def number(self, value, key: str, positive: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f'must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f'must be finite, got {value!r}')
        if positive and value <= 0.0:
            self.fail(key, f'must be > 0, got {value:g}')
        return value

    def numbers(self, data: dict, key: str) -> dict:
        return {name: self.number(value, f'{key}.{name}') for name, value in data.items()}


def vehicle_from_dict(data: dict, source: str = '<memory>') -> Vehicle:
    """Validate a parsed vehicle file and build a :class:`Vehicle`."""
    check = _Checker(source)
    check.mapping(data, '', _TOP_KEYS - {'name'}, optional=('name',))
    parts = {}
    for key, fields in _SCHEMA.items():
        parts[key] = check.numbers(check.mapping(data[key], key, fields), key)

    contact_raw = check.mapping(data['contact'], 'contact', _CONTACT_REQUIRED, _CONTACT_OPTIONAL)
    contact_raw = {k: v for k, v in contact_raw.items() if v is not None}
    contact = Contact(**check.numbers(contact_raw, 'contact'))

    geometry = check.mapping(data['geometry'], 'geometry',
                             ('wheelset_offsets_m', 'bogie_offsets_m'))
    wheelset_offsets = _offsets(check, geometry['wheelset_offsets_m'],
                                'geometry.wheelset_offsets_m', N_WHEELSETS)
    bogie_offsets = _offsets(check, geometry['bogie_offsets_m'],
                             'geometry.bogie_offsets_m', N_BOGIES)
    sensors = _sensors(check, data['sensors'])

    vehicle = Vehicle(
        name=str(data.get('name', Path(source).stem)),
        car_body=Body(**parts['car_body']),
        bogie=Body(**parts['bogie']),
        wheelset=Body(**parts['wheelset']),
        axle_box=Body(**parts['axle_box']),
        secondary=Suspension(**parts['secondary_suspension']),
        primary=Suspension(**parts['primary_suspension']),
        bearing=Suspension(**parts['bearing']),
        contact=contact,
        wheelset_offsets_m=wheelset_offsets,
        bogie_offsets_m=bogie_offsets,
        sensors=sensors,
        source=source,
    )
    for j in (1, 2, 3, 4):
        expected = 1 if j <= 2 else 2
        if vehicle.bogie_of_wheelset(j) != expected:
            check.fail('geometry', f'wheelset {j} is not nearest to bogie {expected}')
    return vehicle


def _offsets(check: _Checker, values, key: str, count: int) -> Tuple[float, ...]:
    if not isinstance(values, list) or len(values) != count:
        check.fail(key, f'expected a list of {count} numbers')
    offsets = tuple(check.number(v, f'{key}[{i}]', positive=False) for i, v in enumerate(values))
    if any(a <= b for a, b in zip(offsets, offsets[1:])):
        check.fail(key, 'must decrease strictly (the leading one first, positive forward)')
    return offsets


def _sensors(check: _Checker, entries) -> Tuple[Sensor, ...]:
    if not isinstance(entries, list) or not 1 <= len(entries) <= 2 * N_WHEELSETS:
        check.fail('sensors', f'expected a list of 1 to {2 * N_WHEELSETS} sensors')
    sensors, seen_names, seen_boxes = [], set(), set()
    for i, entry in enumerate(entries):
        key = f'sensors[{i}]'
        check.mapping(entry, key, ('name', 'wheelset', 'side'))
        name, wheelset, side = entry['name'], entry['wheelset'], entry['side']
        if not isinstance(name, str) or not name.replace('_', '').isalnum():
            check.fail(f'{key}.name', f'must be a ROS-name-like string, got {name!r}')
        if isinstance(wheelset, bool) or wheelset not in range(1, N_WHEELSETS + 1):
            check.fail(f'{key}.wheelset', f'must be 1..{N_WHEELSETS}, got {wheelset!r}')
        if side not in SIDES:
            check.fail(f'{key}.side', f"must be 'left' or 'right', got {side!r}")
        if name in seen_names:
            check.fail(f'{key}.name', f'duplicate sensor name {name!r}')
        if (wheelset, side) in seen_boxes:
            check.fail(key, f'a second sensor on wheelset {wheelset} {side}')
        seen_names.add(name)
        seen_boxes.add((wheelset, side))
        sensors.append(Sensor(name=name, wheelset=int(wheelset), side=side))
    return tuple(sensors)


def load_vehicle(path) -> Vehicle:
    """Load and validate a vehicle file (``UserError`` with one line on any problem)."""
    return vehicle_from_dict(load_yaml(path), source=str(path))
