"""The validity flags against the simulator's truth: whether the wheel flights are flagged.

``truth/contact_loss.csv`` lists, per wheel, the stretches where the simulator's wheel left
the rail (its nonlinear Hertz contact opened); ``quality.csv`` the stretches where the
estimate does not hold, by rail and reason. Scored per rail:

- ``flights_flagged``: of the truth's contact losses longer than ``MIN_FLIGHT_M`` (2 cm), the
  share lying inside a stretch flagged invalid (any reason) on the wheel's rail;
- ``flight_flagged_without_truth``: the share of the rail's length flagged ``wheel_flight``
  more than ``TOLERANCE_M`` from any truth contact loss of one of its wheels.

And the per-bin standard deviation (``roughness.csv``'s ``<rail>_std_m``) against the error
of the estimate (estimate minus the band-limited truth), over the valid bins outside the
defect zones (:func:`std_coverage`): the shares within one and within 1.96 std, which a
calibrated std puts near 68 % and 95 %.
"""
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..io.csvio import read_quality_csv
from ..model.vehicle import rail_of_wheel

MIN_FLIGHT_M = 0.02
TOLERANCE_M = 0.1       # a flagged flight this close to a true one is that one


def read_contact_loss(path) -> List[Tuple[int, float, float]]:
    """``(wheel, start_m, end_m)`` rows of ``truth/contact_loss.csv``."""
    rows = []
    with open(path, encoding='utf-8') as stream:
        next(stream, None)
        for line in stream:
            cells = line.strip().split(',')
            if len(cells) == 3:
                rows.append((int(cells[0]), float(cells[1]), float(cells[2])))
    return rows


def quality_accuracy(out_dir, truth_dir, span_m: Tuple[float, float],
                     rails: Sequence[str]) -> Optional[Dict]:
    """Score ``out_dir/quality.csv`` against ``truth_dir/contact_loss.csv`` (module doc).

    None if either file is missing (a run before validity flags, an older truth).
    """
    quality_path, loss_path = Path(out_dir) / 'quality.csv', Path(truth_dir) / 'contact_loss.csv'
    if not quality_path.is_file() or not loss_path.is_file():
        return None
    stretches = read_quality_csv(quality_path)
    losses = [(rail_of_wheel(w), a, b) for w, a, b in read_contact_loss(loss_path)
              if span_m[0] <= a and b <= span_m[1]]
    out = {}
    for rail in rails:
        mine = [(a, b) for a, b, r, _ in stretches if r == rail]
        flights = [(a, b) for a, b, r, why in stretches if r == rail and why == 'wheel_flight']
        true = [(a, b) for r, a, b in losses if r == rail]
        long_ones = [(a, b) for a, b in true if b - a > MIN_FLIGHT_M]
        inside = sum(any(lo <= a and b <= hi for lo, hi in mine) for a, b in long_ones)
        out[rail] = {
            'true_flights_longer_than_2cm': len(long_ones),
            'flights_flagged': round(inside / len(long_ones), 3) if long_ones else None,
            'flight_flagged_without_truth': round(
                _length_away(flights, true, TOLERANCE_M) / max(span_m[1] - span_m[0], 1e-9),
                5),
        }
    return out


def _length_away(stretches, truth, tolerance_m: float) -> float:
    """Length of ``stretches`` farther than ``tolerance_m`` from every ``truth`` interval."""
    total = 0.0
    for a, b in stretches:
        x = np.linspace(a, b, max(2, int((b - a) / 0.005) + 1))
        near = np.zeros(len(x), bool)
        for lo, hi in truth:
            near |= (x >= lo - tolerance_m) & (x <= hi + tolerance_m)
        total += (b - a) * float((~near).mean())
    return total


def std_coverage(grid: Dict[str, np.ndarray], band_truth: Dict[str, np.ndarray],
                 exclude: np.ndarray) -> Optional[Dict]:
    """Shares of valid bins whose error lies within 1 and 1.96 std, per rail (module doc).

    ``grid``: ``roughness.csv`` by column; ``band_truth``: each rail's band-limited truth on
    its chainage; ``exclude``: bins left out (the defect zones). None without std columns.
    """
    out = {}
    for rail, truth in band_truth.items():
        std, valid = grid.get(f'{rail}_std_m'), grid.get(f'{rail}_valid')
        if std is None or valid is None:
            return None
        error = grid[f'{rail}_m'] - truth
        ok = (valid == 1) & np.isfinite(error) & np.isfinite(std) & (std > 0) & ~exclude
        if not ok.any():
            continue
        ratio = np.abs(error[ok]) / std[ok]
        out[rail] = {'bins': int(ok.sum()), 'within_1_std': round(float(np.mean(ratio <= 1.0)), 4),
                     'within_1.96_std': round(float(np.mean(ratio <= 1.96)), 4)}
    return out
