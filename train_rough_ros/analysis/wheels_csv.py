"""Each wheel's condition as files: ``wheels.csv`` and ``wheel_flats.csv`` (issue #16).

``wheels.csv``, one row per instrumented wheel::

    wheel,name,rail,detected,circumference_m,circumference_std_m,circumference_vs_nominal_pct,
    revolutions,polygon_order,polygon_amplitude_m,polygon_prominence,polygon_found,flats,
    worst_band_above_limit_db,L_<band>_db...

``wheel`` is the input wheel index (0..7: w1 left, w1 right, w2 left, ...), ``name`` as
``w3_left``; ``detected`` 0 where no periodic part stood out (the circumference is then the
vehicle file's, ``circumference_std_m`` empty); the levels (dB re 1 um) are NaN in the bands
the data do not resolve; ``worst_band_above_limit_db`` the largest excess over the ISO 3095
reference in a resolved band. ``wheel_flats.csv``, one row per flat::

    wheel,name,rail,position_m,chainage_m,depth_m,length_m,impact_m,significance

``position_m`` along the circumference from the profile's phase 0, ``chainage_m`` one of its
strikes (then every circumference), ``impact_m`` its dip in the band-limited profile.
"""
import csv
import math
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

from ..io.csvio import read_rows
from ..model.vehicle import rail_of_wheel
from .spectra import format_wavelength
from .wheel_condition import WheelCondition

WHEEL_FIELDS = ('wheel', 'name', 'rail', 'detected', 'circumference_m', 'circumference_std_m',
                'circumference_vs_nominal_pct', 'revolutions', 'polygon_order',
                'polygon_amplitude_m', 'polygon_prominence', 'polygon_found', 'flats',
                'worst_band_above_limit_db')
FLAT_FIELDS = ('wheel', 'name', 'rail', 'position_m', 'chainage_m', 'depth_m', 'length_m',
               'impact_m', 'significance')


def wheel_name(wheel: int) -> str:
    """Return the name of input wheel ``wheel``: ``w<wheelset>_<rail>`` (``w1_left``)."""
    return f'w{wheel // 2 + 1}_{rail_of_wheel(wheel)}'


def band_label(centre_m: float) -> str:
    """Return a band's column name, as ``sections.csv`` names it (``L_16cm_db``)."""
    return f"L_{format_wavelength(centre_m).replace(' ', '')}_db"


def worst_excess_db(condition: WheelCondition) -> float:
    """Largest level above the ISO 3095 reference over the resolved bands (NaN: none)."""
    excess = condition.band_levels_db - condition.limit_db
    excess = excess[condition.resolved & np.isfinite(excess)]
    return float(excess.max()) if len(excess) else float('nan')


def _number(value: float, digits: int = 4) -> str:
    return '' if value is None or not math.isfinite(value) else f'{value:.{digits}g}'


def _bands(conditions: Sequence[Tuple[int, object, WheelCondition]]) -> List[float]:
    """Return the band centres of all wheels, longest first (one column each)."""
    labels: Dict[str, float] = {}
    for _, _, condition in conditions:
        for centre in condition.band_centres_m:
            labels.setdefault(band_label(centre), float(centre))
    return sorted(labels.values(), reverse=True)


def write_wheels_csv(path, conditions: Sequence[Tuple[int, object, WheelCondition]],
                     nominal_circumference_m: float) -> None:
    """Write ``wheels.csv`` from ``(wheel, WheelEstimate, WheelCondition)`` triples."""
    bands = _bands(conditions)
    with open(Path(path), 'w', encoding='utf-8', newline='') as stream:
        out = csv.writer(stream, lineterminator='\n')
        out.writerow(WHEEL_FIELDS + tuple(band_label(b) for b in bands))
        for wheel, estimate, condition in conditions:
            levels = {band_label(c): level for c, level, ok in zip(
                condition.band_centres_m, condition.band_levels_db, condition.resolved) if ok}
            c_m = condition.circumference_m
            out.writerow([
                wheel, wheel_name(wheel), rail_of_wheel(wheel), int(estimate.detected),
                f'{c_m:.6f}', _number(estimate.circumference_std_m if estimate.detected
                                      else float('nan'), 3),
                f'{100 * (c_m / nominal_circumference_m - 1):.4f}',
                f'{estimate.revolutions:.1f}', condition.polygon_order,
                _number(condition.polygon_amplitude_m), _number(condition.polygon_prominence, 3),
                int(condition.polygon_found), len(condition.flats),
                _number(worst_excess_db(condition), 3)]
                + [_number(levels.get(band_label(b), float('nan')), 4) for b in bands])


def write_wheel_flats_csv(path, conditions: Sequence[Tuple[int, object, WheelCondition]]) -> None:
    """Write ``wheel_flats.csv``: every flat found, wheel by wheel."""
    with open(Path(path), 'w', encoding='utf-8', newline='') as stream:
        out = csv.writer(stream, lineterminator='\n')
        out.writerow(FLAT_FIELDS)
        for wheel, _, condition in conditions:
            for flat in condition.flats:
                out.writerow([wheel, wheel_name(wheel), rail_of_wheel(wheel),
                              f'{flat.position_m:.4f}', f'{flat.chainage_m:.3f}',
                              f'{flat.depth_m:.4e}', f'{flat.length_m:.4f}',
                              f'{flat.impact_m:.4e}', f'{flat.significance:.2f}'])


def read_wheels_csv(path) -> List[Dict[str, object]]:
    """Read ``wheels.csv`` (or ``wheel_flats.csv``) back: one dict per row, numbers as float.

    Through :func:`~train_rough_ros.io.csvio.read_rows`: a bad cell is a one-line error.
    """
    with open(Path(path), encoding='utf-8') as stream:
        header = [name.strip() for name in stream.readline().split(',')]
    text = ('name', 'rail')
    return read_rows(path, required=('wheel',) + text,
                     numeric=[name for name in header if name and name not in text])
