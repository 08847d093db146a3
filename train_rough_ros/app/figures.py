"""Figures of a processed run, drawn from what the run holds in memory (no file is re-read).

* :func:`roughness_figure`: per rail the roughness versus chainage as a min/max envelope
  per pixel (:class:`~train_rough_ros.analysis.overview.ProfileOverview`: however long the
  run, every peak survives), the defects marked; a row of zooms on the raw bins around the
  highest-scored defects; the 1/3-octave spectrum. For a simulated run the evaluation passes
  the truth (:class:`TruthOverlay`) and the figure shows it beside the estimate.
* :func:`sections_figure`: per rail, section x band, the level above the ISO 3095 limit.

Drawn for a fixed cost of ~0.2 s each (a 6 s run's figures once took 1.3 s): matplotlib's
object API without ``pyplot``; fixed margins instead of a layout engine (which draws the
figure once more to measure it); titles at a fixed height (``axes.titley``: else every axes
measures its tick labels to place its title); legends at a fixed place (``'best'`` tries
each place against the data); only the axes that show something; one ``plot``/``vlines``
call per kind of mark, not one artist per defect.
"""
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..analysis.overview import ProfileOverview
from ..analysis.spectra import (format_band, format_wavelength, iso3095_level_db,
                                MIN_COVERED_FRACTION)

COLOURS = {'left': 'C0', 'right': 'C3'}
TRUTH_COLOUR = '0.55'
DPI = 100
WIDTH_IN = 14.0
ZOOMS_SHOWN = 6                   # zoom axes in the figure's row (of the overview's zooms)
MAX_LABELS = 30                   # true defects labelled with their kind; more: lines only
# A title at a fixed height: matplotlib otherwise measures each axes' tick labels to place it.
_STYLE = {'axes.titley': 1.0, 'path.simplify': True, 'legend.fontsize': 7}
# zlib level 3 rather than 6: 20 ms less per figure, 4 % larger files.
_PNG = {'pil_kwargs': {'compress_level': 3}}


@dataclass
class TruthOverlay:
    """A simulated run's truth, for the figure: the band-limited truth on the estimate's grid.

    ``overview`` holds it as the estimate's overview does (with zooms at the same defects);
    ``defects`` are the true defects (``chainage_m``, ``rail``, ``kind``).
    """

    overview: ProfileOverview
    defects: Sequence = field(default_factory=list)


def _rails(overview: ProfileOverview):
    """List the rails with at least one known bin."""
    return [rail for rail in overview.rails if np.isfinite(overview.envelope(rail)[1]).any()]


def _new_figure(width_in: float, height_in: float) -> Figure:
    """Make a figure drawn by Agg, without pyplot (no global figure manager to register with)."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _fill_envelope(ax, overview: ProfileOverview, rail: str, pixels: int, **style) -> None:
    edges, lo, hi = overview.envelope(rail, pixels)
    x = np.repeat(edges, 2)[1:-1]
    lo, hi = np.repeat(lo, 2) * 1e6, np.repeat(hi, 2) * 1e6
    known = np.isfinite(lo) & np.isfinite(hi)
    # An edge of the fill's own colour: a cell of one bin (lo == hi) still shows.
    ax.fill_between(x, np.where(known, lo, 0.0), np.where(known, hi, 0.0), where=known,
                    linewidth=0.4, edgecolor=style.get('color'), **style)


def _mark_true_defects(ax, defects: Sequence) -> None:
    """One dotted line per true defect (one artist for all), its kind above while few."""
    if not defects:
        return
    transform = ax.get_xaxis_transform()           # x in data, y in axes fraction
    ax.vlines([d.chainage_m for d in defects], 0.0, 1.0, transform=transform, colors='k',
              linewidths=0.5, linestyles=':')
    if len(defects) <= MAX_LABELS:
        for d in defects:
            ax.text(d.chainage_m, 0.98, d.kind, transform=transform, fontsize=7,
                    ha='center', va='top')


def _draw_quality(ax, rail: str, stretches: Sequence, std: Optional[ProfileOverview],
                  pixels: int) -> None:
    """Shade where the estimate does not hold; the 95 % interval's half width as a band."""
    if std is not None and rail in std.rails:
        edges, _, hi = std.envelope(rail, pixels)
        x = np.repeat(edges, 2)[1:-1]
        half = np.repeat(hi, 2) * 1.96e6
        known = np.isfinite(half)
        ax.fill_between(x, np.where(known, -half, 0.0), np.where(known, half, 0.0),
                        where=known, color='C1', alpha=0.25, linewidth=0, zorder=3,
                        label='95 % interval of a bin (+-1.96 std, largest per pixel)')
    spans = [(lo, hi - lo) for lo, hi, r, _ in stretches if r == rail]
    if spans:
        # One artist for all: a run has hundreds of short stretches (wheel flights).
        ax.broken_barh(spans, (0.0, 1.0), transform=ax.get_xaxis_transform(), color='0.75',
                       zorder=0, label='estimate does not hold (quality.csv)')


def _draw_overview(ax, rail: str, overview, defects, summary, truth, stretches=(),
                   std=None) -> None:
    pixels = int(WIDTH_IN * DPI)
    _draw_quality(ax, rail, stretches, std, pixels)
    if truth is not None and rail in truth.overview.rails:
        _fill_envelope(ax, truth.overview, rail, pixels, color=TRUTH_COLOUR, alpha=0.7,
                       label='truth (wheel-contact profile, band-limited)')
    _fill_envelope(ax, overview, rail, pixels, color=COLOURS.get(rail, 'C2'), alpha=0.8,
                   label='estimate (min/max per pixel)')
    _mark_true_defects(ax, [d for d in (truth.defects if truth else []) if d.rail == rail])
    found = [d for d in defects if d.rail == rail]
    if found:
        ax.plot([d.chainage_m for d in found], [-d.depth_m * 1e6 for d in found], 'kv', ms=6,
                mfc='gold', label=f'detected defect ({len(found)})')
    for i, zone in enumerate(summary.get('track_changes', [])):
        # Where the calibrated track does not hold, the roughness is less reliable.
        ax.axvspan(zone['from_m'], zone['to_m'], color='0.85', zorder=0,
                   label='track differs from the calibrated model' if i == 0 else None)
    ax.set_title(f"{rail} rail: roughness, band {format_band(summary['identifiable_band_m'])}",
                 fontsize=10)
    ax.set_xlabel('chainage (m)')
    ax.set_ylabel('roughness (um)')
    ax.legend(loc='lower right')


def _truth_zoom(truth, zoom):
    if truth is None:
        return None
    for candidate in truth.overview.zooms:
        if candidate.defect.rail == zoom.defect.rail and \
                abs(candidate.defect.chainage_m - zoom.defect.chainage_m) < 1e-6:
            return candidate
    return None


def _draw_zooms(fig, cells, overview: ProfileOverview, truth) -> None:
    """Zooms at the highest-scored defects, one axes each in ``cells`` (gridspec cells).

    The colours are the overview's (truth grey, estimate the rail's), whose legend names
    them; no legend of their own.
    """
    zooms = sorted(overview.zooms[:len(cells)], key=lambda z: z.defect.chainage_m)
    if not zooms:
        ax = fig.add_subplot(cells[0])
        ax.axis('off')
        ax.text(0.0, 0.5, 'no defect detected', fontsize=10, transform=ax.transAxes)
        return
    for k, zoom in enumerate(zooms):
        ax = fig.add_subplot(cells[k])
        d = zoom.defect
        reference = _truth_zoom(truth, zoom)
        # Distance from the defect: readable ticks however far along the run it lies.
        if reference is not None:
            ax.plot(reference.chainage_m - d.chainage_m, reference.roughness_m * 1e6,
                    color=TRUTH_COLOUR, lw=1.0)
        ax.plot(zoom.chainage_m - d.chainage_m, zoom.roughness_m * 1e6,
                color=COLOURS.get(d.rail, 'C2'), lw=1.0)
        ax.axvline(0.0, color='k', lw=0.5, ls=':')
        ax.set_title(f'{d.rail} {d.kind} at {d.chainage_m:.1f} m\n'
                     f'{d.depth_m * 1e3:.2f} mm, score {d.score:.2f}', fontsize=8)
        ax.tick_params(labelsize=7)
        # A narrow axes: fewer ticks, at round steps.
        ax.yaxis.set_major_locator(MaxNLocator(5, steps=[1, 2, 2.5, 5, 10]))
        ax.set_xlabel('from the defect (m)', fontsize=8)
        if k == 0:
            ax.set_ylabel('roughness (um)', fontsize=8)


def _mean_level_db(levels: np.ndarray) -> np.ndarray:
    """Energy mean over the sections with levels, per band (dB)."""
    known = np.all(np.isfinite(levels), axis=1) if levels.size else np.zeros(0, bool)
    if not known.any():
        return np.full(levels.shape[1] if levels.ndim == 2 else 0, np.nan)
    return 10 * np.log10(np.mean(10 ** (levels[known] / 10), axis=0))


def _draw_spectrum(ax, rail: str, summary: Dict, sections: Sequence) -> None:
    accuracy = summary.get('accuracy', {}).get(rail)
    if accuracy:
        bands = np.array(accuracy['bands_m'])
        estimate, reference = accuracy['level_estimate_db'], accuracy['level_truth_db']
        title = (f"1/3-octave level, defects bridged: corr {accuracy['correlation']:.3f}, "
                 f"max |dL| {accuracy['max_abs_level_error_db']:.1f} dB")
    else:
        mine = [s for s in sections if s.rail == rail]
        bands = mine[0].bands_m if mine else np.zeros(0)
        estimate = _mean_level_db(mine[0].table()[1]) if mine else None
        reference = None
        title = '1/3-octave level, energy mean of the sections, defects bridged'
        if estimate is None or not np.isfinite(estimate).any():
            estimate = None
            title = (f'1/3-octave level: no section of {mine[0].section_m:g} m with '
                     f'{MIN_COVERED_FRACTION:.0%} of its bins known' if mine else
                     '1/3-octave level: no section')
    positions = np.arange(len(bands))
    if estimate is not None and len(bands):
        ax.plot(positions, estimate, 'o-', color=COLOURS.get(rail, 'C2'), label='estimate')
    if reference is not None:
        ax.plot(positions, reference, 's--', color='0.4', label='truth')
    if len(bands):
        ax.plot(positions, iso3095_level_db(bands), 'k:', label='ISO 3095 limit')
        ax.set_xticks(positions)
        ax.set_xticklabels([format_wavelength(b) for b in bands], rotation=60, fontsize=7)
        # The limit falls from left to right: the upper right corner is free.
        ax.legend(loc='upper right')
    ax.set_xlabel('wavelength (1/3 octave)')
    ax.set_ylabel('level (dB re 1 um)')
    ax.grid(alpha=0.3)
    ax.set_title(f'{rail} rail: {title}', fontsize=9)


def roughness_figure(overview: ProfileOverview, defects: Sequence, summary: Dict, path,
                     truth: Optional[TruthOverlay] = None,
                     sections: Sequence = (), stretches: Sequence = (),
                     std: Optional[ProfileOverview] = None) -> Path:
    """Draw the run's roughness (overview, zooms, spectrum) and save a PNG at ``path``.

    ``defects``: the detections; ``summary``: the run's summary (band, titles, and the
    accuracy where evaluated); ``sections``: the rails'
    :class:`~train_rough_ros.analysis.sections.SectionLevels`, whose mean level is the
    spectrum shown when there is no accuracy; ``stretches`` (``quality.csv``'s rows) are
    shaded, ``std`` (the bins' std per rail, as an overview) drawn as a band.
    """
    rails = _rails(overview)
    height_in = 2.8 * len(rails) + 6.4
    with rc_context(_STYLE):
        fig = _new_figure(WIDTH_IN, height_in)
        grid = fig.add_gridspec(len(rails) + 2, max(ZOOMS_SHOWN, 2 * len(rails)),
                                height_ratios=[2.8] * len(rails) + [2.8, 3.6])
        for row, rail in enumerate(rails):
            _draw_overview(fig.add_subplot(grid[row, :]), rail, overview, defects, summary,
                           truth, stretches, std)
        _draw_zooms(fig, [grid[len(rails), k] for k in range(ZOOMS_SHOWN)], overview, truth)
        span = grid.ncols // max(1, len(rails))
        for col, rail in enumerate(rails):
            _draw_spectrum(fig.add_subplot(grid[len(rails) + 1, col * span:(col + 1) * span]),
                           rail, summary, sections)
        fig.suptitle(f"{summary.get('vehicle', '')}: {summary.get('bag', '')}", fontsize=10,
                     y=1 - 0.1 / height_in, va='top')
        # Fixed margins (in inches): a layout engine would cost as much as the drawing.
        fig.subplots_adjust(left=0.06, right=0.985, top=1 - 0.7 / height_in,
                            bottom=0.8 / height_in, hspace=0.55, wspace=0.32)
        fig.savefig(path, **_PNG)
    return Path(path)


def _draw_sections(ax, accumulator):
    """Draw one rail's heat map on ``ax``; returns the image (None: nothing to show)."""
    starts, levels = accumulator.table()
    bands = accumulator.bands_m
    if not np.isfinite(levels).any():
        # A run shorter than a section (or with gaps): no section has the bins a level needs.
        ax.axis('off')
        ax.text(0.5, 0.5, f'{accumulator.rail} rail: no section of '
                f'{accumulator.section_m:g} m with {MIN_COVERED_FRACTION:.0%} of its bins '
                'known (the run is shorter, or has gaps)', ha='center', transform=ax.transAxes)
        return None
    excess = (levels - iso3095_level_db(bands)[None, :]).T
    image = ax.imshow(excess, aspect='auto', origin='lower', cmap='RdYlGn_r', vmin=-15,
                      vmax=15, interpolation='nearest',
                      extent=(starts[0], starts[-1] + accumulator.section_m,
                              -0.5, len(bands) - 0.5))
    ax.set_yticks(range(len(bands)))
    ax.set_yticklabels([format_wavelength(b) for b in bands], fontsize=7)
    ax.set_ylabel('wavelength')
    ax.set_title(f'{accumulator.rail} rail: 1/3-octave level minus the ISO 3095 limit per '
                 'section (red: rougher than the limit)', fontsize=10)
    return image


def sections_figure(sections: Sequence, path) -> Path:
    """Heat map, section x band, of the level above the ISO 3095 limit (dB), per rail.

    ``sections``: the rails' :class:`~train_rough_ros.analysis.sections.SectionLevels`; one
    colour bar for all (the same scale).
    """
    sections = sorted(sections, key=lambda s: s.rail)
    rows = max(1, len(sections))
    height_in = 1.0 + 2.2 * rows
    top, bottom = 1 - 0.4 / height_in, 0.6 / height_in
    with rc_context(_STYLE):
        fig = _new_figure(10.0, height_in)
        # Fixed margins: room for the tick labels, the titles and the colour bar.
        fig.subplots_adjust(left=0.09, right=0.885, top=top, bottom=bottom, hspace=0.32)
        axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
        images = [_draw_sections(ax, accumulator) for ax, accumulator in zip(axes, sections)]
        if not sections:
            axes[0].axis('off')
            axes[0].text(0.5, 0.5, 'no section', ha='center', transform=axes[0].transAxes)
        shown = [image for image in images if image is not None]
        if shown:
            fig.colorbar(shown[0], cax=fig.add_axes((0.91, bottom, 0.014, top - bottom)),
                         label='level minus ISO 3095 limit (dB)')
            axes[-1].set_xlabel('chainage (m)')
        fig.savefig(path, **_PNG)
    return Path(path)


def support_figure(rows: Sequence, path) -> Path:
    """Draw the track's support along the line: each section's sleeper line and spacing.

    ``rows``: :class:`~train_rough_ros.pipeline.support.SupportRow` (one per section and
    rail): the line's rms (equivalent rail displacement, um) as steps per section, the
    sleeper spacing found on a second axis; a jump of the line is where the support changes.
    """
    with rc_context(_STYLE):
        fig = _new_figure(WIDTH_IN, 3.6)
        ax = fig.add_subplot(1, 1, 1)
        spacing_ax = ax.twinx()
        for rail in sorted({r.rail for r in rows}):
            mine = sorted((r for r in rows if r.rail == rail), key=lambda r: r.start_m)
            x = [r.start_m for r in mine]
            ax.step(x, [r.line_um for r in mine], where='post', color=COLOURS.get(rail, 'C2'),
                    label=f'{rail} rail: sleeper line (um rms)')
            spacing_ax.plot(x, [r.spacing_m for r in mine], 'o', ms=3, mfc='none',
                            color=COLOURS.get(rail, 'C2'))
        ax.set_xlabel('section start (m)')
        ax.set_ylabel('sleeper line, fundamental (um rms)')
        spacing_ax.set_ylabel('sleeper spacing found (m), circles')
        ax.set_title('track support: the sleeper-passing line per section (taken out of the '
                     'roughness)', fontsize=10)
        ax.legend(loc='upper left')
        fig.subplots_adjust(left=0.06, right=0.94, top=0.88, bottom=0.16)
        fig.savefig(path, **_PNG)
    return Path(path)
