"""Figure: squats at 20 and 30 m/s, the profile the wheel rides on against the estimate.

Writes ``docs/squats_by_speed.png`` (the README's detection-limit figure):
python scripts/figure_squats.py [--out docs/squats_by_speed.png]

Simulates the ``default`` (20 m/s, rigid track), ``fast`` (30 m/s, ballasted track, processed
with the track in the filter's model) and ``fast_rigid_track`` scenarios (same rails, same
defects), processes them, and plots +-0.6 m around each squat: the wheel-contact truth, the truth
band-limited like the estimate, the estimate, where the truth's wheels left the rail
(``truth/contact_loss.csv``) and whether the detector reported it.
"""
import argparse
import csv
from dataclasses import replace
import tempfile

import matplotlib
import numpy as np

from train_rough_ros.evaluation.accuracy import load_profile_csv
from train_rough_ros.evaluation.defect_accuracy import read_truth_defects
from train_rough_ros.estimation.params import load_params
from train_rough_ros.paths import config_path
from train_rough_ros.app.process import process_bag
from train_rough_ros.estimation.binning import apply_bandpass, bandpass_taps
from train_rough_ros.sim.output import write_simulation
from train_rough_ros.sim.scenario import load_scenario
from train_rough_ros.sim.simulate import simulate
from train_rough_ros.model.vehicle import load_vehicle

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - after the backend is chosen


def _run(name: str, tmp: str):
    bag, out = f'{tmp}/{name}', f'{tmp}/{name}_out'
    print(f'simulating and processing {name} ...', flush=True)
    scenario = load_scenario(name)
    write_simulation(simulate(scenario), bag)
    params = load_params(config_path('estimator.yaml'))
    if scenario.track is not None:               # the filter told the track, as a user would
        params = replace(params, track='ballasted')
    summary = process_bag(bag, load_vehicle(f'{bag}/truth/vehicle.yaml'), out, params,
                          figure=False)
    estimate = np.genfromtxt(f'{out}/roughness.csv', delimiter=',', skip_header=1)
    with open(f'{out}/defects.csv', encoding='utf-8') as stream:
        found = list(csv.DictReader(stream))
    loss = np.loadtxt(f'{bag}/truth/contact_loss.csv', delimiter=',', skiprows=1, ndmin=2)
    return (summary, estimate, load_profile_csv(f'{bag}/truth/contact_roughness.csv'),
            read_truth_defects(f'{bag}/truth/defects.csv'), found, loss)


def main():
    """Simulate, process, plot."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='docs/squats_by_speed.png')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: _run(name, tmp) for name in ('default', 'fast', 'fast_rigid_track')}
    squats = [d for d in runs['default'][3] if d.kind == 'squat']
    fig, axes = plt.subplots(len(runs), len(squats), figsize=(3.2 * len(squats), 8.0),
                             sharex=True, squeeze=False)
    for row, (name, (summary, estimate, truth, _, found, loss)) in enumerate(runs.items()):
        shortest, longest = summary['identifiable_band_m']
        taps = bandpass_taps(0.01, longest, shortest)
        speed = 20.0 if name == 'default' else 30.0
        where = 'ballasted track' if name == 'fast' else 'rigid track'
        for col, squat in enumerate(squats):
            ax = axes[row, col]
            rail, x0 = squat.rail, squat.chainage_m
            near = np.abs(truth['chainage_m'] - x0) < 5.0
            limited = apply_bandpass(truth[f'{rail}_m'][near], taps)
            window = np.abs(truth['chainage_m'][near] - x0) < 0.6
            xt = truth['chainage_m'][near][window] - x0
            ax.plot(xt, 1e3 * truth[f'{rail}_m'][near][window], color='0.6', lw=1,
                    label='wheel-contact truth')
            ax.plot(xt, 1e3 * limited[window], 'k--', lw=1, label='truth in the band')
            close = np.abs(estimate[:, 0] - x0) < 0.6
            ax.plot(estimate[close, 0] - x0, 1e3 * estimate[close, 1 if rail == 'left' else 2],
                    color='tab:red', lw=1.2, label='estimate')
            # Where the truth's wheels on this rail were off it (the linear contact fails).
            on_rail = loss[(loss[:, 0] % 2 == (0 if rail == 'left' else 1))
                           & (np.abs(loss[:, 1] - x0) < 0.6)]
            for _, start, stop in on_rail:
                ax.axvspan(start - x0, stop - x0 + 0.002, color='tab:orange', alpha=0.25, lw=0,
                           label='wheels off the rail' if start == on_rail[0, 1] else None)
            kinds = [f['kind'] for f in found if f['rail'] == rail
                     and abs(float(f['chainage_m']) - x0) < 1.0]
            hit = 'squat' in kinds
            verdict = 'found' if hit else (f'found as {kinds[0]}' if kinds else 'missed')
            ax.set_title(f"{speed:.0f} m/s, {where}: {squat.length_m * 100:.0f} cm, "
                         f"{squat.depth_m * 1e3:.1f} mm, {rail}\n"
                         f"{verdict} (band from {shortest * 100:.1f} cm)",
                         fontsize=8, color='black' if hit else 'tab:red')
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel('roughness (mm)')
            if row == len(runs) - 1:
                ax.set_xlabel('chainage from the squat (m)')
    labelled = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    axes[0, 0].legend(labelled.values(), labelled.keys(), fontsize=7, loc='lower left')
    fig.suptitle('Squats on ISO 3095 - 6 dB rails, 1 kHz (at 30 m/s the band ends at '
                 'v/(0.32 fs) = 9.4 cm): on rigid track at 30 m/s the wheels also fly off the '
                 'random roughness', fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
