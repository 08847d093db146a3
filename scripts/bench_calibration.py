"""Benchmark of self-calibration (issue #12): the filter given wrong files, before and after.

Usage: python scripts/bench_calibration.py [--work /tmp/bench_cal] [--only RUN[,RUN]]
       [--cases CASE[,CASE]] [--quick] [--doc docs/calibration_results.md]

What it measures. Simulated truth runs (built in memory from the shipped scenarios, simulated
once and cached under --work) are processed with vehicle (and track) files that are wrong in
one or several values, while the simulator kept the right ones:

- runs: rigid8 (``default``), rigid4 (``seed_study``, 4 sensors on the left rail),
  ballast8 (``flexible_track``), ballast4 (``flexible_track`` with the 4-sensor coach and a
  19.8 -> 24.2 m/s ramp), varying8 (``varying_track`` with the pad modulation at the sleeper
  spacing set to 0; ballast variation and the stiff zone kept).
- cases: the exact files; the Hertz constant x1.25 and x0.75; the bearing stiffness x0.3 and
  x3; the wheelset mass x1.1 and x0.9; a combination (Hertz x1.25, bearing x0.3, wheelset
  mass x0.9); on the ballasted runs also the pad and ballast stiffness both x1.4, both x0.6,
  pad x1.4 with ballast x0.6, and no track given (the filter told the track is rigid).

Each run x case is processed twice with ``app.process.process_bag``: as given (calibration
off) and with ``calibration: auto`` (the same wrong files, calibrated on the bag first), and
scored against the bag's ``truth/`` (1/3-octave band levels with the defect zones bridged,
correlation outside the defects).

How to read the table. Each cell is ``before -> after``. "worst band" is the largest
|level error| over the 1/3-octave bands (dB) of each rail; "corr" the correlation with the
truth outside the defect zones. The values columns are found/true: before, the factor the file
was given wrong by; after, what the calibration found relative to the simulator's value
(``none`` when no track was given, ``-`` where the value is not adjusted). "track" is the
track type found; "flagged" the stretches the calibrated run flags as track changes
(``summary.json: track_changes``; on a constant track any is a false flag). "result" checks
the issue's bars: 8 sensors, every band within 2 dB and correlation >= 0.98 per rail after
calibration; 4 sensors (the instrumented rail only) 3 dB and 0.95; the exact files:
calibration changes no band by more than 0.3 dB (whole run; not on varying8, whose
nominal track file is not exact); the track type right (rigid runs
stay rigid); on varying8, 2.5 dB and 0.98 outside the flagged stretches (``accuracy_outside_
track_changes``; the whole run when nothing is flagged, and always before calibration) and
the stiff zone flagged within 10 m of its ends. The failures are listed under the table with
the band and by how much.

Diagnostic runs (only with --only) change one thing of a run, to tell causes apart:
ballast4_const (ballast4 at a constant 20 m/s), ballast8_ramp (ballast8 with the ramp),
ballast8_22 (ballast8 at a constant 22 m/s, the ramp's mean),
ballast8_left (ballast8 with the 4-sensor coach, constant speed: the same as ballast4_const),
varying8_nozone and varying8_noballast (varying8 without the stiff zone / the random ballast).
"""
import argparse
import contextlib
from dataclasses import dataclass, replace
import hashlib
import io
import json
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import Dict, List, Optional, Tuple

from bench_common import (code_state, command_line, document_head, error_line,
                          markdown_table, write_document)

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.io.yamlio import dump_yaml
from train_rough_ros.model.adjustable import adjusted
from train_rough_ros.model.vehicle import load_vehicle, vehicle_to_dict
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario, SpeedProfile
from train_rough_ros.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'calibration_results.md'
HERTZ = 'contact.hertz_constant_n_per_m1p5'
BEARING = 'bearing.stiffness_n_per_m'
MASS = 'wheelset.mass_kg'
PAD = 'track.pad_stiffness_n_per_m'
BALLAST = 'track.ballast_stiffness_n_per_m'
VALUES = ((HERTZ, 'Hertz'), (BEARING, 'bearing'), (MASS, 'ws mass'), (PAD, 'pad'),
          (BALLAST, 'ballast'))
EXACT_CHANGE_DB = 0.3          # the exact model: calibration moves no band by more
TIMING_LENGTH_M = 500.0        # the cost bar: calibrate on 500 m within 60 s
TIMING_BAR_S = 60.0


@dataclass(frozen=True)
class Case:
    """A wrong model given to the filter: vehicle factors, and the track's (None: no track)."""

    name: str
    vehicle: Dict[str, float]
    track: Optional[Dict[str, float]] = None
    track_case: bool = False      # only on ballasted runs
    no_track: bool = False        # the filter told the track is rigid


CASES = (
    Case('exact', {}),
    Case('hertz x1.25', {HERTZ: 1.25}),
    Case('hertz x0.75', {HERTZ: 0.75}),
    Case('bearing x0.3', {BEARING: 0.3}),
    Case('bearing x3', {BEARING: 3.0}),
    Case('mass x1.1', {MASS: 1.1}),
    Case('mass x0.9', {MASS: 0.9}),
    Case('combo', {HERTZ: 1.25, BEARING: 0.3, MASS: 0.9}),
    Case('track x1.4', {}, {PAD: 1.4, BALLAST: 1.4}, track_case=True),
    Case('track x0.6', {}, {PAD: 0.6, BALLAST: 0.6}, track_case=True),
    Case('pad x1.4 ballast x0.6', {}, {PAD: 1.4, BALLAST: 0.6}, track_case=True),
    Case('no track', {}, None, track_case=True, no_track=True),
)
QUICK_CASES = ('exact', 'hertz x1.25', 'bearing x0.3')


@dataclass(frozen=True)
class Bars:
    """The issue's acceptance bars for a run after calibration."""

    band_db: float
    correlation: float
    outside_flagged: bool = False     # judged outside the stretches flagged as track changes


BARS_8 = Bars(2.0, 0.98)
BARS_4 = Bars(3.0, 0.95)
BARS_VARYING = Bars(2.5, 0.98, outside_flagged=True)
ZONE_END_M = 10.0              # a stiff zone is found when a flagged stretch ends this close


def _varying():
    scenario = load_scenario('varying_track')
    return replace(scenario, track_variation=replace(scenario.track_variation,
                                                     pad_modulation=0.0))


def _ballast4():
    return replace(load_scenario('flexible_track'), vehicle='manchester_coach_4sensors.yaml',
                   speed=SpeedProfile(kind='ramp', speed_mps=19.8, end_speed_mps=24.2))


def _ramp(scenario):
    return replace(scenario, speed=SpeedProfile(kind='ramp', speed_mps=19.8, end_speed_mps=24.2))


# run name -> (how to build its scenario, its bars)
RUNS = {
    'rigid8': (lambda: load_scenario('default'), BARS_8),
    'rigid4': (lambda: load_scenario('seed_study'), BARS_4),
    'ballast8': (lambda: load_scenario('flexible_track'), BARS_8),
    'ballast4': (_ballast4, BARS_4),
    'varying8': (_varying, BARS_VARYING),
}
# Diagnostic runs, only with --only: each changes one thing of a run above, to tell causes apart.
EXTRA_RUNS = {
    'ballast4_const': (lambda: replace(_ballast4(), speed=SpeedProfile()), BARS_4),
    'ballast8_ramp': (lambda: _ramp(load_scenario('flexible_track')), BARS_8),
    'ballast8_22': (lambda: replace(load_scenario('flexible_track'),
                                    speed=SpeedProfile(speed_mps=22.0)), BARS_8),
    'ballast8_left': (lambda: replace(load_scenario('flexible_track'),
                                      vehicle='manchester_coach_4sensors.yaml'), BARS_4),
    'varying8_nozone': (lambda: replace(_varying(), track_variation=replace(
        _varying().track_variation, zones=())), BARS_VARYING),
    'varying8_noballast': (lambda: replace(_varying(), track_variation=replace(
        _varying().track_variation, ballast_variation=0.0)), BARS_VARYING),
}


def say(text: str) -> None:
    """Write a progress line to stderr."""
    print(f'bench_calibration: {text}', file=sys.stderr, flush=True)


# --- the truth runs and the files given to the filter ---------------------------------------

def simulated_bag(work: Path, run: str):
    """Simulate ``run`` once into ``work/runs/RUN/bag``; returns (bag, scenario, vehicle)."""
    scenario = replace({**RUNS, **EXTRA_RUNS}[run][0](), name=run)
    fingerprint = hashlib.sha1(json.dumps(scenario.to_dict(), sort_keys=True,
                                          default=str).encode()).hexdigest()
    folder = work / 'runs' / run
    bag = folder / 'bag'
    stamp = folder / 'scenario.sha1'
    cached = (bag / 'truth' / 'contact_roughness.csv').is_file() and stamp.is_file() \
        and stamp.read_text().strip() == fingerprint
    if not cached:
        say(f'{run}: simulating {scenario.length_m:g} m ...')
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        t0 = time.perf_counter()
        write_simulation(simulate(scenario), bag)
        stamp.write_text(fingerprint + '\n')
        say(f'{run}: simulated in {time.perf_counter() - t0:.0f} s')
    return bag, scenario, load_vehicle(bag / 'truth' / 'vehicle.yaml')


def given_files(folder: Path, case: Case, vehicle, track) -> Tuple[Path, str]:
    """Write the vehicle (and track) files ``case`` gives the filter; returns (vehicle, track)."""
    folder.mkdir(parents=True, exist_ok=True)
    wrong_vehicle, wrong_track = adjusted(vehicle, track, {**case.vehicle, **(case.track or {})})
    slug = case.name.replace(' ', '_')
    vehicle_path = folder / f'vehicle_{slug}.yaml'
    dump_yaml(vehicle_to_dict(wrong_vehicle), vehicle_path)
    if track is None or case.no_track:
        return vehicle_path, 'rigid'
    track_path = folder / f'track_{slug}.yaml'
    dump_yaml({'track': {k: float(v) for k, v in vars(wrong_track).items()}}, track_path)
    return vehicle_path, str(track_path)


def cases_for(track, names: Optional[List[str]]) -> List[Case]:
    """Return the cases that apply to a run (track cases only with a track), as selected."""
    chosen = [c for c in CASES if track is not None or not c.track_case]
    return [c for c in chosen if names is None or c.name.replace(' ', '_') in names
            or c.name in names]


# --- processing one case ---------------------------------------------------------------------

def processed(bag: Path, vehicle_path: Path, track_spec: str, out: Path,
              calibration: str) -> Dict:
    """Process ``bag`` with the given files; returns the summary (its console text logged)."""
    params = params_from_dict({'track': track_spec, 'calibration': calibration})
    log = io.StringIO()
    with contextlib.redirect_stderr(log):
        summary = process_bag(bag, load_vehicle(vehicle_path), out, params, figure=False)
    out.with_name(out.name + '.log').write_text(log.getvalue(), encoding='utf-8')
    return summary


def scores(summary: Dict, rails, outside_flagged: bool = False) -> Dict:
    """Per instrumented rail: band errors, worst band, correlation outside defects.

    With ``outside_flagged``, the stretches flagged as track changes are left out too (when
    there are some).
    """
    key = 'accuracy_outside_track_changes' if outside_flagged else 'accuracy'
    out = {}
    for rail in rails:
        acc = summary.get(key, summary['accuracy'])[rail]
        out[rail] = {'bands_m': acc['bands_m'], 'error_db': acc['level_error_db'],
                     'estimate_db': acc['level_estimate_db'],
                     'worst_db': acc['max_abs_level_error_db'],
                     'correlation': acc['correlation_outside_defects']}
    return out


def found_over_true(calibration: Dict, vehicle, track) -> Dict[str, Optional[float]]:
    """Return the calibrated values over the simulator's (None: not calibrated)."""
    values = calibration.get('values', {})
    truth = {HERTZ: vehicle.contact.hertz_constant_n_per_m1p5,
             BEARING: vehicle.bearing.stiffness_n_per_m, MASS: vehicle.wheelset.mass_kg}
    if track is not None:
        truth.update({PAD: track.pad_stiffness_n_per_m,
                      BALLAST: track.ballast_stiffness_n_per_m})
    return {name: (values[name]['calibrated'] / truth[name]
                   if name in values and name in truth else None) for name, _ in VALUES}


def given_over_true(case: Case, track) -> Dict[str, Optional[float]]:
    """Return the factors the given files are wrong by (None: no such value given)."""
    out = {name: case.vehicle.get(name, 1.0) for name in (HERTZ, BEARING, MASS)}
    for name in (PAD, BALLAST):
        out[name] = None if track is None or case.no_track else (case.track or {}).get(name, 1.0)
    return out


def run_case(bag: Path, folder: Path, case: Case, vehicle, track, bars: Bars) -> Dict:
    """Process one case before and after calibration; returns its record for the table."""
    vehicle_path, track_spec = given_files(folder / 'files', case, vehicle, track)
    slug = case.name.replace(' ', '_')
    rails = sorted({s.side for s in vehicle.sensors})
    before = processed(bag, vehicle_path, track_spec, folder / 'out' / f'{slug}_off', 'off')
    after = processed(bag, vehicle_path, track_spec, folder / 'out' / f'{slug}_auto', 'auto')
    calibration = after['calibration']
    flagged = [(z['from_m'], z['to_m']) for z in after.get('track_changes', [])]
    return {'case': case.name, 'exact': not case.vehicle and not case.track and
            not case.no_track, 'before': scores(before, rails),
            'after': scores(after, rails, bars.outside_flagged), 'after_all': scores(
                after, rails), 'flagged': flagged,
            'outside_flagged': bool(bars.outside_flagged and flagged),
            'track_found': calibration.get('track_type'), 'applied': calibration.get('applied'),
            'given': given_over_true(case, track),
            'found': found_over_true(calibration, vehicle, track),
            'calibration_s': calibration.get('time_s'), 'total_s': after.get('total_s'),
            'warnings': calibration.get('warnings', [])}


# --- the bars ---------------------------------------------------------------------------------

def failures(record: Dict, bars: Bars, track_type: str, zones=()) -> List[str]:
    """Return what misses the issue's bars, each with the band and by how much ([] passes).

    ``zones``: the simulator's stiff zones (from_m, to_m), each to be flagged within
    :data:`ZONE_END_M` of its ends.
    """
    out = []
    for rail, s in record['after'].items():
        for band_m, err in zip(s['bands_m'], s['error_db']):
            if abs(err) > bars.band_db:
                out.append(f'{rail} {100 * band_m:.3g} cm: {err:+.2f} dB '
                           f'(bar {bars.band_db:g}, over by {abs(err) - bars.band_db:.2f})')
        if s['correlation'] < bars.correlation:
            out.append(f"{rail} correlation {s['correlation']:.3f} < {bars.correlation:g}")
    if record['track_found'] != track_type:
        out.append(f"track found {record['track_found']}, is {track_type}")
    for start_m, end_m in zones:
        if not any(abs(a - start_m) <= ZONE_END_M and abs(b - end_m) <= ZONE_END_M
                   for a, b in record['flagged']):
            out.append(f'stiff zone {start_m:g}-{end_m:g} m not flagged within '
                       f'{ZONE_END_M:g} m (flagged: {_stretches(record["flagged"])})')
    if record['exact'] and not bars.outside_flagged:    # a varying track has no exact file
        for rail, s in record['after_all'].items():
            moved = [a - b for a, b in zip(s['estimate_db'],
                                           record['before'][rail]['estimate_db'])]
            worst = max(range(len(moved)), key=lambda i: abs(moved[i]))
            if abs(moved[worst]) > EXACT_CHANGE_DB:
                out.append(f"{rail} exact model moved {100 * s['bands_m'][worst]:.3g} cm by "
                           f'{moved[worst]:+.2f} dB (bar {EXACT_CHANGE_DB:g})')
    return out


def exact_change_db(record: Dict) -> Optional[float]:
    """Return the largest band change calibration made with the exact files (dB)."""
    if not record.get('exact'):
        return None
    return max(abs(a - b) for rail in record['after_all'] for a, b in
               zip(record['after_all'][rail]['estimate_db'],
                   record['before'][rail]['estimate_db']))


def _stretches(flagged) -> str:
    return ', '.join(f'{a:.0f}-{b:.0f}' for a, b in flagged) or 'none'


# --- the table --------------------------------------------------------------------------------

def _pair(before, after, fmt: str) -> str:
    def one(v):
        return 'none' if v is None else format(v, fmt)
    return f'{one(before)} -> {one(after)}'


def _rail_cells(record: Dict, key: str, fmt: str) -> List[str]:
    cells = []
    for rail in ('left', 'right'):
        if rail in record['after']:
            cells.append(_pair(record['before'][rail][key], record['after'][rail][key], fmt))
        else:
            cells.append('-')
    return cells


def _value_cells(record: Dict) -> List[str]:
    cells = []
    for name, _ in VALUES:
        given, found = record['given'][name], record['found'][name]
        if given is None and found is None:
            cells.append('-')
        elif found is None:
            cells.append(_pair(given, None, '.2f').replace('-> none', '-> -'))
        else:
            cells.append(_pair(given, found, '.2f'))
    return cells


HEADER = (['run', 'case', 'worst band L (dB)', 'worst band R (dB)', 'corr L', 'corr R',
           'track'] + [f'{label} f/t' for _, label in VALUES]
          + ['flagged (m)', 'cal s', 'result'])


def table_row(run: str, record: Dict) -> List[str]:
    """Return one row of the table (an error row if the case raised)."""
    if 'error' in record:
        return [run, record['case'], f"ERROR: {record['error']}"] + [''] * (len(HEADER) - 4) \
            + ['FAIL']
    verdict = 'PASS' if not record['failures'] else f"FAIL ({len(record['failures'])})"
    if record['outside_flagged']:
        verdict += ' (outside flagged)'
    track = record['track_found'] + ('' if record['applied'] else ' (not applied)')
    return ([run, record['case']] + _rail_cells(record, 'worst_db', '.2f')
            + _rail_cells(record, 'correlation', '.3f') + [track] + _value_cells(record)
            + [_stretches(record['flagged']).replace('none', '-'),
               f"{record['calibration_s']:.1f}", verdict])


# --- the whole benchmark ----------------------------------------------------------------------

def bench_run(work: Path, run: str, case_names: Optional[List[str]]) -> List[Dict]:
    """Simulate ``run`` (cached) and measure each of its cases; a case that raises is kept."""
    try:
        bag, scenario, vehicle = simulated_bag(work, run)
    except Exception as exc:            # reported in the table, the other runs go on
        return [{'case': '(simulation)', 'error': error_line(exc, work / 'runs' / run)}]
    bars = {**RUNS, **EXTRA_RUNS}[run][1]
    track_type = 'rigid' if scenario.track is None else 'ballasted'
    variation = scenario.track_variation
    zones = [(z.from_m, z.to_m) for z in variation.zones] if variation else []
    records = []
    for case in cases_for(scenario.track, case_names):
        say(f'{run}: {case.name} ...')
        t0 = time.perf_counter()
        try:
            record = run_case(bag, work / 'runs' / run, case, vehicle, scenario.track, bars)
        except Exception as exc:        # reported in the table, the other cases go on
            records.append({'case': case.name, 'error': error_line(exc, work / 'runs' / run)})
            say(f"{run}: {case.name}: ERROR {records[-1]['error']}")
            continue
        record['failures'] = failures(record, bars, track_type, zones)
        records.append(record)
        say(f"{run}: {case.name}: {'PASS' if not record['failures'] else 'FAIL'} "
            f'({time.perf_counter() - t0:.0f} s)')
    return records


def time_calibrate(work: Path) -> Dict:
    """Time ``train-rough calibrate --length-m 500`` on rigid8 from the shell (wall time)."""
    bag, _, vehicle = simulated_bag(work, 'rigid8')
    folder = work / 'timing'
    exe = Path(sys.executable).parent / 'train-rough'
    command = [str(exe) if exe.is_file() else 'train-rough']
    out = {}
    for case in (CASES[0], next(c for c in CASES if c.name == 'combo')):
        vehicle_path, _ = given_files(folder, case, vehicle, None)
        args = command + ['calibrate', str(bag), '--vehicle', str(vehicle_path), '--out',
                          str(folder / f"cal_{case.name}.yaml"), '--length-m',
                          f'{TIMING_LENGTH_M:g}', '--quiet']
        say(f'timing: {" ".join(args[1:3])} ... ({case.name} file)')
        t0 = time.perf_counter()
        done = subprocess.run(args, capture_output=True, text=True)
        wall_s = time.perf_counter() - t0
        first = done.stdout.splitlines()[:1] or done.stderr.splitlines()[-1:]
        out[case.name] = {'wall_s': wall_s, 'rc': done.returncode, 'line': ' '.join(first)}
        say(f'timing: {case.name}: {wall_s:.1f} s (exit {done.returncode})')
    return out


def failure_lines(results: Dict[str, List[Dict]]) -> List[str]:
    """List each failing case with what misses the bars."""
    lines = []
    for run, records in results.items():
        for r in records:
            if 'error' in r:
                lines.append(f"- {run} / {r['case']}: error: {r['error']}")
            elif r['failures']:
                lines.append(f"- {run} / {r['case']}: " + '; '.join(r['failures']))
    return lines or ['- none']


def exact_lines(results: Dict[str, List[Dict]]) -> List[str]:
    """List the largest band change calibration made with the exact files, per run."""
    lines = []
    for run, records in results.items():
        for r in records:
            change = None if 'error' in r else exact_change_db(r)
            if change is not None:
                bar = ('not a bar: the varying track has no exact file'
                       if {**RUNS, **EXTRA_RUNS}[run][1].outside_flagged
                       else f'bar {EXACT_CHANGE_DB:g}')
                lines.append(f'- {run}: {change:.2f} dB ({bar})')
    return lines or ['- (no exact case run)']


def timing_lines(timing: Optional[Dict]) -> List[str]:
    """Describe the ``calibrate`` timings against the cost bar."""
    if not timing:
        return ['- not measured (--no-timing, or rigid8 not selected)']
    lines = []
    for name, t in timing.items():
        verdict = 'PASS' if t['rc'] == 0 and t['wall_s'] <= TIMING_BAR_S else 'FAIL'
        lines.append(f"- rigid8, {name} vehicle file: {t['wall_s']:.1f} s wall, exit {t['rc']} "
                     f"({verdict}, bar {TIMING_BAR_S:g} s): `{t['line']}`")
    return lines


def document(results: Dict[str, List[Dict]], timing: Optional[Dict], command: str,
             code: str) -> str:
    """Return the markdown file: command, date, machine, table, failures, timings."""
    rows = [table_row(run, r) for run, records in results.items() for r in records]
    process_s = [r['total_s'] for r in results.get('rigid8', [])
                 if r.get('case') == 'exact' and 'error' not in r]
    lines = document_head('Self-calibration: the filter given wrong files, before -> after '
                          '(issue #12)', command, code)
    lines += ['How to read it: see the docstring of `scripts/bench_calibration.py`. Cells are '
              'before -> after calibration; worst band = largest |1/3-octave level error| '
              '(defect zones bridged); corr = correlation outside the defects; f/t = value '
              'given (before) or found (after) over the simulator\'s.', '']
    lines += markdown_table(HEADER, rows)
    lines += ['', '## Cases that miss the bars', ''] + failure_lines(results)
    lines += ['', '## Exact files: largest band change made by calibration', '']
    lines += exact_lines(results)
    lines += ['', f'## Cost: `train-rough calibrate --length-m {TIMING_LENGTH_M:g}` from the '
              'shell', ''] + timing_lines(timing)
    if process_s:
        lines += [f'- `process --calibrate` on rigid8 (the default bag, exact files): '
                  f'{process_s[0]:.1f} s in all (summary.json total_s)']
    return '\n'.join(lines) + '\n'


def parse_args(argv=None):
    """Read the command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--work', default='/tmp/bench_cal', help='cache and scratch folder')
    p.add_argument('--only', help=f"runs, comma-separated ({', '.join(RUNS)}; diagnostic: "
                   f"{', '.join(EXTRA_RUNS)})")
    p.add_argument('--cases', help='cases, comma-separated (spaces as _: hertz_x1.25, ...)')
    p.add_argument('--quick', action='store_true',
                   help=f"rigid8 only, cases {', '.join(QUICK_CASES)}")
    p.add_argument('--no-timing', action='store_true', help='skip the calibrate timing')
    p.add_argument('--doc', help='markdown file to write (default: docs/calibration_results.md '
                   'on a full run, WORK/calibration_results.md otherwise)')
    return p.parse_args(argv)


def _selection(args) -> Tuple[List[str], Optional[List[str]]]:
    runs = ['rigid8'] if args.quick else (args.only.split(',') if args.only else list(RUNS))
    unknown = [r for r in runs if r not in RUNS and r not in EXTRA_RUNS]
    if unknown:
        raise SystemExit(f"bench_calibration: unknown run {unknown[0]!r} "
                         f"({', '.join(list(RUNS) + list(EXTRA_RUNS))})")
    cases = list(QUICK_CASES) if args.quick and not args.cases else (
        args.cases.split(',') if args.cases else None)
    known = {c.name for c in CASES} | {c.name.replace(' ', '_') for c in CASES}
    if cases and any(c not in known for c in cases):
        raise SystemExit(f"bench_calibration: unknown case in {args.cases!r} "
                         f"({', '.join(c.name.replace(' ', '_') for c in CASES)})")
    return runs, cases


def main(argv=None) -> int:
    """Run the benchmark; print the table; write the markdown file."""
    args = parse_args(argv)
    runs, cases = _selection(args)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    full = not (args.quick or args.only or args.cases)
    doc = Path(args.doc) if args.doc else (DOC if full else work / 'calibration_results.md')
    t0 = time.perf_counter()
    code = code_state()            # the code the processes import (now, at their start)
    results = {run: bench_run(work, run, cases) for run in runs}
    (work / 'results.json').write_text(json.dumps(results, indent=1, default=str))
    timing = None if args.no_timing or 'rigid8' not in runs else time_calibrate(work)
    command = command_line('bench_calibration.py', argv)
    if code_state() != code:
        code += f' (at the end: {code_state()}; the modules were imported at the start)'
    text = document(results, timing, command, code)
    write_document(doc, text)
    say(f'wrote {doc} in {time.perf_counter() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
