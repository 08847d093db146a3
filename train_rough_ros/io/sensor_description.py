"""What a recording says about its sensors: anti-alias delay, cut-off, noise, who said it.

The estimator needs numbers no ROS message carries: the group delay of the sensors'
anti-alias filter (it shifts every sample along the track by ``speed * delay``), its cut-off
(the band ends below it) and, when the Imu messages carry no covariance, the noise variance.
A recording that knows them (``simulate`` from its sensor model, ``import`` from the mapping
file) writes them into its
``metadata.yaml`` under ``custom_data`` (rosbag2's place for a recording's own data,
``ros2 bag record --custom-data``), as strings under the keys of :data:`KEYS`. Anything it
does not say is left to the parameters or reported as assumed (``pipeline/sensor_defaults``).
"""
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Dict, Optional

import yaml

PREFIX = 'train_rough_ros.sensor.'
KEYS = ('delay_s', 'anti_alias_cutoff_hz', 'noise_variance_mps2_sq', 'anti_alias', 'source')


@dataclass(frozen=True)
class SensorDescription:
    """The sensors of a recording as its writer knew them.

    ``delay_s``: group delay of the anti-alias filter at low frequency (s), None: unknown;
    ``anti_alias_cutoff_hz``: its -3 dB cut-off (Hz; the band's top follows it), None: unknown;
    ``noise_variance_mps2_sq``: white-noise variance of one sample ((m/s^2)^2), None: unknown
    (the Imu covariance may still carry it); ``anti_alias``: the filter in words (e.g.
    ``Butterworth order 4 at 400 Hz``); ``source``: who described it (``simulator``, the
    import mapping's path).
    """

    delay_s: Optional[float] = None
    anti_alias_cutoff_hz: Optional[float] = None
    noise_variance_mps2_sq: Optional[float] = None
    anti_alias: str = ''
    source: str = ''

    def to_custom_data(self) -> Dict[str, str]:
        """Return the ``metadata.yaml`` ``custom_data`` entries (strings; unknowns left out)."""
        out = {}
        for key in KEYS:
            value = getattr(self, key)
            if value is None or value == '':
                continue
            out[PREFIX + key] = repr(float(value)) if isinstance(value, float) else str(value)
        return out

    @classmethod
    def from_custom_data(cls, data: Optional[dict]) -> Optional['SensorDescription']:
        """Parse ``custom_data``; None when it holds no sensor description (or a bad one)."""
        data = data or {}
        if not any(PREFIX + key in data for key in KEYS):
            return None
        values = {}
        for key in ('delay_s', 'anti_alias_cutoff_hz', 'noise_variance_mps2_sq'):
            text = data.get(PREFIX + key)
            try:
                number = None if text is None else float(text)
            except (TypeError, ValueError):
                number = None
            # A value the estimator cannot use is no description of that value (a delay may
            # be 0; a cut-off or a noise variance of 0 says nothing).
            usable = number is not None and math.isfinite(number) and (
                number > 0 or (number == 0 and key == 'delay_s'))
            values[key] = number if usable else None
        return cls(anti_alias=str(data.get(PREFIX + 'anti_alias', '')),
                   source=str(data.get(PREFIX + 'source', '')), **values)


def read_sensor_description(recording) -> Optional[SensorDescription]:
    """Read the description in a rosbag2 directory's ``metadata.yaml``, None if there is none.

    A bare ``.mcap`` file or a directory without ``metadata.yaml`` (a cut recording) has no
    description: its defaults are then the parameters' or assumed.
    """
    path = Path(recording)
    metadata = path / 'metadata.yaml' if path.is_dir() else None
    if metadata is None or not metadata.is_file():
        return None
    try:
        with open(metadata, encoding='utf-8') as stream:
            info = (yaml.safe_load(stream) or {}).get('rosbag2_bagfile_information') or {}
    except (OSError, yaml.YAMLError, AttributeError):
        return None
    return SensorDescription.from_custom_data(info.get('custom_data'))
