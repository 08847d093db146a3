"""The disk cache of per-vehicle results: same inputs hit, other inputs miss, never fatal."""
import numpy as np

from train_rough_ros.estimation import cache


def test_same_parts_hit_other_parts_miss(tmp_path, monkeypatch):
    monkeypatch.setenv('TRAIN_ROUGH_CACHE_DIR', str(tmp_path))
    calls = []

    def compute(value):
        calls.append(value)
        return {'gain': np.full(3, value)}
    first = cache.cached('test', (1.0, 'reduced', b'\x01'), lambda: compute(1.0))
    again = cache.cached('test', (1.0, 'reduced', b'\x01'), lambda: compute(2.0))
    other = cache.cached('test', (1.0, 'full', b'\x01'), lambda: compute(3.0))
    assert calls == [1.0, 3.0]
    np.testing.assert_array_equal(again['gain'], first['gain'])
    assert other['gain'][0] == 3.0 and len(list(tmp_path.glob('test-*.pickle'))) == 2


def test_off_or_unusable_cache_computes_every_time(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setenv('TRAIN_ROUGH_CACHE_DIR', 'off')
    for _ in range(2):
        cache.cached('test', (1,), lambda: calls.append(1) or 5)
    blocked = tmp_path / 'file'
    blocked.write_text('not a folder')
    monkeypatch.setenv('TRAIN_ROUGH_CACHE_DIR', str(blocked))
    assert cache.cached('test', (1,), lambda: calls.append(1) or 5) == 5
    corrupt = tmp_path / 'dir'
    monkeypatch.setenv('TRAIN_ROUGH_CACHE_DIR', str(corrupt))
    cache.cached('test', (2,), lambda: 7)
    for path in corrupt.glob('*.pickle'):
        path.write_bytes(b'garbage')
    assert cache.cached('test', (2,), lambda: calls.append(1) or 8) == 8
    assert len(calls) == 4


def test_cached_filter_model_equals_a_fresh_one(coach, tmp_path, monkeypatch):
    from train_rough_ros.estimation.estimator import filter_model
    from train_rough_ros.model.discretize import discrete_model
    from train_rough_ros.model import linear as mdl
    monkeypatch.setenv('TRAIN_ROUGH_CACHE_DIR', str(tmp_path))
    inputs = tuple(s.axle_box_index for s in coach.sensors)
    filter_model.cache_clear()
    filter_model(coach, 'reduced', 1000.0, 'tustin_prewarped', inputs)
    filter_model.cache_clear()
    _, ss = filter_model(coach, 'reduced', 1000.0, 'tustin_prewarped', inputs)   # from disk
    assert list(tmp_path.glob('discrete_model-*.pickle'))
    fresh = discrete_model(mdl.reduced_model(mdl.full_model(coach)), 1000.0,
                           'tustin_prewarped', list(inputs))
    for name in ('A', 'B', 'C', 'D'):
        np.testing.assert_array_equal(getattr(ss, name), getattr(fresh, name))
