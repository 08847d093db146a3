"""Is the given model one the data agree with? A check of the spectral shape it leaves.

A rail's roughness spectrum is smooth in wavenumber (a power law, no resonance). Inverting
the measured cross-spectra through the model (:class:`~train_rough_ros.estimation.
model_calibration.SpectralCriterion`, the self-calibration's criterion) gives, with the right
model, levels that lie on a smooth cubic in log wavenumber; a wrong model leaves a bump and
a dip around the wheelset's resonance. The criterion's scatter about the cubic (dB) says
how far the shape is from any rail's:

- the other track type (rigid for a ballasted model, the default ballasted track for a rigid
  one) gives less than ``TYPE_RATIO`` of the given model's scatter: the track type is wrong;
- else a scatter above ``SHAPE_SCATTER_DB``: a value of the vehicle or track is off (or the
  rail is corrugated, a true bump).

Measured on the first 500 m of the calibration benchmark's runs (``scripts/
bench_calibration.py``; 8 and 4 sensors): the right model 0.30-0.45 dB; the other track type
4.3-6.1 dB (ratio 0.06-0.17 or 12-14); Hertz constant x0.75/x1.25 2.1-2.3 dB; pad and
ballast x0.6/x1.4 2.5-3.4 dB; bearing stiffness x0.3, wheelset mass x0.9 0.7-0.9 dB (not
caught: their bands move less than 2.5 dB). It reads the first ``length_m`` of the recording
again (0.2-0.5 s).
"""
from typing import Dict, List, Optional

from ..estimation.model_calibration import (MIN_SEGMENTS, MIN_SNR_DB, signal_to_noise_db,
                                            SpectralCriterion)
from ..estimation.params import EstimatorParams
from ..model.linear import Track
from ..model.track_file import load_track
from ..model.vehicle import Vehicle
from .calibration_pass import recording_spectra

MODEL_CHECK_LENGTH_M = 500.0
TYPE_RATIO = 0.5
SHAPE_SCATTER_DB = 1.5


def check_model(stream, vehicle: Vehicle, track: Optional[Track], params: EstimatorParams,
                length_m: float = MODEL_CHECK_LENGTH_M) -> Dict:
    """Judge the given model on the recording's first ``length_m`` (module docstring).

    Returns ``checked`` (False: too little or too smooth data, ``reason`` says), the scatter
    of the given model and of the other track type (dB), the ``verdict`` (``ok``,
    ``track type`` or ``shape``) and the metres used.
    """
    collector, _, spectra, noise_psd = recording_spectra(stream, vehicle, params, length_m)
    record = {'checked': False, 'length_m': round(collector.distance_m(), 1)}
    snr_db = signal_to_noise_db(spectra, noise_psd)
    if len(collector.segments) < MIN_SEGMENTS or not spectra:
        return {**record, 'reason': f'{len(collector.segments)} usable segments (need '
                                    f'{MIN_SEGMENTS}, ~200 m at speed)'}
    if snr_db < MIN_SNR_DB:
        return {**record, 'reason': f'the accelerations stand {snr_db:.0f} dB above the '
                                    f'noise (need {MIN_SNR_DB:.0f} dB)'}
    criterion = SpectralCriterion(spectra, collector.f_hz, [s.wheelset for s in vehicle.sensors],
                                  [s.side for s in vehicle.sensors])
    other = load_track('ballasted') if track is None else None
    given_db = criterion.scatter_db(vehicle, track)
    other_db = criterion.scatter_db(vehicle, other)
    verdict = 'track type' if other_db < TYPE_RATIO * given_db else \
        'shape' if given_db > SHAPE_SCATTER_DB else 'ok'
    return {**record, 'checked': True, 'reason': '', 'scatter_db': round(given_db, 2),
            'other_track': 'ballasted' if track is None else 'rigid',
            'scatter_other_db': round(other_db, 2), 'verdict': verdict}


def model_check_warnings(record: Dict, track_name: str) -> List[str]:
    """One-line warnings for a model the data disagree with (none when ``ok``)."""
    if not record.get('checked') or record['verdict'] == 'ok':
        return []
    if record['verdict'] == 'track type':
        return [f"the accelerations fit {record['other_track']} track far better than the "
                f"given {track_name} (spectral scatter {record['scatter_other_db']:.1f} dB vs "
                f"{record['scatter_db']:.1f} dB on the first {record['length_m']:.0f} m): the "
                'levels may be tens of dB off; check --track, or process with --calibrate']
    return [f"the roughness spectrum the model gives has bumps no smooth rail has (scatter "
            f"{record['scatter_db']:.1f} dB about a smooth curve, a right model gives < 1 dB, "
            f"on the first {record['length_m']:.0f} m): a vehicle or track value is likely "
            'off by 20 % or more (or the rail is corrugated); process with --calibrate']
