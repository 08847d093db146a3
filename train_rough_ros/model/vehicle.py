"""The vehicle description: dataclasses, loading from YAML and validation.

The file format is the one of ``shared/INTERFACES.md``: a bogie vehicle with a car body, two
bogies, four wheelsets and eight axle boxes. Every problem is reported as one ``UserError``
line naming the file and the key, e.g. ``coach.yaml: car_body.mass_kg: must be > 0, got -1``.
"""
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional, Tuple

from ..checks import check_choice, check_keys, check_number, fail
from ..io.yamlio import load_yaml

N_WHEELSETS = 4
N_BOGIES = 2
SIDES = ('left', 'right')
GRAVITY_MPS2 = 9.81
DEFAULT_WHEEL_RADIUS_M = 0.46


def rail_of_wheel(wheel_index: int) -> str:
    """Return the rail (``'left'`` or ``'right'``) under wheel ``wheel_index`` (0..7).

    Wheels are numbered in input order: wheelset 1 left, wheelset 1 right, wheelset 2 left, ...
    """
    return SIDES[wheel_index % len(SIDES)]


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
        return len(SIDES) * (self.wheelset - 1) + SIDES.index(self.side)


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
_TOP_KEYS = tuple(_SCHEMA) + ('contact', 'geometry', 'sensors')
_GEOMETRY_KEYS = ('wheelset_offsets_m', 'bogie_offsets_m')
_SENSOR_KEYS = ('name', 'wheelset', 'side')


def _positive(value, key: str, source: str) -> float:
    # A damping may be zero (an undamped element); masses, inertias, springs, lengths may not.
    zero_allowed = key.endswith('damping_ns_per_m')
    return check_number(value, key=key, source=source, low=0.0, low_open=not zero_allowed)


def _section(data: dict, key: str, required, optional=(), *, source: str) -> dict:
    """Check one section's keys and return its values as positive floats.

    An optional key given as ``~`` (null) takes its default.
    """
    check_keys(data, allowed=tuple(required) + tuple(optional), required=required,
               source=source, section=key)
    return {name: _positive(value, f'{key}.{name}', source)
            for name, value in data.items() if value is not None or name not in optional}


def vehicle_from_dict(data: dict, source: str = '<memory>') -> Vehicle:
    """Validate a parsed vehicle file and build a :class:`Vehicle`."""
    check_keys(data, allowed=('name',) + _TOP_KEYS, required=_TOP_KEYS, source=source)
    parts = {key: _section(data[key], key, fields, source=source)
             for key, fields in _SCHEMA.items()}
    contact = Contact(**_section(data['contact'], 'contact', _CONTACT_REQUIRED,
                                 _CONTACT_OPTIONAL, source=source))
    geometry = check_keys(data['geometry'], allowed=_GEOMETRY_KEYS, required=_GEOMETRY_KEYS,
                          source=source, section='geometry')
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
        wheelset_offsets_m=_offsets(geometry['wheelset_offsets_m'],
                                    'geometry.wheelset_offsets_m', N_WHEELSETS, source),
        bogie_offsets_m=_offsets(geometry['bogie_offsets_m'], 'geometry.bogie_offsets_m',
                                 N_BOGIES, source),
        sensors=sensors_from_list(data['sensors'], source),
        source=source,
    )
    for j in (1, 2, 3, 4):
        expected = 1 if j <= 2 else 2
        if vehicle.bogie_of_wheelset(j) != expected:
            fail(source, 'geometry', f'wheelset {j} is not nearest to bogie {expected}')
    return vehicle


def _offsets(values, key: str, count: int, source: str) -> Tuple[float, ...]:
    if not isinstance(values, list) or len(values) != count:
        fail(source, key, f'expected a list of {count} numbers')
    offsets = tuple(check_number(v, key=f'{key}[{i}]', source=source)
                    for i, v in enumerate(values))
    if any(a <= b for a, b in zip(offsets, offsets[1:])):
        fail(source, key, 'must decrease strictly (the leading one first, positive forward)')
    return offsets


def sensors_from_list(entries, source: str, key: str = 'sensors') -> Tuple[Sensor, ...]:
    """Validate a list of ``{name, wheelset, side}`` sensors: 1 to 8, distinct names and boxes.

    The vehicle file's ``sensors:`` and the node's ``sensor_*`` parameters both come here.
    """
    if not isinstance(entries, list) or not 1 <= len(entries) <= 2 * N_WHEELSETS:
        fail(source, key, f'expected a list of 1 to {2 * N_WHEELSETS} sensors')
    sensors, seen_names, seen_boxes = [], set(), set()
    for i, entry in enumerate(entries):
        where = f'{key}[{i}]'
        check_keys(entry, allowed=_SENSOR_KEYS, required=_SENSOR_KEYS, source=source,
                   section=where)
        name = entry['name']
        if not isinstance(name, str) or not name.replace('_', '').isalnum():
            fail(source, f'{where}.name', f'must be a ROS-name-like string, got {name!r}')
        wheelset = check_number(entry['wheelset'], key=f'{where}.wheelset', source=source,
                                low=1, high=N_WHEELSETS, integer=True)
        side = check_choice(entry['side'], key=f'{where}.side', source=source, choices=SIDES)
        if name in seen_names:
            fail(source, f'{where}.name', f'duplicate sensor name {name!r}')
        if (wheelset, side) in seen_boxes:
            fail(source, where, f'a second sensor on wheelset {wheelset} {side}')
        seen_names.add(name)
        seen_boxes.add((wheelset, side))
        sensors.append(Sensor(name=name, wheelset=wheelset, side=side))
    return tuple(sensors)


def load_vehicle(path) -> Vehicle:
    """Load and validate a vehicle file (``UserError`` with one line on any problem).

    A calibration file (``train-rough calibrate``) is a vehicle file too: its ``vehicle:``
    section, in this schema, holds the calibrated vehicle.
    """
    data = load_yaml(path)
    if 'calibration' in data and isinstance(data.get('vehicle'), dict):
        data = data['vehicle']
    return vehicle_from_dict(data, source=str(path))


def vehicle_to_dict(vehicle: Vehicle) -> dict:
    """Return the vehicle-file mapping of ``vehicle`` (what :func:`vehicle_from_dict` reads)."""
    def numbers(part, keys):
        return {key: float(getattr(part, key)) for key in keys}
    parts = {'car_body': vehicle.car_body, 'bogie': vehicle.bogie, 'wheelset': vehicle.wheelset,
             'axle_box': vehicle.axle_box, 'secondary_suspension': vehicle.secondary,
             'primary_suspension': vehicle.primary, 'bearing': vehicle.bearing}
    data = {'name': vehicle.name}
    data.update({key: numbers(parts[key], keys) for key, keys in _SCHEMA.items()})
    contact = numbers(vehicle.contact, _CONTACT_REQUIRED + _CONTACT_OPTIONAL[1:])
    if vehicle.contact.static_wheel_load_n is not None:
        contact['static_wheel_load_n'] = float(vehicle.contact.static_wheel_load_n)
    data['contact'] = contact
    data['geometry'] = {key: [float(x) for x in getattr(vehicle, key)] for key in _GEOMETRY_KEYS}
    data['sensors'] = [{'name': s.name, 'wheelset': s.wheelset, 'side': s.side}
                       for s in vehicle.sensors]
    return data
