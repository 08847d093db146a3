"""Benchmark of sleeper passing (issue #15): the roughness before and after the support stage.

Usage: python scripts/bench_sleepers.py [--work /tmp/bench_sleep] [--only RUN[,RUN]]
       [--reuse DIR[,DIR]] [--check-before WORKTREE] [--node] [--doc docs/sleepers_results.md]

What it measures. Simulated truth runs (built in memory from the shipped scenarios, simulated
once and cached under --work; ``--reuse`` takes a bag of the same scenario from other folders
instead of simulating it again):

- sleepers8_20: ``varying_track`` (8 sensors, 20 m/s, pad +-15 % at 0.6 m, ballast +-25 %,
  stiff zone 400-460 m);
- sleepers8_30: the same at 30 m/s (sleeper passing at 50 Hz);
- sleepers4_ramp: ``varying_track_4sensors`` (the study's 4 sensors on the left rail,
  19.8 -> 24.2 m/s: v / d_s sweeps 33-40 Hz, through the wheelset-on-track resonance);
- sleepers8_065: ``varying_track`` with sleepers every 0.65 m;
- rigid8: ``default`` (rigid track), the control on which nothing may change, and whose
  recall is the 8-sensor runs' bar; rigid4: ``seed_study`` (4 sensors, rigid track), the
  4-sensor run's;
- plain8: ``varying_track`` without the pad modulation and without the zone: ballasted track
  with random ballast but no sleeper line, where no line may be reported.

Each run is processed four times with ``app.process.process_bag`` and the simulator's own
vehicle file, the filter given ``--track ballasted`` (its default track values; ``rigid`` on
rigid8): "before" and "before --calibrate" with the support stage switched off (every bin
passes it unchanged: what the pipeline published before issue #15), "after" and "after
--calibrate" as the code stands. The stage is switched off by replacing
``pipeline.support.SupportStage`` with a pass-through for the duration of the call (no
switch exists; the pass-through must follow the stage's interface: ``push``, ``flush``,
``screen``); ``--check-before WORKTREE`` processes the "before" variants again with the
code of a git worktree of the commit before the stage and reports how far apart the two are.

How to read the table. Band cells are the 1/3-octave level error against the rail truth (dB,
defect zones bridged; outside the stretches flagged as track changes when the run flags
some, which only a calibrated run does), left / right rail: the 63 cm band holds the
sleeper wavelength (0.6 and 0.65 m), 31.5 cm and 20 cm its second and third harmonics;
"other" the worst of the remaining bands. "corr" the correlation outside the defects.
"spacing" the spacing in use at the end of the run per rail, and the worst section's
spacing error. "line" the worst section's support line error (20 log10 est / truth,
``summary.json: support_accuracy``; the truth's equivalent is stated in
``train_rough_ros/evaluation/support_accuracy.py``) outside the flagged sections, the
flagged ones in brackets. "recall" the weld and squat recall on the instrumented rails
(separable welds, resolvable squats, as ``defect_accuracy`` counts them), "fa" the false
alarms (all rails). "vs before" the largest band level change against the
same run's "before" variant (whole run). "result" checks the issue's bars: every band within
2 dB (8 sensors) or 3 dB (4 sensors), the spacing within 1 % in every section and at the
end, every section's line within +-2 dB with none missed (outside flagged sections), weld
and squat recall at least the rigid control's; on the controls no line reported and no band
moved by more than 0.2 dB against "before". The failures are listed under the table; below
it, each section's line error, the worst band outside the simulator's stiff zone (what an
exact flag would leave) and what calibration moved.
"""
import argparse
import contextlib
from dataclasses import dataclass, replace
import hashlib
import io
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional

from bench_common import (code_state, command_line, document_head, error_line,
                          markdown_table, write_document)
from unittest import mock

from train_rough_ros.analysis.defects import defect_zones, read_defects_csv
from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.evaluation.accuracy import compare, load_profile_csv, weld_separability
from train_rough_ros.evaluation.defect_accuracy import read_truth_defects
from train_rough_ros.io.yamlio import load_yaml
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.pipeline.support import SupportStage
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario, SpeedProfile
from train_rough_ros.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'sleepers_results.md'
SPACING_PCT = 1.0              # the spacing found within 1 %
LINE_DB = 2.0                  # each section's line within +-2 dB of the truth's equivalent
UNCHANGED_DB = 0.2             # rigid / plain: no band moves by more against "before"
NAMED_BANDS = ((0.63, '63 cm'), (0.316, '31.5 cm'), (0.2, '20 cm'))


@dataclass(frozen=True)
class Run:
    """A truth run: how to build its scenario, its band bar, its kind, the filter's track."""

    build: Callable
    band_db: float
    kind: str                  # 'sleepers', 'rigid' (control) or 'plain' (control)
    track: str = 'ballasted'
    control: str = 'rigid8'    # the rigid run whose recall is the bar


def _varying(**variation):
    scenario = load_scenario('varying_track')
    return replace(scenario, track_variation=replace(scenario.track_variation, **variation))


RUNS = {
    'sleepers8_20': Run(lambda: load_scenario('varying_track'), 2.0, 'sleepers'),
    'sleepers8_30': Run(lambda: replace(load_scenario('varying_track'),
                                        speed=SpeedProfile(speed_mps=30.0)), 2.0, 'sleepers'),
    'sleepers4_ramp': Run(lambda: load_scenario('varying_track_4sensors'), 3.0, 'sleepers',
                          control='rigid4'),
    'sleepers8_065': Run(lambda: _varying(sleeper_spacing_m=0.65), 2.0, 'sleepers'),
    'rigid8': Run(lambda: load_scenario('default'), 2.0, 'rigid', 'rigid'),
    'rigid4': Run(lambda: load_scenario('seed_study'), 3.0, 'rigid', 'rigid', 'rigid4'),
    'plain8': Run(lambda: _varying(pad_modulation=0.0, zones=()), 2.0, 'plain'),
}
# variant -> (support stage on, calibration)
VARIANTS = {'before': (False, 'off'), 'before --calibrate': (False, 'auto'),
            'after': (True, 'off'), 'after --calibrate': (True, 'auto')}


def say(text: str) -> None:
    """Write a progress line to stderr."""
    print(f'bench_sleepers: {text}', file=sys.stderr, flush=True)


# --- the truth runs ---------------------------------------------------------------------------

def _comparable(data: Dict) -> str:
    """Return a scenario's plain data without its name, description and run record (JSON)."""
    data = {k: v for k, v in data.items() if k not in ('name', 'description', 'run')}
    return json.dumps(json.loads(json.dumps(data, default=str)), sort_keys=True)


def _reusable(scenario, folders: List[Path]) -> Optional[Path]:
    """Return a bag of ``scenario`` (same data but its name) in one of ``folders``, if any."""
    wanted = _comparable(scenario.to_dict())
    for folder in folders:
        for path in sorted(folder.glob('*/truth/scenario.yaml')) + sorted(
                folder.glob('*/bag/truth/scenario.yaml')):
            if _comparable(load_yaml(path)) == wanted and (
                    path.parent / 'contact_roughness.csv').is_file():
                return path.parent.parent
    return None


def simulated_bag(work: Path, run: str, reuse: List[Path]):
    """Simulate ``run`` once into ``work/runs/RUN/bag`` (or copy a reusable one); the bag."""
    scenario = replace(RUNS[run].build(), name=run)
    fingerprint = hashlib.sha1(_comparable(scenario.to_dict()).encode()).hexdigest()
    folder = work / 'runs' / run
    bag = folder / 'bag'
    stamp = folder / 'scenario.sha1'
    if (bag / 'truth' / 'contact_roughness.csv').is_file() and stamp.is_file() \
            and stamp.read_text().strip() == fingerprint:
        return bag
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    found = _reusable(scenario, reuse)
    if found is not None:
        say(f'{run}: the same scenario simulated in {found}: copied')
        shutil.copytree(found, bag)
    else:
        say(f'{run}: simulating {scenario.length_m:g} m ...')
        t0 = time.perf_counter()
        write_simulation(simulate(scenario), bag)
        say(f'{run}: simulated in {time.perf_counter() - t0:.0f} s')
    stamp.write_text(fingerprint + '\n')
    return bag


# --- processing -------------------------------------------------------------------------------

class PassThrough(SupportStage):
    """The support stage switched off: every bin passes at once, unchanged; no line, no rows."""

    def push(self, bins):
        """Return the bins as they came."""
        return {rail: b for rail, b in bins.items() if len(b.chainage_m)}

    def flush(self):
        """Hold nothing: nothing to return."""
        return {}

    def screen(self, defects):
        """Hand the weld/squat detections on as they come (no void detector runs)."""
        return sorted(defects, key=lambda d: d.chainage_m)


def processed(bag: Path, track: str, calibration: str, stage: bool, out: Path) -> Dict:
    """Process ``bag`` with its own vehicle file; returns the summary (console text logged)."""
    params = params_from_dict({'track': track, 'calibration': calibration})
    log = io.StringIO()
    switch = (contextlib.nullcontext() if stage else
              mock.patch('train_rough_ros.pipeline.support.SupportStage', PassThrough))
    with contextlib.redirect_stderr(log), switch:
        summary = process_bag(bag, load_vehicle(bag / 'truth' / 'vehicle.yaml'), out, params,
                              figure=False)
    out.with_name(out.name + '.log').write_text(log.getvalue(), encoding='utf-8')
    return summary


def record_of(summary: Dict) -> Dict:
    """Keep what the table needs from a summary."""
    flagged = bool(summary.get('track_changes'))
    accuracy = summary['accuracy_outside_track_changes'] if flagged else summary['accuracy']
    return {'accuracy': accuracy, 'accuracy_all': summary['accuracy'],
            'outside_flagged': flagged, 'flagged': [(z['from_m'], z['to_m']) for z in
                                                    summary.get('track_changes') or []],
            'defects': summary['defect_accuracy'],
            'support': summary.get('support_accuracy'), 'sleepers': summary.get('sleepers'),
            'track_found': summary.get('calibration', {}).get('track_type'),
            'calibrated': {name: v['calibrated'] / v['given'] for name, v in
                           summary.get('calibration', {}).get('values', {}).items()
                           if isinstance(v, dict) and v.get('given') and 'calibrated' in v},
            'total_s': summary.get('total_s')}


def bench_run(work: Path, run: str, reuse: List[Path]) -> Dict[str, Dict]:
    """Simulate ``run`` (cached) and process its four variants; an error is kept as a record."""
    try:
        bag = simulated_bag(work, run, reuse)
    except Exception as exc:            # reported in the table, the other runs go on
        return {'(simulation)': {'error': error_line(exc, work / 'runs' / run)}}
    out = {}
    truth = Truth(bag)
    for variant, (stage, calibration) in VARIANTS.items():
        say(f'{run}: {variant} ...')
        t0 = time.perf_counter()
        folder = work / 'runs' / run / 'out' / variant.replace(' --', '_')
        try:
            summary = processed(bag, RUNS[run].track, calibration, stage, folder)
            out[variant] = record_of(summary)
            out[variant]['recall'] = truth.recall(summary)
            out[variant]['outside_zones'] = truth.outside_zones(folder, summary)
        except Exception as exc:        # reported in the table, the other variants go on
            out[variant] = {'error': error_line(exc, work / 'runs' / run)}
        say(f'{run}: {variant}: {time.perf_counter() - t0:.0f} s')
    return out


class Truth:
    """A bag's truth, read once: its defects, the welds' separability, its stiff zones."""

    def __init__(self, bag: Path):
        self.bag = bag
        self.defects = read_truth_defects(bag / 'truth' / 'defects.csv')
        self.profile = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
        variation = load_yaml(bag / 'truth' / 'scenario.yaml').get('track_variation') or {}
        # A zone with its transitions: where the simulator's track is not the line's.
        self.zones = [(z['from_m'] - z.get('transition_m', 0.0),
                       z['to_m'] + z.get('transition_m', 0.0))
                      for z in variation.get('zones') or []]
        self._separability = None

    def recall(self, summary: Dict) -> Dict[str, Optional[float]]:
        """Weld and squat recall over the instrumented rails, counted as the evaluation does.

        Welds of separability at least ``min_weld_separability``, squats longer than
        ``min_squat_length_m`` (``summary.json: defect_accuracy``); found = not missed.
        """
        d = summary['defect_accuracy']
        rails = set(summary['accuracy'])
        welds = [t for t in self.defects if t.kind == 'weld']
        if self._separability is None:
            shortest, longest = summary['identifiable_band_m']
            self._separability = weld_separability(self.profile, welds, shortest, longest)
        separable = {id(t) for t, sep in zip(welds, self._separability)
                     if sep >= (d['min_weld_separability'] or 0.0)}
        missed = {(m['kind'], m['chainage_m'], m['rail']) for m in d['missed']}
        out = {}
        for kind, counted in (
                ('weld_recall', [t for t in welds if id(t) in separable]),
                ('squat_recall', [t for t in self.defects if t.kind == 'squat'
                                  and t.length_m > d['min_squat_length_m']])):
            mine = [t for t in counted if t.rail in rails]
            found = [t for t in mine if (t.kind, t.chainage_m, t.rail) not in missed]
            out[kind] = len(found) / len(mine) if mine else None
        return out

    def outside_zones(self, out_dir: Path, summary: Dict) -> Optional[Dict[str, float]]:
        """Worst band error per rail outside the simulator's stiff zones (None: no zone)."""
        if not self.zones:
            return None
        grid = load_profile_csv(out_dir / 'roughness.csv')
        x = grid['chainage_m']
        known = defect_zones(x, read_defects_csv(out_dir / 'defects.csv')) | defect_zones(
            x, self.defects)
        for a, b in self.zones:
            known |= (x >= a) & (x < b)
        shortest, longest = summary['identifiable_band_m']
        return {rail: acc['max_abs_level_error_db'] for rail, acc in
                compare(grid, self.profile, shortest, longest, exclude=known).items()}


# --- the bars ---------------------------------------------------------------------------------

def band_change_db(record: Dict, before: Dict) -> Optional[float]:
    """Return the largest band level change against ``before`` (whole run, any rail)."""
    if 'error' in before:
        return None
    return max((abs(a - b) for rail, acc in record['accuracy_all'].items()
                for a, b in zip(acc['level_estimate_db'],
                                before['accuracy_all'][rail]['level_estimate_db'])),
               default=None)


def failures(run: str, variant: str, record: Dict, results: Dict) -> List[str]:
    """Return what misses the issue's bars, with the numbers ([]: passes)."""
    spec = RUNS[run]
    out = []
    for rail, acc in record['accuracy'].items():
        for band_m, err in zip(acc['bands_m'], acc['level_error_db']):
            if abs(err) > spec.band_db:
                out.append(f'{rail} {100 * band_m:.3g} cm {err:+.2f} dB (bar {spec.band_db:g})')
    if spec.kind == 'sleepers':
        out += _sleeper_failures(record)
        reference = results.get(spec.control, {}).get(variant, {}).get('recall', {})
        for kind in ('weld_recall', 'squat_recall'):
            got, bar = record['recall'].get(kind), reference.get(kind, 1.0)
            if got is not None and bar is not None and got < bar:
                out.append(f'{kind} {got:.2f} < {spec.control} {bar:.2f}')
    else:
        lines = (record.get('sleepers') or {}).get('sections_with_line', 0)
        if lines:
            out.append(f'{int(lines)} sections report a line (none expected)')
        change = band_change_db(record, results[run][variant.replace('after', 'before')])
        if change is not None and change > UNCHANGED_DB:
            out.append(f'a band moved {change:.2f} dB against before (bar {UNCHANGED_DB:g})')
    return out


def _sleeper_failures(record: Dict) -> List[str]:
    """Return what misses the spacing and support-line bars of a run with sleeper passing."""
    out = []
    support = record.get('support') or {}
    true_m = next((s['spacing_true_m'] for s in support.values()), None)
    for rail, used in ((record.get('sleepers') or {}).get('spacing_m') or {}).items():
        if rail not in record['accuracy']:
            continue                   # a rail without sensors
        if used is None or true_m is None or abs(used / true_m - 1) * 100 > SPACING_PCT:
            out.append(f'{rail} spacing in use {used} (true {true_m})')
    for rail, s in support.items():
        if rail not in record['accuracy']:
            continue
        worst = s['spacing_error_max_pct']
        if worst is not None and worst > SPACING_PCT:
            out.append(f'{rail} a section\'s spacing off by {worst:.2f} % (bar {SPACING_PCT:g})')
        for sec in s['sections']:
            err = sec['line_error_db']
            if sec['flagged']:
                continue
            if err is None:
                out.append(f"{rail} {sec['start_m']:.0f} m: no line (truth "
                           f"{sec['truth_line_um']:.1f} um)")
            elif abs(err) > LINE_DB:
                out.append(f"{rail} {sec['start_m']:.0f} m: line {err:+.2f} dB (bar {LINE_DB:g})")
    if not support:
        out.append('no support_accuracy in the summary')
    return out


# --- the table --------------------------------------------------------------------------------

HEADER = ['run', 'variant', '63 cm', '31.5 cm', '20 cm', 'other (worst)', 'corr', 'spacing',
          'line dB', 'recall w/s', 'fa', 'vs before', 'result']


def _rails(record: Dict) -> List[str]:
    return [r for r in ('left', 'right') if r in record['accuracy']]


def _band_cells(record: Dict) -> List[str]:
    cells = []
    named = []
    for target, _ in NAMED_BANDS:
        parts = []
        for rail in _rails(record):
            acc = record['accuracy'][rail]
            i = min(range(len(acc['bands_m'])), key=lambda k: abs(acc['bands_m'][k] - target))
            named.append(i)
            parts.append(f"{acc['level_error_db'][i]:+.2f}")
        cells.append(' / '.join(parts))
    parts = []
    for rail in _rails(record):
        acc = record['accuracy'][rail]
        others = [k for k in range(len(acc['bands_m'])) if k not in named]
        k = max(others, key=lambda j: abs(acc['level_error_db'][j]))
        parts.append(f"{acc['level_error_db'][k]:+.2f} ({100 * acc['bands_m'][k]:.3g})")
    return cells + [' / '.join(parts)]


def _spacing_cell(record: Dict) -> str:
    used = (record.get('sleepers') or {}).get('spacing_m') or {}
    values = [used.get(r) for r in _rails(record)]
    if not any(values):
        return 'none'
    text = ' / '.join('none' if v is None else f'{v:.4f}' for v in values)
    worst = [s['spacing_error_max_pct'] for r, s in (record.get('support') or {}).items()
             if r in record['accuracy'] and s['spacing_error_max_pct'] is not None]
    return text + (f' (sections <= {max(worst):.2f} %)' if worst else '')


def _line_cell(record: Dict) -> str:
    support = {r: s for r, s in (record.get('support') or {}).items() if r in record['accuracy']}
    if not support:
        return '-'
    outside = [s['line_error_max_abs_db'] for s in support.values()
               if s['line_error_max_abs_db'] is not None]
    inside = [s['line_error_flagged_max_abs_db'] for s in support.values()
              if s['line_error_flagged_max_abs_db'] is not None]
    text = f'{max(outside):.2f}' if outside else 'none'
    return text + (f' [{max(inside):.2f}]' if inside else '')


def table_row(run: str, variant: str, record: Dict, results: Dict) -> List[str]:
    """Return one row of the table (an error row if the variant raised)."""
    if 'error' in record:
        return [run, variant, f"ERROR: {record['error']}"] + [''] * (len(HEADER) - 4) + ['FAIL']
    d = record['defects']
    corr = ' / '.join(f"{record['accuracy'][r]['correlation_outside_defects']:.3f}"
                      for r in _rails(record))
    recall = '/'.join('-' if record['recall'].get(k) is None else f"{record['recall'][k]:.2f}"
                      for k in ('weld_recall', 'squat_recall'))
    if variant.startswith('before'):
        change, verdict = '', '(reference)'
    else:
        value = band_change_db(record, results[run][variant.replace('after', 'before')])
        change = '-' if value is None else f'{value:.2f}'
        verdict = 'PASS' if not record['failures'] else f"FAIL ({len(record['failures'])})"
    if record['outside_flagged']:
        verdict += ' (outside flagged)'
    return ([run, variant] + _band_cells(record)
            + [corr, _spacing_cell(record), _line_cell(record), recall,
               str(d['false_alarms']), change, verdict])


def failure_lines(results: Dict) -> List[str]:
    """List each failing after-variant with what misses the bars."""
    lines = []
    for run, variants in results.items():
        for variant, r in variants.items():
            if 'error' in r:
                lines.append(f"- {run} / {variant}: error: {r['error']}")
            elif r.get('failures'):
                lines.append(f"- {run} / {variant}: " + '; '.join(r['failures']))
    return lines or ['- none']


def zone_lines(results: Dict) -> List[str]:
    """Per run with a stiff zone, the worst band outside it (transitions included)."""
    lines = []
    for run, variants in results.items():
        cells = []
        for variant, r in variants.items():
            worst = r.get('outside_zones')
            if worst:
                cells.append(f"{variant} {' / '.join(f'{v:.2f}' for v in worst.values())}")
        if cells:
            lines.append(f'- {run}: ' + '; '.join(cells))
    return lines or ['- (no run with a stiff zone)']


def calibration_lines(results: Dict) -> List[str]:
    """Per run, the values calibration moved (found over the simulator's: the files are exact)."""
    lines = []
    for run, variants in results.items():
        for variant in ('before --calibrate', 'after --calibrate'):
            moved = {name.split('.')[-1]: f for name, f in
                     variants.get(variant, {}).get('calibrated', {}).items()
                     if abs(f - 1.0) > 0.005}
            lines.append(f"- {run} / {variant}: " + (', '.join(
                f'{name} x{f:.3f}' for name, f in moved.items()) or 'nothing moved'))
    return lines


def support_lines(results: Dict) -> List[str]:
    """Per run (after --calibrate), each section's line error, the flagged ones marked."""
    lines = []
    for run, variants in results.items():
        record = variants.get('after --calibrate', {})
        for rail, s in (record.get('support') or {}).items():
            if rail not in record.get('accuracy', {}):
                continue
            cells = [f"{sec['start_m']:.0f}:" + ('-' if sec['line_error_db'] is None else
                                                 f"{sec['line_error_db']:+.1f}")
                     + ('*' if sec['flagged'] else '') for sec in s['sections']]
            lines.append(f"- {run} {rail}: {' '.join(cells)} (F = "
                         f"{s['sections'][0]['line_factor']:.3f} at "
                         f"{s['sections'][0]['speed_mps']:.1f} m/s)" if s['sections'] else
                         f'- {run} {rail}: no section')
    return lines or ['- (no run with a truth track)']


# --- the checks beside the table --------------------------------------------------------------

OLD_CODE = ('import sys\n'
            'from train_rough_ros.app.process import process_bag\n'
            'from train_rough_ros.estimation.params import params_from_dict\n'
            'from train_rough_ros.model.vehicle import load_vehicle\n'
            'bag, out, track, cal = sys.argv[1:5]\n'
            "process_bag(bag, load_vehicle(bag + '/truth/vehicle.yaml'), out,\n"
            "            params_from_dict({'track': track, 'calibration': cal}), figure=False)\n")


def check_before(work: Path, worktree: Path, results: Dict) -> List[str]:
    """Process the "before" variants with ``worktree``'s code; the largest band difference."""
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=worktree,
                            capture_output=True, text=True).stdout.strip()
    env = dict(os.environ, PYTHONPATH=str(worktree))
    lines = []
    for run, variants in results.items():
        for variant in ('before', 'before --calibrate'):
            record = variants.get(variant)
            if record is None or 'error' in record:
                continue
            out = work / 'runs' / run / 'old' / variant.replace(' --', '_')
            bag = work / 'runs' / run / 'bag'
            done = subprocess.run([sys.executable, '-c', OLD_CODE, str(bag), str(out),
                                   RUNS[run].track, VARIANTS[variant][1]], cwd=worktree,
                                  env=env, capture_output=True, text=True)
            if done.returncode:
                lines.append(f'- {run} / {variant}: the old code failed: '
                             f'{done.stderr.strip().splitlines()[-1:]}')
                continue
            old = json.loads((out / 'summary.json').read_text())
            change = band_change_db(record, {'accuracy_all': old['accuracy']})
            lines.append(f'- {run} / {variant}: largest band difference {change:.3f} dB')
    return ['## "before" against the code before the support stage', '',
            f'"before" (the stage switched off) against the code at {commit} ({worktree}), '
            'the same bags and files:', ''] + lines


LIVE_PERIOD_S = 0.05          # config/node.yaml processing_period_s: the bins of one call


def stage_cost(work: Path, results: Dict) -> List[str]:
    """Time the support stage alone on each run's "before" bins, in the node's block sizes.

    The bins the stage would have taken (``roughness.csv`` of "before", the stage off) are
    pushed rail by rail in blocks of one processing period's travel (``v * 0.05 s``), as the
    node's calls bring them; CPU time (this process) over the data's duration.
    """
    from train_rough_ros.estimation.binning import Bins
    lines = []
    for run, variants in results.items():
        before = variants.get('before', {})
        folder = work / 'runs' / run / 'out' / 'before'
        if 'error' in before or not (folder / 'summary.json').is_file():
            continue
        summary = json.loads((folder / 'summary.json').read_text())
        grid = load_profile_csv(folder / 'roughness.csv')
        rails = [r for r in ('left', 'right') if r in before['accuracy']]
        bin_m = float(summary['params']['bin_m'])
        stage = SupportStage(rails, bin_m, summary['identifiable_band_m'][0])
        x = grid['chainage_m']
        step = max(1, int(round(summary['max_speed_mps'] * LIVE_PERIOD_S / bin_m)))
        t0 = time.process_time()
        for i in range(0, len(x), step):
            stage.push({r: Bins(x[i:i + step], grid[f'{r}_m'][i:i + step]) for r in rails})
        stage.flush()
        cpu_s = time.process_time() - t0
        engaged = ', '.join(f"{r} {'engaged' if s else 'passing'}"
                            for r, s in stage.spacings_m().items())
        lines.append(f"- {run}: {1e3 * cpu_s:.0f} ms CPU for {summary['duration_s']:.0f} s "
                     f"of data = {100 * cpu_s / summary['duration_s']:.2f} % of one core "
                     f'({len(x) // step} calls of {step} bins per rail; {engaged})')
    return ['## The support stage alone, in the node\'s block sizes', '',
            'Its bins (the run\'s "before" roughness.csv) pushed one processing period '
            f'({LIVE_PERIOD_S * 1e3:.0f} ms of travel) at a time, CPU time in this process:',
            ''] + lines


def node_benchmark() -> List[str]:
    """Run ``scripts/bench_node.py --seconds 60`` as it is; its printed figures."""
    say('node benchmark (60 s) ...')
    done = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'bench_node.py')],
                          capture_output=True, text=True, cwd=ROOT)
    printed = [line for line in done.stdout.splitlines() if ':' in line
               and not line.startswith('simulating')]
    return ['## Node CPU and latency with the support stage', '',
            f'`python scripts/bench_node.py` as it is (exit {done.returncode}; the default '
            'scenario, rigid track: the stage searches each section and passes the bins):', '']\
        + [f'- {line}' for line in printed] + [
            '', "Today's budget (README.md, docs/live.md: Node benchmark): 24 % of one core, "
            'latency p50 5.4 ms, p99 14 ms (worst 10 s window 20 ms), 0 samples lost; '
            'targets CPU <= 50 %, p99 <= 100 ms.']


def document(results: Dict, extra: List[str], command: str, code: str) -> str:
    """Return the markdown file: command, date, machine, table, failures, line errors."""
    rows = [table_row(run, variant, r, results) for run, variants in results.items()
            for variant, r in variants.items()]
    lines = document_head('Sleeper passing: the roughness before and after the support stage '
                          '(issue #15)', command, code)
    lines += ['How to read it: see the docstring of `scripts/bench_sleepers.py`. Band cells: '
              '1/3-octave level error vs the rail truth (dB, defect zones bridged, outside '
              'flagged track changes where a calibrated run flags some), left / right; '
              'line: worst section\'s support line error outside flagged sections [flagged].', '']
    lines += markdown_table(HEADER, rows)
    lines += ['', '## Variants that miss the bars', ''] + failure_lines(results)
    lines += ['', '## Support line error per section (after --calibrate; dB, * flagged)', '']
    lines += support_lines(results)
    lines += ['', "## Worst band outside the simulator's stiff zone, its transitions included "
              '(dB, left / right)', '', 'What the bars would see if every run flagged the zone '
              'exactly (an uncalibrated run flags nothing: the monitor needs a calibration).',
              ''] + zone_lines(results)
    lines += ['', '## What calibration moved (found / simulator\'s; the files given are exact)',
              ''] + calibration_lines(results)
    for block in extra:
        lines += [''] + block
    return '\n'.join(lines) + '\n'


def parse_args(argv=None):
    """Read the command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--work', default='/tmp/bench_sleep', help='cache and scratch folder')
    p.add_argument('--only', help=f"runs, comma-separated ({', '.join(RUNS)})")
    p.add_argument('--reuse', help='folders holding simulated bags (NAME/truth or '
                   'NAME/bag/truth) to take a run from instead of simulating it')
    p.add_argument('--check-before', help='a git worktree of the commit before the support '
                   'stage: process the "before" variants with its code too and compare')
    p.add_argument('--node', action='store_true', help='also run scripts/bench_node.py')
    p.add_argument('--doc', help='markdown file to write (default: docs/sleepers_results.md '
                   'on a full run, WORK/sleepers_results.md otherwise)')
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the benchmark; print the table; write the markdown file."""
    args = parse_args(argv)
    runs = args.only.split(',') if args.only else list(RUNS)
    unknown = [r for r in runs if r not in RUNS]
    if unknown:
        raise SystemExit(f"bench_sleepers: unknown run {unknown[0]!r} ({', '.join(RUNS)})")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    reuse = [Path(p) for p in args.reuse.split(',')] if args.reuse else []
    doc = Path(args.doc) if args.doc else (work / 'sleepers_results.md' if args.only else DOC)
    t0 = time.perf_counter()
    code = code_state()
    # The rigid controls first: their recall is the bar of the runs with sleeper passing.
    results = {run: bench_run(work, run, reuse)
               for run in sorted(runs, key=lambda r: RUNS[r].kind != 'rigid')}
    results = {run: results[run] for run in runs}
    for run, variants in results.items():
        for variant, record in variants.items():
            if 'error' not in record and variant.startswith('after'):
                record['failures'] = failures(run, variant, record, results)
    (work / 'results.json').write_text(json.dumps(results, indent=1, default=str))
    extra = []
    if args.check_before:
        extra.append(check_before(work, Path(args.check_before), results))
    extra.append(stage_cost(work, results))
    if args.node:
        extra.append(node_benchmark())
    command = command_line('bench_sleepers.py', argv)
    text = document(results, extra, command, code)
    write_document(doc, text)
    say(f'wrote {doc} in {time.perf_counter() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
