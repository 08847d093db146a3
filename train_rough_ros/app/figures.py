"""Figures of a processed run: roughness versus chainage, a zoom, 1/3-octave spectra."""
from pathlib import Path
from typing import Dict, Optional

import matplotlib
import numpy as np

from ..analysis.defects import Defect, defect_zones
from ..evaluation.accuracy import evaluation_bands, load_profile_csv, truth_on_grid
from ..estimation.binning import apply_bandpass, bandpass_taps
from ..analysis.spectra import format_wavelength, iso3095_level_db, third_octave_levels_db

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen first

COLOURS = {'left': 'C0', 'right': 'C3'}
MAX_POINTS = 4000


def _envelope(x: np.ndarray, y: np.ndarray):
    """Min/max decimation for the long overview: every peak survives, 2 points per pixel."""
    if len(x) <= 2 * MAX_POINTS:
        return x, y
    n = len(x) // MAX_POINTS
    m = (len(x) // n) * n
    xs = x[:m].reshape(-1, n)[:, 0]
    ys = y[:m].reshape(-1, n)
    lo, hi = np.nanmin(ys, axis=1), np.nanmax(ys, axis=1)
    return np.repeat(xs, 2), np.column_stack([lo, hi]).ravel()


def _read_defects(path: Path):
    if path is None or not path.is_file():
        return []
    lines = path.read_text().strip().splitlines()[1:]
    rows = [line.split(',') for line in lines if line]
    return [{'chainage_m': float(r[0]), 'rail': r[1], 'kind': r[2]} for r in rows]


def roughness_figure(grid: Dict[str, np.ndarray], path: Path, summary: Dict,
                     truth_dir: Optional[Path] = None, detected=None) -> Path:
    """Draw the run's roughness (and the truth where known) and save a PNG at ``path``."""
    x = grid['chainage_m']
    rails = [r for r in ('left', 'right') if np.any(np.isfinite(grid[f'{r}_m']))]
    shortest, longest = summary['identifiable_band_m']
    truth = None
    taps = bandpass_taps(float(np.median(np.diff(x))), longest, shortest)
    if truth_dir is not None and (truth_dir / 'contact_roughness.csv').is_file():
        truth = load_profile_csv(truth_dir / 'contact_roughness.csv')
    defects = _read_defects(truth_dir / 'defects.csv' if truth_dir else None)
    fig, axes = plt.subplots(3, len(rails), figsize=(7 * len(rails), 10), squeeze=False)
    for col, rail in enumerate(rails):
        est = grid[f'{rail}_m']
        ref = apply_bandpass(truth_on_grid(truth, x, rail), taps) if truth else None
        ax = axes[0, col]
        with np.errstate(all='ignore'):
            if ref is not None:
                ax.plot(*_envelope(x, ref * 1e6), color='0.6', lw=0.6,
                        label='truth (wheel-contact profile)')
            ax.plot(*_envelope(x, est * 1e6), color=COLOURS[rail], lw=0.5, label='estimate')
        rail_defects = [d for d in defects if d['rail'] == rail]
        for d in rail_defects:
            ax.axvline(d['chainage_m'], color='k', lw=0.5, ls=':')
            ax.annotate(d['kind'], (d['chainage_m'], 1), xycoords=('data', 'axes fraction'),
                        fontsize=7, ha='center', va='bottom')
        found = [d for d in detected or [] if d['rail'] == rail]
        if found:
            ax.plot([d['chainage_m'] for d in found], [-d['depth_m'] * 1e6 for d in found],
                    'kv', ms=6, mfc='gold', label='detected defect')
        ax.set_title(f'{rail} rail: roughness, band {format_wavelength(shortest)} to '
                     f'{longest:g} m', fontsize=10)
        ax.set_xlabel('chainage (m)')
        ax.set_ylabel('roughness (um)')
        ax.legend(fontsize=7, loc='lower right')
        ax = axes[1, col]
        centre = rail_defects[0]['chainage_m'] if rail_defects else float(np.nanmedian(x))
        zoom = (x > centre - 4) & (x < centre + 4)
        if ref is not None:
            ax.plot(x[zoom], ref[zoom] * 1e6, color='0.5', lw=1.0, label='truth')
        ax.plot(x[zoom], est[zoom] * 1e6, color=COLOURS[rail], lw=1.0, label='estimate')
        ax.set_title(f'zoom around {centre:.1f} m', fontsize=10)
        ax.set_xlabel('chainage (m)')
        ax.set_ylabel('roughness (um)')
        ax.legend(fontsize=7)
        ax = axes[2, col]
        bands = evaluation_bands(shortest)
        ok = np.isfinite(est) & (np.isfinite(ref) if ref is not None else True)
        dx = float(np.median(np.diff(x)))
        positions = np.arange(len(bands))
        # The random roughness's spectrum, with the detected defects bridged (EN 15610).
        bridge = defect_zones(x, [Defect(**d) for d in detected or []])[ok]
        ax.plot(positions, third_octave_levels_db(np.where(bridge, 0, est[ok]), dx, bands), 'o-',
                color=COLOURS[rail], label='estimate')
        if ref is not None:
            ax.plot(positions, third_octave_levels_db(np.where(bridge, 0, ref[ok]), dx, bands),
                    's--', color='0.4', label='truth')
        ax.plot(positions, iso3095_level_db(bands), 'k:', label='ISO 3095 limit')
        ax.set_xticks(positions)
        ax.set_xticklabels([format_wavelength(b) for b in bands], rotation=60, fontsize=7)
        ax.set_xlabel('wavelength (1/3 octave)')
        ax.set_ylabel('level (dB re 1 um)')
        ax.grid(alpha=0.3)
        accuracy = summary.get('accuracy', {}).get(rail)
        title = '1/3-octave level, defects bridged'
        if accuracy:
            title += (f": corr {accuracy['correlation']:.3f}, max |dL| "
                      f"{accuracy['max_abs_level_error_db']:.1f} dB")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle(f"{summary.get('vehicle', '')}: {summary.get('bag', '')}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def sections_figure(starts: Dict, levels: Dict, bands: np.ndarray, path: Path) -> Path:
    """Heat map, section x band, of the level above the ISO 3095 limit (dB), per rail."""
    rails = sorted(levels)
    limit = iso3095_level_db(bands)
    fig, axes = plt.subplots(len(rails), 1, figsize=(10, 2.2 + 2.2 * len(rails)), squeeze=False)
    for ax, rail in zip(axes[:, 0], rails):
        excess = (levels[rail] - limit[None, :]).T
        image = ax.imshow(excess, aspect='auto', origin='lower', cmap='RdYlGn_r', vmin=-15,
                          vmax=15, extent=(starts[rail][0], starts[rail][-1] + (
                              starts[rail][1] - starts[rail][0] if len(starts[rail]) > 1 else 100),
                              -0.5, len(bands) - 0.5))
        ax.set_yticks(range(len(bands)))
        ax.set_yticklabels([format_wavelength(b) for b in bands], fontsize=7)
        ax.set_ylabel('wavelength')
        ax.set_title(f'{rail} rail: 1/3-octave level minus the ISO 3095 limit per section '
                     '(red: rougher than the limit)', fontsize=10)
        fig.colorbar(image, ax=ax, label='dB')
    axes[-1, 0].set_xlabel('chainage (m)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
