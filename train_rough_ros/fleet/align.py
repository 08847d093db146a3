"""Register each run's chainage to the line's reference run (issue #14, item 3).

EN 13848-2 compares repeated runs after compensating the odometer's drift on short sections;
here the runs' own roughness profiles give the correction. For each window of a run
(:data:`WINDOW_M`, half overlapping) the window's valid bins of both rails are
cross-correlated with the reference's over a search of +-:data:`MAX_SHIFT_M`; the peak,
refined below the bin by a parabola through its three samples, is the window's offset.
A straight line through the windows' offsets, ``offset(x) = offset_m + drift * (x - x0)``,
is the run's start offset and odometry drift; the RMS of the windows about it is the
residual misalignment.

The fit is made twice: on the profiles as stored (the search of +-50 m), then, about that
fit, on the profiles high-passed at :data:`FINE_LONGEST_M` (+-:data:`FINE_SHIFT_M`). The
estimate is not a pure delay of the rail: the filter's causal drift high-pass (1 Hz) leads
the long wavelengths by ``sqrt(2) f_c lambda^2 / (2 pi v)`` in chainage, in the direction of
travel (10 cm at 3 m, 0.3 cm at 50 cm at 20 m/s), and the long wavelengths carry most of a
profile's power: runs in opposite directions met the reference 4.3 cm apart (``year``
fleet, the increasing ones 0.4). Below 50 cm the lead is a few millimetres.

A run's *nominal* line chainage is its chainage as processed, ``x``, for a run in the
increasing direction, and ``2 x0 - x`` (``x0`` its start chainage) in the decreasing one,
where the run's left rail is the line's right. The store holds the nominal line chainage
and line rails already (:func:`~train_rough_ros.fleet.store.to_line_frame` at storing time),
so :func:`align_line` reads every run as it is; :func:`profiles` reflects run-frame bins when
told their direction. The aligned chainage of a bin is
``nominal + offset_m + drift * (nominal - x0)``: :func:`aligned_chainage`.
"""
from dataclasses import dataclass
import os
from typing import Dict, List, Optional, Tuple

import numpy as np

from .store import PART_FILE, RUNS_SCHEMA, Store
from ..errors import UserError

WINDOW_M = 200.0
MAX_SHIFT_M = 50.0            # two starts +-20 m apart, and the drift over 2 km
GRID_M = 0.01                 # the bins' 1 cm
MIN_PEAK = 0.3                # a window whose best normalized correlation is lower: not used
FINE_LONGEST_M = 0.5          # the refinement correlates the wavelengths below this
FINE_SHORTEST_M = 0.03        # ... and above this (3 bins)
FINE_SHIFT_M = 0.3            # its search about the first fit
# A refinement window counts only with a clear peak: a run binned with a wrong odometry scale
# (0.5 %, no calibration) fuses its wheels' copies of the rail centimetres apart, which smears
# the short wavelengths and lets the peak lock onto one copy, 2 cm off (measured: peaks
# 0.72-0.74 there, 0.98-0.99 on the calibrated runs of the ``year`` fleet).
FINE_MIN_PEAK = 0.85
RAIL_SWAP = {'left': 'right', 'right': 'left'}


@dataclass
class Alignment:
    """One run's registration to the reference."""

    offset_m: float                 # at the run's start chainage
    drift: float                    # d(offset)/d(chainage): the odometry's scale left over
    residual_m: float               # RMS of the windows' offsets about the line
    windows: int                    # windows used
    centres_m: np.ndarray           # nominal chainage of each window's centre
    offsets_m: np.ndarray           # each window's offset


def profiles(bins, direction: str = 'increasing', start_m: float = 0.0
             ) -> Tuple[float, Dict[str, np.ndarray]]:
    """Grid the rails' valid roughness uniformly in nominal line chainage (0 elsewhere).

    ``bins``: a table or dict of columns chainage_m, rail, roughness_m, valid. Returns the
    grid's first chainage and each line rail's profile.
    """
    x = np.asarray(bins['chainage_m'], float)
    rail = np.asarray(bins['rail'], object)
    r = np.asarray(bins['roughness_m'], float)
    valid = np.asarray(bins['valid'], bool) & np.isfinite(r)
    if direction == 'decreasing':
        x = 2.0 * start_m - x
        rail = np.array([RAIL_SWAP.get(v, v) for v in rail], object)
    if not valid.any():
        raise UserError('align: a run has no valid bins')
    x0 = np.floor(x[valid].min() / GRID_M) * GRID_M
    n = int(round((x[valid].max() - x0) / GRID_M)) + 1
    out = {}
    for name in ('left', 'right'):
        keep = valid & (rail == name)
        grid = np.zeros(n)
        index = np.round((x[keep] - x0) / GRID_M).astype(int)
        grid[index] = r[keep]
        out[name] = grid
    return x0, out


def _peak(correlation: np.ndarray) -> Tuple[float, float]:
    """Index of the maximum refined by a parabola through its neighbours, and its value."""
    k = int(np.argmax(correlation))
    if 0 < k < len(correlation) - 1:
        a, b, c = correlation[k - 1:k + 2]
        denominator = a - 2 * b + c
        if denominator < 0:
            return k + 0.5 * (a - c) / denominator, float(b)
    return float(k), float(correlation[k])


def window_offsets(reference, run, window_m: float = WINDOW_M,
                   max_shift_m: float = MAX_SHIFT_M) -> List[Tuple[float, float, float]]:
    """(centre_m, offset_m, peak) of each window of ``run`` against ``reference``.

    Both are :func:`profiles` results; offset = reference chainage - run chainage.
    """
    from scipy.signal import fftconvolve
    (ref0, ref), (run0, own) = reference, run
    w, s = int(round(window_m / GRID_M)), int(round(max_shift_m / GRID_M))
    length = min(len(own['left']), len(own['right']))
    w = min(w, length)
    found = []
    # Half-overlapping windows from the first bin to the last (the last one ends there).
    count = int(np.ceil((length - w) / max(w // 2, 1))) + 1
    for start in np.unique(np.linspace(0, length - w, count).round().astype(int)):
        # The reference's stretch the window may lie in, +-max_shift around it.
        lo = int(round((run0 + start * GRID_M - ref0) / GRID_M)) - s
        total, energy_run, energy_ref = 0.0, 0.0, 0.0
        for rail in ('left', 'right'):
            seg = own[rail][start:start + w]
            ref_part = _slice(ref[rail], lo, w + 2 * s)
            total = total + fftconvolve(ref_part, seg[::-1], mode='valid')
            # Sums, not BLAS dot products: a many-threaded BLAS on a busy machine spins for
            # milliseconds per call (measured 10 ms for 20000 points).
            energy_run += float(np.sum(seg * seg))
            energy_ref += float(np.sum(ref_part * ref_part)) * w / len(ref_part)
        if energy_run <= 0 or energy_ref <= 0:
            continue
        k, value = _peak(np.asarray(total) / np.sqrt(energy_run * energy_ref))
        centre = run0 + (start + w / 2) * GRID_M
        found.append((centre, (lo + k - start) * GRID_M + ref0 - run0, value))
    return found


def _slice(values: np.ndarray, start: int, n: int) -> np.ndarray:
    """values[start:start + n], zeros where that is outside the array."""
    out = np.zeros(n)
    lo, hi = max(start, 0), min(start + n, len(values))
    if hi > lo:
        out[lo - start:hi - start] = values[lo:hi]
    return out


def _fit(reference, run, start_m: float, window_m: float, max_shift_m: float, drift: float,
         min_peak: float = MIN_PEAK):
    """Windows of ``run`` stretched by ``1 + drift`` about ``start_m``: line fit, windows.

    Returns (offset, drift, centres, offsets) in the run's unstretched chainage, or None
    (no window whose peak reaches ``min_peak``).
    """
    run0, own = run
    if drift:
        # A window of a drifting run is stretched against the reference (0.5 % is 0.5 m
        # over 100 m), which flattens its correlation peak: correlate it undone.
        x = run0 + GRID_M * np.arange(len(own['left']))
        seen = start_m + (x - start_m) / (1.0 + drift)      # where the stretched grid reads
        own = {k: np.interp(seen, x, v) for k, v in own.items()}
    windows = [w for w in window_offsets(reference, (run0, own), window_m, max_shift_m)
               if w[2] >= min_peak]
    if not windows:
        return None
    stretched, offsets = (np.array([w[i] for w in windows]) for i in (0, 1))
    centres = start_m + (stretched - start_m) / (1.0 + drift)
    offsets = offsets + (stretched - centres)
    if len(windows) >= 2 and np.ptp(centres) > 0:
        drift, offset = np.polyfit(centres - start_m, offsets, 1)
    else:
        drift, offset = 0.0, float(np.mean(offsets))
    return float(offset), float(drift), centres, offsets


def align(reference, run, start_m: float, window_m: float = WINDOW_M,
          max_shift_m: float = MAX_SHIFT_M) -> Optional[Alignment]:
    """Fit the offset and drift of ``run`` to ``reference`` (:func:`profiles`); None: no fit.

    Twice: the second time with the run's windows stretched by the first fit's drift; then
    refined on the short wavelengths about that fit (module docstring), where it finds one.
    """
    fit = _fit(reference, run, start_m, window_m, max_shift_m, 0.0)
    if fit is not None and fit[1]:
        fit = _fit(reference, run, start_m, window_m, max_shift_m, fit[1]) or fit
    if fit is None:
        return None
    fit = _refined(reference, run, start_m, window_m, fit) or fit
    offset, drift, centres, offsets = fit
    residual = offsets - (offset + drift * (centres - start_m))
    return Alignment(offset, drift, float(np.sqrt(np.mean(residual ** 2))), len(centres),
                     centres, offsets)


def _short(profile):
    """Return a :func:`profiles` result high-passed to the wavelengths the refinement uses."""
    from ..estimation.binning import apply_bandpass, bandpass_taps
    x0, rails = profile
    taps = bandpass_taps(GRID_M, FINE_LONGEST_M, FINE_SHORTEST_M)
    return x0, {name: apply_bandpass(values, taps) for name, values in rails.items()}


def _refined(reference, run, start_m: float, window_m: float, fit):
    """Redo the fit ``(offset, drift, centres, offsets)`` on the short wavelengths.

    The run is shifted by the first fit's offset and searched +-``FINE_SHIFT_M`` about it;
    None (the first fit stands) unless at least half the first fit's windows peak clearly
    (``FINE_MIN_PEAK``).
    """
    offset, drift = fit[0], fit[1]
    run0, own = _short(run)
    fine = _fit(_short(reference), (run0 + offset, own), start_m + offset, window_m,
                FINE_SHIFT_M, drift, FINE_MIN_PEAK)
    if fine is None or 2 * len(fine[2]) < len(fit[2]):
        return None
    extra, drift, centres, offsets = fine
    return offset + extra, drift, centres - offset, offsets + offset


def aligned_chainage(nominal_m, run: Dict):
    """Line chainage of a run's stored (nominal) chainage: its ``runs`` row's alignment.

    ``nominal + align_offset_m + align_drift * (nominal - start_chainage_m)``; a run not
    aligned (nulls) keeps its nominal chainage.
    """
    nominal_m = np.asarray(nominal_m, float)
    offset, drift = run.get('align_offset_m'), run.get('align_drift')
    start = run.get('start_chainage_m') or 0.0
    return nominal_m + (offset or 0.0) + (drift or 0.0) * (nominal_m - start)


ALIGN_COLUMNS = ('aligned_to', 'align_offset_m', 'align_drift', 'align_residual_m',
                 'align_windows')


def align_line(store_path, line: str, reference: Optional[str] = None,
               window_m: float = WINDOW_M, max_shift_m: float = MAX_SHIFT_M) -> Dict:
    """Align every ok run of ``line`` to ``reference`` (default the first by date, run id).

    Writes the result into each run's ``runs`` row (:data:`ALIGN_COLUMNS`; a run that
    could not be aligned gets nulls but ``aligned_to``) and returns run id -> Alignment.
    """
    import pyarrow.parquet as pq
    store = Store(store_path)
    runs = sorted((r for r in store.runs() if r['line'] == line and r['status'] == 'ok'),
                  key=lambda r: (r['date'] is None, r['date'], r['run_id']))
    if not runs:
        raise UserError(f'align: no run of line {line!r} stored with status ok')
    reference = reference or runs[0]['run_id']
    by_id = {r['run_id']: r for r in runs}
    if reference not in by_id:
        raise UserError(f'align: reference {reference!r} is not an ok run of line {line!r}')

    def load(run):
        # The store holds line chainage and line rails (decreasing runs reflected).
        bins = pq.read_table(store.partition('bins', line, run['run_id']) / PART_FILE,
                             columns=['chainage_m', 'rail', 'roughness_m', 'valid'])
        return profiles({k: bins[k].to_numpy() for k in bins.column_names})
    ref = load(by_id[reference])
    results = {}
    for run in runs:
        try:
            own = load(run)
        except UserError:               # no valid bins: nothing to align, nulls
            own = None
        result = own and align(ref, own, run['start_chainage_m'] or 0.0, window_m,
                               max_shift_m)
        results[run['run_id']] = result
        _write_alignment(store, run, reference, result)
    return results


def _write_alignment(store: Store, run: Dict, reference: str,
                     result: Optional[Alignment]) -> None:
    """Replace the run's ``runs`` file by one with the alignment columns (atomic rename)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    values = {k: run.get(k) for k in RUNS_SCHEMA.names}
    values.update({k: None for k in ALIGN_COLUMNS}, aligned_to=reference)   # none stale
    if result is not None:
        values.update(align_offset_m=result.offset_m, align_drift=result.drift,
                      align_residual_m=result.residual_m, align_windows=result.windows)
    path = store.partition('runs', run['line'], run['run_id']) / PART_FILE
    tmp = path.with_name(PART_FILE + '.tmp')
    pq.write_table(pa.Table.from_pylist([values], schema=RUNS_SCHEMA), tmp,
                   compression='zstd')
    os.replace(tmp, path)


def format_alignments(line: str, results: Dict) -> str:
    """One line per run: offset, drift (%), residual and windows, or why it has none."""
    lines = [f'align: line {line}, {len(results)} runs']
    for run_id, result in sorted(results.items()):
        if result is None:
            lines.append(f'  {run_id}: not aligned (no window correlates with the reference)')
        else:
            lines.append(f'  {run_id}: offset {result.offset_m:+.3f} m, drift '
                         f'{100 * result.drift:+.4f} %, residual {result.residual_m * 1e3:.1f} '
                         f'mm ({result.windows} windows)')
    return '\n'.join(lines)
