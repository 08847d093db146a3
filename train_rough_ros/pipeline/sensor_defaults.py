"""Where the sensor values the estimator needs come from: parameters, the recording, assumed.

Three values describe the sensors and no Imu message carries the first two: the anti-alias
filter's group delay (``sensor_delay_s``: every sample is placed ``speed * delay`` behind
where it was measured), its cut-off (``anti_alias_cutoff_hz``: the band ends below it) and the
noise variance (the filter's ``R``; Imu messages may carry it as their covariance). Each is
taken, in this order, from the parameters (the user said so), the data (the Imu covariance,
for the noise), the recording's sensor description
(:mod:`~train_rough_ros.io.sensor_description`: written by ``simulate`` and ``import``), or
assumed; an assumed value is listed in ``summary.json → sensor`` and printed, with what it
may cost, never applied in silence.
"""
from dataclasses import replace
from typing import Dict, Optional, Tuple

from ..estimation.params import EstimatorParams
from ..io.sensor_description import read_sensor_description, SensorDescription
from ..model.discretize import ASSUMED_CUTOFF_FRACTION_OF_FS

ASSUMED_DELAY_S = 0.0     # no correction: the honest choice when the sensor is unknown
NAMES = ('delay_s', 'anti_alias_cutoff_hz', 'noise_variance_mps2_sq')
# parameter <- description field, and the value assumed when neither gives it (a cut-off
# None is 0.4 fs, known once the rate is: completed()).
_DESCRIBED = (('sensor_delay_s', 'delay_s', ASSUMED_DELAY_S),
              ('anti_alias_cutoff_hz', 'anti_alias_cutoff_hz', None))


def for_recording(params: EstimatorParams, recording) -> Tuple[EstimatorParams, Dict]:
    """:func:`resolve_sensor` with the description of ``recording`` (a bag path), if any."""
    return resolve_sensor(params, read_sensor_description(recording))


def resolve_sensor(params: EstimatorParams, description: Optional[SensorDescription]
                   ) -> Tuple[EstimatorParams, Dict]:
    """Fill the sensor's parameters the user left unset; returns the params and the sources.

    ``sensor_delay_s`` None: the description's delay, else :data:`ASSUMED_DELAY_S`.
    ``anti_alias_cutoff_hz`` None: the description's, else left None (0.4 fs assumed, known
    once the rate is: :func:`completed`). The noise: ``r_mps2_sq`` if given; else the Imu
    covariance (known only once the data are read: :func:`completed`); else the
    description's variance, which replaces ``default_r_mps2_sq``; else that default, assumed.
    The record's noise entry is that last fallback until :func:`completed`.
    """
    given = description or SensorDescription()
    described = f'recording ({given.source or "sensor description"})'
    record = {'description': _described(description)}
    for name, key, assumed in _DESCRIBED:
        if getattr(params, name) is not None:
            value, source = getattr(params, name), 'parameters'
        elif getattr(given, key) is not None:
            value, source = getattr(given, key), described
        else:
            value, source = assumed, 'assumed'
        params = replace(params, **{name: value})
        record[key] = {'value': value, 'source': source}
    user_default = params.default_r_mps2_sq != EstimatorParams().default_r_mps2_sq
    if given.noise_variance_mps2_sq and not user_default:
        params = replace(params, default_r_mps2_sq=given.noise_variance_mps2_sq)
        source = described
    else:
        source = 'parameters (default_r_mps2_sq)' if user_default else 'assumed'
    record['noise_variance_mps2_sq'] = {'value': params.default_r_mps2_sq, 'source': source}
    return params, record


def completed(record: Dict, params: EstimatorParams, fs_hz: float,
              r_from_data: Optional[float], r_used: float) -> Dict:
    """Complete ``record`` once the data are read: the cut-off at the rate, the noise used."""
    record = dict(record)
    source = record['noise_variance_mps2_sq']['source']
    if params.r_mps2_sq:
        source = 'parameters (r_mps2_sq)'
    elif r_from_data:
        source = 'data (Imu covariance)'
    record['noise_variance_mps2_sq'] = {'value': float(r_used), 'source': source}
    if record['anti_alias_cutoff_hz']['value'] is None:
        record['anti_alias_cutoff_hz'] = {'value': ASSUMED_CUTOFF_FRACTION_OF_FS * fs_hz,
                                          'source': 'assumed'}
    record['assumed'] = [name for name in NAMES if record[name]['source'] == 'assumed']
    return record


def assumption_lines(record: Dict, speed_mps: Optional[float]) -> list:
    """One line per assumed value, saying what it is and what a wrong one costs."""
    lines, assumed = [], record.get('assumed', ())
    if 'delay_s' in assumed:
        shift = f' (each ms of true delay shifts the roughness {100 * speed_mps * 1e-3:.1f} ' \
                f'cm at {speed_mps:.1f} m/s)' if speed_mps else ''
        lines.append(f"sensor delay assumed {record['delay_s']['value'] * 1e3:g} ms: the "
                     f'recording does not describe its anti-alias filter{shift}; set '
                     'sensor_delay_s to its group delay')
    if 'anti_alias_cutoff_hz' in assumed:
        lines.append(f"anti-alias cut-off assumed 0.4 x the sampling rate "
                     f"({record['anti_alias_cutoff_hz']['value']:g} Hz): the band ends at 0.8 "
                     'of it; if the sensor filters lower, set anti_alias_cutoff_hz')
    if 'noise_variance_mps2_sq' in assumed:
        lines.append(f"sensor noise variance assumed "
                     f"{record['noise_variance_mps2_sq']['value']:.3g} (m/s^2)^2: neither the "
                     'Imu covariance nor the recording gives it; set r_mps2_sq (or the import '
                     "mapping's sensor noise_std_mps2)")
    return lines


def _described(description: Optional[SensorDescription]) -> Optional[Dict]:
    if description is None:
        return None
    return {'delay_s': description.delay_s,
            'anti_alias_cutoff_hz': description.anti_alias_cutoff_hz,
            'noise_variance_mps2_sq': description.noise_variance_mps2_sq,
            'anti_alias': description.anti_alias, 'source': description.source}
