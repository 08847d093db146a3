"""Self-calibration: the vehicle and track values that make the rail's spectrum a rail's.

A rail's roughness spectrum is smooth in wavelength (a power law, no resonance); a wrong model
puts a bump and a dip into the estimate around the resonances it misplaces. So, for a model
``theta``, each wheelset's measured cross-spectra ``S_yy(f)`` (:mod:`.spectral`) are inverted
through the model's frequency response ``H_theta(f)`` (:mod:`..model.response`):

- two sensors on a wheelset: ``S_rr = H^-1 S_yy H^-H``, the diagonal is each rail's PSD;
- one sensor (the seed study's layout): ``S_rr = S_yy / (|H_L|^2 + |H_R|^2)`` for its rail,
  the other rail's roughness taken as alike in spectrum (it cannot be told apart);

averaged in 1/12-octave bands, converted to wavenumber ``k = f / v`` (``Phi(k) = v S_rr``),
and the criterion is the scatter (dB) of ``10 log10 Phi`` about a cubic in ``log10 k``
common to every wheelset and speed on a rail. It is minimised over the log-factors ``x`` of
the adjustable values (:mod:`..model.adjustable`) with a Gaussian prior about the given file
(maximum a posteriori):

    J(x) = (n_eff / n) sum_i (e_i(x) / sigma_dB)^2 + sum_p (x_p / sigma_p)^2

``n_eff``, the number of distinct (rail, band, speed) levels, stands for the independent
information (the wheelsets of a rail see one rail). The covariance of ``x`` is the inverse of
the Gauss-Newton Hessian, scaled up by the data's scatter when it exceeds ``sigma_dB``.

The track type is chosen by the data: the fit runs on rigid track and on the lumped ballasted
track (rail and sleeper under each wheel), and the ballasted one is taken only where it
lowers the scatter clearly (``TRACK_GAIN``): a rigid track stays rigid.

Not separable from the spectra alone (reported with the correlations): the wheelset mass
against the Hertz constant (their ratio sets the wheelset-on-contact resonance) and, where
its mode lies above the band, the bearing stiffness against the rail's spectral slope.
A real rail with a corrugation at one wavelength, run at one speed, looks like a model error
to this criterion; runs at several speeds separate them (the resonance stays in frequency,
the corrugation moves).
"""
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import UserError
from ..model import linear as mdl
from ..model.discretize import band_rate_hz
from ..model.adjustable import Adjustable, adjusted, TRACK_VALUES, value_of, VEHICLE_VALUES
from ..model.response import acceleration_frf, inversion, wheelset_inputs
from ..model.vehicle import Vehicle
from .spectral import CrossSpectra

DATA_SD_DB = 0.5           # scatter of a real rail's 1/12-octave levels about a smooth curve
POLY_DEGREE = 3
BANDS_PER_OCTAVE = 12
F_LOW_HZ = 10.0            # below: the primary suspension and the bias filter
TOP_FRACTION_OF_FS = 0.3   # above: the sensors' anti-alias filter
TRACK_GAIN = 0.8           # ballasted only if it brings the scatter below this x rigid's
MIN_SNR_DB = 10.0          # spectra less far above the sensors' noise: too smooth
MIN_SEGMENTS = 20          # fewer kept segments (~200 m at 20 m/s): too short to calibrate
NOT_IDENTIFIED = 0.7       # posterior sd above this x the prior's: the data do not fix it
# Always fitted, as they place the resonances: on rigid track the contact (the wheelset on
# its contact), on ballasted track the support (the contact then matters little).
CORE_RIGID = ('contact.hertz_constant_n_per_m1p5',)
CORE_BALLASTED = ('track.pad_stiffness_n_per_m', 'track.ballast_stiffness_n_per_m')
STEP_STRONG = 0.8          # another value is fitted if it lowers the scatter below this x,
STEP_GAIN = 0.95           # or below this x
STEP_CHI2 = 20.0           # ... and the data term of J by this much (_clearly_better)
MAX_EVALUATIONS = 60       # per start (each evaluation is one Jacobian too)
INSEPARABLE = 0.8          # |correlation| above: the data fix only a combination
# A fit of the given track type that moves no 1/3-octave band of the spectrum it fits by more
# than this is not applied: below it the criterion's own bias is as large as the correction
# (measured: the exact files on the one-sided layout, the contact fitted 1.7 % softer, which
# moves the 10 cm band by 0.31 dB; on two-sided wheelsets the exact files stay exact).
MATERIAL_DB = 0.5


def fit_band_hz(fs_hz: float, cutoff_hz: Optional[float] = None) -> Tuple[float, float]:
    """Return the band (Hz) the fit uses: ``F_LOW_HZ`` to ``TOP_FRACTION_OF_FS * f_b``.

    ``f_b`` = :func:`~train_rough_ros.model.discretize.band_rate_hz` (``fs``, lower for an
    anti-alias cut-off ``cutoff_hz`` below 0.4 fs).
    """
    return F_LOW_HZ, TOP_FRACTION_OF_FS * band_rate_hz(fs_hz, cutoff_hz)


class SpectralCriterion:
    """The smoothness criterion of one recording's cross-spectra (module docstring)."""

    def __init__(self, spectra: Sequence[CrossSpectra], f_hz: np.ndarray,
                 wheelsets: Sequence[int], sides: Sequence[str]):
        self.spectra, self.f_hz = list(spectra), np.asarray(f_hz, dtype=float)
        self.wheelsets, self.sides = list(wheelsets), list(sides)
        edges = F_LOW_HZ * 2.0 ** (np.arange(0, 200) / BANDS_PER_OCTAVE)
        edges = edges[edges <= self.f_hz[-1] * 1.0001]
        band = np.digitize(self.f_hz, edges) - 1
        bins = [np.flatnonzero(band == b) for b in range(len(edges) - 1)]
        bins = [b for b in bins if len(b)]
        self.centre_hz = np.array([np.exp(np.mean(np.log(self.f_hz[b]))) for b in bins])
        # The bands are contiguous runs of bins: a band's mean is one reduceat.
        self._span = slice(bins[0][0], bins[-1][-1] + 1) if bins else slice(0, 0)
        self._starts = np.array([b[0] - bins[0][0] for b in bins], dtype=int)
        self._counts = np.array([len(b) for b in bins])
        self.n_eff = len(bins) * len({s.speed_mps for s in self.spectra}) * len(set(sides))

    def rail_levels_db(self, vehicle: Vehicle, track: Optional[mdl.Track]) -> Dict[str, List]:
        """Per rail: ``(log10 k, level dB re 1 m^2/(1/m))`` rows, one per wheelset and speed."""
        H = acceleration_frf(mdl.reduced_model(mdl.full_model(vehicle, track)),
                             self.f_hz[self._span])
        rows: Dict[str, List] = {}
        for cs in self.spectra:
            wheels = wheelset_inputs(self.wheelsets[cs.sensors[0]])
            Hg = H[:, list(cs.sensors)][:, :, wheels]
            psds = _rail_psd(inversion(Hg), cs.S[self._span],
                             [self.sides[i] for i in cs.sensors])
            keep = np.ones(len(H)) if cs.lines is None else (~cs.lines[self._span]).astype(float)
            counts = np.add.reduceat(keep, self._starts)
            for rail, psd in psds.items():
                with np.errstate(invalid='ignore', divide='ignore'):
                    level = np.add.reduceat(psd * keep, self._starts) / counts * cs.speed_mps
                known = counts > 0            # a band that is all line: left out
                rows.setdefault(rail, []).append(
                    (np.log10(self.centre_hz[known] / cs.speed_mps),
                     10.0 * np.log10(np.maximum(level[known], 1e-300))))
        return rows

    def residuals_db(self, vehicle: Vehicle, track: Optional[mdl.Track]) -> np.ndarray:
        """Each level's distance (dB) from its rail's cubic in ``log10 k``."""
        out = []
        for rows in self.rail_levels_db(vehicle, track).values():
            x, y, coef = _cubic(rows)
            out.append(y - np.vander(x, POLY_DEGREE + 1) @ coef)
        return np.concatenate(out)

    def reference_cubics(self, vehicle: Vehicle, track: Optional[mdl.Track]) -> Dict:
        """Per rail the smooth spectrum under the model: the cubic's coefficients.

        ``np.polyval(coef, log10 k)`` is the level (dB re 1 m^2/(1/m)) at wavenumber ``k``.
        """
        return {rail: [float(c) for c in _cubic(rows)[2]]
                for rail, rows in self.rail_levels_db(vehicle, track).items()}

    def band_change_db(self, model_a: Tuple[Vehicle, Optional[mdl.Track]],
                       model_b: Tuple[Vehicle, Optional[mdl.Track]]) -> float:
        """Largest change (dB) of a 1/3-octave level of the rails' spectra, ``a`` to ``b``.

        The same data inverted through both models (:meth:`rail_levels_db`); the 1/12-octave
        levels are averaged in power four at a time (``10 log10 mean 10^(L/10)``), per rail,
        wheelset and speed: the change the calibration would make to the published bands.
        """
        levels_a, levels_b = self.rail_levels_db(*model_a), self.rail_levels_db(*model_b)
        group = BANDS_PER_OCTAVE // 3
        worst = 0.0
        for rail, rows_a in levels_a.items():
            for (_, y_a), (_, y_b) in zip(rows_a, levels_b[rail]):
                n = len(y_a) // group * group
                if n == 0:
                    continue
                power_a = np.mean(10.0 ** (y_a[:n].reshape(-1, group) / 10.0), axis=1)
                power_b = np.mean(10.0 ** (y_b[:n].reshape(-1, group) / 10.0), axis=1)
                worst = max(worst, float(np.max(np.abs(10.0 * np.log10(power_b / power_a)))))
        return worst

    def scatter_db(self, vehicle: Vehicle, track: Optional[mdl.Track]) -> float:
        """RMS of :meth:`residuals_db` (dB): the criterion's value."""
        return float(np.sqrt(np.mean(self.residuals_db(vehicle, track) ** 2)))


def _cubic(rows):
    """Stack a rail's rows and fit the cubic: ``(log10 k, level dB, coefficients)``."""
    x = np.concatenate([r[0] for r in rows])
    y = np.concatenate([r[1] for r in rows])
    return x, y, np.linalg.lstsq(np.vander(x, POLY_DEGREE + 1), y, rcond=None)[0]


def _rail_psd(inverse: np.ndarray, S: np.ndarray, sides: Sequence[str]) -> Dict[str, np.ndarray]:
    """Roughness PSD per rail: ``H^-1 S H^-H`` (two sensors), ``S w`` (one).

    ``inverse``: the wheelset's :func:`~train_rough_ros.model.response.inversion`; ``S``
    (nf, n_g, n_g) its sensors' cross-spectra.
    """
    if len(sides) == 2:
        P = np.einsum('fij,fjk,flk->fil', inverse, S, inverse.conj()).real
        return {'left': P[:, 0, 0], 'right': P[:, 1, 1]}     # rows of H^-1: the wheels
    return {sides[0]: S[:, 0, 0].real * inverse}


@dataclass
class Fit:
    """One maximum-a-posteriori fit: the values, factors, spreads, criterion."""

    track_type: str
    vehicle: Vehicle
    track: Optional[mdl.Track]
    items: Tuple[Adjustable, ...]
    log_factor: np.ndarray
    log_sd: np.ndarray
    correlation: np.ndarray
    scatter_db: float


@dataclass
class CalibrationResult:
    """What the self-calibration found, and what it could not tell."""

    given_vehicle: Vehicle
    given_track: Optional[mdl.Track]
    chosen: Fit
    other: Optional[Fit]
    scatter_given_db: float
    segments_used: int
    segments_trimmed: int
    speeds_mps: Tuple[float, float]
    applied: bool = True
    warnings: List[str] = field(default_factory=list)
    distance_m: float = 0.0        # data the spectra came from
    fs_hz: float = 0.0
    criterion: Optional[SpectralCriterion] = None   # for the figure
    snr_db: float = np.inf          # the spectra above the sensors' noise (inf: unknown)

    @property
    def vehicle(self) -> Vehicle:
        """The vehicle to process with (the given one when not applied)."""
        return self.chosen.vehicle if self.applied else self.given_vehicle

    @property
    def track(self) -> Optional[mdl.Track]:
        """The track to process with (None: rigid)."""
        return self.chosen.track if self.applied else self.given_track

    def table(self) -> List[Dict]:
        """One row per adjustable value: given, found, factor, sd, whether the data fix it.

        Values the stepwise fit left alone (the data did not call for them) keep the given
        value, with their prior spread as the uncertainty, ``fitted`` false.
        """
        fit = self.chosen
        base_track = self.given_track if self.given_track is not None else mdl.Track()
        items = VEHICLE_VALUES + (TRACK_VALUES if fit.track is not None else ())
        rows = []
        for item in items:
            given = value_of(self.given_vehicle, base_track, item)
            found = value_of(fit.vehicle, fit.track, item)
            i = fit.items.index(item) if item in fit.items else None
            sd = fit.log_sd[i] if i is not None else item.prior_log_sd
            rows.append({'name': item.name, 'label': item.label, 'given': given,
                         'calibrated': found, 'factor': found / given,
                         'relative_sd': float(np.expm1(min(sd, 5.0))), 'fitted': i is not None,
                         'identified': bool(i is not None
                                            and sd < NOT_IDENTIFIED * item.prior_log_sd)})
        return rows

    def inseparable(self) -> List[Tuple[str, str, float]]:
        """Pairs of values the data fix only in combination: ``(a, b, correlation)``."""
        fit, out = self.chosen, []
        for a in range(len(fit.items)):
            for b in range(a + 1, len(fit.items)):
                if abs(fit.correlation[a, b]) > INSEPARABLE:
                    out.append((fit.items[a].name, fit.items[b].name,
                                float(fit.correlation[a, b])))
        return out


def fit_stepwise(criterion: SpectralCriterion, vehicle: Vehicle, track: Optional[mdl.Track],
                 items: Sequence[Adjustable], given: bool = False) -> Fit:
    """Fit the core values, then add one at a time those that lower the scatter clearly.

    A value joins only if its best fit lowers the scatter clearly (:func:`_clearly_better`):
    the criterion is blind to a smooth tilt of the spectrum, so a value whose effect is mostly
    one (the bearing's mode above the band, the mass against the pads)
    would otherwise follow the noise and tilt the estimate's top bands (measured: the bearing
    fitted to 0.57x on a ballasted line, -3 dB at 8 cm, where the given value was right).
    With ``given`` (the model given is of this track type) even the core values move only if
    their fit beats the given model clearly: a right model stays as it is (measured: on the
    exact files the contact came out 2 % softer, a 0.33 dB change of the 10 cm band).
    """
    core = CORE_BALLASTED if track is not None else CORE_RIGID
    current = fit_model(criterion, vehicle, track, [it for it in items if it.name in core])
    rest = [it for it in items if it.name not in core]
    if given:
        unchanged = _given_fit(criterion, vehicle, track)
        if not _clearly_better(criterion, current, unchanged):
            current, rest = unchanged, list(items)
    while rest:
        trials = [fit_model(criterion, vehicle, track, current.items + (it,), start=current)
                  for it in rest]
        best = min(trials, key=lambda fit: fit.scatter_db)
        if not _clearly_better(criterion, best, current):
            break
        current = best
        rest = [it for it in rest if it not in best.items]
    return _without_unidentified(criterion, vehicle, track, current, core)


def _given_fit(criterion: SpectralCriterion, vehicle: Vehicle,
               track: Optional[mdl.Track]) -> Fit:
    """Return the given model as a fit of no values."""
    return Fit('rigid' if track is None else 'ballasted', vehicle, track, (), np.zeros(0),
               np.zeros(0), np.zeros((0, 0)), criterion.scatter_db(vehicle, track))


def _clearly_better(criterion: SpectralCriterion, new: Fit, old: Fit) -> bool:
    """Whether ``new`` lowers the scatter clearly (below ``STEP_STRONG`` x, or ``STEP_GAIN``).

    Below ``STEP_GAIN`` x, the data term of ``J`` (``n_eff mean(e^2) / sigma_dB^2``) must
    also drop by ``STEP_CHI2``. Measured: a noise fit on a well-fitted run lowered the
    scatter 11 % (0.16 -> 0.14 dB, a drop of ~2); a bearing given x0.3 on a poorly fitted
    one 10 % (a drop of ~185); the wheelset mass given x0.9 beside it 25 % (0.19 -> 0.14 dB).
    """
    drop = criterion.n_eff * (old.scatter_db ** 2 - new.scatter_db ** 2) / DATA_SD_DB ** 2
    ratio = new.scatter_db / old.scatter_db
    return ratio < STEP_STRONG or (ratio < STEP_GAIN and drop > STEP_CHI2)


def _without_unidentified(criterion, vehicle, track, fit: Fit, core) -> Fit:
    """Fit again without the values the data do not fix (they go back to the given).

    A value whose posterior spread stays near its prior's may still have moved far, following
    another value's error (measured: the Hertz constant to its bound, x3, standing in for a
    bearing given x0.3 on a ballasted line, 4 sensors): it would be applied unsupported.
    """
    while True:
        loose = [it for i, it in enumerate(fit.items) if it.name not in core
                 and fit.log_sd[i] >= NOT_IDENTIFIED * it.prior_log_sd]
        if not loose:
            return fit
        # The core values are never loose, so something is always left to fit.
        fit = fit_model(criterion, vehicle, track, [it for it in fit.items if it not in loose],
                        start=fit)


def fit_model(criterion: SpectralCriterion, vehicle: Vehicle, track: Optional[mdl.Track],
              items: Sequence[Adjustable], start: Optional[Fit] = None) -> Fit:
    """Minimise ``J`` (module docstring) over the log-factors of ``items``.

    From the given values (and, with a track, softer and stiffer support too), or from
    ``start``'s values for the items it has.
    """
    from scipy.optimize import least_squares
    items = tuple(items)
    prior_sd = np.array([it.prior_log_sd for it in items])
    low = np.log([it.bounds[0] for it in items])
    high = np.log([it.bounds[1] for it in items])

    def model_at(x):
        return adjusted(vehicle, track, {it.name: float(np.exp(v)) for it, v in zip(items, x)})

    def residual(x):
        e = criterion.residuals_db(*model_at(x))
        weight = np.sqrt(criterion.n_eff / len(e)) / DATA_SD_DB
        return np.concatenate([weight * e, x / prior_sd])

    best = None
    for x0 in _starts(items) if start is None else [_warm_start(items, start)]:
        # Tolerances of a 1e-4 relative change of J: far below the data's scatter.
        sol = least_squares(residual, np.clip(x0, low + 1e-9, high - 1e-9),
                            bounds=(low, high), x_scale=0.1, diff_step=1e-3, ftol=1e-4,
                            xtol=1e-4, max_nfev=MAX_EVALUATIONS)
        if best is None or sol.cost < best.cost:
            best = sol
    scatter = criterion.scatter_db(*model_at(best.x))
    jac = best.jac
    cov = np.linalg.pinv(jac.T @ jac) * max(1.0, (scatter / DATA_SD_DB) ** 2)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(np.maximum(sd, 1e-300), np.maximum(sd, 1e-300))
    found_vehicle, found_track = model_at(best.x)
    return Fit('rigid' if track is None else 'ballasted', found_vehicle, found_track, items,
               best.x, sd, corr, scatter)


def _warm_start(items: Sequence[Adjustable], fit: Fit) -> np.ndarray:
    """Log-factors of ``items`` at ``fit``'s values (0 for the items it did not fit)."""
    found = {it.name: x for it, x in zip(fit.items, fit.log_factor)}
    return np.array([found.get(it.name, 0.0) for it in items])


def _starts(items: Sequence[Adjustable]) -> List[np.ndarray]:
    """Start points: the given values; with a track also softer and stiffer support."""
    zero = np.zeros(len(items))
    starts = [zero]
    support = [i for i, it in enumerate(items) if it.name.endswith('stiffness_n_per_m')
               and it.section == 'track']
    for shift in (np.log(0.5), np.log(2.0)) if support else ():
        start = zero.copy()
        start[support] = shift
        starts.append(start)
    return starts


def signal_to_noise_db(spectra: Sequence[CrossSpectra], noise_psd: float) -> float:
    """Median over the fitted band of the sensors' mean PSD over the noise's (dB).

    ``noise_psd`` the sensors' white noise, ``2 R / fs`` ((m/s^2)^2/Hz) for a variance ``R``.
    """
    if not spectra or noise_psd <= 0:
        return np.inf
    mean_psd = np.concatenate([np.trace(cs.S, axis1=1, axis2=2).real / len(cs.sensors)
                               for cs in spectra])
    return float(10.0 * np.log10(np.median(mean_psd) / noise_psd))


def calibrate(spectra: Sequence[CrossSpectra], f_hz: np.ndarray, vehicle: Vehicle,
              track: Optional[mdl.Track], *, track_choice: str = 'auto',
              noise_psd: float = 0.0) -> CalibrationResult:
    """Fit the vehicle (and track) to the recording's cross-spectra; choose the track type.

    ``track_choice``: ``auto`` (fit rigid and ballasted, keep the clearly better),
    ``rigid`` or ``ballasted`` (that type only). The given ``track`` (None: rigid) is the
    prior and the start; a rigid start gets the default ballasted track for the other fit.
    ``noise_psd``: the sensors' noise floor ((m/s^2)^2/Hz, 0: unknown); spectra less than
    ``MIN_SNR_DB`` above it are too smooth to calibrate on (the given model is kept).
    """
    wheelsets = [s.wheelset for s in vehicle.sensors]
    sides = [s.side for s in vehicle.sensors]
    if not spectra:
        raise UserError('calibration: no usable data (no segment at speed without gaps)')
    criterion = SpectralCriterion(spectra, f_hz, wheelsets, sides)
    scatter_given = criterion.scatter_db(vehicle, track)
    fits = {}
    if track_choice in ('auto', 'rigid'):
        fits['rigid'] = fit_stepwise(criterion, vehicle, None, VEHICLE_VALUES,
                                     given=track is None)
    if track_choice in ('auto', 'ballasted'):
        fits['ballasted'] = fit_stepwise(criterion, vehicle, track or mdl.Track(),
                                         VEHICLE_VALUES + TRACK_VALUES, given=track is not None)
    chosen = _choose(fits)
    other = next((f for k, f in fits.items() if f is not chosen), None)
    speeds = [cs.speed_mps for cs in spectra]
    result = CalibrationResult(
        given_vehicle=vehicle, given_track=track, chosen=chosen, other=other,
        scatter_given_db=scatter_given,
        segments_used=sum(cs.used for cs in spectra) // max(1, _groups(spectra)),
        segments_trimmed=sum(cs.trimmed for cs in spectra) // max(1, _groups(spectra)),
        speeds_mps=(min(speeds), max(speeds)), criterion=criterion)
    result.snr_db = signal_to_noise_db(spectra, noise_psd)
    _guard(result)
    return result


def _groups(spectra: Sequence[CrossSpectra]) -> int:
    return len({cs.sensors for cs in spectra})


def _choose(fits: Dict[str, Fit]) -> Fit:
    """Take the ballasted fit only where it lowers the scatter clearly (``TRACK_GAIN``)."""
    if 'rigid' in fits and 'ballasted' in fits:
        rigid, ballasted = fits['rigid'], fits['ballasted']
        return ballasted if ballasted.scatter_db < TRACK_GAIN * rigid.scatter_db else rigid
    return next(iter(fits.values()))


def _guard(result: CalibrationResult) -> None:
    """Keep the given model where the data cannot support a change; say why."""
    if result.segments_used < MIN_SEGMENTS:
        result.applied = False
        result.warnings.append(
            f'calibration: only {result.segments_used} usable segments of data (need '
            f'{MIN_SEGMENTS}, ~200 m at speed): the given model is kept')
    elif result.snr_db < MIN_SNR_DB:
        result.applied = False
        result.warnings.append(
            f'calibration: the accelerations stand only {result.snr_db:.0f} dB above the '
            f'sensors\' noise (need {MIN_SNR_DB:.0f} dB): the rail is too smooth (or the '
            'noise variance too high) to calibrate on; the given model is kept')
    elif (result.chosen.track is None) == (result.given_track is None):
        _keep_unless_material(result)


def _keep_unless_material(result: CalibrationResult) -> None:
    """Keep the given model (same track type) unless the fit beats it and matters."""
    if result.chosen.scatter_db >= result.scatter_given_db:
        result.applied = False
        result.warnings.append(
            'calibration: no model fits the spectra clearly better than the given one: it is '
            'kept')
        return
    change_db = result.criterion.band_change_db(
        (result.given_vehicle, result.given_track), (result.chosen.vehicle, result.chosen.track))
    if change_db < MATERIAL_DB:
        result.applied = False
        result.warnings.append(
            f'calibration: the fitted model would move no 1/3-octave band by more than '
            f'{change_db:.2f} dB (below {MATERIAL_DB:g} dB, the criterion\'s own bias): the '
            'given model is kept')
