"""A simulated fleet's store and condition report against the fleet's truth (issue #14).

:func:`fleet_numbers` reads ``simulate-fleet``'s ``truth/`` (passes, growth, events, the
defects of each pass), the store (runs, each run's valid bins) and the condition report
(``section_trends.csv``, ``track_defects.csv``): each run's alignment error against where its
bins truly lie, per direction; the trends, steps and tracks beside the truth's.
:func:`fleet_scores` makes the acceptance numbers of them (``scripts/bench_fleet.py``, the
end-to-end test).
"""
from datetime import datetime

import numpy as np

from ..fleet import trends as fleet_trends
from ..fleet.store import Store
from ..io.csvio import read_rows

SECTION_M = 100.0


def _truth_rows(path):
    import csv
    with open(path, newline='', encoding='utf-8') as stream:
        return list(csv.DictReader(stream))


def _line_m(nominal_m, run, truth):
    """Return the true line chainage of a run's stored chainage ``n``.

    ``S + offset + (n - S) (1 + ê) / (1 + e)``:

    ``S`` the nominal start the run was told, ``offset`` its true start's error, ``e`` its
    odometry's scale error and ``ê`` the estimator's estimate of it (the run's chainage is
    the odometry's divided by ``1 + ê``); a decreasing run's store chainage is reflected
    about ``S``, which gives the same form.
    """
    start = float(truth['nominal_start_m'])
    k = (1.0 + (run['odometry_scale_error'] or 0.0)) / (1.0 + float(truth['scale_error']))
    return start + float(truth['offset_m']) + (np.asarray(nominal_m) - start) * k


def _nominal_m(line_m, run, truth):
    """Inverse of :func:`_line_m`: the run's stored chainage of a line chainage."""
    start = float(truth['nominal_start_m'])
    k = (1.0 + (run['odometry_scale_error'] or 0.0)) / (1.0 + float(truth['scale_error']))
    return start + (np.asarray(line_m) - start - float(truth['offset_m'])) / k


def fleet_numbers(fleet_dir, store, report) -> dict:
    """Return the acceptance numbers of a simulated fleet's store and condition report."""
    import pyarrow.parquet as pq
    from train_rough_ros.fleet.align import aligned_chainage
    passes = {r['bag'].rsplit('/', 1)[-1]: r for r in _truth_rows(fleet_dir / 'truth' /
                                                                  'passes.csv')}
    runs = fleet_trends.ok_runs(Store(store), Store(store).runs()[0]['line'])
    truth = {r['run_id']: passes[r['bag'].rsplit('/', 1)[-1]] for r in runs}
    reference = runs[0]
    errors = {'increasing': [], 'decreasing': []}
    for run in runs[1:]:
        bins = pq.read_table(Store(store).partition('bins', run['line'], run['run_id'])
                             / 'part-0.parquet', columns=['chainage_m', 'valid'])
        x = bins['chainage_m'].to_numpy()[bins['valid'].to_numpy(zero_copy_only=False)]
        nominal = np.arange(np.ceil(x.min()), np.floor(x.max()), 1.0)   # every metre
        # Where the reference's chainage puts the bin, against where the bin truly is.
        in_reference = _nominal_m(_line_m(nominal, run, truth[run['run_id']]), reference,
                                  truth[reference['run_id']])
        errors[run['direction']].append(aligned_chainage(nominal, run) - in_reference)
    errors = {k: np.concatenate(v) for k, v in errors.items() if v}

    def to_reference(x):
        """Return a line chainage of the truth's in the reference's chainage."""
        return float(_nominal_m(x, reference, truth[reference['run_id']]))
    trends = {(r['rail'], float(r['section_start_m']), r['band']): r
              for r in read_rows(report / 'section_trends.csv')}
    growth = _truth_rows(fleet_dir / 'truth' / 'growth.csv')[0]
    grinding = [e for e in _truth_rows(fleet_dir / 'truth' / 'events.csv')
                if e['kind'] == 'grinding'][0]
    squat = [e for e in _truth_rows(fleet_dir / 'truth' / 'events.csv')
             if e['kind'] == 'squat'][0]
    defects = {(d['rail'], float(d['chainage_m'])) for d in
               _truth_rows(fleet_dir / 'truth' / 'pass_defects.csv')}
    tracks = read_rows(report / 'track_defects.csv')
    return {'errors_m': errors, 'to_reference': to_reference, 'trends': trends,
            'growth': growth, 'grinding': grinding, 'squat': squat, 'defects': defects,
            'tracks': tracks, 'runs': runs}


def fleet_scores(numbers: dict, line_m: float) -> dict:
    """Return the acceptance numbers of :func:`fleet_numbers`' result.

    Alignment (median, p95, bias per direction; m), the growing section's trends against the
    truth's rate, the grinding's step (passes off its date), the squat's track, the confirmed
    defects no truth has (per km).
    """
    out = {}
    for direction, errors in numbers['errors_m'].items():
        bias = float(np.median(errors))
        out[direction] = {'median_m': float(np.median(np.abs(errors))),
                          'p95_m': float(np.percentile(np.abs(errors), 95)), 'bias_m': bias,
                          'p95_less_bias_m': float(np.percentile(np.abs(errors - bias), 95))}
    trends, to_reference, growth = numbers['trends'], numbers['to_reference'], numbers['growth']
    lo, hi = to_reference(float(growth['from_m'])), to_reference(float(growth['to_m']))
    slopes = [float(r['trend_db_per_year']) for (rail, start, band), r in trends.items()
              if lo <= start and start + SECTION_M <= hi and band in ('L_6.3cm_db', 'L_8cm_db')]
    out['growth_db_per_year'] = float(growth['db_per_year'])
    out['growth_trends_db_per_year'] = [round(x, 2) for x in slopes]
    grinding = numbers['grinding']
    lo, hi = to_reference(float(grinding['from_m'])), to_reference(float(grinding['to_m']))
    dates = sorted({r['date'] for r in numbers['runs']})
    when = datetime.fromisoformat(grinding['date'].replace('Z', '+00:00'))
    first_after = next((i for i, d in enumerate(dates) if d > when), None)
    steps = [dates.index(datetime.fromisoformat(r['step_date'])) for k, r in trends.items()
             if lo <= k[1] and k[1] + SECTION_M <= hi and r['step_date'] and
             float(r['step_db']) < 0 and datetime.fromisoformat(r['step_date']) in dates]
    out['grinding_steps_passes_off'] = [s - first_after for s in steps] \
        if first_after is not None else []
    squat = numbers['squat']
    x = to_reference(float(squat['chainage_m']))
    track = [t for t in numbers['tracks'] if t['rail'] == squat['rail']
             and abs(float(t['chainage_m']) - x) <= 0.5]
    out['squat'] = {k: track[0][k] for k in ('status', 'repeat_rate', 'passes_since_first',
                                             'depth_trend_m_per_year')} if track else None
    true = [(r, to_reference(c)) for r, c in numbers['defects']]
    false = [t for t in numbers['tracks'] if t['status'] == 'confirmed' and not any(
        r == t['rail'] and abs(float(t['chainage_m']) - c) <= 1.0 for r, c in true)]
    out['confirmed_false'] = len(false)
    out['confirmed_false_per_km'] = len(false) / (line_m / 1000.0)
    return out
