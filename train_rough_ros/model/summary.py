"""Text and JSON summaries of the vehicle model (``train-rough model``).

Per model (full and reduced), mode by mode in ascending order: the undamped natural
frequency (``*_frequencies_hz``), the damping ratio from the damped eigenproblem
(``*_damping_ratios``, >= 1 for an overdamped mode), a label (``*_mode_labels``; equal modes
share one), whether the mode is overdamped (``*_overdamped``) and then its two real poles
(``*_real_poles_hz``, ``[]`` otherwise), and how well the damped poles' shapes match the mode
(``*_damped_shape_mac``; below :data:`COUPLED_MAC` damping couples it to other modes and its
damping ratio is only indicative); see :mod:`train_rough_ros.model.modes`.
"""
from typing import Dict, List, Optional

from . import linear as mdl
from .modes import Mode, modes
from .vehicle import Vehicle

COUPLED_MAC = 0.5


def _mode_table(which: str, found: List[Mode]) -> Dict:
    return {
        f'{which}_frequencies_hz': [round(m.frequency_hz, 3) for m in found],
        f'{which}_damping_ratios': [round(m.damping_ratio, 4) for m in found],
        f'{which}_mode_labels': [m.label for m in found],
        f'{which}_overdamped': [m.overdamped for m in found],
        f'{which}_real_poles_hz': [[round(p, 3) for p in m.real_poles_hz] for m in found],
        f'{which}_damped_shape_mac': [round(m.match_mac, 3) for m in found],
    }


def model_summary(vehicle: Vehicle, track: Optional[mdl.Track] = None) -> Dict:
    """Everything ``train-rough model --json`` prints: sizes, names, modes."""
    full = mdl.full_model(vehicle, track)
    reduced = mdl.reduced_model(full)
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
        **_mode_table('full', modes(full)),
        **_mode_table('reduced', modes(reduced)),
    }


def _span(values, digits: int) -> str:
    low, high = min(values), max(values)
    return f'{low:.{digits}f}' if f'{low:.{digits}f}' == f'{high:.{digits}f}' \
        else f'{low:.{digits}f}-{high:.{digits}f}'


def _mode_lines(summary: Dict, which: str) -> List[str]:
    """One line per label (equal modes share one, ``x4``): f_n, zeta, overdamped, coupled."""
    groups: Dict[str, list] = {}
    for row in zip(summary[f'{which}_mode_labels'], summary[f'{which}_frequencies_hz'],
                   summary[f'{which}_damping_ratios'], summary[f'{which}_real_poles_hz'],
                   summary[f'{which}_damped_shape_mac']):
        groups.setdefault(row[0], []).append(row[1:])
    names = {label: label + (f' x{len(rows)}' if len(rows) > 1 else '')
             for label, rows in groups.items()}
    width = max(len(name) for name in names.values())
    lines = [f'{which} model modes (undamped natural frequency f_n, damping ratio zeta):',
             f"  {'mode':<{width}} {'f_n (Hz)':>15} {'zeta':>11}"]
    for label, rows in groups.items():
        line = (f'  {names[label]:<{width}} {_span([r[0] for r in rows], 3):>15} '
                f'{_span([r[1] for r in rows], 3):>11}')
        poles = [r[2] for r in rows if r[2]]
        if poles:
            line += ('  overdamped: real poles at '
                     + ' and '.join(f'{p:.2f}' for p in poles[0]) + ' Hz')
        worst = min(r[3] for r in rows)
        if worst < COUPLED_MAC:
            line += f'  (damping couples modes: shape MAC {worst:.2f}, zeta indicative)'
        lines.append(line)
    return lines + ['']


def format_model_summary(summary: Dict) -> str:
    """Human-readable form of :func:`model_summary`, one line per kind of mode."""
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
        lines += _mode_lines(summary, which)
    return '\n'.join(lines).rstrip()
