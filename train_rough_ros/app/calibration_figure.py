"""The calibration's figure: the criterion over the pair the data separate worst, and spectra.

Left: the spectral scatter (dB, :class:`~train_rough_ros.estimation.model_calibration.
SpectralCriterion`) over the Hertz constant and the wheelset mass, both as factors of the
given values, the other values at the calibrated ones: a valley along ``k_H / m`` is what
"only their combination is fixed" looks like. Right: each rail's inverted spectrum (one
line per wheelset and speed) with the given model and with the calibrated one; a model error
is the bump and dip about the wheelset-on-contact resonance.
"""
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..estimation.model_calibration import CalibrationResult
from ..model.adjustable import adjusted
from matplotlib.ticker import ScalarFormatter

GRID_POINTS = 15
HERTZ = 'contact.hertz_constant_n_per_m1p5'
MASS = 'wheelset.mass_kg'


def _criterion_map(result: CalibrationResult, ax) -> None:
    """Scatter over (Hertz factor, mass factor) about the calibrated model."""
    crit, fit = result.criterion, result.chosen
    found = {row['name']: row['factor'] for row in result.table()}
    grid_kh = np.geomspace(0.6, 1.6, GRID_POINTS)
    grid_mass = np.geomspace(0.8, 1.25, GRID_POINTS)
    values = np.empty((len(grid_mass), len(grid_kh)))
    for i, m in enumerate(grid_mass):
        for j, k in enumerate(grid_kh):
            vehicle, _ = adjusted(fit.vehicle, None, {HERTZ: k, MASS: m})
            values[i, j] = crit.scatter_db(vehicle, fit.track)
    kh, mass = found[HERTZ] * grid_kh, found[MASS] * grid_mass
    mesh = ax.pcolormesh(kh, mass, values, shading='nearest', cmap='viridis_r',
                         vmax=np.percentile(values, 90))
    ax.figure.colorbar(mesh, ax=ax, label='spectral scatter (dB)')
    ax.plot([1.0], [1.0], 'wx', ms=9, mew=2, label='given')
    ax.plot([found[HERTZ]], [found[MASS]], 'o', mfc='none', mec='w', ms=9, mew=2,
            label='calibrated')
    ax.set_xscale('log')
    ax.set_yscale('log')
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(ScalarFormatter())
    ax.set_xlabel('Hertz constant / given')
    ax.set_ylabel('wheelset mass / given')
    ax.legend(loc='upper left')
    ax.set_title('criterion: k_H against the unsprung mass')


def _spectra(result: CalibrationResult, ax) -> None:
    """Each rail's inverted spectrum under the given and the calibrated model."""
    crit = result.criterion
    models = (('given', result.given_vehicle, result.given_track, '0.6'),
              ('calibrated', result.chosen.vehicle, result.chosen.track, 'C0'))
    offset = 0.0
    for rail in ('left', 'right'):
        for label, vehicle, track, colour in models:
            rows = crit.rail_levels_db(vehicle, track).get(rail, [])
            for n, (log_k, level) in enumerate(rows):
                ax.plot(100.0 / 10 ** log_k, level + offset, color=colour, lw=0.8,
                        label=f'{label} model' if n == 0 and rail == 'left' else None)
        if crit.rail_levels_db(result.given_vehicle, result.given_track).get(rail):
            ax.text(0.02, 0.95 if rail == 'left' else 0.45, f'{rail} rail'
                    + (f' (shifted {offset:+.0f} dB)' if offset else ''),
                    transform=ax.transAxes, fontsize=8, va='top')
            offset -= 20.0
    ax.set_xscale('log')
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.invert_xaxis()
    ax.set_xlabel('wavelength (cm)')
    ax.set_ylabel('roughness PSD (dB re 1 m^2 m)')
    ax.legend(loc='lower left', fontsize=7)
    ax.set_title('inverted spectra: smooth is right')


def calibration_figure(result: CalibrationResult, path) -> Path:
    """Draw the figure (module docstring) to ``path`` (PNG)."""
    fig = Figure(figsize=(13.0, 4.8), dpi=100)
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2)
    if result.criterion is not None:
        _criterion_map(result, left)
        _spectra(result, right)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.92, wspace=0.25)
    fig.savefig(path)
    return Path(path)
