"""Self-calibration: the frequency response, the spectral fit on simulated bags, the file."""
from dataclasses import replace

import numpy as np
import pytest

from train_rough_ros.app.calibrate import write_calibration
from train_rough_ros.app.cli import main
from train_rough_ros.app.process import open_recording, process_bag
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.params import EstimatorParams, params_from_dict
from train_rough_ros.estimation.spectral import line_bins
from train_rough_ros.io.yamlio import dump_yaml, load_yaml
from train_rough_ros.model import linear as mdl
from train_rough_ros.model.adjustable import adjusted, calibrated_values
from train_rough_ros.model.response import acceleration_frf
from train_rough_ros.model.track_file import load_track
from train_rough_ros.model.vehicle import load_vehicle, vehicle_to_dict
from train_rough_ros.pipeline.calibration_pass import calibrate_recording

HERTZ = 'contact.hertz_constant_n_per_m1p5'
MASS = 'wheelset.mass_kg'


def _factor(result, name):
    return next(row for row in result.table() if row['name'] == name)['factor']


def test_frf_is_the_state_space_transfer(coach):
    """``acceleration_frf`` equals ``C (i w - A)^-1 B + D`` of the model's state space."""
    model = mdl.reduced_model(mdl.full_model(coach, mdl.Track()))
    ss = mdl.state_space(model)
    f = np.array([5.0, 40.0, 160.0, 300.0])
    H = acceleration_frf(model, f)
    for k, fk in enumerate(f):
        s = 2j * np.pi * fk
        direct = ss.C @ np.linalg.solve(s * np.eye(ss.n_states) - ss.A, ss.B) + ss.D
        np.testing.assert_allclose(H[k], direct, rtol=1e-8, atol=1e-6 * np.abs(direct).max())


def test_line_bins_marks_lines_not_resonances():
    """A line 20 dB up is marked; a damped resonance (zeta 0.02 at 160 Hz) is not."""
    f = np.arange(10.0, 300.0, 1.0)
    resonance = 1.0 / np.abs(1 - (f / 160.0) ** 2 + 2j * 0.02 * f / 160.0) ** 2
    psd = resonance.copy()
    psd[np.argmin(np.abs(f - 33.0))] *= 100.0
    marked = line_bins(psd)
    assert marked[np.argmin(np.abs(f - 33.0))]
    assert not marked[np.abs(f - 160.0) < 10].any()
    assert marked.sum() == 3                   # the line and one bin either side


def test_adjusted_and_calibrated_values(coach):
    """Factors multiply the named values; calibrated values set them, nothing else changes."""
    wrong, _ = adjusted(coach, None, {HERTZ: 1.25, MASS: 0.9})
    assert wrong.contact.hertz_constant_n_per_m1p5 == pytest.approx(1.25 * 8.6e10)
    assert wrong.wheelset.mass_kg == pytest.approx(0.9 * 1813)
    back = calibrated_values(wrong, {HERTZ: 8.6e10, MASS: 1813.0})
    assert back == coach


@pytest.mark.slow
def test_calibration_recovers_a_wrong_hertz_constant(runs):
    """Given a Hertz constant 25 % high, the fit finds the truth's within 3 %."""
    bag, truth_vehicle = runs('no_defects')
    wrong, _ = adjusted(truth_vehicle, None, {HERTZ: 1.25})
    result = calibrate_recording(open_recording(bag, wrong), wrong, None, EstimatorParams())
    assert result.applied and result.chosen.track_type == 'rigid'
    assert 1.25 * _factor(result, HERTZ) == pytest.approx(1.0, abs=0.03)
    assert result.chosen.scatter_db < 0.5 * result.scatter_given_db
    exact = calibrate_recording(open_recording(bag, truth_vehicle), truth_vehicle, None,
                                EstimatorParams())
    assert _factor(exact, HERTZ) == pytest.approx(1.0, abs=0.03)
    assert _factor(exact, MASS) == pytest.approx(1.0, abs=0.03)


@pytest.mark.slow
def test_calibration_finds_a_ballasted_track_nobody_gave(runs):
    """A bag from ballasted track, the filter told nothing: the fit finds ballast, near truth."""
    bag, vehicle = runs('flexible_track')
    result = calibrate_recording(open_recording(bag, vehicle), vehicle, None, EstimatorParams())
    assert result.applied and result.chosen.track_type == 'ballasted'
    truth = mdl.Track()
    assert result.track.pad_stiffness_n_per_m == pytest.approx(
        truth.pad_stiffness_n_per_m, rel=0.25)


@pytest.mark.slow
def test_too_short_a_bag_keeps_the_given_model(runs, tmp_path, capsys):
    """120 m: a warning, the given model kept, the file says so, exit 0."""
    bag, vehicle = runs('short', length_m=120.0)
    vehicle_file = tmp_path / 'v.yaml'
    dump_yaml(vehicle_to_dict(adjusted(vehicle, None, {HERTZ: 1.25})[0]), vehicle_file)
    out = tmp_path / 'cal.yaml'
    assert main(['calibrate', str(bag), '--vehicle', str(vehicle_file), '--out', str(out),
                 '--quiet']) == 0
    text = capsys.readouterr().out
    assert 'the given model is kept' in text and 'warning: calibration: only' in text
    record = load_yaml(out)['calibration']
    assert record['applied'] is False
    kept = load_vehicle(out)
    assert kept.contact.hertz_constant_n_per_m1p5 == pytest.approx(1.25 * 8.6e10)


@pytest.mark.slow
def test_calibration_file_is_a_vehicle_and_track_file(runs, tmp_path):
    """The file written loads as vehicle and track and validates as ``calibration:``."""
    bag, vehicle = runs('flexible_track')
    result = calibrate_recording(open_recording(bag, vehicle), vehicle, None, EstimatorParams())
    path = write_calibration(result, tmp_path / 'cal.yaml', str(bag))
    assert load_vehicle(path) == replace(result.vehicle, name=load_vehicle(path).name)
    assert load_track(str(path)) == result.track
    assert params_from_dict({'calibration': str(path)}).calibration == str(path)
    with pytest.raises(UserError, match='not a calibration file'):
        params_from_dict({'calibration': 'config/tracks/ballasted.yaml'})
    with pytest.raises(UserError, match='file not found'):
        params_from_dict({'calibration': str(tmp_path / 'none.yaml')})


@pytest.mark.slow
def test_process_calibrate_records_and_uses_the_calibration(runs, tmp_path):
    """``process`` with ``calibration: auto``: calibration.yaml beside the outputs, recorded."""
    bag, truth_vehicle = runs('no_defects')
    wrong, _ = adjusted(truth_vehicle, None, {HERTZ: 1.25})
    params = params_from_dict({'calibration': 'auto'})
    summary = process_bag(bag, wrong, tmp_path / 'out', params, figure=False)
    calibration = summary['calibration']
    assert calibration['mode'] == 'auto' and calibration['applied']
    assert calibration['values'][HERTZ]['factor'] == pytest.approx(0.8, abs=0.03)
    assert load_vehicle(tmp_path / 'out' / 'calibration.yaml').contact. \
        hertz_constant_n_per_m1p5 == pytest.approx(8.6e10, rel=0.03)
    assert summary['track'] == 'calibration.yaml'


@pytest.mark.slow
def test_too_smooth_a_rail_keeps_the_given_model(runs):
    """A smooth rail (the accelerations mostly sensor noise): a warning, the model kept."""
    bag, vehicle = runs('no_defects', length_m=300.0, random_roughness=False)
    wrong, _ = adjusted(vehicle, None, {HERTZ: 1.25})
    result = calibrate_recording(open_recording(bag, wrong), wrong, None, EstimatorParams())
    assert not result.applied
    assert any('too smooth' in w for w in result.warnings)
    assert result.vehicle == wrong


def _model_spectra(vehicle, f_hz, speed_mps=20.0):
    """Each wheelset's sensor cross-spectra for a smooth rail (power law), through the model."""
    from train_rough_ros.estimation.spectral import CrossSpectra
    from train_rough_ros.model.response import wheelset_inputs
    H = acceleration_frf(mdl.reduced_model(mdl.full_model(vehicle, None)), f_hz)
    rail_psd = 1e-9 * (f_hz / 10.0) ** -3.0            # m^2/Hz, both rails alike, independent
    out = []
    for wheelset in sorted({s.wheelset for s in vehicle.sensors}):
        sensors = tuple(i for i, s in enumerate(vehicle.sensors) if s.wheelset == wheelset)
        Hg = H[:, list(sensors)][:, :, wheelset_inputs(wheelset)]
        S = np.einsum('fiw,f,fjw->fij', Hg, rail_psd, Hg.conj())
        out.append(CrossSpectra(sensors, speed_mps, S, used=40, trimmed=0))
    return out


def test_a_fit_that_moves_no_band_by_half_a_db_is_not_applied(coach):
    """The given model (Hertz x1.01 against the spectra's x1) is kept: the fit would move the
    bands by less than MATERIAL_DB; given x1.25 it is corrected, and moves them by more."""
    from train_rough_ros.estimation import model_calibration as mc
    f_hz = np.linspace(10.0, 300.0, 600)
    spectra = _model_spectra(coach, f_hz)
    near, _ = adjusted(coach, None, {HERTZ: 1.01})
    kept = mc.calibrate(spectra, f_hz, near, None, track_choice='rigid')
    if kept.chosen.scatter_db < kept.scatter_given_db:       # the fit did find the 1 %
        change = kept.criterion.band_change_db((near, None), (kept.chosen.vehicle, None))
        assert change < mc.MATERIAL_DB
    assert not kept.applied and kept.vehicle is near
    far, _ = adjusted(coach, None, {HERTZ: 1.25})
    fixed = mc.calibrate(spectra, f_hz, far, None, track_choice='rigid')
    assert fixed.applied
    assert 1.25 * _factor(fixed, HERTZ) == pytest.approx(1.0, abs=0.02)
    assert fixed.criterion.band_change_db((far, None), (fixed.vehicle, None)) > mc.MATERIAL_DB
