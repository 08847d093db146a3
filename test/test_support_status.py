"""The support stage's status for /diagnostics: a line found, its spacing and size."""
import numpy as np

from synthetic import BIN_M, broadband_profile, SHORTEST_M
from train_rough_ros.estimation.binning import Bins
from train_rough_ros.pipeline.support import SupportStage


def test_status_names_the_spacing_and_the_line_once_found():
    """A 0.6 m line 80 um rms in the bins: the status gives its spacing and size per rail."""
    x, r = broadband_profile(400.0, 1, 15e-6)
    line = 80e-6 * np.sqrt(2) * np.cos(2 * np.pi * x / 0.6)
    stage = SupportStage(['left'], BIN_M, SHORTEST_M, deflection_m=1.16e-3, keep=False)
    assert stage.status_values()['left rail: sleeper spacing (m)'] == 'none'
    for k in range(0, len(x), 500):
        stage.push({'left': Bins(x[k:k + 500], (r + line)[k:k + 500])})
    stage.flush()
    values = stage.status_values()
    assert abs(float(values['left rail: sleeper spacing (m)']) - 0.6) < 0.006
    assert abs(float(values['left rail: sleeper line (um rms)']) - 80.0) < 16.0
    assert float(values['left rail: support variation']) > 0.05
    assert stage.rows == []                                 # live: nothing kept
