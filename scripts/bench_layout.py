"""Benchmark of the seed study's layout at speed (issue #13, item 4): accuracy per 1/3 octave.

Usage: python scripts/bench_layout.py [--work /tmp/bench_layout] [--doc docs/layout_results.md]

What it measures. Each run is simulated once with ``train-rough simulate`` (cached under
--work: delete a run's folder to simulate it again), processed with ``train-rough process``
and the default parameters, and scored against its ``truth/`` (``summary.json: accuracy``:
correlation, 1/3-octave level errors with the defect zones bridged). Runs:

- ``study_layout_fast``: 4 sensors on the left rail, 25 -> 30 m/s, ISO 3095 -3 dB (the
  wheels leave the rail for brief moments), odometry 0.3 % long;
- ``study_layout_fast seed 2``: the same with another roughness (written to --work);
- ``seed_study``: the same layout at 20 m/s, ISO 3095 -6 dB (the "no worse than today" run);
- ``default``: 8 sensors, 20 m/s (the layout that must not change).

How to read the table. "contact lost" is the share of wheel-distance the truth has a wheel
off the rail (``truth/contact_loss.csv``, all eight wheels, 50 m from either end). "worst"
is the largest |level error| over the bands of the instrumented rail(s), with its band, over
every bin; "valid" the same over the valid bins (``accuracy_valid``: the wheel flights and the
start-up flagged out, as ``sections.csv`` publishes the levels) and the share valid.
"other rail" is what the uninstrumented rail is predicted to add to the band where it adds
most, ``10 log10(1 + leak)`` with the leak of :func:`~train_rough_ros.model.discretize.
uninstrumented_leak` averaged over the band and the run's speeds (both rails alike in
spectrum): the part of the overshoot a linear model with one side's inputs cannot avoid, and
what the leak equaliser (``leak_equalizer_taps``) takes out once the estimator applies it.
"""
import argparse
from dataclasses import replace
import json
from pathlib import Path
import subprocess
import sys
from typing import Dict, List, Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import (code_state, command_line, document_head, error_line,  # noqa: E402
                          markdown_table, write_document)

from train_rough_ros.io.yamlio import dump_yaml, load_yaml  # noqa: E402
from train_rough_ros.model import linear as mdl  # noqa: E402
from train_rough_ros.model.discretize import uninstrumented_leak  # noqa: E402
from train_rough_ros.model.vehicle import load_vehicle  # noqa: E402
from train_rough_ros.sim.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'layout_results.md'
EDGE_M = 50.0                  # contact loss counted this far from either end
BANDS_SHOWN_M = (0.25, 0.2, 0.16, 0.125, 0.1)
# Measured apart (not by this script): truth-side experiments with a copy of the simulator
# changed to make the right rail smooth and/or the contact linear (no flights), processed by
# the code at 33d2413, and the leak equaliser prototyped in a copy of the estimator.
FINDINGS = '''## Why the short wavelengths overshoot (measured apart, code at 33d2413)

Level errors (dB) of the instrumented rail; "smooth R": the simulator's right rail without
random roughness; "linear": the simulator's contact linearised at the static load (no flight,
no Hertz curvature). Seed 1, 1 km, odometry 0.3 % long.

| run | band | both rough, Hertz | smooth R | linear | linear, smooth R | other rail predicted |
| --- | --- | --- | --- | --- | --- | --- |
| 20 m/s, -6 dB | 12.5 cm | +2.2 | -0.4 | +2.1 | -0.4 | +2.6 |
| 25-30 m/s, -4.5 dB (0.34 % lost) | 16 cm | +1.0 | -1.2 | +1.6 | -0.7 | +2.3 (at 27.5 m/s) |
| 25-30 m/s, -4.5 dB | 20 cm | +1.8 | +0.4 | +0.6 | -0.2 | +0.8 |
| 25-30 m/s, 0 dB (6.6 % lost) | 20 cm | +4.9 | +2.6 | +0.6 | -0.2 | +0.8 |

1. The other rail (the main cause at 20 m/s, half of it at speed): with one side's inputs the
   estimate is ``r_left + M r_right``; ``|M|^2`` peaks at ~3 near 161 Hz, where a one-sided
   axle box's responses to wheelset roll (~158 Hz) and bounce (~166 Hz) cancel
   (``discretize.uninstrumented_leak``). Predicted and measured excess agree within 0.4 dB.
   The leak equaliser (``estimation/leak.py`` with ``discretize.leak_equalizer_taps``, a
   513-tap linear-phase FIR per wheel, gain ``(1 + |M|^2)^-1/2``, its delay 0.256 s
   compensated in the chainage; parameter ``other_rail_equalizer``, on by default), now in
   the estimator: the table above this section is measured with it (``process`` with and
   without it, same bags: seed_study 2.2 -> 1.3 dB, study_layout_fast 2.5 -> 1.9 dB, seed 2
   3.2 -> 2.5 dB); 8 sensors unchanged (no equaliser). Its price: a smooth other rail comes
   out low in that band (-2.2 dB at 20 m/s, -2.8 dB at speed, measured).
2. The flights (the rest at speed): +1.2 dB in the 20 cm band at -4.5 dB, +4 dB at 0 dB.
   Bridging the truth's flight stretches of the instrumented wheels (1.1 % of the rail) in
   the scoring: study_layout_fast (equalised) +1.86 -> +0.97 dB, seed 2 +2.46 -> +0.69 dB.
   ``calibration: auto`` finds the softer equivalent contact (Hertz x0.86 at 0 dB: +4.90 ->
   +1.97 dB) but costs -2.5 dB at 12.5 cm at -3 dB; no fixed Hertz scale helps both speeds
   (x0.9: study_layout_fast +1.54, seed_study +3.56).
Since 9016fff the bins are Lanczos-interpolated: linear interpolation had read the 20 cm band
0.6-0.9 dB low at 25-30 m/s (3 cm between samples), which hid that much of the flights' excess
(every bin: study_layout_fast +1.9 -> +2.5 dB, seed 2 +2.5 -> +3.4 dB; the valid bins, the
flights flagged out: +1.1 and +1.4 dB), and had read seed_study's and default's 7.9-10 cm
bands ~1 dB low (now within 0.7 dB).

3. Not the cause (study_layout_fast, worst band +2.47 dB, before 9016fff): Q_p 1e-12 ..
   3e-11 (+2.46 .. +2.47; lower loses the long wavelengths), R x10 (+2.46), no delay
   correction (+2.45), the band edge at 12 cm instead of 9.4 cm (+2.53), an anti-alias
   cut-off of 300 Hz (+2.54), plain Tustin (+3.96).
'''


def _cli() -> List[str]:
    """Return the ``train-rough`` command of this interpreter's environment (else the PATH)."""
    here = Path(sys.executable).parent / 'train-rough'
    return [str(here)] if here.is_file() else ['train-rough']


def _runs(work: Path) -> Dict[str, Path]:
    """Scenario files by run name; the seed-2 variant is written into ``work``."""
    scenarios = ROOT / 'config' / 'scenarios'
    seed2 = work / 'study_layout_fast_seed2.yaml'
    if not seed2.is_file():
        data = load_yaml(scenarios / 'study_layout_fast.yaml')
        data.update(name='study_layout_fast_seed2', roughness_seed=2,
                    vehicle=str(ROOT / 'config' / 'vehicles' / data['vehicle']))
        work.mkdir(parents=True, exist_ok=True)
        dump_yaml(data, seed2)
    return {'study_layout_fast': scenarios / 'study_layout_fast.yaml',
            'study_layout_fast seed 2': seed2,
            'seed_study': scenarios / 'seed_study.yaml',
            'default': scenarios / 'default.yaml'}


def _simulate(scenario: Path, bag: Path) -> None:
    if (bag / 'metadata.yaml').is_file():
        return
    subprocess.run(_cli() + ['simulate', '--scenario', str(scenario), '--out', str(bag),
                             '--quiet'], check=True, capture_output=True, text=True)


def _process(bag: Path, vehicle: Path, out: Path) -> Dict:
    subprocess.run(_cli() + ['process', str(bag), '--vehicle', str(vehicle), '--out', str(out),
                             '--quiet'], check=True, capture_output=True, text=True)
    return json.loads((out / 'summary.json').read_text(encoding='utf-8'))


def contact_lost_percent(bag: Path, length_m: float) -> float:
    """Share (%) of wheel-distance off the rail, all wheels, ``EDGE_M`` from either end."""
    path = bag / 'truth' / 'contact_loss.csv'
    rows = np.atleast_1d(np.genfromtxt(path, delimiter=',', names=True))
    if rows.size == 0 or rows.dtype.names is None:
        return 0.0
    lo, hi = EDGE_M, length_m - EDGE_M
    start = np.clip(rows['start_chainage_m'], lo, hi)
    end = np.clip(rows['end_chainage_m'], lo, hi)
    return float(100.0 * np.sum(end - start) / (8 * (hi - lo)))


def predicted_leak_db(scenario, vehicle_path: Path, bands_m) -> Optional[np.ndarray]:
    """Per band: ``10 log10(1 + leak)`` averaged over the band and the run's speeds (by distance).

    None for a vehicle with every wheel instrumented.
    """
    vehicle = load_vehicle(vehicle_path)
    inputs = [s.axle_box_index for s in vehicle.sensors]
    if len(inputs) == 2 * len(vehicle.wheelset_offsets_m):
        return None
    model = mdl.reduced_model(mdl.full_model(vehicle))
    duration = scenario.speed.duration_for(scenario.length_m)
    t = np.linspace(0.0, duration, 201)
    v = scenario.speed.speed_at(t, duration)
    weights = v / v.sum()                                 # equal distance, not equal time
    out = []
    for band in bands_m:
        lo, hi = band * 2 ** (-1 / 6), band * 2 ** (1 / 6)
        total = 0.0
        for speed, weight in zip(v, weights):
            f_hz = np.linspace(speed / hi, speed / lo, 24)
            total += weight * float(np.mean(uninstrumented_leak(model, inputs, f_hz)))
        out.append(10 * np.log10(1.0 + total))
    return np.array(out)


def _row(name: str, scenario, vehicle_path: Path, bag: Path, summary: Dict) -> List[str]:
    accuracy = summary.get('accuracy', {})
    rails = [rail for rail in ('left', 'right') if rail in accuracy]
    worst, worst_valid, corr, shown = [], [], [], []
    for rail in rails:
        acc = accuracy[rail]
        bands = np.asarray(acc['bands_m'])
        errors = np.asarray(acc['level_error_db'])
        i = int(np.argmax(np.abs(errors)))
        worst.append(f'{rail[0].upper()} {errors[i]:+.2f} at {100 * bands[i]:.1f} cm')
        corr.append(f'{rail[0].upper()} {acc["correlation"]:.3f}')
        valid = summary.get('accuracy_valid', {}).get(rail)
        share = summary.get('quality', {}).get(rail, {}).get('valid_fraction')
        if valid and share is not None:
            worst_valid.append(f"{rail[0].upper()} {valid['max_abs_level_error_db']:.2f} "
                               f'({100 * share:.0f} %)')
        cells = []
        for band in BANDS_SHOWN_M:
            j = np.flatnonzero(np.isclose(bands, band, rtol=0.03))
            cells.append(f'{errors[j[0]]:+.1f}' if len(j) else '-')
        shown.append(f'{rail[0].upper()} ' + ' / '.join(cells))
    leak = predicted_leak_db(scenario, vehicle_path, accuracy[rails[0]]['bands_m']) \
        if rails else None
    if leak is None:
        other = 'none (8 sensors)'
    else:
        i = int(np.argmax(leak))
        other = f'+{leak[i]:.2f} dB at {100 * accuracy[rails[0]]["bands_m"][i]:.1f} cm'
    speed = scenario.speed
    speeds = f'{speed.speed_mps:g}' if speed.kind == 'constant' else \
        f'{speed.speed_mps:g}-{speed.end_speed_mps:g}'
    return [name, str(summary.get('sensors', '?')), speeds, f'{scenario.level_offset_db:g}',
            f'{contact_lost_percent(bag, scenario.length_m):.2f} %', '<br>'.join(corr),
            '<br>'.join(worst), '<br>'.join(worst_valid) or '-', '<br>'.join(shown), other]


def main(argv=None) -> int:
    """Simulate (cached), process, score; print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--work', type=Path, default=Path('/tmp/bench_layout'))
    parser.add_argument('--doc', type=Path, default=DOC)
    args = parser.parse_args(argv)
    rows = []
    for name, path in _runs(args.work).items():
        folder = args.work / name.replace(' ', '_')
        try:
            scenario = load_scenario(str(path))
            vehicle_path = scenario.vehicle_path()
            _simulate(path, folder / 'bag')
            summary = _process(folder / 'bag', vehicle_path, folder / 'out')
            rows.append(_row(name, replace(scenario), vehicle_path, folder / 'bag', summary))
        except (subprocess.CalledProcessError, OSError, ValueError, KeyError) as exc:
            detail = getattr(exc, 'stderr', '') or ''
            rows.append([name] + ['-'] * 8 + [error_line(exc, args.work) + (
                f' ({detail.strip().splitlines()[-1]})' if detail.strip() else '')])
    header = ['run', 'sensors', 'speed (m/s)', 'ISO 3095 offset (dB)', 'contact lost',
              'correlation', 'worst band (dB)', 'valid: worst band (share)',
              'band errors (dB) at ' + ' / '.join(f'{100 * b:g}' for b in BANDS_SHOWN_M) + ' cm',
              'other rail (predicted)']
    lines = document_head('The seed study\'s layout at speed (issue 13, item 4)',
                          command_line('bench_layout.py', argv), code_state())
    lines += ['What it measures.' + __doc__.split('What it measures.', 1)[1].rstrip(), '']
    lines += markdown_table(header, rows) + ['', FINDINGS]
    write_document(args.doc, '\n'.join(lines) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
