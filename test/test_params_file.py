"""One parameter file for ``process``: the estimator's keys and a ``detector:`` section."""
import pytest

from train_rough_ros.app.cli import _load_run_params
from train_rough_ros.errors import UserError
from train_rough_ros.estimation.params import load_params


def _file(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def test_detector_section_sets_the_detector_and_leaves_the_estimator(tmp_path):
    path = _file(tmp_path, 'q_p_m2: 2.0e-11\ndetector:\n  weld_threshold_sigma: 6.5\n')
    params, detector = _load_run_params(path)
    assert params.q_p_m2 == 2.0e-11 and detector.weld_threshold_sigma == 6.5
    assert detector.squat_threshold_sigma == 15.0                   # the default kept
    assert load_params(path).q_p_m2 == 2.0e-11                      # other readers: fine
    nested = _file(tmp_path, 'estimator:\n  bin_m: 0.02\ndetector: {exclusion_m: 4.0}\n')
    params, detector = _load_run_params(nested)
    assert params.bin_m == 0.02 and detector.exclusion_m == 4.0
    empty = _file(tmp_path, 'bin_m: 0.01\ndetector:\n')
    assert _load_run_params(empty)[1].exclusion_m == 3.0


@pytest.mark.parametrize('text, message', [
    ('detector:\n  bogus: 1\n', 'detector.bogus'),
    ('detector:\n  min_depth_m: -1\n', 'detector.min_depth_m'),
    ('estimator:\n  bin_m: 0.01\nbogus: 1\n', 'bogus: unknown section'),
    ('detector:\n  template_lengths_m: [0.04]\n', 'template_lengths_m'),
])
def test_bad_detector_settings_are_one_line_errors(tmp_path, text, message):
    with pytest.raises(UserError) as error:
        _load_run_params(_file(tmp_path, text))
    assert message in str(error.value) and '\n' not in str(error.value)
