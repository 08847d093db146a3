"""The support condition against a simulated bag's track (``support_accuracy``).

Each section's sleeper line in ``sections.csv`` (``sleeper_spacing_m``, ``sleeper_line_um``:
the rms of the line's fundamental as an equivalent rail displacement, eq. 4 of
:mod:`~train_rough_ros.estimation.sleepers`) is compared with the truth's equivalent, from
the simulator's ``truth/track.csv`` (the pad and ballast stiffness under the wheel along the
line), ``truth/vehicle.yaml`` and ``truth/scenario.yaml`` (the true sleeper spacing):

    a_true = F(v / d) * A_1[x -> P0 (1 / k_pad(x) + 1 / k_ballast(x))]                (1)

- ``A_1`` the rms amplitude of the fundamental at the true spacing ``d`` over the section's
  stretch of ``track.csv`` (:func:`~train_rough_ros.estimation.sleepers.
  periodic_amplitude_m`, the least-squares ``a cos + b sin`` over the stretch, as an rms):
  the quasi-static line, the wheel's static sinking on the varying support;
- ``P0`` the mean static wheel load of the simulated vehicle
  (:func:`~train_rough_ros.model.linear.static_wheel_loads_n` of ``truth/vehicle.yaml``);
- ``F`` the dynamic factor of the filter's own track model at the sleeper-passing frequency
  (:func:`~train_rough_ros.estimation.sleepers.pad_line_factor`: what the filter, inverting
  through its track, reports for a free rail displacement; 1 for a rigid model), the track the
  run was processed with (``summary.json: track``, a calibration file in the output folder
  included);
- ``v`` the section's mean speed, from the bag's odometry placed on the chainage as the
  estimator does (``start_chainage_m + distance / (1 + odometry_scale_error)``), averaged over
  the section's chainage; ``summary.json: max_speed_mps`` if the bag cannot be read.

Per section and rail the line error is ``20 log10(a_est / a_true)`` (dB) and the spacing
error ``100 (d_est / d - 1)`` (%). Sections overlapping a flagged track change (``sections.
csv: track_flag``, or ``summary.json: track_changes``) are reported apart: the filter's
track model does not hold there, nor ``F``. Only sections of which at least
:data:`MIN_COVERAGE` lies within the estimate are compared.
"""
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import UserError
from ..estimation.sleepers import pad_line_factor, periodic_amplitude_m, static_deflection_m
from ..io.csvio import read_columns, read_rows
from ..io.yamlio import load_yaml
from ..model.linear import static_wheel_loads_n
from ..model.track_file import load_track
from ..model.vehicle import load_vehicle

TRACK_COLUMNS = ('chainage_m', 'pad_stiffness_n_per_m', 'ballast_stiffness_n_per_m')
SLEEPER_COLUMNS = ('section_start_m', 'sleeper_spacing_m', 'sleeper_line_um')
MIN_COVERAGE = 0.5            # a section is compared if this much of it holds estimate bins
MIN_TRUE_VARIATION = 0.01     # the truth has a line if its support varies by 1 % (eq. 4)


def truth_line_m(chainage_m: np.ndarray, pad_n_per_m: np.ndarray, ballast_n_per_m: np.ndarray,
                 wheel_load_n: float, spacing_m: float,
                 factor: float = 1.0) -> Tuple[float, float]:
    """Return eq. (1)'s ``a_true`` over a stretch of track, and its support variation.

    The variation is eq. 4 of :mod:`~train_rough_ros.estimation.sleepers` on the truth's own
    track: ``eps = sqrt(2) A_1 / mean(u)``, ``u`` the static deflection along the stretch.
    """
    deflection = static_deflection_m(wheel_load_n, pad_n_per_m, ballast_n_per_m)
    quasi_static = periodic_amplitude_m(chainage_m, deflection, spacing_m)
    variation = math.sqrt(2.0) * quasi_static / float(np.mean(deflection))
    return factor * quasi_static, variation


def line_error_db(estimate_m: float, truth_m: float) -> Optional[float]:
    """Return ``20 log10(estimate / truth)`` (dB); None unless both are finite and positive."""
    if not (np.isfinite(estimate_m) and np.isfinite(truth_m)) or estimate_m <= 0 \
            or truth_m <= 0:
        return None
    return 20.0 * math.log10(estimate_m / truth_m)


def flagged_sections(starts_m: Sequence[float], section_m: float, zones: Sequence[Dict],
                     flags: Dict[float, bool]) -> List[bool]:
    """Return per section whether a flagged track change overlaps it (CSV flag or zone)."""
    return [bool(flags.get(round(a, 3))) or any(z['from_m'] < a + section_m and z['to_m'] > a
                                                for z in zones) for a in starts_m]


def section_speeds_mps(bag_dir: Path, summary: Dict, starts_m: Sequence[float],
                       section_m: float) -> Tuple[List[float], str]:
    """Return each section's mean speed and where it came from (``odometry``, ``max_speed``).

    The odometry's speed placed on the chainage (module doc), averaged over a 1 m grid of each
    section; a section the odometry does not reach, or a bag that cannot be read, takes
    ``summary.json: max_speed_mps``.
    """
    fallback = float(summary.get('max_speed_mps') or np.nan)
    try:
        distance_m, speed_mps = _odometry(bag_dir)
    except (UserError, OSError, ValueError):
        return [fallback] * len(starts_m), 'max_speed_mps'
    params = summary.get('params', {})
    chainage_m = (float(params.get('start_chainage_m') or 0.0)
                  + distance_m / (1.0 + float(summary.get('odometry_scale_error') or 0.0)))
    order = np.argsort(chainage_m, kind='stable')
    chainage_m, speed_mps = chainage_m[order], speed_mps[order]
    out = []
    for a in starts_m:
        grid = np.arange(a + 0.5, a + section_m, 1.0)
        inside = grid[(grid >= chainage_m[0]) & (grid <= chainage_m[-1])]
        out.append(float(np.mean(np.interp(inside, chainage_m, speed_mps))) if len(inside)
                   else fallback)
    return out, 'odometry'


def _odometry(bag_dir: Path) -> Tuple[np.ndarray, np.ndarray]:
    """Read the bag's odometry: distance (m) and speed (m/s), in stamp order."""
    from ..io.mcap_stream import BagStream
    stream = BagStream(bag_dir, imu_topics=[], verify_crc=False)
    parts = [batch.odom for batch in stream.batches() if batch.odom is not None]
    if not parts:
        raise UserError(f'{bag_dir}: no odometry')
    stamp = np.concatenate([p.stamp_ns for p in parts])
    order = np.argsort(stamp, kind='stable')
    return (np.concatenate([p.distance_m for p in parts])[order],
            np.concatenate([p.speed_mps for p in parts])[order])


def filter_track(out_dir: Path, summary: Dict):
    """Return the track the run was processed with (None: rigid), as ``load_track`` reads it.

    A calibration file named relative to the output folder (``calibration.yaml``) is read
    there.
    """
    spec = summary.get('track') or summary.get('params', {}).get('track') or 'rigid'
    local = out_dir / spec
    return load_track(str(local) if spec != 'rigid' and local.is_file() else spec)


def _sleeper_rows(path: Path) -> List[Dict]:
    """``sections.csv``'s rows, if it has the sleeper columns ([]: an older run, no file)."""
    if not path.is_file():
        return []
    try:
        rows = read_rows(path, required=('rail',), numeric=SLEEPER_COLUMNS)
    except UserError:
        return []            # no sleeper columns: written before the support stage
    return rows


def support_accuracy(out_dir, truth_dir, summary: Dict,
                     extent_m: Optional[Tuple[float, float]] = None) -> Optional[Dict]:
    """Score each section's sleeper line against the truth's equivalent (module doc).

    ``extent_m`` the estimate's first and last chainage (default: the truth track's). Returns
    ``{rail: {...}}`` (:func:`rail_scores`), or None when the bag has no ``truth/track.csv``
    or no sleeper spacing, or ``sections.csv`` has no sleeper columns (a run without the
    support stage). A run that found no line is scored too (its misses counted).
    """
    out_dir, truth_dir = Path(out_dir), Path(truth_dir)
    scenario_path = truth_dir / 'scenario.yaml'
    if not (truth_dir / 'track.csv').is_file() or not scenario_path.is_file():
        return None
    spacing_m = (load_yaml(scenario_path).get('track_variation') or {}).get('sleeper_spacing_m')
    rows = _sleeper_rows(out_dir / 'sections.csv')
    if not spacing_m or not rows:
        return None
    track = read_columns(truth_dir / 'track.csv', required=TRACK_COLUMNS)
    load_n = float(np.mean(static_wheel_loads_n(load_vehicle(truth_dir / 'vehicle.yaml'))))
    section_m = float(summary.get('sections', {}).get('section_m', 100.0))
    lo, hi = extent_m or (track['chainage_m'][0], track['chainage_m'][-1])
    starts = sorted({r['section_start_m'] for r in rows
                     if min(hi, r['section_start_m'] + section_m) - max(lo, r['section_start_m'])
                     >= MIN_COVERAGE * section_m})
    speeds, source = section_speeds_mps(truth_dir.parent, summary, starts, section_m)
    truths = section_truths(track, starts, speeds, section_m, (lo, hi), load_n, spacing_m,
                            filter_track(out_dir, summary))
    out = {}
    for rail in sorted({r['rail'] for r in rows}):
        mine = [r for r in rows if r['rail'] == rail and r['section_start_m'] in truths]
        flags = {round(r['section_start_m'], 3): str(r.get('track_flag', '')) == '1'
                 for r in mine}
        flagged = flagged_sections([r['section_start_m'] for r in mine], section_m,
                                   summary.get('track_changes') or [], flags)
        out[rail] = rail_scores(mine, truths, flagged, float(spacing_m))
        out[rail].update(wheel_load_n=round(load_n, 1), speed_source=source,
                         track=summary.get('track', 'rigid'))
    return out


def section_truths(track: Dict[str, np.ndarray], starts_m: Sequence[float],
                   speeds_mps: Sequence[float], section_m: float,
                   extent_m: Tuple[float, float], wheel_load_n: float, spacing_m: float,
                   model_track) -> Dict[float, Dict]:
    """Return eq. (1) per section start: the truth's line (um), variation, speed, ``F``.

    ``track`` the columns of ``truth/track.csv``; ``model_track`` the filter's (None:
    rigid, ``F = 1``). Each section's stretch is clipped to ``extent_m``; a section the
    track file does not cover is left out.
    """
    lo, hi = extent_m
    x = track['chainage_m']
    out = {}
    for a, v in zip(starts_m, speeds_mps):
        inside = (x >= max(a, lo)) & (x < min(a + section_m, hi))
        if inside.sum() < 2:
            continue
        factor = (float(pad_line_factor(model_track, v / spacing_m)[0])
                  if model_track is not None and np.isfinite(v) else 1.0)
        line, variation = truth_line_m(x[inside], track['pad_stiffness_n_per_m'][inside],
                                       track['ballast_stiffness_n_per_m'][inside],
                                       wheel_load_n, spacing_m, factor)
        out[a] = {'speed_mps': v, 'line_factor': factor, 'truth_line_um': line * 1e6,
                  'truth_variation': variation}
    return out


def rail_scores(rows: Sequence[Dict], truths: Dict[float, Dict], flagged: Sequence[bool],
                spacing_m: float) -> Dict:
    """One rail's comparison: the sections, and the errors outside and inside flagged ones.

    ``rows`` the rail's ``sections.csv`` rows (``section_start_m``, ``sleeper_spacing_m``,
    ``sleeper_line_um``), ``truths`` eq. (1) per section start, ``flagged`` per row.
    """
    sections = []
    for row, flag in zip(rows, flagged):
        a = row['section_start_m']
        found = row['sleeper_spacing_m']
        truth = truths[a]
        error = line_error_db(row['sleeper_line_um'], truth['truth_line_um'])
        sections.append({
            'start_m': a, 'flagged': flag,
            'spacing_m': _rounded(found, 5),
            'spacing_error_pct': _rounded(100.0 * (found / spacing_m - 1.0), 3),
            'line_um': _rounded(row['sleeper_line_um'], 2),
            'truth_line_um': round(truth['truth_line_um'], 2),
            'line_error_db': None if error is None else round(error, 2),
            'truth_variation': round(truth['truth_variation'], 4),
            'speed_mps': _rounded(truth['speed_mps'], 2),
            'line_factor': round(truth['line_factor'], 4)})
    spacing_errors = [abs(s['spacing_error_pct']) for s in sections
                      if s['spacing_error_pct'] is not None]
    outside = [s['line_error_db'] for s in sections
               if not s['flagged'] and s['line_error_db'] is not None]
    inside = [s['line_error_db'] for s in sections
              if s['flagged'] and s['line_error_db'] is not None]
    has_truth = [s['truth_variation'] >= MIN_TRUE_VARIATION for s in sections]
    has_line = [s['line_um'] is not None for s in sections]
    return {
        'spacing_true_m': spacing_m,
        'sections': sections,
        'spacing_error_max_pct': max(spacing_errors) if spacing_errors else None,
        'line_error_db': outside,
        'line_error_max_abs_db': max(map(abs, outside)) if outside else None,
        'line_error_flagged_db': inside,
        'line_error_flagged_max_abs_db': max(map(abs, inside)) if inside else None,
        'sections_line_missed': sum(t and not e for t, e in zip(has_truth, has_line)),
        'sections_line_false': sum(e and not t for t, e in zip(has_truth, has_line)),
    }


def _rounded(value: float, digits: int) -> Optional[float]:
    return round(float(value), digits) if np.isfinite(value) else None


def format_support_accuracy(result: Optional[Dict]) -> List[str]:
    """Describe ``support_accuracy`` in a line per rail (nothing without it)."""
    lines = []
    for rail, s in (result or {}).items():
        spacing = s['spacing_error_max_pct']
        text = (f"{rail} rail support vs truth: spacing within "
                f"{'-' if spacing is None else format(spacing, '.2f')} % of "
                f"{s['spacing_true_m']:g} m, line within "
                f"{_db(s['line_error_max_abs_db'])} dB over {len(s['line_error_db'])} sections")
        if s['line_error_flagged_db']:
            text += (f" ({_db(s['line_error_flagged_max_abs_db'])} dB over "
                     f"{len(s['line_error_flagged_db'])} flagged as track changes)")
        if s['sections_line_missed'] or s['sections_line_false']:
            text += (f"; {s['sections_line_missed']} sections with a line missed, "
                     f"{s['sections_line_false']} with a line the truth has not")
        lines.append(text)
    return lines


def _db(value: Optional[float]) -> str:
    return '-' if value is None else f'{value:.1f}'
