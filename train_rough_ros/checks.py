"""Validation of user-given values: numbers with units and ranges, choices, mapping keys.

Every parameter file (vehicle, estimator, detector, track, scenario) and the node's ROS
parameters check their values with these helpers, so that every mistake is one
:class:`~train_rough_ros.errors.UserError` line naming the file (``source``) and the key, in
one wording: ``coach.yaml: car_body.mass_kg: must be > 0, got -1``.
"""
import math
from typing import Iterable, Optional, Sequence

from .errors import UserError


def fail(source: str, key: str, problem: str):
    """Raise the one-line ``UserError`` ``"{source}: {key}: {problem}"`` (no key: no key part)."""
    raise UserError(f'{source}: {key}: {problem}' if key else f'{source}: {problem}')


def _range_text(low: Optional[float], high: Optional[float], low_open: bool,
                integer: bool = False) -> str:
    """Describe the allowed range: ``> 0``, ``>= 0``, ``<= 1``, ``within 500..10000``, ``1..4``."""
    if low is not None and high is not None and not low_open:
        return f'{low:g}..{high:g}' if integer else f'within {low:g}..{high:g}'
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f'<= {high:g}')
    return ' and '.join(parts)


def check_number(value, *, key: str, source: str, low: Optional[float] = None,
                 high: Optional[float] = None, low_open: bool = False,
                 integer: bool = False) -> float:
    """Return ``value`` as a finite number in ``[low, high]`` (``(low, high]`` if ``low_open``).

    Accepts ints, floats and strings that spell a number (a ROS parameter typed as text);
    rejects booleans (YAML ``yes``), other strings, NaN and infinities. With ``integer`` the
    value must be whole and an ``int`` is returned. Any problem raises one ``UserError`` line,
    e.g. ``coach.yaml: car_body.mass_kg: must be a number > 0, got 'abc'``.
    """
    wanted = ('an integer' if integer else 'a number')
    bounds = _range_text(low, high, low_open, integer)
    if isinstance(value, bool):
        fail(source, key, f'must be {wanted}{" " + bounds if bounds else ""}, got {value!r}')
    number = value
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            number = None
    if not isinstance(number, (int, float)):
        fail(source, key, f'must be {wanted}{" " + bounds if bounds else ""}, got {value!r}')
    number = float(number)
    if not math.isfinite(number):
        fail(source, key, f'must be finite, got {value!r}')
    if integer and not number.is_integer():
        fail(source, key, f'must be an integer, got {value!r}')
    too_low = low is not None and (number <= low if low_open else number < low)
    if too_low or (high is not None and number > high):
        fail(source, key, f'must be {bounds}, got {number:g}')
    return int(number) if integer else number


def check_bool(value, *, key: str, source: str) -> bool:
    """Return ``value`` if it is a boolean (YAML ``true``/``false``), else a ``UserError``."""
    if not isinstance(value, bool):
        fail(source, key, f'must be true or false, got {value!r}')
    return value


def check_choice(value, *, key: str, source: str, choices: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``choices``; the message lists them all."""
    if isinstance(value, str) and value in choices:
        return value
    quoted = [repr(c) for c in choices]
    allowed = ' or '.join(quoted) if len(quoted) <= 2 else 'one of ' + ', '.join(quoted)
    fail(source, key, f'must be {allowed}, got {value!r}')


def check_keys(data, *, allowed: Iterable[str], required: Iterable[str] = (), source: str,
               section: str = '', noun: str = 'key') -> dict:
    """Check that ``data`` is a mapping with only ``allowed`` keys and every ``required`` one.

    ``section`` (e.g. ``car_body``) prefixes the key in messages (``car_body.mass_lb``);
    ``noun`` names what a key is (``key``, ``parameter``). An unknown key lists the allowed
    ones, in their given order. Returns ``data``.
    """
    allowed = list(allowed)
    if not isinstance(data, dict):
        fail(source, section, 'expected a mapping')
    prefix = f'{section}.' if section else ''
    for name in data:
        if name not in allowed:
            fail(source, f'{prefix}{name}', f'unknown {noun} (allowed: {", ".join(allowed)})')
    for name in required:
        if name not in data:
            fail(source, f'{prefix}{name}', 'missing')
    return data
