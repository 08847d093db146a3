"""How well the detector did against a simulated bag's true defects (``defect_accuracy``).

The true defects are the simulator's own type, :class:`~train_rough_ros.sim.rails.Defect`,
read back from ``truth/defects.csv``; the detections are
:class:`~train_rough_ros.analysis.defects.Defect`.
"""
from typing import List, Optional, Sequence

import numpy as np

from ..checks import check_choice
from ..io.csvio import read_rows
from ..sim.rails import DEFECT_KINDS, Defect, RAILS

MIN_WELD_SEPARABILITY = 6.0
TRUTH_DEFECT_COLUMNS = ('chainage_m', 'rail', 'kind', 'depth_m', 'length_m')


def read_truth_defects(path) -> List[Defect]:
    """Read a simulated bag's ``truth/defects.csv`` (an optional ``peak`` column: true/false)."""
    rows = read_rows(path, required=TRUTH_DEFECT_COLUMNS,
                     numeric=('chainage_m', 'depth_m', 'length_m'))
    return [Defect(chainage_m=row['chainage_m'], depth_m=row['depth_m'],
                   length_m=row['length_m'],
                   rail=check_choice(row['rail'], key=f'defect {i + 1}: rail', source=str(path),
                                     choices=RAILS),
                   kind=check_choice(row['kind'], key=f'defect {i + 1}: kind', source=str(path),
                                     choices=DEFECT_KINDS),
                   peak=str(row.get('peak', '')).lower() in ('true', '1'))
            for i, row in enumerate(rows)]


def match(detections: Sequence, truth: Sequence[Defect], tolerance_m: float = 1.0):
    """Pair detections with true defects (same rail, nearest within ``tolerance_m``).

    Returns ``(pairs, false_alarms, missed)`` with ``pairs`` as (truth, detection) tuples.
    """
    pairs, used = [], set()
    for t in truth:
        candidates = [(abs(d.chainage_m - t.chainage_m), i) for i, d in enumerate(detections)
                      if d.rail == t.rail and i not in used
                      and abs(d.chainage_m - t.chainage_m) <= tolerance_m]
        if candidates:
            _, i = min(candidates)
            used.add(i)
            pairs.append((t, detections[i]))
    false_alarms = [d for i, d in enumerate(detections) if i not in used]
    missed = [t for t in truth if all(t is not p[0] for p in pairs)]
    return pairs, false_alarms, missed


def _described(t: Defect, separability: dict) -> dict:
    row = {'chainage_m': t.chainage_m, 'rail': t.rail, 'kind': t.kind, 'depth_m': t.depth_m,
           'length_m': t.length_m}
    if id(t) in separability:
        row['separability'] = round(separability[id(t)], 2)
    return row


def defect_scores(detections: Sequence, truth: Sequence[Defect], length_m: float,
                  min_squat_length_m: float = 0.0, tolerance_m: float = 1.0,
                  weld_separability: Optional[Sequence[float]] = None,
                  min_weld_separability: float = MIN_WELD_SEPARABILITY) -> dict:
    """Recall per kind, false alarms per km, location and weld-depth errors vs the truth.

    Squats no longer than ``min_squat_length_m`` (``2 v / fs``: shorter than one sample of
    travel each way) are reported but not counted in the squat recall. Likewise welds whose
    best achievable significance against their rail's own random roughness
    (``weld_separability``, one per true weld, from
    :func:`~train_rough_ros.evaluation.accuracy.weld_separability`) is below
    ``min_weld_separability``: an ideal detector set just above the background's maximum over
    a km (4.3-4.7 on these rails; threshold 4.7) finds a weld of 6 nine times in ten (its
    statistic ~ N(d', 1)), one of 4 a quarter of the time. ``weld_recall_all`` counts every
    weld.
    """
    pairs, false_alarms, missed = match(detections, truth, tolerance_m)
    found = {id(t) for t, _ in pairs}

    def recall(items):
        return (sum(id(t) in found for t in items) / len(items)) if items else None
    all_welds = [t for t in truth if t.kind == 'weld']
    if weld_separability is not None and len(weld_separability) != len(all_welds):
        raise ValueError(f'{len(weld_separability)} separabilities for {len(all_welds)} welds')
    separable = dict(zip(map(id, all_welds), weld_separability or ()))
    welds = [t for t in all_welds if separable.get(id(t), np.inf) >= min_weld_separability]
    squats = [t for t in truth if t.kind == 'squat' and t.length_m > min_squat_length_m]
    weld_depth = [d.depth_m / t.depth_m - 1 for t, d in pairs if t.kind == 'weld']
    return {
        'true_defects': len(truth), 'detections': len(detections), 'matched': len(pairs),
        'weld_recall': recall(welds), 'squat_recall': recall(squats),
        'weld_recall_all': recall(all_welds), 'welds_counted': len(welds),
        'min_weld_separability': min_weld_separability if separable else None,
        'squats_counted': len(squats), 'min_squat_length_m': min_squat_length_m,
        'false_alarms': len(false_alarms),
        'false_alarms_per_km': len(false_alarms) / max(length_m, 1.0) * 1000.0,
        'mean_location_error_m': float(np.mean([abs(d.chainage_m - t.chainage_m)
                                                for t, d in pairs])) if pairs else None,
        'weld_depth_errors': [round(e, 3) for e in weld_depth],
        'max_abs_weld_depth_error': float(np.max(np.abs(weld_depth))) if weld_depth else None,
        'missed': [_described(t, separable) for t in missed],
        'kinds_correct': sum(t.kind == d.kind for t, d in pairs),
    }
