"""Track files (``config/tracks/*.yaml``): the track under the wheels, for the filter's model.

``rigid`` (no file) leaves the track out of the model; any other name is a file in
``config/tracks/`` (``ballasted``), or a path to one. A file holds a ``track:`` mapping of the
fields of :class:`train_rough_ros.model.linear.Track`, units in the names. A calibration file
(``train-rough calibrate``) is a track file too: its ``track:`` is the track found
(``rigid``, or the mapping).
"""
from dataclasses import fields
from pathlib import Path
from typing import Optional

from ..checks import check_keys, check_number
from ..errors import UserError
from .linear import Track
from ..paths import config_path
from ..io.yamlio import load_yaml

RIGID = 'rigid'
TRACK_FIELDS = tuple(f.name for f in fields(Track))


def track_names() -> list:
    """Names a track may be given by: ``rigid`` and the files in ``config/tracks/``."""
    return [RIGID] + sorted(p.stem for p in config_path('tracks').glob('*.yaml'))


def track_path(spec: str) -> Path:
    """Return the file ``spec`` names: a path, or a name in ``config/tracks/``."""
    if spec.endswith(('.yaml', '.yml')) or '/' in spec:
        return Path(spec)
    return config_path('tracks', f'{spec}.yaml')


def load_track(spec: str) -> Optional[Track]:
    """Return the track ``spec`` names, or None for ``rigid``; a bad one is a ``UserError``."""
    if spec == RIGID:
        return None
    path = track_path(spec)
    if not path.is_file():
        raise UserError(f"track {spec!r}: no such track file (names: "
                        f"{', '.join(track_names())}; or a path to a .yaml file)")
    data = load_yaml(path)
    if 'calibration' in data and data.get('track') == RIGID:
        return None                     # a calibration file that found the track rigid
    return track_from_dict(data.get('track', data) if isinstance(data, dict) else data, str(path))


def track_from_dict(data, source: str, section: str = 'track') -> Track:
    """Validate a ``track:`` mapping: known names; masses and springs > 0, dampings >= 0.

    The one validation of a :class:`Track`, for track files and for a scenario's ``track:``
    section alike; omitted fields keep their defaults.
    """
    check_keys(data, allowed=TRACK_FIELDS, source=source, section=section, noun='parameter')
    return Track(**{name: check_number(value, key=f'{section}.{name}', source=source, low=0.0,
                                       low_open='damping' not in name)
                    for name, value in data.items()})
