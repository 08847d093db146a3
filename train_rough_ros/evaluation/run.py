"""The evaluation step: a processed run's outputs against its simulated bag's ``truth/``.

Apart from the product path (``process`` estimates and writes; this reads what it wrote):
``roughness.csv``, ``defects.csv`` and ``summary.json`` (band, sampling rate, top speed) of
``OUT_DIR`` and ``truth/contact_roughness.csv`` and ``truth/defects.csv`` of the bag. It adds
``accuracy`` and ``defect_accuracy`` (and, with a ``truth/track.csv``, ``support_accuracy``:
:mod:`.support_accuracy`; with ``quality.csv`` and ``truth/contact_loss.csv``,
``quality_accuracy``: :mod:`.quality_accuracy`; with ``truth/wheels.csv``,
``wheel_accuracy``: :mod:`.wheel_accuracy`) to ``summary.json`` and, if asked, draws
``roughness.png`` again with the truth beside the estimate. ``process`` runs it when the bag
has a ``truth/``; ``train-rough evaluate OUT_DIR BAG_DIR`` runs it on its own.
"""
import json
import os
from pathlib import Path
from typing import Dict, List

import numpy as np

from ..analysis.defects import defect_zones, read_defects_csv
from ..analysis.overview import overview_of
from ..errors import UserError
from ..estimation.binning import bandpass_taps
from ..io.csvio import RAILS, read_quality_csv
from .accuracy import band_limited_truth, compare, load_profile_csv, weld_separability
from .defect_accuracy import (defect_scores, format_void_scores, read_truth_defects,
                              read_truth_voids)
from .quality_accuracy import quality_accuracy, std_coverage
from .support_accuracy import format_support_accuracy, support_accuracy
from .wheel_accuracy import wheel_accuracy

TRUTH_FILES = ('contact_roughness.csv', 'defects.csv')


def _load_summary(out_dir: Path) -> Dict:
    path = out_dir / 'summary.json'
    if not path.is_file():
        raise UserError(f'{out_dir}: no summary.json (run `train-rough process` first)')
    try:
        return json.loads(path.read_text(encoding='utf-8'))
    except ValueError as exc:
        raise UserError(f'{path}: not valid JSON ({exc})') from None


def _write_summary(out_dir: Path, summary: Dict) -> None:
    """Write ``summary.json`` whole or not at all (a temporary file moved in place)."""
    path = out_dir / 'summary.json'
    partial = path.with_name(path.name + '.partial')
    with open(partial, 'w', encoding='utf-8') as stream:
        json.dump(summary, stream, indent=2, default=float)
    os.replace(partial, path)


def evaluate_outputs(out_dir, truth_dir, figure: bool = False) -> Dict:
    """Score ``out_dir``'s outputs against ``truth_dir``: ``{accuracy, defect_accuracy}``.

    Both are also written into ``out_dir/summary.json``; with ``figure``, ``roughness.png`` is
    drawn again with the truth (the zooms at the same defects as the estimate's).
    """
    out_dir, truth_dir = Path(out_dir), Path(truth_dir)
    missing = [name for name in TRUTH_FILES if not (truth_dir / name).is_file()]
    if missing:
        raise UserError(f'{truth_dir}: no {missing[0]} (only a simulated bag has a truth)')
    summary = _load_summary(out_dir)
    for key in ('identifiable_band_m', 'sampling_rate_hz'):
        if key not in summary:
            raise UserError(f'{out_dir / "summary.json"}: no {key!r} (not written by process)')
    shortest, longest = summary['identifiable_band_m']
    grid = load_profile_csv(out_dir / 'roughness.csv')
    severe_depth_m = summary.get('detector', {}).get('severe_depth_m')
    detections = (read_defects_csv(out_dir / 'defects.csv', severe_depth_m)
                  if severe_depth_m else read_defects_csv(out_dir / 'defects.csv'))
    truth = load_profile_csv(truth_dir / 'contact_roughness.csv')
    true_defects = read_truth_defects(truth_dir / 'defects.csv')
    x = grid['chainage_m']
    if len(x) < 2:
        raise UserError(f'{out_dir / "roughness.csv"}: fewer than 2 rows, nothing to compare')
    # The random roughness's spectrum is judged with every defect bridged, found or not: a
    # squat the detector missed would otherwise stand in both profiles.
    known = defect_zones(x, detections) | defect_zones(x, true_defects)
    speed_mps = summary.get('max_speed_mps')
    welds = [d for d in true_defects if d.kind == 'weld']
    result = {
        'accuracy': compare(grid, truth, shortest, longest, exclude=known),
        'defect_accuracy': defect_scores(
            detections, true_defects, float(x[-1] - x[0]),
            min_squat_length_m=2 * speed_mps / summary['sampling_rate_hz'] if speed_mps else 0.0,
            weld_separability=weld_separability(truth, welds, shortest, longest),
            voids=read_truth_voids(truth_dir / 'scenario.yaml'),
            rails=summary.get('rails', RAILS)),
    }
    # The sleeper line per section against the truth's track (a bag with truth/track.csv).
    support = support_accuracy(out_dir, truth_dir, summary, (float(x[0]), float(x[-1])))
    if support is not None:
        result['support_accuracy'] = support
    result.update(_honesty(out_dir, truth_dir, summary, grid, truth, known))
    wheels = wheel_accuracy(out_dir, truth_dir, shortest)      # a bag with wheels in truth/
    if wheels:
        result['wheel_accuracy'] = wheels
    zones = summary.get('track_changes')
    if zones:
        # Where the track differs from the calibrated model (flagged): judged without it too.
        flagged = np.zeros(len(x), dtype=bool)
        for zone in zones:
            flagged |= (x >= zone['from_m']) & (x < zone['to_m'])
        result['accuracy_outside_track_changes'] = compare(
            grid, truth, shortest, longest, exclude=known | flagged)
    summary.update(result)
    _write_summary(out_dir, summary)
    if figure:
        _draw(out_dir, summary, grid, truth, detections, true_defects)
    return result


def _honesty(out_dir: Path, truth_dir: Path, summary: Dict, grid, truth, known) -> Dict:
    """Judge the validity and the std against the truth: flights, coverage, accuracy there."""
    x = grid['chainage_m']
    shortest, longest = summary['identifiable_band_m']
    rails = [r for r in summary.get('rails', RAILS) if f'{r}_m' in grid]
    out = {}
    flights = quality_accuracy(out_dir, truth_dir, (float(x[0]), float(x[-1])), rails)
    if flights is not None:
        out['quality_accuracy'] = flights
    invalid = np.zeros(len(x), dtype=bool)
    for rail in rails:
        if f'{rail}_valid' in grid:
            invalid |= grid[f'{rail}_valid'] == 0
    if invalid.any():
        # Judged where the output says it holds: its invalid stretches bridged as defects are.
        out['accuracy_valid'] = compare(grid, truth, shortest, longest, exclude=known | invalid)
    taps = bandpass_taps(float(x[1] - x[0]), longest, shortest)
    coverage = std_coverage(grid, {r: band_limited_truth(truth, x, r, taps) for r in rails},
                            known)
    if coverage is not None:
        out['uncertainty_coverage'] = coverage
    return out


def _draw(out_dir: Path, summary: Dict, grid, truth, detections, true_defects) -> None:
    """``roughness.png`` with the band-limited truth beside the estimate."""
    from ..app.figures import roughness_figure, TruthOverlay
    x = grid['chainage_m']
    bin_m = float(summary.get('params', {}).get('bin_m') or (x[1] - x[0]))
    shortest, longest = summary['identifiable_band_m']
    taps = bandpass_taps(bin_m, longest, shortest)
    rails = [r for r in summary.get('rails', RAILS) if f'{r}_m' in grid]
    estimate = overview_of(x, {r: grid[f'{r}_m'] for r in rails}, detections, bin_m)
    reference = overview_of(x, {r: band_limited_truth(truth, x, r, taps) for r in rails},
                            detections, bin_m)
    stds = {r: grid[f'{r}_std_m'] for r in rails if f'{r}_std_m' in grid}
    quality = out_dir / 'quality.csv'
    roughness_figure(estimate, detections, summary, out_dir / 'roughness.png',
                     truth=TruthOverlay(reference, true_defects),
                     stretches=read_quality_csv(quality) if quality.is_file() else (),
                     std=overview_of(x, stds, [], bin_m) if stds else None)


def format_evaluation(result: Dict) -> List[str]:
    """Describe the evaluation in a few lines (``accuracy``, ``defect_accuracy``)."""
    lines = []
    for rail, acc in result.get('accuracy', {}).items():
        lines.append(f"{rail} rail vs truth: correlation {acc['correlation']:.3f} "
                     f"({acc['correlation_outside_defects']:.3f} outside defects), "
                     f"1/3-octave levels within {acc['max_abs_level_error_db']:.1f} dB "
                     f"({len(acc['bands_m'])} bands)")
    for rail, acc in result.get('accuracy_valid', {}).items():
        lines.append(f"{rail} rail vs truth where valid: correlation "
                     f"{acc['correlation_outside_defects']:.3f}, 1/3-octave levels within "
                     f"{acc['max_abs_level_error_db']:.1f} dB")
    for rail, c in (result.get('uncertainty_coverage') or {}).items():
        lines.append(f"{rail} rail std: {100 * c['within_1_std']:.0f} % of valid bins within 1 "
                     f"std, {100 * c['within_1.96_std']:.0f} % within 1.96 (calibrated: 68, 95)")
    lines += format_support_accuracy(result.get('support_accuracy'))
    d = result.get('defect_accuracy')
    if d is None:
        return lines
    lines.append(f"defects vs truth: {d['matched']}/{d['true_defects']} found, "
                 f"{d['false_alarms']} false alarms, mean location error "
                 f"{(d['mean_location_error_m'] or 0) * 100:.1f} cm")
    lines += format_void_scores(d.get('voids'))
    for m in d['missed']:
        why = (f", separability {m['separability']:.1f} (< {d['min_weld_separability']:g}: "
               'within the rail\'s own roughness)' if 'separability' in m
               and m['separability'] < (d['min_weld_separability'] or 0) else '')
        if m['kind'] == 'squat' and m['length_m'] <= d['min_squat_length_m']:
            why = (f", not longer than 2 v/fs = {d['min_squat_length_m'] * 100:.0f} cm "
                   '(below what the sampling resolves)')
        lines.append(f"  missed: {m['kind']} at {m['chainage_m']:.1f} m, {m['rail']} rail, "
                     f"{m['depth_m'] * 1e3:.2f} mm over {m['length_m']:.2f} m{why}")
    return lines
