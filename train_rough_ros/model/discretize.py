"""Discretisation of the vehicle model at a sampling rate.

``tustin``: the bilinear transform ``s = (2/T)(z-1)/(z+1)`` (seed study), in the realisation of
``scipy.signal.cont2discrete(..., method='bilinear')``:
``A_d = (I - A T/2)^-1 (I + A T/2)``, ``B_d = (I - A T/2)^-1 B T``,
``C_d = C (I - A T/2)^-1``, ``D_d = D + C (I - A T/2)^-1 B T/2``.
It maps every zero at infinity to ``z = -1`` (the input stays invertible by a stable filter)
and gives the direct feedthrough ``D_d`` the DKF's input stage needs, but it warps frequency:
``H_d(e^{jwT}) = H_c(j (2/T) tan(wT/2))``. At 1 kHz that moves the wheelset-on-contact
resonance of the default coach from 166.6 Hz to 152 Hz and folds the ~540 Hz
axle-box-on-bearing modes, above Nyquist, down to ~330 Hz: the response is 12 % off at 100 Hz
and several times off near the resonance.

``tustin_prewarped`` (the default): Tustin of the model with its wheelset-on-contact modes
prewarped by two physical parameters (:func:`contact_prewarped_model`: the contact stiffness,
in ``K`` and in the input force together, and the wheelsets' roll inertia), so that Tustin
maps the bounce and roll resonances back to their true frequencies. It keeps Tustin's zeros
(on or inside the unit circle, hence a stable inverse for the DKF) and its well-conditioned
feedthrough; for the default coach at 1 kHz it is within 1 % of the continuous response below
100 Hz on every path of a sensor to its own wheelset (``test/test_discretize.py``), 10-28 %
at the resonance peaks, against 12 % at 100 Hz and +260 % / +580 % there for plain Tustin.
Above ~200 Hz both are limited by the axle-box-on-bearing modes, which lie above Nyquist.
A mode-by-mode prewarp (each mode to ``(2/T) tan(wT/2)``) was tried and rejected: it spreads
the input force onto the axle boxes and puts transmission zeros outside the unit circle
(|z| up to 3), and the DKF diverges.
"""
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np

from .linear import SecondOrderModel, StateSpace, state_space

METHODS = ('tustin', 'tustin_prewarped')
# The band edge, as a fraction of the sampling rate, up to which the discrete model is
# trusted: the prewarped model matches the continuous one within ~1.5 dB up to it, while
# above it the sensors' anti-alias filter (-3 dB at 0.4 fs), Tustin's frequency warping and
# the axle-box-on-bearing modes above Nyquist (only their skirt is matched) make it unreliable.
# The identifiable band's short end (v_max / (0.32 fs)), the prewarp fit and the L-curve's
# band-pass all end here.
BAND_FRACTION_OF_FS = 0.32
ASSUMED_CUTOFF_FRACTION_OF_FS = 0.4    # the anti-alias cut-off assumed when none is described


def band_rate_hz(fs_hz: float, cutoff_hz: Optional[float] = None) -> float:
    """Return the rate whose fractions set the tops of the bands: ``min(fs, f_c / 0.4)``.

    The band fractions (:data:`BAND_FRACTION_OF_FS`, the calibration's) were set for a sensor
    whose anti-alias filter cuts at 0.4 fs (-3 dB); a sensor that cuts lower (a 400 Hz filter
    sampled at 5 kHz) attenuates the top of the band, which the model does not know: the band
    follows its cut-off ``cutoff_hz`` instead. None: 0.4 fs assumed (``fs_hz``).
    """
    if not cutoff_hz:
        return fs_hz
    return min(fs_hz, cutoff_hz / ASSUMED_CUTOFF_FRACTION_OF_FS)


# The prewarp fit's low end: the contact and bearing modes matter above it.
_FIT_LOW_FRACTION_OF_FS = 0.02


def tustin(ss: StateSpace, fs_hz: float) -> StateSpace:
    """Bilinear (Tustin) transform of a continuous ``ss`` at sampling rate ``fs_hz``."""
    _check_continuous(ss, fs_hz)
    T = 1.0 / fs_hz
    n = ss.n_states
    import scipy.linalg as sla        # here: a run with a cached model needs none of it
    lu = sla.lu_factor(np.eye(n) - 0.5 * T * ss.A)
    A_d = sla.lu_solve(lu, np.eye(n) + 0.5 * T * ss.A)
    B_d = sla.lu_solve(lu, T * ss.B)
    C_d = sla.lu_solve(lu, ss.C.T, trans=1).T
    D_d = ss.D + 0.5 * ss.C @ B_d
    return replace(ss, A=A_d, B=B_d, C=C_d, D=D_d, dt_s=T, method='tustin')


def contact_prewarped_model(model: SecondOrderModel, fs_hz: float,
                            iterations: int = 12) -> SecondOrderModel:
    """Prewarp the wheelset-on-contact modes for Tustin by two physical parameters.

    Tustin maps a continuous resonance ``w'`` to ``(2/T) atan(w' T/2)``: to land a mode at its
    true ``w``, its frequency must first become ``(2/T) tan(w T/2)``. The wheelset bounce
    modes are set by the contact springs, so ``k_H`` is scaled by ``kappa`` in ``K`` and in the
    input force ``W K_H r`` together (the static response stays: the wheel still follows the
    rail), ``c_H`` by ``sqrt(kappa)`` (same damping ratio). The roll modes then land by
    scaling the wheelsets' roll inertia by ``mu``. Both come from a fixed-point iteration.
    Unlike a mode-by-mode prewarp, this keeps the physical structure: no force reaches the
    axle boxes directly, so the zeros stay those of a Tustin-discretised mechanical system (on
    or inside the unit circle) and the DKF's inverse stays stable.
    """
    T = 1.0 / fs_hz
    G, k_h = model.G_contact, model.k_h_n_per_m
    roll = [i for i, name in enumerate(model.dof_names) if name.startswith('wheelset')
            and name.endswith('roll')]
    bounce_modes, roll_modes = _wheelset_modes(model)
    w_true = _undamped_frequencies(model)
    kappa, mu = 1.0, 1.0
    scaled = model
    for _ in range(iterations):
        M = model.M.copy()
        M[roll, roll] *= mu
        scaled = replace(
            model, M=M, K=model.K + (kappa - 1.0) * G.T @ (k_h[:, None] * G),
            C=model.C + (np.sqrt(kappa) - 1.0) * model.c_h_ns_per_m * G.T @ G,
            k_h_n_per_m=kappa * k_h, c_h_ns_per_m=np.sqrt(kappa) * model.c_h_ns_per_m)
        w_mapped = (2.0 / T) * np.arctan(_undamped_frequencies(scaled) * T / 2.0)
        bounce_error = np.exp(np.mean(np.log(w_true[bounce_modes] / w_mapped[bounce_modes])))
        roll_error = np.exp(np.mean(np.log(w_true[roll_modes] / w_mapped[roll_modes])))
        kappa *= bounce_error ** 2
        mu *= (bounce_error / roll_error) ** 2
    return scaled


def _undamped_frequencies(model: SecondOrderModel) -> np.ndarray:
    """Return the undamped natural angular frequencies (rad/s), ascending."""
    from .modes import undamped_modes
    return undamped_modes(model)[0]


def _wheelset_modes(model: SecondOrderModel):
    """Return the indices of the undamped modes led by wheelset bounce, and by roll."""
    from .modes import undamped_modes
    _, phi = undamped_modes(model)
    energy = np.diag(model.M)[:, None] * phi ** 2
    leaders = [model.dof_names[int(np.argmax(e))] for e in energy.T]
    bounce = [i for i, name in enumerate(leaders) if name.startswith('wheelset')
              and name.endswith('bounce')]
    roll = [i for i, name in enumerate(leaders) if name.startswith('wheelset')
            and name.endswith('roll')]
    return bounce, roll


def with_bearing_scale(model: SecondOrderModel, scale: float) -> SecondOrderModel:
    """``model`` with the bearing stiffness times ``scale`` (damping times its root)."""
    g = model.bearing_coupling
    outer = g.T @ g
    return replace(model, K=model.K + (scale - 1.0) * model.bearing_k_n_per_m * outer,
                   C=model.C + (np.sqrt(scale) - 1.0) * model.bearing_c_ns_per_m * outer,
                   bearing_k_n_per_m=scale * model.bearing_k_n_per_m,
                   bearing_c_ns_per_m=np.sqrt(scale) * model.bearing_c_ns_per_m)


def with_rail_mass_scale(model: SecondOrderModel, scale: float) -> SecondOrderModel:
    """``model`` with every rail mass (a track model's) times ``scale``."""
    rails = [i for i, name in enumerate(model.dof_names) if name.startswith('rail ')]
    M = model.M.copy()
    M[rails, rails] *= scale
    return replace(model, M=M)


def prewarped_model(model: SecondOrderModel, fs_hz: float,
                    band_fraction=(_FIT_LOW_FRACTION_OF_FS, BAND_FRACTION_OF_FS),
                    n_freq: int = 41) -> SecondOrderModel:
    """Return the model Tustin should discretise: contact modes prewarped, bearing matched.

    The axle-box-on-bearing modes (~540 Hz for the default coach) lie above Nyquist, where no
    Tustin model can place them; what counts is their skirt inside the band, which raises the
    axle-box response by ~28 % at 250 Hz. Tustin maps them to ~330 Hz instead, several times
    too high. The bearing stiffness is therefore scaled (a 1-D search over 0.5..20) so that
    the discrete response of each axle box to its own wheel matches the continuous one best
    (least rms dB error) between ``band_fraction`` of ``fs``; for each candidate the
    contact modes are prewarped by :func:`contact_prewarped_model`. A track model's rail
    masses ride on the contact spring at ~710 Hz, which Tustin folds to ~370 Hz (+2..6 dB
    from 150 Hz up); their mass is scaled likewise (0.05..1): within 1.5 dB up to
    :data:`BAND_FRACTION_OF_FS` (0.32 fs).
    """
    if model.bearing_coupling is None or model.bearing_k_n_per_m <= 0:
        return contact_prewarped_model(model, fs_hz)
    f_hz = np.linspace(band_fraction[0] * fs_hz, band_fraction[1] * fs_hz, n_freq)
    reference = frequency_response(state_space(model), f_hz)
    pairs = _own_wheel_paths(model)

    def error_db(bearing: float, rail: float):
        candidate = contact_prewarped_model(
            with_rail_mass_scale(with_bearing_scale(model, bearing), rail), fs_hz)
        response = frequency_response(tustin(state_space(candidate), fs_hz), f_hz)
        ratio = np.array([response[:, o, i] / reference[:, o, i] for o, i in pairs])
        return float(np.sqrt(np.mean((20 * np.log10(np.abs(ratio))) ** 2))), candidate

    bearing = _search(lambda b: error_db(b, 1.0)[0], 0.5, 20.0)
    rail = 1.0
    if any(name.startswith('rail ') for name in model.dof_names):
        # The error is flat in the bearing scale beyond ~10 once the rails are placed (0.71 dB
        # rms at 10, 0.60 at 20 for the default coach): one pass is enough.
        rail = _search(lambda r: error_db(bearing, r)[0], 0.05, 1.0, grid=7)
    return error_db(bearing, rail)[1]


def _search(error, lo: float, hi: float, grid: int = 13) -> float:
    """Minimise ``error`` over ``[lo, hi]``: a log grid, then golden section (10 steps)."""
    scales = np.geomspace(lo, hi, grid)
    errors = [error(scale) for scale in scales]
    best = int(np.argmin(errors))
    lo, hi = scales[max(best - 1, 0)], scales[min(best + 1, len(scales) - 1)]
    # Golden-section refinement between the neighbours, one new evaluation per step.
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    m1, m2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    e1, e2 = error(m1), error(m2)
    for _ in range(10):
        if e1 < e2:
            hi, m2, e2 = m2, m1, e1
            m1 = hi - ratio * (hi - lo)
            e1 = error(m1)
        else:
            lo, m1, e1 = m1, m2, e2
            m2 = lo + ratio * (hi - lo)
            e2 = error(m2)
    return 0.5 * (lo + hi)


def _own_wheel_paths(model: SecondOrderModel):
    """(sensor, wheel) index pairs of each sensor and the wheel at its own axle-box end."""
    pairs = []
    for o, row in enumerate(model.sensor_rows):
        _, _, wheelset, side = model.dof_names[int(np.argmax(row))].split()   # axle box j side
        pairs.append((o, list(model.wheel_names).index(f'w{wheelset}_{side}')))
    return pairs


def discrete_model(model: SecondOrderModel, fs_hz: float, method: str = 'tustin_prewarped',
                   inputs: Optional[Sequence[int]] = None) -> StateSpace:
    """Discrete state space of ``model`` at ``fs_hz`` by ``method`` (one of :data:`METHODS`)."""
    if method == 'tustin':
        return tustin(state_space(model, inputs), fs_hz)
    if method == 'tustin_prewarped':
        return replace(tustin(state_space(prewarped_model(model, fs_hz), inputs), fs_hz),
                       method=method)
    raise ValueError(f'unknown discretisation {method!r}; expected one of {METHODS}')


def frequency_response(ss: StateSpace, f_hz) -> np.ndarray:
    """Frequency response (n_f, n_out, n_in) of a continuous or discrete ``ss`` at ``f_hz``."""
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    if ss.dt_s is None:
        points = 2j * np.pi * f_hz
    else:
        points = np.exp(2j * np.pi * f_hz * ss.dt_s)
    pencils = points[:, None, None] * np.eye(ss.n_states) - ss.A       # (n_f, n, n)
    return ss.C @ np.linalg.solve(pencils, np.broadcast_to(ss.B, (len(points),) + ss.B.shape)) \
        + ss.D


def _check_continuous(ss: StateSpace, fs_hz: float) -> None:
    if ss.dt_s is not None:
        raise ValueError('the state space is already discrete')
    if not np.isfinite(fs_hz) or fs_hz <= 0:
        raise ValueError(f'sampling rate must be > 0 Hz, got {fs_hz!r}')


# ------------------------------------------------------------------ the uninstrumented rail
# The leak equaliser's length: its resolution, fs / taps (~2 Hz at 1 kHz), must resolve the
# leak's peak between the wheelset's roll and bounce modes (|M|^2 > 0.3 over ~15 Hz for the
# default coach); its delay, (taps - 1) / 2 samples (0.256 s at 1 kHz), is compensated in the
# chainage like the sensor's own.
LEAK_EQUALIZER_TAPS = 513


def uninstrumented_leak(model: SecondOrderModel, inputs: Sequence[int],
                        f_hz) -> np.ndarray:
    """Return the leak ``sum_k |M_ik(f)|^2`` (n_f, n_inputs) of the wheels left out.

    ``M = H_s^+ H_u`` (continuous ``model``): ``H_s`` is the sensors' response to the estimated
    ``inputs``, ``H_u`` to the wheels left out. An estimator that inverts ``H_s`` (inputs
    restricted to the instrumented side, the other rail an unknown disturbance) returns
    ``r_s + M r_u``: with both rails alike in spectrum, the estimate's power is
    ``(1 + leak)`` times the true one. Zero where every wheel is an input. For the seed
    study's layout on the Manchester coach the leak peaks at ~3 near 161 Hz, where a
    one-sided sensor's responses to the wheelset's roll (~158 Hz) and bounce (~166 Hz) cancel:
    +2.6 dB in the 1/3 octave around it (12.5 cm at 20 m/s, 16 cm at 27.5 m/s;
    docs/layout_results.md), as measured against a simulation with the other rail smooth.
    """
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    inputs = list(inputs)
    others = [i for i in range(len(model.wheel_names)) if i not in inputs]
    if not others:
        return np.zeros((len(f_hz), len(inputs)))
    response = frequency_response(state_space(model), f_hz)          # (n_f, n_out, 8)
    leak = np.empty((len(f_hz), len(inputs)))
    for k, H in enumerate(response):
        M = np.linalg.lstsq(H[:, inputs], H[:, others], rcond=None)[0]
        leak[k] = np.sum(np.abs(M) ** 2, axis=1)
    return leak


def leak_equalizer_taps(model: SecondOrderModel, inputs: Sequence[int], fs_hz: float,
                        taps: int = LEAK_EQUALIZER_TAPS) -> Optional[np.ndarray]:
    """Return linear-phase FIR filters (n_inputs, taps) of gain ``(1 + leak(f))^-1/2``.

    Applied to each wheel's roughness in time (the leak is a function of frequency in Hz,
    whatever the speed), they take out the power the other rail adds on average
    (:func:`uninstrumented_leak`), assuming both rails alike in spectrum: a level correction,
    not a separation (a smooth other rail comes out up to 2.6 dB low in that one band).
    Frequency sampling on ``taps`` (odd) points, Hann window; delay ``(taps - 1) / 2``
    samples. None where no wheel is left out (nothing to equalise).
    """
    if taps < 3 or taps % 2 == 0:
        raise ValueError(f'taps must be odd and >= 3, got {taps}')
    if len(list(inputs)) == len(model.wheel_names):
        return None
    f_hz = np.arange(taps // 2 + 1) * fs_hz / taps
    f_hz[0] = 1e-3 * fs_hz / taps                   # the model is singular at 0 Hz
    gain = 1.0 / np.sqrt(1.0 + uninstrumented_leak(model, inputs, f_hz))     # (n_f, n_in)
    # The zero-phase impulse response (real, even), centred and windowed; the DC gain kept.
    h = np.roll(np.fft.irfft(gain.T, n=taps, axis=1), taps // 2, axis=1)
    h *= np.hanning(taps + 2)[1:-1]
    return h * (gain[0] / h.sum(axis=1))[:, None]
