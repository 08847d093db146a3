"""Benchmark of the per-bin roughness uncertainty (issue #13, item 2): calibration and coverage.

Usage: python scripts/bench_coverage.py [--work /tmp/bench_cov] [--only RUN[,RUN]]
       [--calibrate] [--doc docs/uncertainty_results.md]

Simulated truth runs (shipped scenarios, simulated once and cached under ``--work``; the bags
of ``/tmp/bench_cal/runs/*/bag`` are taken when they are there and simulated from the same
scenario) are processed with the exact vehicle and track files. Per rail, the standard
deviation of each bin comes from :mod:`train_rough_ros.estimation.uncertainty` on the run's own
``roughness.csv`` (the speed per bin from the scenario's speed profile) and is compared with
the error ``estimate - band-limited truth`` over the *valid* bins: past the first 30 m, not
NaN, and outside the defect zones (``analysis.defects.defect_zones`` of the true defects,
reach ``bridge_reach_m``). "68 %" is the fraction of valid bins with ``|e| <= std``, "95 %"
with ``|e| <= 1.96 std`` (bars: 60-76 % and 90-98 %).

The model-error coefficients (``uncertainty.MODEL_ERROR``) were fitted by ``--calibrate`` on
the TRAINING runs only (``TRAINING``); every other run verifies them.
"""
import argparse
import json
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Dict, List, Optional

import numpy as np

from bench_common import code_state, command_line, document_head, markdown_table, write_document

from train_rough_ros.analysis.defects import bridge_reach_m, defect_zones
from train_rough_ros.estimation import uncertainty as unc
from train_rough_ros.estimation.binning import bandpass_taps
from train_rough_ros.estimation.estimator import RoughnessEstimator
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.evaluation.accuracy import band_limited_truth, load_profile_csv
from train_rough_ros.evaluation.defect_accuracy import read_truth_defects
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.io.yamlio import load_yaml
from train_rough_ros.sim.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'uncertainty_results.md'
EDGE_M = 30.0
# name: (scenario, vehicle file, track for the filter, cached bag of bench_calibration or None)
RUNS = {
    'rigid8': ('default', 'manchester_coach.yaml', 'rigid', 'rigid8'),
    'ballast4': (None, 'manchester_coach_4sensors.yaml', 'ballasted', 'ballast4'),
    'rigid4': ('seed_study', 'manchester_coach_4sensors.yaml', 'rigid', 'rigid4'),
    'ballast8': ('flexible_track', 'manchester_coach.yaml', 'ballasted', 'ballast8'),
    'varspeed8': ('variable_speed', 'manchester_coach.yaml', 'rigid', None),
    'fast8': ('fast', 'manchester_coach.yaml', 'ballasted', None),
    'varying8': (None, 'manchester_coach.yaml', 'ballasted', 'varying8'),
    'varying4': ('varying_track_4sensors', 'manchester_coach_4sensors.yaml', 'ballasted', None),
    'study4fast': ('study_layout_fast', 'manchester_coach_4sensors.yaml', 'rigid', None),
}
TRAINING = ('rigid8', 'fast8', 'ballast4', 'rigid4')
DESCRIPTION = {
    'rigid8': '8 sensors, rigid, 20 m/s, ISO 3095 -6 dB',
    'ballast4': '4 sensors (left), ballasted, 19.8-24.2 m/s ramp, +10 dB',
    'rigid4': '4 sensors (left, the study), rigid, 20 m/s, -6 dB',
    'ballast8': '8 sensors, ballasted, 20 m/s, +10 dB',
    'varspeed8': '8 sensors, rigid, 14-26 m/s sinusoidal, -6 dB',
    'fast8': '8 sensors, ballasted, 30 m/s, -6 dB',
    'varying8': '8 sensors, varying track (sleepers, ballast, stiff zone), 20 m/s, 0 dB',
    'varying4': '4 sensors (left), varying track, 19.8-24.2 m/s ramp, 0 dB',
    'study4fast': '4 sensors (left, the study), rigid, 25-30 m/s, -3 dB, wheels lifting',
}


def say(text: str) -> None:
    """Progress on stderr (the document goes to stdout)."""
    print(text, file=sys.stderr, flush=True)


def bag_of(work: Path, run: str) -> Path:
    """Return the run's bag, simulated here once (with the simulator's sensor description).

    Not bench_calibration's cached bags: those predate the sensor description (the filter
    then assumes no delay), which changes the errors the tables are fitted to.
    """
    scenario, _, _, _ = RUNS[run]
    bag = work / 'runs' / run / 'bag'
    if not (bag / 'truth').is_dir():
        say(f'{run}: simulating')
        if bag.exists():
            shutil.rmtree(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
        from bench_calibration import RUNS as CALIBRATION_RUNS
        from train_rough_ros.sim.output import write_simulation
        from train_rough_ros.sim.scenario import load_scenario
        from train_rough_ros.sim.simulate import simulate
        built = load_scenario(scenario) if scenario else CALIBRATION_RUNS[RUNS[run][3]][0]()
        write_simulation(simulate(built), bag)
    return bag


def processed(work: Path, run: str) -> Path:
    """Return the run's output folder (processed once, again when the bag is newer)."""
    _, vehicle, track, _ = RUNS[run]
    bag = bag_of(work, run)
    out = work / 'runs' / run / 'out'
    summary = out / 'summary.json'
    if not summary.is_file() or summary.stat().st_mtime < (bag / 'metadata.yaml').stat().st_mtime:
        say(f'{run}: processing')
        out.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(ROOT / '.venv' / 'bin' / 'train-rough'), 'process', str(bag),
                        '--vehicle', str(ROOT / 'config' / 'vehicles' / vehicle), '--track',
                        track, '--out', str(out), '--quiet'], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return out


def speed_at_chainage(truth_dir: Path, chainage_m: np.ndarray) -> np.ndarray:
    """Return the reference point's speed at each chainage (the scenario's profile)."""
    data = load_yaml(truth_dir / 'scenario.yaml')
    data.pop('run', None)                   # what the simulator reports of the run
    scenario = scenario_from_dict(data, source=str(truth_dir / 'scenario.yaml'))
    duration = scenario.speed.duration_for(scenario.length_m)
    t = np.linspace(0.0, duration, 200001)
    v = scenario.speed.speed_at(t, duration)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return np.interp(chainage_m, scenario.start_chainage_m + d, v)


def run_data(work: Path, run: str) -> Dict:
    """Return everything the coverage needs of one processed run, per rail."""
    out = processed(work, run)
    summary = json.loads((out / 'summary.json').read_text())
    truth_dir = Path(summary['bag']) / 'truth'
    params = params_from_dict({k: v for k, v in summary['params'].items()
                               if k not in ('calibration',)})
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / RUNS[run][1])
    estimator = RoughnessEstimator(vehicle, params, summary['sampling_rate_hz'],
                                   r_mps2_sq=summary['measurement_variance_mps2_sq'],
                                   max_speed_mps=summary['max_speed_mps'])
    grid = load_profile_csv(out / 'roughness.csv')
    x = grid['chainage_m']
    shortest, longest = summary['identifiable_band_m']
    taps = bandpass_taps(params.bin_m, longest, shortest)
    truth = load_profile_csv(truth_dir / 'contact_roughness.csv')
    zones = defect_zones(x, read_truth_defects(truth_dir / 'defects.csv'), bridge_reach_m())
    speed = speed_at_chainage(truth_dir, x)
    rails = {}
    for rail in summary['rails']:
        est = grid[f'{rail}_m']
        ref = band_limited_truth(truth, x, rail, taps)
        finite = np.isfinite(est) & np.isfinite(ref)
        valid = finite & (x >= x[finite].min() + EDGE_M) & ~zones
        if f'{rail}_valid' in grid:          # and where the output says the estimate holds
            valid &= grid[f'{rail}_valid'] == 1
        rails[rail] = {'estimate_m': est, 'error_m': est - ref, 'valid': valid}
    return {'run': run, 'x': x, 'speed_mps': speed, 'estimator': estimator, 'rails': rails,
            'band_m': (shortest, longest), 'bin_m': params.bin_m, 'summary': summary}


def uncertainty_of(data: Dict, model=None) -> Dict[str, unc.BinUncertainty]:
    """Build one :class:`BinUncertainty` per rail, as the estimator would."""
    return unc.rail_uncertainties(data['estimator'], model=model)


def coverage(data: Dict, model=None) -> Dict[str, Dict]:
    """Per rail: the fractions of valid bins inside +-1 and +-1.96 std, and the std's scale."""
    out = {}
    for rail, u in uncertainty_of(data, model).items():
        r = data['rails'][rail]
        std = u.std_m(r['estimate_m'], data['speed_mps'])
        ok = r['valid'] & np.isfinite(std)
        e = np.abs(r['error_m'][ok])
        out[rail] = {'c68': float(np.mean(e <= std[ok])),
                     'c95': float(np.mean(e <= 1.96 * std[ok])),
                     'error_rms_um': float(np.sqrt(np.mean(e ** 2)) * 1e6),
                     'std_rms_um': float(np.sqrt(np.mean(std[ok] ** 2)) * 1e6),
                     'noise_um': float(np.sqrt(np.median(u.noise_variance_m2(
                         data['speed_mps'][ok]))) * 1e6),
                     'bins': int(ok.sum())}
    return out


def calibrate(datas: List[Dict], axis: str) -> Dict[str, unc.ModelErrorTable]:
    """Fit ``alpha`` per band and layout on the training runs (module ``uncertainty``)."""
    samples: Dict[str, List] = {}
    for data in datas:
        for rail, u in uncertainty_of(data).items():
            r = data['rails'][rail]
            rows = u.fit_samples(r['estimate_m'], r['error_m'], r['valid'], data['speed_mps'])
            samples.setdefault(u.layout, []).append(rows)
            alone = unc.fit_table([rows], axis)
            say(f"{data['run']} {rail} ({u.layout}) alone: " + ', '.join(
                f'{f:.1f} {a:.3f}' for f, a in zip(alone.points, alone.alpha)))
    tables = {layout: unc.fit_table(items, axis) for layout, items in samples.items()}
    return {layout: _coverage_scaled(datas, tables, layout) for layout in tables}


# The 95 % interval's coverage the level is set for, per layout (bars 90-98 %): near the bars'
# middle, as 500 m stretches of one run spread +-2-3 % about their mean; the one-sided level
# a little lower, as its 68 % interval already reaches 74 % on study4fast (bar 76 %).
TARGET_95 = {'both_rails': 0.945, 'one_side': 0.935}


def _coverage_scaled(datas: List[Dict], tables, layout: str) -> unc.ModelErrorTable:
    """Scale the layout's ``alpha`` so the training rails' mean 95 % coverage is its target.

    The errors are heavier-tailed than a normal law (the squats' ringing, the flights' edges):
    the level that carries their variance (:func:`fit_table`) covers only ~89 % at 1.96 std.
    Setting the level by the coverage itself (a bisection on one factor) keeps the interval
    calibrated where it is read, and leaves the shape across the bands as fitted.
    """
    table = tables[layout]
    mine = [d for d in datas if all(u.layout == layout for u in uncertainty_of(d).values())]

    def mean_c95(factor: float) -> float:
        scaled = dict(tables, **{layout: unc.ModelErrorTable(
            table.points, tuple(factor * a for a in table.alpha), table.axis)})
        values = [c['c95'] for d in mine for c in coverage(d, scaled).values()]
        return float(np.mean(values))
    lo, hi = 0.7, 2.0
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mean_c95(mid) < TARGET_95[layout] else (lo, mid)
    factor = 0.5 * (lo + hi)
    say(f'{layout}: level x{factor:.3f} for a mean 95 % coverage of {TARGET_95[layout]:.3f}')
    return unc.ModelErrorTable(table.points, tuple(round(factor * a, 4) for a in table.alpha),
                               table.axis)


def document(results: Dict[str, Dict], command: str) -> str:
    """Return the markdown result file."""
    lines = document_head('Uncertainty of the roughness per bin: coverage on simulated truth',
                          command, code_state())
    lines += [
        'Each row: one rail of one run, processed with the exact vehicle (and track) files. '
        '"68 %" and "95 %": the fraction of valid bins whose error (estimate - band-limited '
        'truth) lies within 1 and 1.96 standard deviations (bars 60-76 % and 90-98 %); '
        'valid: past the first 30 m, not NaN, outside the true defects\' zones '
        f'(+-{bridge_reach_m():g} m). "error rms" and "std rms": over the valid bins; "noise": '
        'the median of the noise floor (component a) alone. Runs marked "training" fitted the '
        'model-error coefficients; the others verify them.', '']
    rows = []
    for run, per_rail in results.items():
        for rail, c in per_rail.items():
            ok = 0.60 <= c['c68'] <= 0.76 and 0.90 <= c['c95'] <= 0.98
            rows.append([run, 'training' if run in TRAINING else 'verification',
                         DESCRIPTION[run], rail, f"{100 * c['c68']:.1f}",
                         f"{100 * c['c95']:.1f}", f"{c['error_rms_um']:.2f}",
                         f"{c['std_rms_um']:.2f}", f"{c['noise_um']:.2f}", str(c['bins']),
                         'pass' if ok else 'FAIL'])
    lines += markdown_table(['run', 'set', 'scenario', 'rail', '68 %', '95 %', 'error rms um',
                             'std rms um', 'noise um', 'bins', 'bars'], rows)
    lines += ['', 'Model-error coefficients used (relative error per band, per layout):', '']
    for layout, table in unc.MODEL_ERROR.items():
        unit = 'Hz' if table.axis == 'frequency' else '1/m'
        lines.append(f'- {layout}: ' + ', '.join(
            f'{f:.3g} {unit} {a:.3f}' for f, a in zip(table.points, table.alpha)))
    lines += ['', 'Model (train_rough_ros/estimation/uncertainty.py): std^2 = var_n(v) + sum_b '
              'alpha_b^2 P_b. var_n: the measurement noise through the steady-state DKF, the '
              'drift high-pass, the interpolation, the fusion and the band-pass at the bin\'s '
              'speed (analytic; within ~1 % of a Monte Carlo). P_b: the local power of the '
              'estimate in octave band b (its FIR band-pass squared, averaged over max(1 m, '
              'longest wavelength of the band)); alpha_b: the layout\'s relative error per band '
              '(against wavenumber: against frequency, fast8 went to 85 %/99 % and '
              'varspeed8 to 76 %/95 % with rigid8 alone as the two-rail training run). '
              'The varying-track runs fail the bars: a support varying along the line (sleeper '
              'passing, random ballast, the stiff zone) leaves errors that do not scale with '
              'the roughness; that needs a term of its own (or the validity flags).']
    return '\n'.join(lines) + '\n'


def main(argv: Optional[List[str]] = None) -> int:
    """Run the benchmark; write the document."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--work', default='/tmp/bench_cov')
    parser.add_argument('--only', default='')
    parser.add_argument('--calibrate', action='store_true',
                        help='fit the model-error coefficients on the training runs, print '
                             'them (to paste into uncertainty.MODEL_ERROR) and use them')
    parser.add_argument('--axis', default='wavenumber', choices=('wavenumber', 'frequency'),
                        help='with --calibrate: tabulate alpha against wavenumber or frequency')
    parser.add_argument('--doc', default=str(DOC))
    args = parser.parse_args(argv)
    work = Path(args.work)
    runs = [r for r in args.only.split(',') if r] or list(RUNS)
    model = None
    if args.calibrate:
        model = calibrate([run_data(work, r) for r in TRAINING], args.axis)
        for layout, table in model.items():
            say(f"    '{layout}': ModelErrorTable({table.points!r},\n"
                f"        {table.alpha!r}, {table.axis!r}),")
    results = {}
    for run in runs:
        results[run] = coverage(run_data(work, run), model)
        for rail, c in results[run].items():
            say(f"{run} {rail}: 68 % {100 * c['c68']:.1f}, 95 % {100 * c['c95']:.1f}, "
                f"error {c['error_rms_um']:.2f} um, std {c['std_rms_um']:.2f} um")
    text = document(results, command_line('bench_coverage.py', argv))
    if args.only:
        print(text)
    else:
        write_document(Path(args.doc), text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
