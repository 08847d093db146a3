"""``train-rough calibrate``: the calibration file, its table on the console, its figure.

The file (``docs/interfaces.md``, "Calibration file") is at once the record of what was
found and a vehicle and track file: ``calibration:`` (the values given and found, their
uncertainty, what the data cannot separate, the criterion), ``vehicle:`` (the calibrated
vehicle in the vehicle-file schema) and ``track:`` (``rigid`` or the track found).
"""
from pathlib import Path
from typing import Dict, List, Optional

from ..errors import UserError
from ..estimation.model_calibration import CalibrationResult
from ..io.yamlio import dump_yaml
from ..model.linear import Track
from ..model.vehicle import vehicle_to_dict

HEADER = ('# Written by train-rough calibrate. Give it as --vehicle (its vehicle: section), as\n'
          '# --track (its track: section) or as the parameter calibration: FILE.\n')


def _track_section(track: Optional[Track]):
    return 'rigid' if track is None else {k: float(v) for k, v in vars(track).items()}


def calibration_record(result: CalibrationResult, bag: str = '') -> Dict:
    """Return the ``calibration:`` mapping: data used, values, separability, criterion."""
    chosen = result.chosen
    scatter = {chosen.track_type: round(chosen.scatter_db, 3)}
    if result.other is not None:
        scatter[result.other.track_type] = round(result.other.scatter_db, 3)
    return {
        'recording': bag,
        'applied': result.applied,
        'data_m': round(result.distance_m, 1),
        'segments': {'used': result.segments_used, 'trimmed': result.segments_trimmed},
        'speeds_mps': [round(v, 2) for v in result.speeds_mps],
        'sampling_rate_hz': result.fs_hz,
        'track_type': chosen.track_type if result.applied else (
            'rigid' if result.given_track is None else 'ballasted'),
        'scatter_db': {'given': round(result.scatter_given_db, 3), **scatter},
        'values': {row['name']: {
            'given': float(f"{row['given']:.6g}"), 'calibrated': float(f"{row['calibrated']:.6g}"),
            'factor': round(row['factor'], 4), 'relative_sd': round(row['relative_sd'], 4),
            'fitted': row['fitted'], 'identified': row['identified']}
            for row in result.table()},
        'inseparable': [{'values': [a, b], 'correlation': round(r, 3)}
                        for a, b, r in result.inseparable()],
        'warnings': list(result.warnings),
        # The rails' smooth spectrum under the model used: the track-change monitor's
        # reference (np.polyval(coefficients, log10 k) in dB re 1 m^2/(1/m)).
        'spectrum_cubic_db': result.criterion.reference_cubics(result.vehicle, result.track)
        if result.criterion is not None else {},
    }


def write_calibration(result: CalibrationResult, path, bag: str = '') -> Path:
    """Write the calibration file (module docstring); returns its path."""
    path = Path(path)
    if path.suffix not in ('.yaml', '.yml'):
        raise UserError(f'{path}: the calibration file must end in .yaml')
    path.parent.mkdir(parents=True, exist_ok=True)
    vehicle = vehicle_to_dict(result.vehicle)
    vehicle['name'] = f'{result.given_vehicle.name} (calibrated)' if result.applied \
        else result.given_vehicle.name
    tmp = path.with_name(path.name + '.partial')
    dump_yaml({'calibration': calibration_record(result, bag), 'vehicle': vehicle,
               'track': _track_section(result.track)}, tmp)
    tmp.write_text(HEADER + tmp.read_text(encoding='utf-8'), encoding='utf-8')
    tmp.replace(path)
    return path


def format_calibration(result: CalibrationResult) -> List[str]:
    """Describe the calibration in a few lines: data, track, each value, what is not told."""
    chosen = result.chosen
    lines = [f'calibration on {result.distance_m:.0f} m ({result.segments_used} segments, '
             f'{result.segments_trimmed} left out as impacts), speeds '
             f'{result.speeds_mps[0]:.1f}-{result.speeds_mps[1]:.1f} m/s',
             f'track: {chosen.track_type} (spectral scatter {chosen.scatter_db:.2f} dB'
             + (f'; {result.other.track_type} {result.other.scatter_db:.2f} dB'
                if result.other else '') + f'; the given model {result.scatter_given_db:.2f} dB)']
    for row in result.table():
        note = ('  (kept: the data do not call for a change)' if not row['fitted'] else
                '' if row['identified'] else '  (not fixed by the data: stays near the given)')
        lines.append(f"  {row['label']:18s} {row['given']:11.4g} -> {row['calibrated']:11.4g}"
                     f"  x{row['factor']:.3f} +- {100 * row['relative_sd']:.1f} %{note}")
    for a, b, r in result.inseparable():
        lines.append(f'  {a} and {b}: correlation {r:+.2f}, only their combination is fixed')
    if not result.applied:
        lines.append('the given model is kept')
    return lines + [f'warning: {w}' for w in result.warnings]
