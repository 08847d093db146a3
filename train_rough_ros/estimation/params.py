"""Estimator parameters: defaults, units, validation; shared by ``process`` and the node.

Loaded from a YAML mapping (``config/estimator.yaml``; the node reads the same names from its
ROS parameters). Unknown names and bad values are one-line ``UserError``s.
"""
from dataclasses import asdict, dataclass, fields, replace
from typing import Optional

from ..checks import check_bool, check_choice, check_keys, check_number
from ..errors import UserError
from ..model.track_file import load_track
from ..io.yamlio import load_yaml

FILTERS = ('steady_state', 'time_varying', 'smoother')
MODELS = ('reduced', 'full')
CHAINAGE_SOURCES = ('distance', 'speed')
MIN_SECTION_WAVELENGTHS = 4    # a section's spectrum needs its longest band a few times over
MIN_SECTION_M = 10.0           # and several sleeper bays (the support condition per section)


@dataclass(frozen=True)
class EstimatorParams:
    """Everything the estimator can be told; each name carries its unit."""

    model: str = 'reduced'                 # reduced (wheelsets + axle boxes) or full
    track: str = 'rigid'                   # rigid, or a track file's name or path (ballasted)
    filter: str = 'steady_state'           # steady_state, time_varying, or smoother
    smoother_lag_s: float = 0.4            # filter: smoother's fixed lag (its extra delay)
    other_rail_equalizer: bool = True      # one side instrumented: equalise the other rail's leak
    discretization: str = 'tustin_prewarped'
    q_p_m2: float = 1e-11                  # input random-walk variance per sample (m^2)
    q_x: float = 1e-18                     # state process noise per sample (state units^2)
    r_mps2_sq: Optional[float] = None      # measurement noise; None: from the Imu covariance
    default_r_mps2_sq: float = 0.0025      # used when neither is given
    sensor_delay_s: Optional[float] = None  # anti-alias group delay; None: the recording's
    #                                         sensor description, else 0 s assumed (reported)
    anti_alias_cutoff_hz: Optional[float] = None  # -3 dB; None: the description, else 0.4 fs
    bias_time_constant_s: float = 5.0      # causal gravity + bias removal
    bin_m: float = 0.01                    # output chainage grid
    longest_wavelength_m: float = 3.0      # identifiable band, long end (drift)
    drift_highpass_hz: float = 1.0         # causal high-pass of each wheel's estimate
    shortest_wavelength_m: Optional[float] = None  # None: max_speed / (BAND_FRACTION_OF_FS fs)
    max_speed_mps: Optional[float] = None  # for the short end; None (offline): from the bag
    min_speed_mps: float = 1.0             # below this nothing is binned (a stopped train)
    max_gap_m: float = 0.25                # no interpolation across longer sample gaps
    chainage_source: str = 'distance'      # distance: pose.position.x; speed: integrate
    start_chainage_m: float = 0.0
    scale_calibration: bool = True         # odometry scale from the wheelset delays
    calibration_window_m: float = 50.0     # cross-correlation window
    stamp_tolerance_s: float = 0.0002      # samples of the sensors closer than this: one instant
    gap_reset_s: float = 0.1               # a gap in all sensors longer than this resets
    calibration: str = 'off'               # off, auto (self-calibrate), or a calibration file
    section_m: float = 100.0               # EN 15610 section length: sections.csv, live levels
    wheel_separation: bool = True          # take each wheel's periodic out-of-roundness out
    wheel_warmup_m: float = 120.0          # a wheel's bins held to learn its circumference

    def to_dict(self) -> dict:
        """Plain-data form (for summary.json)."""
        return asdict(self)


_CHOICES = {'model': MODELS, 'filter': FILTERS, 'chainage_source': CHAINAGE_SOURCES,
            'discretization': ('tustin', 'tustin_prewarped')}
_MAY_BE_ZERO = {'q_x', 'sensor_delay_s', 'min_speed_mps'}
_SIGNED = {'start_chainage_m'}
_OPTIONAL = {'r_mps2_sq', 'shortest_wavelength_m', 'max_speed_mps', 'sensor_delay_s',
             'anti_alias_cutoff_hz'}


def _checked(name: str, value, source: str):
    """Validate one parameter by its kind: track, choice, flag, or number with its range."""
    default = getattr(EstimatorParams(), name)
    if name == 'track':
        if not isinstance(value, str):
            raise UserError(f'{source}: track: must be a name or a path, got {value!r}')
        load_track(value)                      # a wrong one fails here, in one line
        return value
    if name == 'calibration':
        return _calibration(value, source)
    if name in _CHOICES:
        return check_choice(value, key=name, source=source, choices=_CHOICES[name])
    if isinstance(default, bool):
        return check_bool(value, key=name, source=source)
    if value is None and name in _OPTIONAL:
        return None
    if name in _SIGNED:
        return check_number(value, key=name, source=source)
    return check_number(value, key=name, source=source, low=0.0,
                        low_open=name not in _MAY_BE_ZERO)


def _calibration(value, source: str) -> str:
    """``off``, ``auto`` or the path of a file ``train-rough calibrate`` wrote."""
    if value in ('off', 'auto'):
        return value
    if not isinstance(value, str) or not value:
        raise UserError(f"{source}: calibration: must be off, auto or a calibration file, "
                        f"got {value!r}")
    if 'calibration' not in load_yaml(value):     # a missing file fails here, in one line
        raise UserError(f'{source}: calibration: {value} is not a calibration file (write one '
                        'with train-rough calibrate)')
    return value


def params_from_dict(data: dict, source: str = '<memory>',
                     base: Optional[EstimatorParams] = None) -> EstimatorParams:
    """Validate ``data`` (a subset of the parameters) on top of ``base`` (default values)."""
    data = check_keys(data or {}, allowed=[f.name for f in fields(EstimatorParams)],
                      source=source, noun='parameter')
    values = {name: _checked(name, value, source) for name, value in data.items()}
    params = replace(base or EstimatorParams(), **values)
    shortest_section_m = max(MIN_SECTION_M, MIN_SECTION_WAVELENGTHS * params.longest_wavelength_m)
    if params.section_m < shortest_section_m:
        raise UserError(f'{source}: section_m must be at least {shortest_section_m:g} m (10 m, '
                        f'and {MIN_SECTION_WAVELENGTHS} x longest_wavelength_m: a section holds '
                        f'its longest band a few times), got {params.section_m:g}')
    if params.shortest_wavelength_m is not None and \
            params.shortest_wavelength_m >= params.longest_wavelength_m:
        raise UserError(f'{source}: shortest_wavelength_m must be < longest_wavelength_m')
    return params


def load_params(path) -> EstimatorParams:
    """Load a parameter file (YAML mapping; an ``estimator:`` section is also accepted)."""
    data = dict(load_yaml(path))
    data.pop('detector', None)            # the detector's settings (analysis.defects)
    if 'estimator' in data and isinstance(data['estimator'], dict):
        data = data['estimator']
    return params_from_dict(data, source=str(path))
