"""Benchmark of the fixed-lag smoother (issue #13 item 5) against the steady-state DKF.

Usage: python scripts/bench_smoother.py [--work /tmp/bench_cal] [--only RUN[,RUN]]
       [--lags-s 0.2,0.4] [--doc docs/smoother_results.md]

What it measures. The bags that ``bench_calibration.py`` simulated and cached under
``--work/runs/RUN/bag`` (no new simulation: rigid8, rigid4, ballast8, varying8 by default),
each processed with ``app.process.process_bag`` and the exact vehicle (and track) files of
``--work/runs/RUN/files``, calibration off:

- ``filter``: as the project processes today (the steady-state DKF);
- ``smoother L``: the same with ``filter: smoother`` and ``smoother_lag_s: L`` (the
  estimator's own :class:`~train_rough_ros.estimation.smoother.FixedLagSmoother` wiring: each
  row paired with the stamp of the sample it belongs to, flushed at a reset and at the end).

Scores: ``summary.json: accuracy`` (the evaluation against the bag's ``truth/``):
correlation outside the defect zones and the worst |1/3-octave level error| (defect zones
bridged), per instrumented rail. Cost: the filter alone, 8 outputs at 1 kHz, chunks of 1000
samples, in µs per sample. Model: the standard deviation of the input error in the band
(3 m to the band's short end at 20 m/s) on the filters' own model
(:func:`~train_rough_ros.estimation.smoother.input_error_psd`), filter against smoother.
"""
import argparse
import contextlib
import io
from pathlib import Path
import sys
import time
from typing import Dict, List

import numpy as np

from bench_common import (code_state, command_line, document_head, error_line,
                          markdown_table, write_document)

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation import estimator as est
from train_rough_ros.estimation import smoother as sm
from train_rough_ros.estimation.dkf import SteadyStateDKF
from train_rough_ros.estimation.params import params_from_dict
from train_rough_ros.model.track_file import load_track
from train_rough_ros.model.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'smoother_results.md'
RUNS = ('rigid8', 'rigid4', 'ballast8', 'varying8')
SPEED_MPS = 20.0               # the runs' speed, for the model's band
READING = [
    'How to read it. The smoother is the optimal estimate on the filters\' model (random-walk '
    'input, white noise), and on that model it is better than the DKF only a little in the '
    'band (the "model" column: a few per cent, all of it at the long wavelengths): at '
    '`D^2 Q_p / R` ~ 4e3 the DKF is already close to an exact inverse of the model. What '
    'remains against the truth is model error (the contact\'s nonlinearity and flights, '
    'the anti-alias filter, the sleepers on varying8), which no linear smoother of the same '
    'model removes. Below 0.2 s the smoother has not yet converged (the joint filter alone, '
    'lag 0, sees almost nothing of the input in the band: its error spectrum is the '
    'input\'s own; the look-ahead does the work); from 0.4 s on nothing changes. '
    'The last 0.4 s of a run come from `flush()`, smoothed with the data there are.', '']


def say(text: str) -> None:
    """Write a progress line to stderr."""
    print(f'bench_smoother: {text}', file=sys.stderr, flush=True)


def run_files(folder: Path):
    """Return the exact vehicle file and track (``rigid`` or the exact track file) of a run."""
    files = folder / 'files'
    track = files / 'track_exact.yaml'
    return files / 'vehicle_exact.yaml', str(track) if track.is_file() else 'rigid'


def processed(folder: Path, name: str, lag_s: float = 0.0) -> Dict:
    """Process the run's bag (the smoother of ``lag_s`` s, 0: the filter); per rail scores.

    Returns per rail (correlation outside the defects, worst band dB, its band m).
    """
    vehicle_path, track = run_files(folder)
    settings = {'track': track, 'calibration': 'off'}
    if lag_s:
        settings.update(filter='smoother', smoother_lag_s=lag_s)
    params = params_from_dict(settings)
    out = folder / 'smoother' / name
    log = io.StringIO()
    with contextlib.redirect_stderr(log):
        summary = process_bag(folder / 'bag', load_vehicle(vehicle_path), out, params,
                              figure=False)
    rails = sorted({s.side for s in load_vehicle(vehicle_path).sensors})
    return {rail: (summary['accuracy'][rail]['correlation_outside_defects'],
                   summary['accuracy'][rail]['max_abs_level_error_db'],
                   summary['accuracy'][rail]['bands_m'][int(np.argmax(np.abs(
                       summary['accuracy'][rail]['level_error_db'])))]) for rail in rails}


def model_of(folder: Path):
    """Return the run's discrete model and covariances, as the estimator builds them."""
    vehicle_path, track = run_files(folder)
    vehicle = load_vehicle(vehicle_path)
    params = params_from_dict({'track': track})
    inputs = tuple(s.axle_box_index for s in vehicle.sensors)
    _, ss = est.filter_model(vehicle, params.model, 1000.0, params.discretization, inputs,
                             load_track(params.track))
    cov = est.Covariances(q_p=np.full(len(inputs), params.q_p_m2), q_x=params.q_x,
                          r=np.full(len(inputs), params.default_r_mps2_sq))
    return ss, cov, params


def model_band_sd(folder: Path, lags_s: List[float]) -> Dict[str, float]:
    """In-band input error sd (µm) on the model: the filter's and each lag's smoother's."""
    ss, cov, params = model_of(folder)
    fs = 1.0 / ss.dt_s
    short_m = est.shortest_wavelength_m(params, fs, SPEED_MPS)
    f = np.linspace(SPEED_MPS / params.longest_wavelength_m, SPEED_MPS / short_m, 400)
    df = f[1] - f[0]

    def sd(psd):
        return float(1e6 * np.sqrt(np.mean(psd.sum(axis=0) * df)))   # mean over inputs
    dkf = SteadyStateDKF(ss, cov)
    out = {'filter': sd(sm.input_error_psd(ss, cov, sm.dkf_response(dkf, f), f))}
    for lag_s in lags_s:
        smoother = sm.FixedLagSmoother(ss, cov, lag_samples=int(round(lag_s * fs)))
        out[f'{lag_s:g}'] = sd(smoother.error_psd(f))
    return out


def cost_us(folder: Path, lags_s: List[float], seconds: float = 20.0) -> Dict[str, float]:
    """µs per sample of the filter and of each smoother, 8 outputs at 1 kHz, 1000 a chunk."""
    ss, cov, _ = model_of(folder)
    Y = np.random.default_rng(0).normal(0.0, 1.0, (int(seconds * 1000), ss.C.shape[0]))
    filters = {'filter': SteadyStateDKF(ss, cov)}
    for lag_s in lags_s:
        filters[f'{lag_s:g}'] = sm.FixedLagSmoother(ss, cov, lag_samples=int(lag_s * 1000))
    out = {}
    for name, f in filters.items():
        f.run(Y[:10])                              # compiled loops loaded, not timed
        best = np.inf
        for _ in range(3):                         # the best of 3: others share the machine
            t0 = time.perf_counter()
            for i in range(0, len(Y), 1000):
                f.run(Y[i:i + 1000])
            best = min(best, time.perf_counter() - t0)
        out[name] = 1e6 * best / len(Y)
    return out


def bench_run(work: Path, run: str, lags_s: List[float]) -> Dict:
    """Filter and smoothers on one run; returns its record."""
    folder = work / 'runs' / run
    if not (folder / 'bag' / 'truth').is_dir():
        raise FileNotFoundError(f'{folder / "bag"}: no cached bag (run bench_calibration.py)')
    record = {'filter': processed(folder, 'filter')}
    say(f'{run}: filter {record["filter"]}')
    for lag_s in lags_s:
        record[f'{lag_s:g}'] = processed(folder, f'smoother_{lag_s:g}', lag_s)
        say(f'{run}: smoother {lag_s:g} s {record[f"{lag_s:g}"]}')
    record['model_sd_um'] = model_band_sd(folder, lags_s)
    return record


def table(results: Dict[str, Dict], lags_s: List[float]) -> List[str]:
    """One row per run and rail: correlation and worst band, filter then each smoother."""
    names = ['filter'] + [f'{lag:g}' for lag in lags_s]
    header = ['run', 'rail'] + [f'corr {n if n == "filter" else "smoother " + n + " s"}'
                                for n in names] + \
        [f'worst band dB {n if n == "filter" else "smoother " + n + " s"}' for n in names] + \
        ['model in-band error sd µm (' + ' / '.join(names) + ')']
    rows = []
    for run, record in results.items():
        if 'error' in record:
            rows.append([run, '-', record['error']] + [''] * (len(header) - 3))
            continue
        for rail in record['filter']:
            rows.append([run, rail] + [f'{record[n][rail][0]:.4f}' for n in names] +
                        [f'{record[n][rail][1]:.2f} ({100 * record[n][rail][2]:.1f} cm)'
                         for n in names] +
                        [' / '.join(f'{record["model_sd_um"][n]:.3f}' for n in names)])
    return markdown_table(header, rows)


def document(results: Dict, cost: Dict, lags_s: List[float], command: str) -> str:
    """Return the result file's text."""
    lines = document_head('Fixed-lag smoother against the steady-state DKF (issue #13 item 5)',
                          command, code_state())
    lines += ['Each run processed with its exact vehicle (and track) files, calibration off; '
              '"corr": correlation with the truth outside the defect zones; "worst band": '
              'largest |1/3-octave level error| (defect zones bridged) and its band. '
              '"model in-band error sd": the input error on the filters\' own model '
              '(random-walk input, white noise) from the longest wavelength (3 m) to the band\'s '
              f'short end at {SPEED_MPS:g} m/s, mean over the wheels. See '
              '`scripts/bench_smoother.py` for what is measured and how.', '']
    lines += table(results, lags_s) + ['']
    lines += ['Cost of the filter stage alone (8 outputs, 1 kHz, chunks of 1000 samples), '
              'µs per sample:', '']
    lines += markdown_table(['filter'] + [f'smoother {lag:g} s' for lag in lags_s],
                            [[f'{cost[n]:.1f}' for n in ['filter'] +
                              [f'{lag:g}' for lag in lags_s]]]) + ['']
    lines += READING
    return '\n'.join(lines)


def parse_args(argv=None):
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--work', type=Path, default=Path('/tmp/bench_cal'))
    parser.add_argument('--only', help='runs, comma-separated (default: ' + ','.join(RUNS) + ')')
    parser.add_argument('--lags-s', default='0.2,0.4', help='smoother lags (s), comma-separated')
    parser.add_argument('--doc', type=Path, default=DOC)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    """Run the benchmark, print and write the document."""
    args = parse_args(argv)
    runs = args.only.split(',') if args.only else list(RUNS)
    lags_s = [float(v) for v in args.lags_s.split(',')]
    sm.warm_up()
    results = {}
    for run in runs:
        try:
            results[run] = bench_run(args.work, run, lags_s)
        except Exception as exc:               # one run's failure is a row, not the end
            results[run] = {'error': error_line(exc, args.work / 'runs' / run)}
    cost = cost_us(args.work / 'runs' / runs[0], lags_s)
    write_document(args.doc, document(results, cost, lags_s,
                                      command_line('bench_smoother.py', argv)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
