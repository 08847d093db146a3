"""How well the detector did against a simulated bag's true defects (``defect_accuracy``).

The true defects are the simulator's own type, :class:`~train_rough_ros.sim.rails.Defect`,
read back from ``truth/defects.csv``; the detections are
:class:`~train_rough_ros.analysis.defects.Defect`. Welds and squats are scored against
``truth/defects.csv``, voided sleepers (detections of kind ``void``) against the voids of
``truth/scenario.yaml`` (``track_variation.voids``): :func:`void_scores`.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from ..checks import check_choice, check_number, fail
from ..io.csvio import read_rows
from ..io.yamlio import load_yaml
from ..sim.rails import DEFECT_KINDS, Defect, RAILS
from ..sim.track_line import Void, void_span_m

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
                  min_weld_separability: float = MIN_WELD_SEPARABILITY,
                  voids: Optional[Sequence['TrueVoid']] = None,
                  rails: Sequence[str] = RAILS) -> dict:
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
    With ``voids`` (the true voids, :func:`read_truth_voids`), the detections of kind
    ``void`` are scored against them on each of ``rails`` (:func:`void_scores`, the entry
    ``voids``); the other scores leave them out either way. Only the true defects of ``rails``
    (the rails estimated) are scored: with one side instrumented, the other rail's defects
    are nobody's to find.
    """
    if voids is not None:
        void_part = void_scores(detections, voids, length_m, rails)
    detections = [d for d in detections if d.kind != 'void']
    all_welds = [t for t in truth if t.kind == 'weld']
    if weld_separability is not None and len(weld_separability) != len(all_welds):
        raise ValueError(f'{len(weld_separability)} separabilities for {len(all_welds)} welds')
    separable = dict(zip(map(id, all_welds), weld_separability or ()))
    truth = [t for t in truth if t.rail in rails]
    pairs, false_alarms, missed = match(detections, truth, tolerance_m)
    found = {id(t) for t, _ in pairs}

    def recall(items):
        return (sum(id(t) in found for t in items) / len(items)) if items else None
    all_welds = [t for t in truth if t.kind == 'weld']
    welds = [t for t in all_welds if separable.get(id(t), np.inf) >= min_weld_separability]
    squats = [t for t in truth if t.kind == 'squat' and t.length_m > min_squat_length_m]
    weld_depth = [d.depth_m / t.depth_m - 1 for t, d in pairs if t.kind == 'weld']
    scores = {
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
    if voids is not None:
        scores['voids'] = void_part
    return scores


@dataclass(frozen=True)
class TrueVoid:
    """A simulated void: the centre of its voided spans, their count, their support factor."""

    centre_m: float
    sleepers: int
    factor: float
    length_m: float


def read_truth_voids(path) -> List[TrueVoid]:
    """Read the voids of a simulated bag's ``truth/scenario.yaml`` (none if it has none).

    Each lies where :func:`~train_rough_ros.sim.track_line.void_span_m` puts its spans (the
    sleepers from the one nearest its ``chainage_m``, at the scenario's spacing and phase); a
    bag without the file (made before voids were simulated) has none.
    """
    path = Path(path)
    if not path.is_file():
        return []
    variation = (load_yaml(path) or {}).get('track_variation') or {}
    if not isinstance(variation, dict):
        fail(str(path), 'track_variation', 'must be a mapping')
    entries = variation.get('voids') or []
    if not entries:
        return []
    spacing = check_number(variation.get('sleeper_spacing_m'), key='sleeper_spacing_m',
                           source=str(path), low=0.0, low_open=True)
    phase = check_number(variation.get('sleeper_phase_m', 0.0), key='sleeper_phase_m',
                         source=str(path))
    out = []
    for i, entry in enumerate(entries):
        key = f'track_variation.voids[{i}]'
        if not isinstance(entry, dict) or 'chainage_m' not in entry:
            fail(str(path), key, 'needs a chainage_m')
        void = Void(check_number(entry['chainage_m'], key=f'{key}.chainage_m', source=str(path)),
                    int(check_number(entry.get('sleepers', 1), key=f'{key}.sleepers',
                                     source=str(path), low=1, integer=True)),
                    check_number(entry.get('factor', 0.1), key=f'{key}.factor',
                                 source=str(path), low=0.0, high=1.0))
        start, end = void_span_m(void, spacing, phase)
        out.append(TrueVoid(0.5 * (start + end), void.sleepers, void.factor, end - start))
    return out


def void_scores(detections: Sequence, truth: Sequence[TrueVoid], length_m: float,
                rails: Sequence[str] = RAILS, tolerance_m: float = 1.0,
                count_tolerance: int = 1) -> dict:
    """Voids found (within ``tolerance_m`` of the true centre), counted, and false voids.

    A simulated void lowers the support under both rails: it is looked for on each of
    ``rails``, the nearest unused detection of kind ``void`` on that rail within
    ``tolerance_m`` of its centre; counted right if its ``sleepers`` are within
    ``count_tolerance``. The void detections left are false voids, per km of track (both
    rails together).
    """
    found = [d for d in detections if d.kind == 'void']
    used, rows = set(), []
    for t in truth:
        for rail in rails:
            near = [(abs(d.chainage_m - t.centre_m), i) for i, d in enumerate(found)
                    if d.rail == rail and i not in used
                    and abs(d.chainage_m - t.centre_m) <= tolerance_m]
            row = {'centre_m': round(t.centre_m, 3), 'rail': rail, 'sleepers': t.sleepers,
                   'factor': t.factor, 'found': bool(near)}
            if near:
                _, i = min(near)
                used.add(i)
                row.update(location_error_m=round(found[i].chainage_m - t.centre_m, 3),
                           sleepers_found=found[i].sleepers,
                           counted=abs(found[i].sleepers - t.sleepers) <= count_tolerance)
            rows.append(row)
    hits = [r for r in rows if r['found']]
    false = [d for i, d in enumerate(found) if i not in used]
    return {
        'true_voids': len(truth), 'rails': list(rails), 'void_detections': len(found),
        'found': len(hits), 'expected': len(rows),
        'recall': len(hits) / len(rows) if rows else None,
        'counted_right': sum(r['counted'] for r in hits),
        'count_exact': sum(r['sleepers_found'] == r['sleepers'] for r in hits),
        'max_abs_location_error_m': max((abs(r['location_error_m']) for r in hits),
                                        default=None),
        'false_voids': len(false),
        'false_voids_per_km': len(false) / max(length_m, 1.0) * 1000.0,
        'false': [{'chainage_m': d.chainage_m, 'rail': d.rail, 'sleepers': d.sleepers}
                  for d in false],
        'per_void': rows,
    }


def format_void_scores(scores: Optional[dict]) -> List[str]:
    """Describe :func:`void_scores` in a line or two (nothing without voids, true or found)."""
    if not scores or not (scores['true_voids'] or scores['void_detections']):
        return []
    lines = [f"voids vs truth: {scores['found']}/{scores['expected']} found (each void on each "
             f"rail), {scores['counted_right']} counted within +-1 sleeper "
             f"({scores['count_exact']} exactly), {scores['false_voids']} false "
             f"({scores['false_voids_per_km']:.2f}/km)"]
    missed = [r for r in scores['per_void'] if not r['found']]
    if missed:
        lines.append('  missed voids: ' + ', '.join(
            f"{r['sleepers']} sleeper(s) x{r['factor']:g} at {r['centre_m']:.1f} m "
            f"({r['rail']})" for r in missed))
    return lines
