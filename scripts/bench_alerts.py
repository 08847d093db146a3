"""Benchmark of the defect alerts where the rail changes character (issue #13, item 3).

Usage: python scripts/bench_alerts.py [--work /tmp/bench_alerts] [--only NAME[,NAME]]
       [--doc docs/alerts_results.md]

What it measures. Each scenario (the shipped files) is simulated once and cached under
``--work/bags/NAME`` (re-simulated when the scenario file changes: ``scenario.sha1``), with
its ``roughness_zones`` applied (:func:`simulate_scenario`), then processed twice with
``app.process.process_bag`` and the coach's own vehicle file (the filter told the track where
the scenario has one, as ``test/conftest.py`` does): "before", the detector as it was before
issue #13 (``lead_m: 0``, the profile path at the slope's threshold, 5.2: exactly the old
detections), and "after", the defaults. The scenarios: ``default``, ``many_defects``, ``fast``,
``variable_speed`` (whose recall must not change), ``smooth_start_ground`` (60 m smooth start,
a 200 m ground section) and ``long_no_defects`` (6 km of defect-free rough rail).

How to read the table. "welds" and "squats": recall as ``summary.json: defect_accuracy``
counts it (welds an ideal detector separates, squats longer than ``2 v / fs``), with the
number counted; "FA" the false alarms (both rails), "FA/km" per km of track; "on truth" how
many of the false alarms the detector as it is now ("after") also finds on the band-limited
true profile: bumps of the simulated rail itself, not of the estimate or of a background
learnt on other rail.
The false alarms are listed under the table.
"""
import argparse
from dataclasses import replace
import hashlib
import json
from pathlib import Path
import sys
from typing import Dict, List

from bench_common import (code_state, command_line, document_head, error_line,
                          markdown_table, write_document)

from train_rough_ros.analysis.defects import detect, DetectorParams
from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.binning import bandpass_taps
from train_rough_ros.estimation.params import load_params
from train_rough_ros.evaluation.accuracy import band_limited_truth, load_profile_csv
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.sim import simulate as simulate_module
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'alerts_results.md'
SCENARIOS = ('default', 'many_defects', 'fast', 'variable_speed', 'smooth_start_ground',
             'long_no_defects')
VARIANTS = {'before': DetectorParams(lead_m=0.0, weld_profile_threshold_sigma=5.2),
            'after': DetectorParams()}
FA_PER_KM = 0.2               # the bar on the scenarios with changes of character


def say(text: str) -> None:
    """Write a progress line to stderr."""
    print(f'bench_alerts: {text}', file=sys.stderr, flush=True)


def simulate_scenario(scenario):
    """Simulate ``scenario`` (its ``roughness_zones`` included)."""
    return simulate_module.simulate(scenario)


def _fingerprint(scenario) -> str:
    data = json.dumps(scenario.to_dict(), sort_keys=True, default=str)
    return hashlib.sha1(data.encode()).hexdigest()


def simulated_bag(work: Path, name: str) -> Path:
    """Simulate ``name`` once into ``work/bags/NAME`` (again if its scenario changed)."""
    scenario = load_scenario(name)
    bag, stamp = work / 'bags' / name, work / 'bags' / f'{name}.sha1'
    if bag.is_dir() and stamp.is_file() and stamp.read_text().strip() == _fingerprint(scenario):
        return bag
    say(f'simulating {name} ({scenario.length_m / 1000:g} km)')
    result = simulate_scenario(scenario)
    write_simulation(result, bag)
    stamp.write_text(_fingerprint(scenario) + '\n')
    return bag


def _truth_features(bag: Path, out: Path, params: DetectorParams) -> List:
    """Detect on the band-limited true profile (same grid, band and settings)."""
    summary = json.loads((out / 'summary.json').read_text())
    shortest, longest = summary['identifiable_band_m']
    grid = load_profile_csv(out / 'roughness.csv')
    truth = load_profile_csv(bag / 'truth' / 'contact_roughness.csv')
    x = grid['chainage_m']
    taps = bandpass_taps(float(x[1] - x[0]), longest, shortest)
    return [d for rail in summary.get('rails', ('left', 'right'))
            for d in detect(x, band_limited_truth(truth, x, rail, taps), rail, taps, params)]


def _false_alarms(scores: Dict, out: Path, truth_defects_csv: Path) -> List[Dict]:
    """Return the detections no true defect explains (as ``defect_accuracy`` matches them)."""
    from train_rough_ros.analysis.defects import read_defects_csv
    from train_rough_ros.evaluation.defect_accuracy import match, read_truth_defects
    found = [d for d in read_defects_csv(out / 'defects.csv') if d.kind != 'void']
    _, false, _ = match(found, read_truth_defects(truth_defects_csv))
    assert len(false) == scores['false_alarms']
    return [{'chainage_m': d.chainage_m, 'rail': d.rail, 'kind': d.kind, 'depth_m': d.depth_m,
             'z': d.significance, 'threshold': d.threshold} for d in false]


def measure(work: Path, name: str, variant: str) -> Dict:
    """Process ``name``'s bag with one detector variant; its scores and false alarms."""
    bag = simulated_bag(work, name)
    scenario = load_scenario(name)
    params = load_params(ROOT / 'config' / 'estimator.yaml')
    if scenario.track is not None:
        params = replace(params, track='ballasted')
    out = work / 'out' / f'{name}_{variant}'
    detector = VARIANTS[variant]
    summary = process_bag(bag, load_vehicle(scenario.vehicle_path()), out, params,
                          figure=False, detector_params=detector)
    scores = summary['defect_accuracy']
    alarms = _false_alarms(scores, out, bag / 'truth' / 'defects.csv')
    on_truth = _truth_features(bag, out, DetectorParams()) if alarms else []
    for alarm in alarms:
        alarm['on_truth'] = any(d.rail == alarm['rail']
                                and abs(d.chainage_m - alarm['chainage_m']) <= 1.0
                                for d in on_truth)
    return {'km': scenario.length_m / 1000.0, 'scores': scores, 'alarms': alarms}


def _recall(scores: Dict, kind: str) -> str:
    value, count = scores[f'{kind}_recall'], scores[f'{kind}s_counted']
    return '-' if value is None else f'{value:.2f} ({count})'


def main(argv=None) -> int:
    """Measure every scenario before and after; write the table (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--work', type=Path, default=Path('/tmp/bench_alerts'))
    parser.add_argument('--only', default='', help='comma-separated scenario names')
    parser.add_argument('--doc', type=Path, default=DOC)
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(',') if n] or list(SCENARIOS)
    rows, listed, failures = [], [], []
    for name in names:
        results = {}
        for variant in VARIANTS:
            say(f'{name}: {variant}')
            try:
                results[variant] = measure(args.work, name, variant)
            except Exception as exc:         # one failed run is a row, not a lost table
                results[variant] = error_line(exc, args.work)
        cells = [name]
        for variant, result in results.items():
            if isinstance(result, str):
                cells += [result, '', '', '', '']
                failures.append(f'{name} {variant}: {result}')
                continue
            s, km = result['scores'], result['km']
            cells += [_recall(s, 'weld'), _recall(s, 'squat'), str(s['false_alarms']),
                      f"{s['false_alarms'] / km:.2f}",
                      str(sum(a['on_truth'] for a in result['alarms']))]
            listed += [f"- {name} {variant}: {a['chainage_m']:.2f} m {a['rail']} {a['kind']} "
                       f"{a['depth_m'] * 1e3:.3f} mm, z {a['z']:.2f} (threshold "
                       f"{a['threshold']:.1f}){', also on the truth' if a['on_truth'] else ''}"
                       for a in result['alarms']]
        km = next((r['km'] for r in results.values() if not isinstance(r, str)), None)
        rows.append(cells[:1] + [f'{km:g}' if km else '?'] + cells[1:])
    header = ['scenario', 'km'] + [f'{v} {c}' for v in VARIANTS
                                   for c in ('welds', 'squats', 'FA', 'FA/km', 'on truth')]
    after = DetectorParams()
    lines = document_head('Defect alerts where the rail changes character (issue #13)',
                          command_line('bench_alerts.py', argv), code_state())
    lines += ['How to read it: see the docstring of `scripts/bench_alerts.py`. "before": '
              '`lead_m: 0`, `weld_profile_threshold_sigma: 5.2` (the detector before issue '
              f'#13); "after": the defaults (`lead_m: {after.lead_m:g}`, `change_ratio: '
              f'{after.change_ratio:g}`, `weld_profile_threshold_sigma: '
              f'{after.weld_profile_threshold_sigma:g}`). Recall cells: recall (counted).', '']
    lines += markdown_table(header, rows) + ['', '## False alarms', '']
    lines += listed or ['none']
    if failures:
        lines += ['', '## Failed runs', ''] + [f'- {f}' for f in failures]
    write_document(args.doc, '\n'.join(lines) + '\n')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
