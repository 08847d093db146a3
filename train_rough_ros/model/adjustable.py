"""The physical values self-calibration may adjust, and vehicles and tracks with them changed.

Each value is named as in its file (``contact.hertz_constant_n_per_m1p5`` in a vehicle file,
``track.pad_stiffness_n_per_m`` in a track file) and is changed by a factor. The prior
spread says how well a user who fits sensors to a train usually knows it (a standard
deviation of the natural log of the factor): the Hertz constant depends on the profiles and
their wear (+-20-30 %), a bearing's radial stiffness is rarely published (a factor of 10:
the prior barely holds it; the stepwise fit decides whether it moves at all),
the unsprung mass is known to a few per cent, a track's pads and ballast to a factor of 2-3.
"""
from dataclasses import dataclass, replace
from typing import Dict, Optional, Tuple

import numpy as np

from .linear import Track
from .vehicle import Vehicle


@dataclass(frozen=True)
class Adjustable:
    """One adjustable value: where it lives, its prior log-spread and the factor bounds."""

    name: str                   # section.key, as in the vehicle or track file
    prior_log_sd: float         # sd of ln(factor) a user's value is typically off by
    bounds: Tuple[float, float]  # factor range searched
    label: str                  # for tables and figures

    @property
    def section(self) -> str:
        """Return the file section: ``contact``, ``bearing``, ``wheelset`` or ``track``."""
        return self.name.split('.')[0]

    @property
    def key(self) -> str:
        """Return the key within its section."""
        return self.name.split('.')[1]


VEHICLE_VALUES = (
    Adjustable('contact.hertz_constant_n_per_m1p5', np.log(1.5), (0.3, 3.0), 'Hertz constant'),
    Adjustable('contact.damping_ns_per_m', np.log(2.0), (0.25, 4.0), 'contact damping'),
    Adjustable('bearing.stiffness_n_per_m', np.log(10.0), (0.1, 10.0), 'bearing stiffness'),
    Adjustable('wheelset.mass_kg', 0.15, (0.6, 1.6), 'wheelset mass'),
)
TRACK_VALUES = (
    Adjustable('track.pad_stiffness_n_per_m', np.log(3.0), (0.1, 10.0), 'pad stiffness'),
    Adjustable('track.ballast_stiffness_n_per_m', np.log(3.0), (0.1, 10.0), 'ballast stiffness'),
    Adjustable('track.pad_damping_ns_per_m', np.log(2.0), (0.2, 5.0), 'pad damping'),
)
_VEHICLE_SECTIONS = {'contact': 'contact', 'bearing': 'bearing', 'wheelset': 'wheelset'}


def value_of(vehicle: Vehicle, track: Optional[Track], item: Adjustable) -> float:
    """Return the value ``item`` names in ``vehicle`` or ``track``."""
    holder = track if item.section == 'track' else getattr(vehicle, _VEHICLE_SECTIONS[
        item.section])
    return float(getattr(holder, item.key))


def adjusted(vehicle: Vehicle, track: Optional[Track],
             factors: Dict[str, float]) -> Tuple[Vehicle, Optional[Track]]:
    """Return ``vehicle`` and ``track`` with each value named in ``factors`` multiplied by it."""
    for name, factor in factors.items():
        vehicle, track = _with_value(vehicle, track, name,
                                     value_of(vehicle, track, _item(name)) * factor)
    return vehicle, track


def _with_value(vehicle: Vehicle, track: Optional[Track], name: str, value: float):
    section, key = name.split('.')
    if section == 'track':
        return vehicle, replace(track, **{key: value})
    attr = _VEHICLE_SECTIONS[section]
    return replace(vehicle, **{attr: replace(getattr(vehicle, attr), **{key: value})}), track


def calibrated_values(vehicle: Vehicle, values: Dict[str, float]) -> Vehicle:
    """Return ``vehicle`` with the adjustable values set to ``values`` (name -> value).

    A calibration found on one run applies to the same coach with another sensor layout: only
    the calibrated values are taken, the rest of the vehicle file stays.
    """
    known = {item.name for item in VEHICLE_VALUES}
    for name, value in values.items():
        if name in known:
            vehicle = _with_value(vehicle, None, name, float(value))[0]
    return vehicle


def _item(name: str) -> Adjustable:
    return next(item for item in VEHICLE_VALUES + TRACK_VALUES if item.name == name)
