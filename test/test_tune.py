"""app/tune.py: the L-curve over Q_p on the committed bag, its proposal and its figure."""
import numpy as np

from conftest import ROOT
from train_rough_ros.app.tune import l_curve, l_curve_figure
from train_rough_ros.estimation.params import load_params

BAG = ROOT / 'bags' / 'default_short'


def test_l_curve_on_the_committed_bag_proposes_a_q_p_past_the_corner(coach, tmp_path):
    q_p = np.geomspace(1e-15, 1e-8, 8)
    fractions = []
    result = l_curve(BAG, coach, load_params(ROOT / 'config' / 'estimator.yaml'),
                     q_p_values=q_p, progress=fractions.append)
    assert result['q_p_m2'] == list(q_p)
    assert fractions[-1] == 1.0 and len(fractions) == len(q_p)
    residual = np.array(result['residual_rms_mps2'])
    roughness = np.array(result['roughness_rms_m'])
    # More input noise: the filter follows the data more closely and the roughness grows
    # until it has converged (the plateau).
    assert np.all(np.diff(residual) < 0) and residual[0] > 100 * residual[-1]
    assert roughness[0] < 0.5 * roughness.max()
    # The bag's simulated rail is a few tens of micrometres rms in the band.
    assert 1e-5 < roughness.max() < 1e-4
    proposed, corner = result['proposed_index'], result['corner_index']
    assert 0 < proposed < len(q_p) - 1                  # inside the scanned range, not an end
    assert corner <= proposed
    assert result['proposed_q_p_m2'] == q_p[proposed]
    assert roughness[proposed] >= 0.99 * roughness.max() > roughness[proposed - 1]
    assert 1e-14 < result['proposed_q_p_m2'] <= 1e-10
    curvature = np.array(result['curvature'])
    assert np.isnan(curvature[[0, -1]]).all() and np.isfinite(curvature[1:-1]).all()

    path = l_curve_figure(result, tmp_path / 'lcurve.png')
    assert path == tmp_path / 'lcurve.png'
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and path.stat().st_size > 10_000
