"""Text and JSON summaries of the vehicle model (``train-rough model``)."""
from typing import Dict, Optional

from . import linear as mdl
from .vehicle import Vehicle


def model_summary(vehicle: Vehicle, track: Optional[mdl.Track] = None) -> Dict:
    """Everything ``train-rough model --json`` prints: sizes, names and frequencies."""
    full = mdl.full_model(vehicle, track)
    reduced = mdl.reduced_model(full)
    full_modes = mdl.modes(full)
    reduced_modes = mdl.modes(reduced)
    return {
        'vehicle': vehicle.name,
        'track': 'rigid' if track is None else 'flexible',
        'full_dofs': full.n_dof,
        'full_states': 2 * full.n_dof,
        'reduced_dofs': reduced.n_dof,
        'reduced_states': 2 * reduced.n_dof,
        'inputs': [f'r_{w}_m' for w in full.wheel_names],
        'outputs': [f'{s}_accel_mps2' for s in full.sensor_names],
        'static_wheel_load_n': [round(float(x), 1) for x in full.static_wheel_load_n],
        'hertz_stiffness_n_per_m': [float(f'{x:.6g}') for x in full.k_h_n_per_m],
        'full_frequencies_hz': [round(m.frequency_hz, 3) for m in full_modes],
        'full_damping_ratios': [round(m.damping_ratio, 4) for m in full_modes],
        'full_mode_labels': [m.label for m in full_modes],
        'reduced_frequencies_hz': [round(m.frequency_hz, 3) for m in reduced_modes],
        'reduced_damping_ratios': [round(m.damping_ratio, 4) for m in reduced_modes],
        'reduced_mode_labels': [m.label for m in reduced_modes],
    }


def format_model_summary(summary: Dict) -> str:
    """Human-readable form of :func:`model_summary`, with the modes grouped by kind."""
    lines = [
        f"vehicle: {summary['vehicle']}, on {summary['track']} track",
        f"full model:    {summary['full_dofs']} DOF, {summary['full_states']} states",
        f"reduced model: {summary['reduced_dofs']} DOF, {summary['reduced_states']} states "
        '(wheelsets + axle boxes' + (', rail and sleeper under each wheel'
                                     if summary['track'] != 'rigid' else '')
        + '; bogie frames held fixed)',
        f"inputs ({len(summary['inputs'])}): roughness under each wheel, m: "
        + ', '.join(summary['inputs']),
        f"outputs ({len(summary['outputs'])}): axle-box vertical acceleration, m/s^2: "
        + ', '.join(summary['outputs']),
        f"static wheel load: {summary['static_wheel_load_n'][0] / 1e3:.2f} kN, "
        f"linearised Hertz stiffness k_H: {summary['hertz_stiffness_n_per_m'][0]:.4g} N/m",
        '',
    ]
    for which in ('full', 'reduced'):
        lines.append(f'{which} model natural frequencies:')
        lines.append(f"  {'mode':<28} {'f_n (Hz)':>18} {'zeta':>6}")
        groups = {}
        for f, z, label in zip(summary[f'{which}_frequencies_hz'],
                               summary[f'{which}_damping_ratios'],
                               summary[f'{which}_mode_labels']):
            key = label.replace(' (several)', '')
            key = ' '.join(w for w in key.split() if not w.isdigit())
            groups.setdefault(key, []).append((f, z))
        for key, items in groups.items():
            fs = [f for f, _ in items]
            span = f'{min(fs):.2f}' if max(fs) - min(fs) < 0.01 else f'{min(fs):.2f}-{max(fs):.2f}'
            count = f' x{len(items)}' if len(items) > 1 else ''
            lines.append(f'  {key + count:<28} {span:>18} {items[0][1]:>6.3f}')
        lines.append('')
    return '\n'.join(lines).rstrip()
