"""A disk cache for what the estimator computes from the vehicle alone, once per vehicle.

The prewarped discretisation searches the bearing stiffness (and, on a track, the rail mass)
by ~30 frequency-response evaluations, and the steady-state gains solve two Riccati equations:
0.1-0.7 s together, paid by every ``process`` run and every node start although the result
depends only on the vehicle file, the parameters and the sampling rate. Like numba's cache,
results are kept in ``~/.cache/train_rough_ros`` (``TRAIN_ROUGH_CACHE_DIR``; ``off`` turns it
off), under a key made of the inputs, the package's version and the source of the modules
that compute them, so a change of code never meets an old result. A cache that cannot be
read or written is passed over silently: the value is computed, the run goes on.
"""
from functools import lru_cache
import hashlib
import os
from pathlib import Path
import pickle
from typing import Callable, Iterable, Optional, TypeVar

from .. import __version__

T = TypeVar('T')
_SOURCES = ('model/linear.py', 'model/discretize.py', 'model/vehicle.py',
            'model/track_file.py', 'estimation/dkf.py')


def cache_dir() -> Optional[Path]:
    """Where results are kept, or None when the cache is off."""
    setting = os.environ.get('TRAIN_ROUGH_CACHE_DIR', '')
    if setting.lower() == 'off':
        return None
    if setting:
        return Path(setting)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'train_rough_ros'


@lru_cache(maxsize=1)
def _code_hash() -> str:
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(__version__.encode())
    for name in _SOURCES:
        try:
            digest.update((root / name).read_bytes())
        except OSError:
            digest.update(name.encode())
    return digest.hexdigest()


def cached(kind: str, parts: Iterable, compute: Callable[[], T]) -> T:
    """Return ``compute()``, from the cache when the same ``parts`` were seen before.

    ``parts``: what the result depends on, as bytes or objects with a faithful ``repr``
    (frozen dataclasses of floats, tuples, numbers, strings).
    """
    folder = cache_dir()
    if folder is None:
        return compute()
    digest = hashlib.sha256(f'{kind}\0{_code_hash()}'.encode())
    for part in parts:
        digest.update(part if isinstance(part, bytes) else repr(part).encode())
        digest.update(b'\0')
    path = folder / f'{kind}-{digest.hexdigest()[:32]}.pickle'
    try:
        with open(path, 'rb') as stream:
            return pickle.load(stream)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ValueError):
        pass
    value = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f'{path.name}.{os.getpid()}.partial')
        with open(partial, 'wb') as stream:
            pickle.dump(value, stream, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(partial, path)               # whole or not at all
    except OSError:
        pass
    return value
