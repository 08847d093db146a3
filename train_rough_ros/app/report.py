"""One self-contained HTML page per processed run: summary, figures, defects, sections.

``train-rough report OUT_DIR`` (also written by ``process``) reads ``summary.json``,
``defects.csv``, ``sections.csv`` and the PNG figures of ``OUT_DIR`` and writes
``OUT_DIR/report.html`` with the figures embedded (base64), so the file can be mailed on.
The tables show their first ``MAX_TABLE_ROWS`` rows (the CSV files hold them all), so the
page stays a few MB however long the run.
"""
import base64
import html
import json
from pathlib import Path

from ..analysis.spectra import format_band, format_section_bands
from ..errors import UserError
from ..io.csvio import read_rows

MAX_TABLE_ROWS = 200
DEFECT_NUMBERS = ('chainage_m', 'depth_m', 'length_m', 'score')

# The reports' style sheet (also the fleet condition report's, fleet/condition.py).
REPORT_STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 1300px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: right; }
th { background: #eee; } td.text { text-align: left; }
tr.severe td { background: #fdd; } img { max-width: 100%; border: 1px solid #ddd; }
"""


def _table(header, rows, row_class=None, table_id=None) -> str:
    head = ''.join(f'<th>{html.escape(str(h))}</th>' for h in header)
    body = []
    for i, row in enumerate(rows):
        cls = f' class="{row_class(i)}"' if row_class and row_class(i) else ''
        cells = ''.join(
            f'<td class="text">{html.escape(str(c))}</td>' if isinstance(c, str) and not
            c.replace('.', '').replace('-', '').replace('+', '').isdigit()
            else f'<td>{html.escape(str(c))}</td>' for c in row)
        body.append(f'<tr{cls}>{cells}</tr>')
    ident = f' id="{table_id}"' if table_id else ''
    return f'<table{ident}><tr>{head}</tr>{"".join(body)}</table>'


def _image(path: Path, alt: str) -> str:
    if not path.is_file():
        return f'<p>({html.escape(path.name)} not available)</p>'
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _more(rows, shown: int, name: str) -> str:
    """Return the note under a table cut at ``shown`` rows."""
    more = len(rows) - shown
    return (f'<p class="more">{more} more in {html.escape(name)} (the first {shown} are '
            'shown).</p>' if more > 0 else '')


def _background_text(row) -> str:
    """``12.5 x (5.2; 0.024 mm)``: how far above its background the alert stood."""
    try:
        z, threshold, background = (float(row.get(k) or 'nan') for k in
                                    ('significance', 'threshold', 'background_m'))
    except ValueError:
        return ''
    if z != z:                                     # not in the file (a void, an older file)
        return ''
    return f'{z:.1f} x ({threshold:.1f}; {background * 1e3:.3f} mm)'


def _defects_part(out_dir: Path, summary) -> str:
    path = out_dir / 'defects.csv'
    rows = read_rows(path, required=('rail', 'kind'), numeric=DEFECT_NUMBERS) \
        if path.is_file() else []
    part = f'<h2>Isolated defects ({len(rows)})</h2>'
    if not rows:
        return part + '<p id="defects">No isolated defect detected.</p>'
    severe_depth = summary.get('detector', {}).get('severe_depth_m', 0.5e-3)
    shown = rows[:MAX_TABLE_ROWS]
    cells = [[f"{r['chainage_m']:.2f}", r['rail'], r['kind'], f"{r['depth_m'] * 1e3:.3f}",
              f"{r['length_m']:.2f}", f"{r['score']:.2f}", _background_text(r)] for r in shown]
    part += _table(['chainage (m)', 'rail', 'kind', 'depth (mm)', 'length (m)', 'score',
                    'above its background (alerts at; background depth)'],
                   cells, table_id='defects',
                   row_class=lambda i: 'severe' if shown[i]['depth_m'] >= severe_depth else '')
    part += _more(rows, len(shown), 'defects.csv')
    if any(r['kind'] == 'squat' for r in rows):
        # The wheel flies over a squat: what the estimate holds is much shallower.
        part += ('<p>A squat\'s depth is what the band-limited estimate shows where the '
                 'wheel flew over it, several times less than the true depth (measured '
                 'on simulated squats: 0.1-0.3 mm for 0.5-1.4 mm); its presence and '
                 'score are what count.</p>')
    return part


def _sections_part(out_dir: Path) -> str:
    part = ('<h2>Section spectra (EN 15610 style)</h2>' +
            _image(out_dir / 'sections.png', 'section spectra heat map'))
    if (out_dir / 'support.png').is_file():
        part += ('<h3>Track support (sleeper passing, taken out of the roughness)</h3>' +
                 _image(out_dir / 'support.png', 'sleeper line per section'))
    path = out_dir / 'sections.csv'
    rows = read_rows(path) if path.is_file() else []
    if rows:
        # Each band level with its uncertainty (U_<band>_db) in one cell: "L ± U".
        header = [h for h in rows[0] if not h.startswith('U_')]
        shown = rows[:MAX_TABLE_ROWS]
        part += ('<p>Band levels in dB re 1 um, ± one standard deviation against the '
                 'section\'s own roughness; <code>valid_fraction</code>: the share of the '
                 'section where the estimate held (its levels are those of that share).</p>')
        part += _table(header, [[_with_uncertainty(r, h) for h in header] for r in shown],
                       table_id='sections')
        part += _more(rows, len(shown), 'sections.csv')
    return part


def _with_uncertainty(row, column: str) -> str:
    """Return a band level with its uncertainty (``U_<band>_db``) where both are known."""
    value, u = row[column], row.get('U' + column[1:]) if column.startswith('L_') else None
    return f'{value} ± {u}' if value and u else value


def _quality_part(out_dir: Path, summary) -> str:
    """Where the estimate holds: valid share per rail, metres per reason, the stretches."""
    quality = summary.get('quality')
    if not quality:
        return ''
    reasons = sorted({k for q in quality.values() for k in q['invalid_m_by_reason']})
    cells = [[rail, '' if q['valid_fraction'] is None else f"{100 * q['valid_fraction']:.1f}"]
             + [f"{q['invalid_m_by_reason'].get(k, 0.0):.1f}" for k in reasons]
             for rail, q in quality.items()]
    part = ('<h2>Where the estimate holds</h2><p>Bins outside these stretches are valid '
            '(<code>roughness.csv: &lt;rail&gt;_valid</code>); their standard deviation is '
            '<code>&lt;rail&gt;_std_m</code>, the band in the figure. The stretches are in '
            '<code>quality.csv</code>; the figure shades them.</p>')
    return part + _table(['rail', 'valid (%)'] + [f'{k} (m)' for k in reasons], cells,
                         table_id='quality')


def _calibration_part(out_dir: Path, summary) -> str:
    """Describe the calibration (values given and found, uncertainty) and the track changes."""
    record = summary.get('calibration', {})
    if record.get('mode', 'off') == 'off':
        return ''
    source = ('on this recording' if record['mode'] == 'auto'
              else f"from {html.escape(str(record.get('file', '')))}")
    scatter = ', '.join(f'{k} {v:.2f} dB' for k, v in record.get('scatter_db', {}).items())
    part = (f"<h2>Calibration ({source})</h2><p>track: "
            f"{html.escape(str(record.get('track_type')))}; spectral scatter: {scatter}; "
            f"applied: {record.get('applied')}.</p>")
    rows = [[name, f"{v['given']:.4g}", f"{v['calibrated']:.4g}", f"{v['factor']:.3f}",
             f"{100 * v['relative_sd']:.1f}",
             'fitted' if v.get('fitted', True) else 'kept as given']
            for name, v in record.get('values', {}).items()]
    part += _table(['value', 'given', 'calibrated', 'factor', '1 sd (%)', ''], rows,
                   table_id='calibration')
    for pair in record.get('inseparable', []):
        part += (f"<p>{html.escape(' and '.join(pair['values']))}: correlation "
                 f"{pair['correlation']:+.2f}, only their combination is fixed.</p>")
    if record['mode'] == 'auto':
        part += _image(out_dir / 'calibration.png', 'calibration criterion')
    changes = summary.get('track_changes', [])
    part += f'<h3>Track that differs from the calibrated model ({len(changes)})</h3>'
    part += _table(['from (m)', 'to (m)', 'support stiffness factor'],
                   [[f"{z['from_m']:.0f}", f"{z['to_m']:.0f}", f"{z['support_factor']:.2g}"]
                    for z in changes], table_id='track_changes') if changes else \
        '<p>None: the calibrated track fits the whole run.</p>'
    return part


def write_report(out_dir) -> Path:
    """Write ``report.html`` for a processed run in ``out_dir``."""
    out_dir = Path(out_dir)
    summary_path = out_dir / 'summary.json'
    if not summary_path.is_file():
        raise UserError(f'{out_dir}: no summary.json (run `train-rough process` first)')
    try:
        summary = json.loads(summary_path.read_text(encoding='utf-8'))
    except ValueError as exc:
        raise UserError(f'{summary_path}: not valid JSON ({exc})') from None
    parts = [f'<h1>Rail roughness report</h1><p>{html.escape(summary.get("vehicle", ""))} '
             f'&mdash; bag <code>{html.escape(summary.get("bag", ""))}</code></p>']
    facts = _facts(summary)
    parts.append('<h2>Summary</h2>' + _table(
        ['item', 'value'], facts, table_id='summary',
        row_class=lambda i: 'severe' if facts[i][0] == 'warning' else ''))
    parts.append('<h2>Roughness versus chainage</h2>' +
                 _image(out_dir / 'roughness.png', 'roughness versus chainage'))
    parts.append(_defects_part(out_dir, summary))
    parts.append(_quality_part(out_dir, summary))
    parts.append(_sections_part(out_dir))
    parts.append(_calibration_part(out_dir, summary))
    page = (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>Rail roughness '
            f'report</title><style>{REPORT_STYLE}</style></head><body>{"".join(parts)}'
            '</body></html>')
    path = out_dir / 'report.html'
    path.write_text(page, encoding='utf-8')
    return path


def _scale_fact(summary) -> tuple:
    scale = summary.get('odometry_scale', {'status': 'calibrated'})
    if scale['status'] == 'calibrated':
        return ('odometry scale error', f"{summary.get('odometry_scale_error', 0) * 100:+.4f} %")
    return ('odometry scale', f"not calibrated ({scale['status']}): {scale['reason']}")


def _facts(summary) -> list:
    """List the summary table's (item, value) rows."""
    band = summary.get('identifiable_band_m', [0, 0])
    sections = summary.get('sections', {})
    facts = [
        ('data', f"{summary.get('duration_s', 0):.1f} s, {summary.get('samples', 0)} samples "
                 f"x {summary.get('sensors', 0)} sensors"),
        ('processing', f"{summary.get('processing_s', 0):.1f} s "
                       f"({summary.get('realtime_factor', 0):.0f}x real time)"),
        ('model / filter', f"{summary.get('model')} ({summary.get('model_states')} states, "
                           f"{summary.get('track', 'rigid')} track), {summary.get('filter')}"),
        ('identifiable band', format_band(band)),
        ('sections', f"{sections.get('section_m', 100):g} m, 1/3-octave bands "
                     f"{format_section_bands(sections.get('bands_m', []))}"),
        _scale_fact(summary),
        ('defects found', str(summary.get('defects_found', 0))),
    ]
    for rail, count in sections.get('sections_exceeding_iso3095', {}).items():
        facts.append((f'{rail} rail: sections above ISO 3095',
                      f"{count} of {sections.get('section_m', 0):g} m"))
    facts += [('warning', w) for w in summary.get('warnings', [])]
    facts += [('assumed', a) for a in summary.get('assumed_defaults', [])]
    for rail, acc in summary.get('accuracy', {}).items():
        facts.append((f'{rail} rail vs truth', f"correlation {acc['correlation']:.3f}, levels "
                                               f"within {acc['max_abs_level_error_db']:.1f} dB"))
    if 'defect_accuracy' in summary:
        d = summary['defect_accuracy']
        facts.append(('defects vs truth', f"{d['matched']}/{d['true_defects']} found, "
                                          f"{d['false_alarms']} false alarms"))
    return facts
