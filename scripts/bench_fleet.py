"""Benchmark of the fleet chain on a simulated year (issue #14): accuracy and Dask's speed-up.

Usage: python scripts/bench_fleet.py [--fleet year] [--work /tmp/bench_fleet]
       [--doc docs/fleet_results.md] [--no-speedup]

What it measures. ``train-rough simulate-fleet FLEET`` once into ``--work/fleet`` (kept while
the fleet file is unchanged: ``fleet.sha1``); then the whole commands, each timed from
outside as a user runs them: ``train-rough batch --from batch.csv`` with ``--workers 1`` and
``--workers 2`` into two fresh stores (process workers on a ``LocalCluster``), and
``train-rough condition`` on the second. The acceptance numbers come from
:mod:`train_rough_ros.evaluation.fleet_accuracy` against the fleet's ``truth/``.

How to read it. "alignment": each run's bins placed by the alignment against where they truly
lie (every metre of valid bins), median and 95th percentile of the absolute error, and the
median (bias) per direction; "growth": the trends (dB/year) of the 6.3 and 8 cm bands of the
sections wholly inside the growing stretch, against the truth's rate; "grinding": for each
section and band inside the ground stretch where a drop was found, how many passes its date
lies from the first pass after the grinding; "squat": its track; "confirmed false": tracked
defects seen in >= 2 passes where the truth has none.
"""
import argparse
import hashlib
import json
from pathlib import Path
import shutil
import subprocess
import sys
import time

from bench_common import (code_state, command_line, document_head, markdown_table,
                          write_document)

from train_rough_ros.evaluation.fleet_accuracy import fleet_numbers, fleet_scores
from train_rough_ros.paths import config_path
from train_rough_ros.sim.fleet import load_fleet

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'fleet_results.md'
NOTES = [
    '## What it says, what is left (measured on `year`, 2026-12-16)', '',
    '- Alignment: every run within 0.1 cm (p95), both directions (bar: median 2 cm, p95 5 cm):',
    '  met. The windows are fitted again on the wavelengths below 50 cm about the first fit:',
    '  the filter\'s causal 1 Hz drift high-pass leads the long wavelengths along the direction',
    '  of travel (10 cm at 3 m, 0.3 cm at 50 cm, 20 m/s), and on the whole band the decreasing',
    '  runs met the reference 4.3 cm off (c8cbf3d).',
    '- Trends of the growing section (truth +3 dB/year): 2.68-3.28 dB/year (bar +-1): met. The',
    '  grinding: a drop found at the first pass after it, or the one after, in every section and',
    '  band inside it: met. The squat: confirmed, seen in every pass since it appeared: met; its',
    '  depth trend (0.06 mm/year against 1 mm/year) is the band-limited estimate\'s, not the',
    '  geometry\'s.',
    '- Confirmed defects the truth has not (seen in >= 2 passes, the issue\'s definition): 4 on',
    '  1 km (bar 0.05 per km): not met. Their repeat rates 0.13-0.30 (2-3 of 17-24 passes: one',
    '  at the line\'s start, one on the left rail opposite the right rail\'s squat, one 26 m',
    '  before the ground stretch); the true ones 0.42-1.0. A repeat-rate threshold between',
    '  would separate them here, with too little margin to call it a rule.',
    '- Dask: 2 workers 1.50x as fast as 1 on this 2-core machine (bar 1.6): not met. The',
    '  tasks took 68.6 s in all on one worker, 85.0 s on two: one pass already uses ~1.2',
    '  cores (its reading, filtering and binning threads), so two share the two cores and each',
    '  runs 24 % slower; the rest (start, hashing, the alignment: 3 s) is ~8 s.',
]
CLI = [sys.executable, '-m', 'train_rough_ros.app.cli']


def _timed(argv) -> float:
    """Run one ``train-rough`` command; return its wall time (s); stop on failure."""
    start = time.perf_counter()
    done = subprocess.run(CLI + [str(a) for a in argv], capture_output=True, text=True)
    if done.returncode:
        sys.exit(f'bench_fleet: {" ".join(map(str, argv[:2]))} failed:\n{done.stderr[-2000:]}')
    return time.perf_counter() - start


def _fleet(name: str, work: Path) -> Path:
    source = Path(name) if Path(name).is_file() else config_path('fleets', f'{name}.yaml')
    digest = hashlib.sha1(source.read_bytes()).hexdigest()
    out = work / 'fleet'
    stamp = out / 'fleet.sha1'
    if not (stamp.is_file() and stamp.read_text() == digest and (out / 'batch.csv').is_file()):
        seconds = _timed(["simulate-fleet", source, "--out", out, "--quiet"])
        print(f"simulating {source}: {seconds:.0f} s",
              file=sys.stderr)
        stamp.write_text(digest)
    return out


def _batch(fleet: Path, store: Path, workers: int) -> float:
    shutil.rmtree(store, ignore_errors=True)
    return _timed(['batch', '--from', fleet / 'batch.csv', '--out', store, '--workers', workers,
                   '--quiet'])


def main(argv=None) -> int:
    """Simulate, batch with 1 and 2 workers, the condition report, the numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--fleet', default='year')
    parser.add_argument('--work', type=Path, default=Path('/tmp/bench_fleet'))
    parser.add_argument('--doc', type=Path, default=DOC)
    parser.add_argument('--no-speedup', action='store_true', help='batch once, 2 workers')
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    fleet = _fleet(args.fleet, args.work)
    times = {}
    if not args.no_speedup:
        times[1] = _batch(fleet, args.work / 'store1', 1)
    times[2] = _batch(fleet, args.work / 'store2', 2)
    times['condition'] = _timed(['condition', args.work / 'store2', '--out',
                                 args.work / 'report'])
    spec = load_fleet(args.fleet)
    scores = fleet_scores(fleet_numbers(fleet, args.work / 'store2', args.work / 'report'),
                          spec.length_m)
    print(json.dumps(scores, indent=1, default=str), file=sys.stderr)
    passes = len(list((fleet / 'passes').iterdir()))
    rows = [[d, f"{s['median_m'] * 100:.1f}", f"{s['p95_m'] * 100:.1f}",
             f"{s['bias_m'] * 100:.1f}", f"{s['p95_less_bias_m'] * 100:.1f}"]
            for d, s in scores.items() if d in ('increasing', 'decreasing')]
    text = document_head('The fleet chain on a simulated year (issue #14)',
                         command_line('bench_fleet.py', argv), code_state())
    text += [f'Fleet `{args.fleet}`: {passes} passes, {spec.length_m:g} m. How to read it: see '
             'the docstring of `scripts/bench_fleet.py`.', '', '## Alignment (cm)', '']
    text += markdown_table(['direction', 'median', 'p95', 'bias', 'p95 less the bias'], rows)
    text += ['', '## Condition', '',
             f"- growth: truth {scores['growth_db_per_year']:g} dB/year, found "
             f"{scores['growth_trends_db_per_year']} dB/year",
             f"- grinding: steps found, passes from the first pass after it: "
             f"{scores['grinding_steps_passes_off']}",
             f"- squat: {scores['squat']}",
             f"- confirmed defects the truth has not: {scores['confirmed_false']} "
             f"({scores['confirmed_false_per_km']:.2f} per km)", '', '## Time (s, whole commands)',
             '']
    if 1 in times:
        text += [f'- batch, 1 worker: {times[1]:.0f}; 2 workers: {times[2]:.0f}; speed-up '
                 f'{times[1] / times[2]:.2f}x']
    else:
        text += [f'- batch, 2 workers: {times[2]:.0f}']
    text += [f"- condition: {times['condition']:.0f}", ''] + NOTES
    write_document(args.doc, '\n'.join(text) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
