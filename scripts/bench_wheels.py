"""Benchmark of the wheel / rail separation (issue #16).

Usage: python scripts/bench_wheels.py [--work /tmp/bench_wheels] [--only NAME[,NAME]]
       [--doc docs/wheels_results.md]

What it measures. Each scenario (the shipped files) is simulated once and cached under
``--work/bags/NAME`` (again when the scenario file changes: ``scenario.sha1``), then
processed twice with ``app.process.process_bag`` and the scenario's own vehicle file:
``wheel_separation: false`` ("off") and the default ("on"). The scenarios: ``wheels`` and
``wheels_fast`` (8 sensors, 20 and 30 m/s, polygons, order 18 on w2_left), their 4-sensor
twins (the study's layout), ``wheel_flats`` (flats of 50 mm on w3_left and 35 mm on
w4_right) and ``default`` (round wheels: nothing may change).

How to read the table. "worst band": the largest 1/3-octave level error of the rails against
the rail truth (defect zones bridged, ``summary.json: accuracy``: every bin); "valid": the same
over the valid bins (``accuracy_valid``), as ``sections.csv`` publishes the levels, and the
smallest share of a rail's bins that is valid; "welds", "squats": recall,
"FA/km" false rail alerts per km (``defect_accuracy``); "C error": the largest circumference
error of the instrumented wheels (%); "order 18": whether w2_left's polygon was found;
"wheel bands": the largest wheel band error (dB) over the bands shorter than 1 m (the longer
orders hold the filter's drift and are not subtracted) that the data resolve (``wheels.csv``
gives a level only where the band stands 12 dB above its noise); "flats": true flats
found / missed / false; "RT": the offline realtime factor.
"""
import argparse
import hashlib
import json
from pathlib import Path
import sys

from bench_common import (code_state, command_line, document_head, error_line,
                          markdown_table, write_document)

from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.params import load_params
from train_rough_ros.fleet.trends import band_wavelength_m
from train_rough_ros.model.vehicle import load_vehicle
from train_rough_ros.paths import config_path
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'wheels_results.md'
SCENARIOS = ('wheels', 'wheels_fast', 'wheels_4sensors', 'wheels_4sensors_fast', 'wheel_flats',
             'default')
NOTES = [
    '## What it says, what is left', '',
    '- The bins are Lanczos-interpolated since 9016fff (linear read the band top ~1 dB low): the',
    '  "off" rows change with it (the wheel lines are no longer attenuated either).',
    '- Polygons and tread roughness: the rail within 1.0 dB at 20 m/s (2.8 dB without), welds',
    '  4/4 (3/4 without) on 8 sensors; 1.15 dB (2.7 without) on 4; circumferences within',
    '  0.02 %; order 18 found on w2_left in every scenario. Round wheels (`default`): bands as',
    '  "off" (0.63 against 0.62 dB).',
    '- At 30 m/s the worst band over every bin is 20 cm (150 Hz, the wheelset-on-contact',
    '  resonance): +2.04 dB with 8 sensors (+2.41 without; bar 2), 1.77 with 4 (bar 3). It is',
    '  the wheel flights\' (11 % of the rail flagged wheel_flight there): over the valid bins,',
    '  which the section levels use, 0.65 dB (8) and 0.83 dB (4). The false alarms at 30 m/s',
    '  were wheel flights read as short rises (the detector takes a rise shorter than 0.25 m',
    '  for a flight): 0 per km.',
    '- Wheel bands (those shorter than 1 m that the data resolve, 12 dB above their noise):',
    '  within 1.5 dB at 30 m/s (only 3 bands per wheel resolved there, against ~10 at 20 m/s)',
    '  and within 2 dB at 20 m/s but for one: the 8 cm band of w2_left, +3.6 dB, order 36, the',
    '  second harmonic of its order-18 polygon (both layouts), which the nonlinear contact makes',
    '  and the linear filter reads as the wheel\'s. The longest wheel bands (orders 1-3) hold the',
    '  filter\'s drift: not subtracted, not to be trusted.',
    '- Flats on rigid track (`wheel_flats`): both found on the right wheel, none false on any',
    '  scenario (42 km of wheel run in all). The 50 mm flat throws its wheel every revolution,',
    '  the 35 mm one in 45 % of them: the 35 mm flat is found by these periodic flights (its',
    '  dip is lost in the tread roughness). Depths read from the dip under-read a flat that',
    '  throws the wheel: the linear contact does not hold in flight (nor do those wheels\'',
    '  band levels: up to 10 dB off). Their wheels\' bins from',
    '  -0.15 to +1.25 m about each strike are left out of the fusion: the left rail\'s worst',
    '  band 10.8 -> 3.9 dB (7.9 cm; the flats\' bounces go on past the left-out stretch), welds',
    '  1.0. Open: 1.6 false rail alerts per km (bar 0.2). Both lie in stretches flagged',
    '  wheel_flight (truth/contact_loss.csv): the flat wheel bouncing 1.5 m past its strike,',
    '  and w2_left (the order-18 polygon) bouncing for 2.5 m. Leaving flying wheels out of the',
    '  fusion where the rail has wheels in contact was tried and rejected: at squats the wheels',
    '  fly at slightly different bins, the fused value became a patchwork of wheel subsets and',
    '  the 30 m/s squats were lost (recall 1.0 -> 0, 13 false alarms per km).',
    '- Cost: the trackers ~0.5 us per bin and wheel; RT in the table was measured beside',
    '  another benchmark on this 2-core machine (compare the rows with each other only).',
]
LONGEST_WHEEL_BAND_M = 1.0     # longer wheel bands: the drift's (not subtracted)


def _bag(name: str, work: Path) -> Path:
    """Simulate ``name`` once into ``work/bags/name`` (again when its file changed)."""
    source = config_path('scenarios', f'{name}.yaml')
    digest = hashlib.sha1(source.read_bytes()).hexdigest()
    bag = work / 'bags' / name
    stamp = bag / 'scenario.sha1'
    if not (stamp.is_file() and stamp.read_text() == digest):
        write_simulation(simulate(load_scenario(name)), bag)
        stamp.write_text(digest)
    return bag


def _row(name: str, mode: str, summary: dict) -> list:
    acc, det = summary['accuracy'], summary['defect_accuracy']
    worst = max(acc[r]['max_abs_level_error_db'] for r in acc)
    valid = summary.get('accuracy_valid', {})
    worst_valid = max((valid[r]['max_abs_level_error_db'] for r in valid), default=float('nan'))
    share = min((q['valid_fraction'] for q in summary.get('quality', {}).values()),
                default=float('nan'))
    cells = [name, mode, f'{worst:.2f}', f'{worst_valid:.2f} ({100 * share:.0f} %)',
             f"{det.get('weld_recall', float('nan')):.2f}",
             f"{det.get('squat_recall', float('nan')):.2f}",
             f"{det.get('false_alarms_per_km', float('nan')):.2f}"]
    wheels = summary.get('wheel_accuracy')
    if not wheels:
        return cells + ['-', '-', '-', '-', f"{summary.get('realtime_factor', 0):.0f}"]
    per = wheels['wheels']
    c_err = max(abs(w['circumference_error_pct']) for w in per.values())
    w2 = per.get('w2_left', {})
    mid = [abs(e) for w in per.values() for b, e in w['band_error_db'].items()
           if band_wavelength_m(b) < LONGEST_WHEEL_BAND_M]
    found = sum(w['flats_found'] for w in per.values())
    return cells + [f'{c_err:.3f}', 'yes' if w2.get('polygon_order') == 18 else 'no',
                    f'{max(mid):.2f}' if mid else '-',
                    f"{found}/{wheels['flats_missed']}/{wheels['false_flats']}",
                    f"{summary.get('realtime_factor', 0):.0f}"]


def main(argv=None) -> int:
    """Simulate, process with and without the separation, write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--work', type=Path, default=Path('/tmp/bench_wheels'))
    parser.add_argument('--only', default='')
    parser.add_argument('--doc', type=Path, default=DOC)
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(',') if n] or list(SCENARIOS)
    base = load_params(ROOT / 'config' / 'estimator.yaml')
    rows = []
    for name in names:
        try:
            bag = _bag(name, args.work)
            vehicle = load_vehicle(load_scenario(name).vehicle_path())
            for mode in ('off', 'on'):
                params = base.__class__(**{**base.to_dict(), 'wheel_separation': mode == 'on'})
                summary = process_bag(bag, vehicle, args.work / 'out' / f'{name}_{mode}', params,
                                      figure=False)
                rows.append(_row(name, mode, summary))
                print(json.dumps(rows[-1]), file=sys.stderr)
        except Exception as exc:        # a failing scenario is a row, the others go on
            rows.append([name, 'error', error_line(exc, args.work)] + ['-'] * 9)
    header = ['scenario', 'separation', 'worst band (dB)', 'valid: worst band (share)', 'welds',
              'squats', 'FA/km', 'C error (%)', 'order 18', 'wheel bands < 1 m (dB)',
              'flats ok/missed/false', 'RT']
    text = document_head('Wheel / rail separation (issue #16)',
                         command_line('bench_wheels.py', argv), code_state())
    text += ['How to read it: see the docstring of `scripts/bench_wheels.py`.', '']
    text += markdown_table(header, rows) + [''] + NOTES
    write_document(args.doc, '\n'.join(text) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
