"""Figure: axle-box response to roughness, full vs reduced model, continuous vs discrete.

Writes ``docs/model_frf.png`` and prints the numbers quoted in the README:
python scripts/figure_model.py [--vehicle FILE] [--out docs/model_frf.png]
"""
import argparse

import matplotlib
import numpy as np

from train_rough_ros.model import linear as mdl
from train_rough_ros.model.discretize import discrete_model, frequency_response
from train_rough_ros.paths import default_vehicle_path
from train_rough_ros.model.vehicle import load_vehicle

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - after the backend is chosen


def main():
    """Plot and print the frequency responses."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--vehicle', default=str(default_vehicle_path()))
    parser.add_argument('--out', default='docs/model_frf.png')
    parser.add_argument('--fs-hz', type=float, default=1000.0)
    args = parser.parse_args()
    vehicle = load_vehicle(args.vehicle)
    full = mdl.full_model(vehicle)
    reduced = mdl.reduced_model(full)
    f_hz = np.geomspace(1.0, 0.45 * args.fs_hz, 1500)
    curves = {
        'full, continuous': frequency_response(mdl.state_space(full), f_hz),
        'reduced, continuous': frequency_response(mdl.state_space(reduced), f_hz),
        'reduced, Tustin': frequency_response(discrete_model(reduced, args.fs_hz, 'tustin'), f_hz),
        'reduced, Tustin prewarped (default)': frequency_response(
            discrete_model(reduced, args.fs_hz), f_hz),
    }
    styles = ['k-', 'C0--', 'C3:', 'C2-.']
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, (wheel, title) in enumerate([(0, 'own wheel (w1 left)'),
                                          (1, 'other wheel (w1 right)')]):
        ref = curves['full, continuous'][:, 0, wheel]
        for (name, H), style in zip(curves.items(), styles):
            axes[0, col].loglog(f_hz, np.abs(H[:, 0, wheel]), style, label=name, lw=1.2)
            if name != 'full, continuous':
                axes[1, col].semilogx(f_hz, 20 * np.log10(np.abs(H[:, 0, wheel] / ref)), style,
                                      label=name, lw=1.2)
        axes[0, col].set_title(f'axle box 1 left / roughness under {title}')
        axes[1, col].set_ylim(-6, 6)
        axes[1, col].axhspan(20 * np.log10(0.9), 20 * np.log10(1.1), color='0.9')
        axes[1, col].set_xlabel('frequency (Hz)')
    axes[0, 0].set_ylabel('|a / r|  ((m/s^2) / m)')
    axes[1, 0].set_ylabel('dB re full continuous')
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f'{vehicle.name}: substructuring and discretisation at {args.fs_hz:g} Hz')
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f'wrote {args.out}')
    band = (f_hz >= 20) & (f_hz <= 200)
    for name in list(curves)[1:]:
        for wheel in (0, 1):
            ratio = np.abs(curves[name][band, 0, wheel] / curves['full, continuous'][band, 0,
                                                                                     wheel])
            print(f'{name:38s} wheel {wheel}: 20-200 Hz max |ratio-1| = '
                  f'{np.abs(ratio - 1).max() * 100:6.2f} %')


if __name__ == '__main__':
    main()
