"""The wheels' condition against the simulator's wheel truth (issue #16).

Reads ``OUT/wheels.csv`` and ``OUT/wheel_flats.csv`` (``process``) and the bag's
``truth/wheels.csv``, ``wheel_profiles.csv``, ``wheel_flats.csv``
(:func:`~train_rough_ros.sim.wheels.read_wheel_truth`). Per instrumented wheel:

- ``circumference_error_pct``: the estimate against the true ``2 pi R_w``;
- ``polygon_order`` found against the truth's most prominent order 6..20 (orders 1..5 hold
  the filter's drift, :mod:`~train_rough_ros.estimation.wheels`);
- ``band_error_db``: each resolved 1/3-octave band's level against the truth's, computed the
  same way (:func:`~train_rough_ros.analysis.wheel_condition.band_levels`) from the harmonics
  of the profile the contact sees (``contact_m``);
- flats: each true flat found on its wheel (a reported strike within ``FLAT_TOLERANCE_M``
  of a true strike, modulo the circumference), and the flats reported where there is none.
"""
from pathlib import Path
from types import SimpleNamespace
from typing import Dict, List

import numpy as np

from ..analysis.wheel_condition import band_levels
from ..analysis.wheels_csv import band_label, read_wheels_csv
from ..sim.wheels import read_wheel_truth

FLAT_TOLERANCE_M = 0.05
MIN_TRUTH_ORDER = 6


def _truth_estimate(truth) -> SimpleNamespace:
    """Return the true contact profile as a noise-free estimate (its harmonics' amplitudes)."""
    n = len(truth.contact_m)
    amplitude = 2 * np.abs(np.fft.rfft(truth.contact_m - truth.contact_m.mean())) / n
    return SimpleNamespace(circumference_m=truth.circumference_m,
                           harmonic_amplitude_m=amplitude,
                           harmonic_std_m=np.zeros(len(amplitude)))


def _flat_found(flat: Dict, found: List[Dict], circumference_m: float) -> bool:
    for f in found:
        d = (f['chainage_m'] - flat['first_strike_chainage_m']) % circumference_m
        if min(d, circumference_m - d) <= FLAT_TOLERANCE_M:
            return True
    return False


def wheel_accuracy(out_dir, truth_dir, shortest_m: float) -> Dict:
    """Score the run's wheels (see module docstring); empty without a wheel truth."""
    out_dir, truth_dir = Path(out_dir), Path(truth_dir)
    truths = {t.wheel: t for t in read_wheel_truth(truth_dir)}
    if not truths or not (out_dir / 'wheels.csv').is_file():
        return {}
    flats = read_wheels_csv(out_dir / 'wheel_flats.csv') \
        if (out_dir / 'wheel_flats.csv').is_file() else []
    per_wheel, missed, false_flats = {}, 0, 0
    for row in read_wheels_csv(out_dir / 'wheels.csv'):
        truth = truths[int(row['wheel'])]
        centres, levels, _, resolved = band_levels(_truth_estimate(truth), shortest_m)
        errors = {band_label(c): round(row.get(band_label(c), np.nan) - level, 2)
                  for c, level, ok in zip(centres, levels, resolved)
                  if ok and np.isfinite(row.get(band_label(c), np.nan))}
        found = [f for f in flats if int(f['wheel']) == truth.wheel]
        hits = [_flat_found(f, found, truth.circumference_m) for f in truth.flats]
        missed += hits.count(False)
        false_flats += max(0, len(found) - hits.count(True))
        order, _ = truth.dominant_harmonic(max_order=20, min_order=MIN_TRUTH_ORDER)
        per_wheel[row['name']] = {
            'circumference_error_pct': round(
                100 * (row['circumference_m'] / truth.circumference_m - 1), 4),
            'polygon_order': int(row['polygon_order']) if row['polygon_found'] else None,
            'truth_polygon_order': int(order),
            'band_error_db': errors,
            'max_abs_band_error_db': max((abs(e) for e in errors.values()), default=None),
            'flats_true': len(truth.flats), 'flats_found': hits.count(True)}
    return {'wheels': per_wheel, 'flats_missed': missed, 'false_flats': false_flats}
