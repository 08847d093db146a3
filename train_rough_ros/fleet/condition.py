"""``train-rough condition STORE --out DIR``: the line's condition over time (issue #14, item 5).

Writes into ``DIR``:

* ``condition.html``: self-contained (figures embedded as base64 PNG, as the run report
  :mod:`~train_rough_ros.app.report` is): the runs and their alignment; per band a chainage x
  date heat map of the section levels above the limit; the trend per section and band
  (:mod:`~train_rough_ros.fleet.trends`), the fastest-growing sections and the steps found;
  the grinding-need table; the tracked defects and their histories
  (:mod:`~train_rough_ros.fleet.tracking`);
* ``runs.csv``: each run's alignment to its line's reference (:data:`RUN_COLUMNS`);
* ``track_defects.csv``: one row per tracked defect (:data:`~.tracking.TRACK_COLUMNS`);
* ``section_trends.csv``: one row per section, rail and band (:data:`~.trends.TREND_COLUMNS`);
* ``grinding_need.csv``: per band and rail, km and % above the limit.

Only the runs aligned to their line (``train-rough align``, or ``batch``, which aligns) are
placed by their alignment; a run whose alignment failed keeps its nominal chainage, and the
runs table says so.
"""
import base64
import csv
import html
import io
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from .tracking import track_defects, track_row, TRACK_COLUMNS, TrackedDefect
from .trends import (grinding_need, GrindingNeed, lines_of, load_levels, section_trends,
                     SectionTrend, trend_row, TREND_COLUMNS)
from ..app.report import REPORT_STYLE
from ..errors import UserError

RUN_COLUMNS = ('run', 'bag', 'date', 'vehicle', 'direction', 'offset_m', 'scale',
               'residual_m', 'line', 'aligned_to', 'windows', 'status', 'error')
MAX_TABLE_ROWS = 200
SERIES_SHOWN = 6
DEFECTS_SHOWN = 8
DPI = 80
_PNG = {'pil_kwargs': {'compress_level': 3}}


def run_row(run: Dict) -> Dict:
    """Return one ``runs.csv`` row: the run, its bag and date, its alignment to the reference.

    ``scale`` is ``1 + align_drift``: the factor the run's chainage is stretched by about
    its start to lie on the reference's.
    """
    drift = run.get('align_drift')
    return {'run': run['run_id'], 'bag': run.get('bag') or '',
            'date': run['date'].isoformat() if run.get('date') else '',
            'vehicle': run.get('vehicle') or '', 'direction': run.get('direction') or '',
            'offset_m': _text(run.get('align_offset_m'), '.4f'),
            'scale': _text(None if drift is None else 1.0 + drift, '.6f'),
            'residual_m': _text(run.get('align_residual_m'), '.4f'), 'line': run['line'],
            'aligned_to': run.get('aligned_to') or '',
            'windows': '' if run.get('align_windows') is None else run['align_windows'],
            'status': run.get('status') or '', 'error': run.get('error') or ''}


def _text(value, form: str) -> str:
    return '' if value is None or not np.isfinite(value) else format(value, form)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[Dict]) -> None:
    """Write ``rows`` (dicts) with the header ``columns``."""
    with open(path, 'w', encoding='utf-8', newline='') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(columns), lineterminator='\n')
        writer.writeheader()
        writer.writerows(rows)


def write_condition(store_path, out_dir, line: Optional[str] = None,
                    limit_db: Optional[float] = None) -> Dict[str, Path]:
    """Write the report and its CSV files for ``line`` (default: every line); their paths."""
    from .store import Store
    out_dir = Path(out_dir)
    lines = lines_of(store_path, line)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = [r for r in Store(store_path).runs() if r['line'] in lines]
    runs.sort(key=lambda r: (r['line'], r['date'] is None, r['date'] or 0, r['run_id']))
    parts, trend_rows, track_rows, need_rows = [], [], [], []
    for name in lines:
        table = load_levels(store_path, name)
        trends = section_trends(table, limit_db)
        need = grinding_need(trends)
        tracks = track_defects(store_path, name)
        trend_rows += [trend_row(t) for t in trends]
        track_rows += [track_row(t, name) for t in tracks]
        need_rows += [_need_row(n, name) for n in need]
        parts.append(_line_part(name, table, trends, need, tracks,
                                [r for r in runs if r['line'] == name], limit_db))
    paths = {'report': out_dir / 'condition.html', 'runs': out_dir / 'runs.csv',
             'track_defects': out_dir / 'track_defects.csv',
             'section_trends': out_dir / 'section_trends.csv',
             'grinding_need': out_dir / 'grinding_need.csv'}
    write_csv(paths['runs'], RUN_COLUMNS, [run_row(r) for r in runs])
    write_csv(paths['track_defects'], TRACK_COLUMNS, track_rows)
    write_csv(paths['section_trends'], TREND_COLUMNS, trend_rows)
    write_csv(paths['grinding_need'], NEED_COLUMNS, need_rows)
    limit = 'ISO 3095' if limit_db is None else f'{limit_db:g} dB in every band'
    page = (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>Track condition'
            f'</title><style>{REPORT_STYLE}</style></head><body><h1>Track condition</h1>'
            f'<p>Store <code>{html.escape(str(store_path))}</code>; limit: {limit}; '
            f'{len(runs)} runs. The tables in full: <code>runs.csv</code>, '
            '<code>section_trends.csv</code>, <code>grinding_need.csv</code>, '
            f'<code>track_defects.csv</code>.</p>{"".join(parts)}</body></html>')
    paths['report'].write_text(page, encoding='utf-8')
    return paths


NEED_COLUMNS = ('line', 'band', 'rail', 'limit_db', 'km_measured', 'km_over', 'percent_over')


def _need_row(need: GrindingNeed, line: str) -> Dict:
    return {'line': line, 'band': need.band, 'rail': need.rail,
            'limit_db': _text(need.limit_db, '.2f'), 'km_measured': f'{need.km_measured:.3f}',
            'km_over': f'{need.km_over:.3f}', 'percent_over': _text(need.percent_over, '.1f')}


def _table(header, rows, table_id=None, severe=None) -> str:
    head = ''.join(f'<th>{html.escape(str(h))}</th>' for h in header)
    body = []
    for i, row in enumerate(rows):
        cls = ' class="severe"' if severe and severe(i) else ''
        cells = ''.join(f'<td class="text">{html.escape(c)}</td>' if isinstance(c, str)
                        else f'<td>{html.escape(str(c))}</td>' for c in row)
        body.append(f'<tr{cls}>{cells}</tr>')
    ident = f' id="{table_id}"' if table_id else ''
    return f'<table{ident}><tr>{head}</tr>{"".join(body)}</table>'


def _more(total: int, shown: int, name: str) -> str:
    return (f'<p>{total - shown} more in {html.escape(name)} (the first {shown} are '
            'shown).</p>' if total > shown else '')


def _png(figure, alt: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format='png', dpi=DPI, **_PNG)
    data = base64.b64encode(buffer.getvalue()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _day(value) -> str:
    return value.strftime('%Y-%m-%d') if value else ''


def _line_part(line, table, trends: List[SectionTrend], need: List[GrindingNeed],
               tracks: List[TrackedDefect], runs: List[Dict], limit_db) -> str:
    part = f'<h2>Line {html.escape(line)}</h2>'
    part += _runs_part(runs)
    part += _heat_part(table, trends)
    part += _trends_part(trends)
    part += _need_part(need, limit_db)
    part += _defects_part(tracks)
    return part


def _runs_part(runs: List[Dict]) -> str:
    rows = [run_row(r) for r in runs]
    cells = [[r['run'], r['date'][:19], r['vehicle'], r['direction'], r['offset_m'],
              r['scale'], r['residual_m'], r['status']] for r in rows]
    return (f'<h3>Runs ({len(rows)}) and their alignment to {html.escape(_reference(runs))}'
            '</h3><p>offset at the run\'s start, scale of its chainage, RMS of its windows '
            'about the fit (<code>runs.csv</code>).</p>' +
            _table(['run', 'date (UTC)', 'vehicle', 'direction', 'offset (m)', 'scale',
                    'residual (m)', 'status'], cells[:MAX_TABLE_ROWS], 'runs',
                   severe=lambda i: rows[i]['status'] == 'ok' and not rows[i]['offset_m']) +
            _more(len(rows), min(len(rows), MAX_TABLE_ROWS), 'runs.csv'))


def _reference(runs: List[Dict]) -> str:
    names = {r.get('aligned_to') for r in runs if r.get('aligned_to')}
    return ', '.join(sorted(names)) or 'no reference (not aligned: train-rough align)'


def _heat_part(table, trends: List[SectionTrend]) -> str:
    from matplotlib.figure import Figure
    limits = {t.band: t.limit_db for t in trends}
    rails = sorted(set(table.rail.tolist()))
    part = ('<h3>Section levels over time</h3><p>Per band: each pass (by date, rows) and '
            'section (by aligned chainage), the level above the limit (dB; red: above). '
            'White: no valid level.</p>')
    dates = [r['date'] for r in table.runs]
    for band in table.bands:
        limit = limits.get(band, np.nan)
        figure = Figure(figsize=(14, 2.4 + 0.06 * len(dates)))
        for k, rail in enumerate(rails):
            axes = figure.add_subplot(1, len(rails), k + 1)
            starts, levels = table.matrix(rail, band)
            if not len(starts):
                continue
            shown = levels - (limit if np.isfinite(limit) else 0.0)
            span = max(np.nanmax(np.abs(shown)) if np.isfinite(shown).any() else 1.0, 1.0)
            edges = np.append(starts, starts[-1] + table.section_m)
            mesh = axes.pcolormesh(edges, np.arange(len(dates) + 1), np.ma.masked_invalid(shown),
                                   cmap='RdBu_r', vmin=-span, vmax=span)
            figure.colorbar(mesh, ax=axes, label='above limit (dB)' if np.isfinite(limit)
                            else 'level (dB re 1 um)')
            ticks = np.unique(np.linspace(0, len(dates) - 1, min(len(dates), 8)).round())
            axes.set_yticks(ticks + 0.5)
            axes.set_yticklabels([_day(dates[int(i)]) for i in ticks], fontsize=7)
            axes.set_xlabel('aligned chainage (m)')
            axes.set_title(f'{rail} rail, {band[2:-3]}', fontsize=9)
        figure.subplots_adjust(left=0.08, right=0.97, bottom=0.2, top=0.88, wspace=0.25)
        part += f'<h4>{html.escape(band[2:-3])}</h4>' + _png(figure, f'levels {band}')
    return part


def _trends_part(trends: List[SectionTrend]) -> str:
    from matplotlib.figure import Figure
    part = ('<h3>Trend per section</h3><p>Least-squares trend of each section\'s level by '
            'run date (dB/year; since the step where one is found), with its 95 % '
            'interval (t distribution). Dots: the interval excludes 0; triangles: a step '
            '(down: a drop, a grinding or renewal).</p>')
    if not trends:
        return part + '<p>No section with two passes.</p>'
    rails = sorted({t.rail for t in trends})
    bands = sorted({(t.band_m, t.band) for t in trends}, reverse=True)
    starts = sorted({t.section_start_m for t in trends})
    section_m = trends[0].section_m
    figure = Figure(figsize=(14, 4.2))
    slopes = np.array([t.fit.slope for t in trends], float)
    span = max(np.nanmax(np.abs(slopes)) if np.isfinite(slopes).any() else 1.0, 1.0)
    for k, rail in enumerate(rails):
        axes = figure.add_subplot(1, len(rails), k + 1)
        grid = np.full((len(bands), len(starts)), np.nan)
        marks = {'sig': [], 'drop': [], 'rise': []}
        for t in (t for t in trends if t.rail == rail):
            i, j = bands.index((t.band_m, t.band)), starts.index(t.section_start_m)
            grid[i, j] = t.fit.slope
            x, y = t.section_start_m + section_m / 2, i + 0.5
            if np.isfinite(t.fit.ci95) and abs(t.fit.slope) > t.fit.ci95:
                marks['sig'].append((x, y))
            if t.step:
                marks['drop' if t.step.size_db < 0 else 'rise'].append((x, y))
        edges = np.append(starts, starts[-1] + section_m)
        mesh = axes.pcolormesh(edges, np.arange(len(bands) + 1), np.ma.masked_invalid(grid),
                               cmap='RdBu_r', vmin=-span, vmax=span)
        figure.colorbar(mesh, ax=axes, label='trend (dB/year)')
        for key, style in (('sig', 'k.'), ('drop', 'kv'), ('rise', 'k^')):
            if marks[key]:
                xs, ys = zip(*marks[key])
                axes.plot(xs, ys, style, markersize=4 if key == 'sig' else 6)
        axes.set_yticks(np.arange(len(bands)) + 0.5)
        axes.set_yticklabels([b[1][2:-3] for b in bands], fontsize=7)
        axes.set_xlabel('aligned chainage (m)')
        axes.set_title(f'{rail} rail', fontsize=9)
    figure.subplots_adjust(left=0.07, right=0.97, bottom=0.13, top=0.92, wspace=0.2)
    part += _png(figure, 'trend per section and band')
    growing = sorted((t for t in trends if np.isfinite(t.fit.ci95)
                      and t.fit.slope - t.fit.ci95 > 0), key=lambda t: -t.fit.slope)
    steps = sorted((t for t in trends if t.step),
                   key=lambda t: (t.step_date, t.rail, t.section_start_m, -t.band_m))
    part += f'<h4>Growing: the interval above 0 ({len(growing)})</h4>'
    part += _trend_table(growing[:MAX_TABLE_ROWS], 'growing')
    part += _more(len(growing), min(len(growing), MAX_TABLE_ROWS), 'section_trends.csv')
    part += f'<h4>Steps ({len(steps)})</h4>'
    part += _table(['section (m)', 'rail', 'band', 'step (dB)', 'between', 'and',
                    'trend since (dB/yr)'],
                   [[f'{t.section_start_m:.0f}', t.rail, t.band[2:-3], f'{t.step.size_db:+.1f}',
                     _day(t.step_after_date), _day(t.step_date), f'{t.fit.slope:+.2f}']
                    for t in steps[:MAX_TABLE_ROWS]], 'steps')
    shown = (growing[:SERIES_SHOWN // 2] + steps[:SERIES_SHOWN // 2]) or trends[:1]
    part += '<h4>Levels over time (the fastest growing, the steps)</h4>' + _series_figure(shown)
    return part


def _trend_table(trends: List[SectionTrend], table_id: str) -> str:
    return _table(['section (m)', 'rail', 'band', 'passes', 'latest (dB)', 'limit (dB)',
                   'trend (dB/yr)', '95 % (dB/yr)'],
                  [[f'{t.section_start_m:.0f}', t.rail, t.band[2:-3], t.passes,
                    f'{t.latest_db:.1f}', _text(t.limit_db, '.1f'), f'{t.fit.slope:+.2f}',
                    f'± {t.fit.ci95:.2f}'] for t in trends], table_id)


def _series_figure(trends: List[SectionTrend]) -> str:
    from matplotlib.figure import Figure
    figure = Figure(figsize=(14, 2.6 * ((len(trends) + 2) // 3)))
    for k, t in enumerate(trends):
        axes = figure.add_subplot((len(trends) + 2) // 3, 3, k + 1)
        from .trends import years_of
        years = years_of(t.dates)
        axes.plot(t.dates, t.levels_db, 'o', markersize=3)
        start = t.step.index if t.step else 0
        fitted = t.fit.intercept + t.fit.slope * years[start:]
        axes.plot(t.dates[start:], fitted, '-', color='C3')
        if np.isfinite(t.limit_db):
            axes.axhline(t.limit_db, color='0.5', linestyle='--', linewidth=0.8)
        axes.set_title(f'{t.section_start_m:.0f} m {t.rail}, {t.band[2:-3]}: '
                       f'{t.fit.slope:+.2f} dB/yr', fontsize=8)
        axes.set_ylabel('level (dB)', fontsize=7)
        axes.tick_params(labelsize=6)
    figure.subplots_adjust(left=0.06, right=0.98, bottom=0.1, top=0.9, wspace=0.25,
                           hspace=0.6)
    return _png(figure, 'levels over time')


def _need_part(need: List[GrindingNeed], limit_db) -> str:
    limit = 'ISO 3095' if limit_db is None else f'{limit_db:g} dB'
    part = (f'<h3>Grinding need (latest level of each section against {limit})</h3><p>Per '
            'band and rail: km measured, km above the limit and its share '
            '(<code>grinding_need.csv</code>).</p>')
    cells = [[n.band if n.band == 'any band' else n.band[2:-3], n.rail,
              _text(n.limit_db, '.1f'), f'{n.km_measured:.2f}', f'{n.km_over:.2f}',
              _text(n.percent_over, '.1f')] for n in need]
    return part + _table(['band', 'rail', 'limit (dB)', 'km measured', 'km above',
                          '% above'], cells, 'grinding_need',
                         severe=lambda i: need[i].km_over > 0)


def _defects_part(tracks: List[TrackedDefect]) -> str:
    from matplotlib.figure import Figure
    counts = {s: sum(t.status == s for t in tracks)
              for s in ('confirmed', 'new', 'unconfirmed', 'likely_false')}
    part = (f'<h3>Defects across passes ({len(tracks)} tracked)</h3><p>'
            + ', '.join(f'{v} {k.replace("_", " ")}' for k, v in counts.items()) +
            '. Confirmed: seen in 2 passes or more; likely false: seen once and missed by '
            'the next 3 passes over it or more (<code>track_defects.csv</code>).</p>')
    if not tracks:
        return part
    rails = sorted({t.rail for t in tracks})
    figure = Figure(figsize=(14, 3.2))
    colours = {'confirmed': 'C3', 'new': 'C1', 'unconfirmed': 'C0', 'likely_false': '0.6'}
    for k, rail in enumerate(rails):
        axes = figure.add_subplot(1, len(rails), k + 1)
        for status, colour in colours.items():
            points = [(s.chainage_m, t.runs[s.run_index]['date']) for t in tracks
                      if t.rail == rail and t.status == status for s in t.sightings]
            if points:
                xs, ys = zip(*points)
                axes.plot(xs, ys, '.', color=colour, markersize=4, label=status)
        axes.legend(loc='upper right', fontsize=7)
        axes.set_xlabel('aligned chainage (m)')
        axes.set_title(f'{rail} rail: sightings by pass date', fontsize=9)
        axes.tick_params(labelsize=7)
    figure.subplots_adjust(left=0.07, right=0.98, bottom=0.16, top=0.9, wspace=0.2)
    part += _png(figure, 'defect sightings')
    order = sorted(tracks, key=lambda t: (t.status != 'confirmed', -t.passes_seen,
                                          t.rail, t.chainage_m))
    shown = order[:MAX_TABLE_ROWS]
    part += _table(['chainage (m)', 'rail', 'kind', 'status', 'seen / over it', 'since first',
                    'first seen', 'last seen', 'last depth (mm)', 'depth trend (mm/yr)'],
                   [[f'{t.chainage_m:.2f}', t.rail, t.kind, t.status,
                     f'{t.passes_seen} / {t.passes_total}',
                     f'{100 * t.repeat_rate:.0f} %', _day(t.first_seen), _day(t.last_seen),
                     f'{t.last_depth_m * 1e3:.3f}',
                     _text(t.depth_trend_m_per_year() * 1e3, '+.3f')] for t in shown],
                   'track_defects', severe=lambda i: shown[i].new)
    part += _more(len(order), len(shown), 'track_defects.csv')
    history = [t for t in order if t.passes_seen >= 2][:DEFECTS_SHOWN]
    if history:
        figure = Figure(figsize=(14, 3.0))
        axes = figure.add_subplot(1, 1, 1)
        for t in history:
            axes.plot([t.runs[s.run_index]['date'] for s in t.sightings],
                      [s.depth_m * 1e3 for s in t.sightings], 'o-', markersize=3,
                      label=f'{t.kind} {t.rail} {t.chainage_m:.1f} m')
        axes.set_ylabel('depth (mm)')
        axes.legend(fontsize=7, loc='upper left')
        axes.set_title('depth over time of the most seen defects', fontsize=9)
        figure.subplots_adjust(left=0.06, right=0.98, bottom=0.12, top=0.9)
        part += _png(figure, 'defect depth histories')
    return part


def check_limit(limit_db: Optional[float]) -> Optional[float]:
    """Return ``limit_db`` if it is a finite level (dB re 1 um)."""
    if limit_db is not None and not np.isfinite(limit_db):
        raise UserError(f'--limit-db: a level in dB re 1 um, got {limit_db}')
    return limit_db
