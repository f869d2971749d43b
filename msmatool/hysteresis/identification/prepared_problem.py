"""Identification of an MPIM from a current/displacement log, docs/design.md §4.

Three stages, and a fourth when the thresholds are optimized:

1. thresholds placed (:mod:`msmatool.hysteresis.thresholds`): ``uniform``, the a-priori rule
   r_j = j/(N+1) max|i - i_0|, d'_{±l} = ±l/(L+1) max|x - sigma_0| (output units, relative to
   sigma); ``quantile``, from the input's reversal amplitudes and the output's distribution;
   or the user's own. With ``optimize`` they are only the start of an outer search of the
   thresholds whose every candidate gets its weights from the QP of stage 2 (variable
   projection);
2. Kuhnen's linear-in-the-parameters error e_k = p^T H[i]_k - w'^T S'(x_k - sigma) - c solved as
   a convex QP (Clarabel, posed directly; cvxpy states the same problem readably and can be
   chosen with ``qp_modeler``) on its Gram matrix, with w'_0 = 1 and the invertibility
   constraints P_i >= eps, W'±_i >= eps as linear inequalities; sigma is re-centred from c and the
   QP repeated a few times. The threshold search's hundreds of solves per candidate go to an
   exact active-set solver of the same QP in the slopes' coordinates, where the constraints
   are a box (:class:`_SlopeBoxQP`);
3. an output-error refinement: minimize sum_k (x_k - Gamma[i]_k - sigma)^2 over the play slopes
   P_i, the inverse dead-zone slopes W'±_i and sigma (the breakpoints d' stay where they were
   put), by a bounded Levenberg–Marquardt whose every step is a box-constrained least-squares
   problem on the Gram matrix, so the invertibility constraints hold at every iterate. Several
   seeded starts; the best is kept. The loss is least squares or Huber's;
4. with ``optimize``, the same refinement over slopes and thresholds together (the thresholds'
   ordering is a box on their increments).

Residuals beyond 8 robust scales are reported as glitches (sample, time, value).

All work is done in normalized units (centred input / max|i - i_0|, output relative to sigma_0 /
max|x - sigma_0|), which keeps the QP and the refinement well conditioned whatever the units.
"""

from __future__ import annotations

import functools
import math
import threading
from warnings import catch_warnings, simplefilter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, NamedTuple, Optional, Union

import numpy as np
from msmatool.hysteresis._jit import kernel

from msmatool.errors import ConfigError, DataError, SolverError, TooFewSamplesError
from msmatool.hysteresis.blas import search_workers, single_blas_thread
from msmatool.hysteresis.evaluate import resolve_warmup
from msmatool.hysteresis.lagged import (
    BandwidthSearch, check_bandwidth, noise_gain, predicted_through_lag, quasi_static_output,
    search_bandwidth,
)
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics, residuals_beyond
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import (
    SampledSignal, forgetting_sample, play_bank_sampled, qp_regressors,
)
from msmatool.hysteresis.output_error import (
    JointLayout, Loss, SlopeLayout, bounded_levenberg_marquardt, box_qp, gram_factor,
    huber_loss, joint_objective, robust_scale, slope_objective,
)
from msmatool.hysteresis.thresholds import (
    MINIMUM_GAP, THRESHOLD_METHODS, adapted_thresholds, quantile_deadzone_thresholds,
    quantile_play_thresholds,
    search_thresholds, uniform_deadzone_thresholds, uniform_play_thresholds,
)

#: progress(stage, completed, total): called by long computations; the CLI draws it on stderr.
ProgressCallback = Callable[[str, int, int], None]

#: how the identification QP reaches Clarabel: posed directly (P, q, A, b and the cones), or
#: through cvxpy, the readable statement of the same problem (imports cvxpy, about 1 s)
QP_MODELERS = ("clarabel", "cvxpy")

#: several logs: one offset for all, or one per log
OFFSET_MODES = ("shared", "per-log")
#: several logs: each counts by its samples, or all equally
LOG_WEIGHTINGS = ("samples", "equal")
#: ``bandwidth_per_s`` to search for lambda* (:func:`~msmatool.hysteresis.lagged.search_bandwidth`)
BANDWIDTH_AUTO = "auto"

_QP_RECENTRING_PASSES = 2
#: reweighting steps of a log's Huber location (its offset under --loss huber)
_HUBER_LOCATION_STEPS = 100
#: most rounds of the per-log offsets' block coordinate descent after the refinement, and
#: the change of every offset (normalized) below which it stops
_OFFSET_ROUNDS = 50
#: samples each of several logs must keep after its warm-up (its metrics need a range)
_LEAST_SAMPLES_PER_LOG = 10
_OFFSET_TOLERANCE = 1e-9
_MULTISTART_MAX_ROWS = 5_000
#: iterations every start gets before only the best one goes on
_SCREEN_ITERATIONS = 3
#: Nelder-Mead runs of the optimize search sharing its budget; the best of each is refined
_OPTIMIZE_RESTARTS = 3
#: fewer fitted samples per parameter than this get a warning
_SAMPLES_PER_PARAMETER = 10
#: a lag whose inversion amplifies white sensor noise more than this gets a warning (a time
#: constant of about 14 samples)
_LAG_NOISE_GAIN_WARNED = 20.0
#: residuals beyond this many robust scales are reported as glitches
GLITCH_SCALES = 8.0
#: glitches listed by sample in the fit block (all are counted)
_GLITCHES_LISTED = 20


@dataclass(frozen=True)
class IdentificationSettings:
    """Settings of :func:`identify` (what the user chooses, never what is learned).

    Attributes
    ----------
    play_order : int
        N, plays besides the identity play (N + 1 weights).
    deadzone_order : int
        L, dead zones on each side (2L + 1 weights).
    play_thresholds : tuple of float, optional
        r_0 = 0 < r_1 < ... < r_N in input units; default: placed by ``threshold_method``.
    deadzone_thresholds : tuple of float, optional
        Inverse dead-zone breakpoints d' in output units relative to sigma, ascending, 2L + 1
        values with the middle one 0; default: placed by ``threshold_method``.
    threshold_method : {"uniform", "quantile", "optimize"}
        How thresholds the user did not give are placed (given ones are kept, except that
        ``optimize`` starts from them): ``uniform``, r_j = j/(N+1)
        max|i - i_0| and ±l/(L+1) max|x - sigma_0|; ``quantile``, from the input's reversal
        amplitudes and the output's distribution; ``optimize``, searched (from the better of
        the two, or from the user's) with the weights solved by the QP for every candidate,
        then refined jointly with the weights.
    threshold_evaluations : int
        Budget of QP solves of the ``optimize`` search.
    loss : {"l2", "huber"}
        Loss of the output-error refinement; Huber's threshold is 1.345 robust scales of the
        QP solution's residuals, then re-estimated from the refined model's (up to three
        times, while it shrinks by more than 10 %).
    input_offset : float, optional
        i_0 in input units; default the centre of the input's range.
    warmup_s : float, optional
        Seconds at the start excluded from the fit and metrics; default: until every play has
        forgotten its unknown initial state (the states from the two extreme initial conditions
        have met).
    refine : bool
        Run the output-error refinement after the QP.
    refine_starts : int
        Number of starts of the refinement (the QP solution is always one of them).
    epsilon : float
        Floor on every slope (P_i, W'±_i) in normalized units, and 1/epsilon the ceiling, so the
        model and its inverse have slopes within [epsilon, 1/epsilon] of the nominal gain.
    max_iterations : int
        Levenberg–Marquardt iterations per start.
    max_fit_samples : int
        Longer logs are fitted on this many evenly spaced samples after the warm-up (the play
        states are still computed on every sample, and the metrics use every sample); 0 fits
        on all of them. The QP and the starts use at most 5,000 of those.
    seed : int
        Seed of the random perturbations that make the extra starts.
    offsets : {"shared", "per-log"}
        With several logs: one offset for all (the default), or one per log (run-to-run
        offsets are real); the model's offset is then their mean, and the result lists each.
    log_weighting : {"samples", "equal"}
        With several logs: each counts by its samples (the default), or all count equally
        (each log's rows weighted by the inverse of its share of the rows).
    bandwidth_per_s : float or "auto", optional
        lambda* of a first-order lag between the model's output and the measured displacement,
        1/s (:mod:`msmatool.hysteresis.lagged`): the MPIM is then fitted to the lag's input
        (the quasi-static characteristic), and every prediction and metric runs its output
        through the lag. "auto": lambda* searched, by the output error of a whole
        identification per candidate (the result's settings hold the one chosen). None: no
        lag, the model is fitted to the displacement itself.
    qp_modeler : {"clarabel", "cvxpy"}
        How the identification QP is handed to Clarabel: posed directly in its standard form
        (the default, fast to import and to solve), or stated in cvxpy (the readable form of
        the same problem; the same weights to round-off, at the cost of importing cvxpy). The
        ``optimize`` search's own QP solves use neither (:class:`_SlopeBoxQP`).
    """

    play_order: int = 5
    deadzone_order: int = 3
    play_thresholds: Optional[tuple] = None
    deadzone_thresholds: Optional[tuple] = None
    input_offset: Optional[float] = None
    warmup_s: Optional[float] = None
    refine: bool = True
    refine_starts: int = 2
    epsilon: float = 1e-3
    max_iterations: int = 200
    max_fit_samples: int = 15_000
    seed: int = 0
    threshold_method: str = "uniform"
    threshold_evaluations: int = 300
    loss: str = "l2"
    qp_modeler: str = "clarabel"
    offsets: str = "shared"
    log_weighting: str = "samples"
    bandwidth_per_s: Union[float, str, None] = None  # 1/s, "auto" or None

    @property
    def threshold_placement(self) -> str:
        """How the thresholds were placed, as the fit block and the summary name it: the
        method, with the thresholds the user gave (which ``optimize`` starts from) named."""
        given = [name for name, values in (("play", self.play_thresholds),
                                           ("dead-zone", self.deadzone_thresholds))
                 if values is not None]
        if not given:
            return self.threshold_method
        if self.threshold_method == "optimize":
            return f"optimize, from the given {' and '.join(given)} thresholds"
        if len(given) == 2:
            return "given"
        return f"given {given[0]} thresholds, {self.threshold_method} for the others"

    def __post_init__(self):
        for name, order in (("play_thresholds", "play_order"),
                            ("deadzone_thresholds", "deadzone_order")):
            values = getattr(self, name)
            if values is None:
                continue
            if not isinstance(values, (tuple, list)):
                raise ConfigError(f"{name} must be a list of numbers, got {values!r}")
            object.__setattr__(self, name, tuple(values))
            count = len(values) - 1 if name == "play_thresholds" else len(values) // 2
            object.__setattr__(self, order, count)
        self.validate()
        for name in ("play_thresholds", "deadzone_thresholds"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))

    def validate(self):
        def integer(name, minimum):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
                raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")

        def numbers(name, values):
            if not isinstance(values, (tuple, list)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
            ):
                raise ConfigError(f"{name} must be a list of numbers, got {values!r}")
            return np.array(values, dtype=np.float64)

        integer("play_order", 0)
        integer("deadzone_order", 0)
        integer("refine_starts", 1)
        integer("max_iterations", 1)
        integer("max_fit_samples", 0)
        integer("seed", 0)
        integer("threshold_evaluations", 1)
        if self.threshold_method not in THRESHOLD_METHODS:
            raise ConfigError(
                f"threshold_method must be one of {', '.join(THRESHOLD_METHODS)}, got "
                f"{self.threshold_method!r}")
        if self.loss not in ("l2", "huber"):
            raise ConfigError(f"loss must be l2 or huber, got {self.loss!r}")
        if self.offsets not in OFFSET_MODES:
            raise ConfigError(
                f"offsets must be one of {', '.join(OFFSET_MODES)}, got {self.offsets!r}")
        if self.log_weighting not in LOG_WEIGHTINGS:
            raise ConfigError(f"log_weighting must be one of {', '.join(LOG_WEIGHTINGS)}, got "
                              f"{self.log_weighting!r}")
        if self.qp_modeler not in QP_MODELERS:
            raise ConfigError(
                f"qp_modeler must be one of {', '.join(QP_MODELERS)}, got {self.qp_modeler!r}")
        if self.play_thresholds is not None:
            r = numbers("play_thresholds", self.play_thresholds)
            if r.size == 0 or r[0] != 0.0 or np.any(np.diff(r) <= 0) or not np.all(np.isfinite(r)):
                raise ConfigError(
                    "play thresholds must start at 0 and increase strictly, got "
                    + ",".join(f"{v:g}" for v in r)
                )
        if self.deadzone_thresholds is not None:
            d = numbers("deadzone_thresholds", self.deadzone_thresholds)
            if (
                d.size % 2 != 1
                or d[d.size // 2] != 0.0
                or np.any(np.diff(d) <= 0)
                or not np.all(np.isfinite(d))
            ):
                raise ConfigError(
                    "dead-zone thresholds must be 2L+1 strictly increasing values with 0 in the "
                    "middle, got " + ",".join(f"{v:g}" for v in d)
                )
        for name in ("epsilon", "warmup_s", "input_offset"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise ConfigError(f"{name} must be a number, got {value!r}")
        if not 0.0 < self.epsilon < 1.0:
            raise ConfigError(f"epsilon must be in (0, 1), got {self.epsilon}")
        if not isinstance(self.refine, bool):
            raise ConfigError(f"refine must be true or false, got {self.refine!r}")
        if self.warmup_s is not None and not (np.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise ConfigError(f"warmup must be >= 0 seconds, got {self.warmup_s}")
        if self.input_offset is not None and not np.isfinite(self.input_offset):
            raise ConfigError(f"input_offset must be finite, got {self.input_offset}")
        if self.bandwidth_per_s is not None and self.bandwidth_per_s != BANDWIDTH_AUTO:
            check_bandwidth(self.bandwidth_per_s)

    @property
    def parameter_count(self) -> int:
        """Values fitted: (N+1) + 2L + 1 weights and offset (w'_0 is fixed by normalization),
        and the N + 2L thresholds besides r_0 = d'_0 = 0 when they are optimized."""
        weights = self.play_order + 1 + 2 * self.deadzone_order + 1
        if self.threshold_method == "optimize":
            return weights + self.play_order + 2 * self.deadzone_order
        return weights

    def to_dict(self) -> dict:
        out = asdict(self)
        for key in ("play_thresholds", "deadzone_thresholds"):
            if out[key] is not None:
                out[key] = list(out[key])
        return out


@dataclass(frozen=True)
class RefinementReport:
    """What the output-error refinement did: starts tried, samples it was polished on,
    iterations, and the normalized rms error before and after."""

    starts: int
    samples: int
    iterations: int
    initial_rms: float
    final_rms: float
    converged: bool
    kept_qp_solution: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ThresholdSearch:
    """What the ``optimize`` search did: QP solves used, the output-error rms (normalized) of
    the QP solution at the start thresholds and at the best ones, how many distinct candidates
    were refined, and the iterations of the kept one's joint refinement of thresholds and
    slopes."""

    evaluations: int
    start_rms: float
    best_rms: float
    joint_iterations: int
    joint_converged: bool
    candidates: int = 1

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Glitches:
    """Samples whose residual (measured - predicted) exceeds ``GLITCH_SCALES`` robust scales.

    Attributes
    ----------
    robust_scale : float
        1.4826 MAD of the residuals after the warm-up, output units.
    threshold : float
        GLITCH_SCALES robust scales, output units.
    count : int
    samples : tuple of (sample, time_s, measured, residual)
        The first glitches, at most 20 (sample: 0-based index in the log).
    """

    robust_scale: float
    threshold: float
    count: int
    samples: tuple

    def to_dict(self) -> dict:
        return {
            "robust_scale": self.robust_scale, "threshold": self.threshold, "count": self.count,
            "samples": [{"sample": int(k), "time_s": float(t), "measured": float(x),
                         "residual": float(r)} for k, t, x, r in self.samples],
        }

    def message(self, units: str = "") -> Optional[str]:
        """One line naming the glitches, or None when there are none."""
        if self.count == 0:
            return None
        unit = f" {units}" if units else ""
        shown = ", ".join(f"t = {t:g} s (measured {x:.6g}, residual {r:+.3g})"
                          for _, t, x, r in self.samples[:5])
        more = f" and {self.count - 5} more" if self.count > 5 else ""
        return (f"{self.count} sample(s) lie beyond {GLITCH_SCALES:g} robust scales "
                f"({self.threshold:.3g}{unit}) of the model, sensor glitches?: {shown}{more}")


#: the least robust scale of the residuals, as a fraction of the output's range
GLITCH_SCALE_FLOOR = 1e-9


def find_glitches(time, measured, predicted, start: int = 0,
                  scale_rows: Optional[slice] = None) -> Glitches:
    """The samples from ``start`` on whose residual (measured - predicted) lies more than
    GLITCH_SCALES robust scales from the residuals' median (the scale floored at
    GLITCH_SCALE_FLOOR of the output's range, so that round-off is never a glitch).

    Parameters
    ----------
    time, measured, predicted : (n,) arrays (s, output units)
    start : int
        The first sample compared (e.g. after the warm-up); sample indices refer to the arrays.
    scale_rows : slice, optional
        The samples the median and robust scale are estimated on (default all from
        ``start``): an evenly spaced subsample of a long log estimates them as well, at a
        fraction of the cost of the medians.
    """
    measured = np.asarray(measured, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    rows = slice(start, None) if scale_rows is None else scale_rows
    sample = measured[rows] - predicted[rows]
    # round-off is not a glitch: the scale is floored at a part in 1e9 of the output's range
    # (noise-free data from a known model leaves residuals of 1e-13 of it)
    floor = GLITCH_SCALE_FLOOR * float(np.ptp(measured[start:])) if measured.size > start else 0.0
    scale = max(robust_scale(sample), floor)
    centre = float(np.median(sample))
    threshold = GLITCH_SCALES * scale
    if scale == 0.0:
        count, listed = 0, np.zeros(0, dtype=np.int64)
    else:
        count, listed = residuals_beyond(measured, predicted, start, centre, threshold,
                                         _GLITCHES_LISTED)
    return Glitches(
        robust_scale=scale, threshold=threshold, count=count,
        samples=tuple((int(k), float(time[k]), float(measured[k]),
                       float(measured[k] - predicted[k])) for k in listed),
    )


class _Rows(NamedTuple):
    """The rows an objective runs on (normalized units): the plays at them, the target and
    each row's weight's square root (None: all 1)."""

    plays: np.ndarray
    target: np.ndarray
    row_scale: Optional[np.ndarray]


def _objective(slopes: SlopeLayout, rows: _Rows, loss: Loss):
    """The output-error objective over the slopes on these rows."""
    return slope_objective(slopes, rows.plays, rows.target, loss, rows.row_scale)


def _residuals(slopes: SlopeLayout, rows: _Rows, theta) -> np.ndarray:
    """The weighted residuals on these rows."""
    residuals, _ = slopes.residuals(rows.plays, rows.target, theta, want_jacobian=False)
    return residuals if rows.row_scale is None else residuals * rows.row_scale


@dataclass(frozen=True, eq=False)
class _Fitted:
    """One candidate's outcome inside :func:`identify` (normalized units)."""

    slopes: SlopeLayout
    theta: np.ndarray
    play_thresholds: np.ndarray
    deadzone_thresholds: np.ndarray
    fine: tuple
    status: str
    refinement: Optional[RefinementReport]
    loss: Loss
    joint_run: tuple
    offset_shifts: np.ndarray


def fit_block(fit: FitMetrics, warmup_s: float) -> dict:
    """The start of a model file's fit block (or of one log's entry): samples, warm-up, then
    the metrics."""
    out = {"samples": fit.samples, "warmup_s": warmup_s}
    out.update({k: v for k, v in fit.to_dict().items() if k != "samples"})
    return out


@dataclass(frozen=True, eq=False)
class LogFit:
    """One log's share of an identification from several logs.

    Attributes
    ----------
    name : str
        "log 1", "log 2", ... (the workflow knows their file names).
    fit : FitMetrics
        Metrics on its samples after its warm-up.
    predicted : (n_samples,) array
        The model's prediction over the whole log (with its own offset under per-log
        offsets), output units.
    warmup_samples : int
    warmup_s : float
    offset : float or None
        Its own offset (output units) under per-log offsets, else None.
    """

    name: str
    fit: FitMetrics
    predicted: np.ndarray
    warmup_samples: int
    warmup_s: float
    offset: Optional[float] = None

    @classmethod
    def of(cls, log, predicted: np.ndarray, offset: Optional[float] = None) -> "LogFit":
        """A fitted log's share: ``predicted`` scored on its samples after its warm-up."""
        return cls(name=log.name,
                   fit=fit_metrics(log.measured[log.warmup:], predicted[log.warmup:]),
                   predicted=predicted, warmup_samples=log.warmup,
                   warmup_s=float(log.time[log.warmup] - log.time[0]) if log.warmup < log.n
                   else 0.0, offset=offset)

    def to_dict(self) -> dict:
        out = fit_block(self.fit, self.warmup_s)
        if self.offset is not None:
            out["offset"] = self.offset
        return out


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """An identified model with its fit.

    Attributes
    ----------
    model : MPIM
    fit : FitMetrics
        Metrics on the samples after the warm-up.
    predicted : (n_samples,) array
        The model's prediction over the whole log (output units).
    warmup_samples : int
    warmup_s : float
    solver, status : str
        The QP solver and its final status.
    refinement : RefinementReport or None
    settings : IdentificationSettings
    warnings : tuple of str
    threshold_search : ThresholdSearch or None
        Set when the thresholds were optimized.
    glitches : Glitches or None
        Residuals beyond 8 robust scales on the fitted samples (sample indices of the log;
        with several logs, of their fitted samples one after the other).
    logs : tuple of LogFit
        With several logs, each one's fit (``fit`` is then over all of them, ``predicted``
        their predictions one after the other, and ``warmup_*`` the first log's); empty for
        one log.
    bandwidth_search : BandwidthSearch or None
        How lambda* was chosen, when ``bandwidth_per_s`` was "auto" (``settings`` then holds
        the one chosen). With a lag, ``predicted`` and every metric are the model's output
        through it.
    """

    model: MPIM
    fit: FitMetrics
    predicted: np.ndarray
    warmup_samples: int
    warmup_s: float
    solver: str
    status: str
    refinement: Optional[RefinementReport]
    settings: IdentificationSettings
    warnings: tuple = field(default=())
    threshold_search: Optional[ThresholdSearch] = None
    glitches: Optional[Glitches] = None
    logs: tuple = ()
    bandwidth_search: Optional[BandwidthSearch] = None

    def fit_dict(self) -> dict:
        """The model file's ``fit`` block."""
        out = fit_block(self.fit, self.warmup_s)
        out["solver"] = self.solver
        out["status"] = self.status
        out["thresholds"] = self.settings.threshold_placement
        if self.refinement is not None:  # the loss is the refinement's: none without it
            out["loss"] = self.settings.loss
            out["refinement"] = self.refinement.to_dict()
        if self.threshold_search is not None:
            out["threshold_search"] = self.threshold_search.to_dict()
        if self.glitches is not None:
            out["glitches"] = self.glitches.to_dict()
        if self.logs:
            out["offsets"] = self.settings.offsets
            out["log_weighting"] = self.settings.log_weighting
            out["logs"] = [entry.to_dict() for entry in self.logs]
        return out


@functools.lru_cache(maxsize=32)
def _linear_in_parameters_qp(play_order, deadzone_order, epsilon, modeler="clarabel"):
    """The QP for these orders, built once per process (its data enter only through the Gram
    matrix of each solve)."""
    if modeler == "cvxpy":
        return _LinearInParametersQP(play_order, deadzone_order, epsilon)
    return _ClarabelQP(play_order, deadzone_order, epsilon)


@functools.lru_cache(maxsize=32)
def _search_qp(play_order, deadzone_order, epsilon):
    """The threshold search's QP for these orders (:class:`_SlopeBoxQP`), built once per
    process."""
    return _SlopeBoxQP(play_order, deadzone_order, epsilon)


def _slope_rows(play_order, deadzone_order):
    """The rows S of the invertibility constraints eps <= S theta <= 1/eps on
    theta = (p, w', q): the partial sums P_i = p_0 + ... + p_i, then the slopes of the inverse
    dead zones outwards from d'_0, W'+_i = w'_0 + ... + w'_i and W'-_i = w'_0 + ... + w'_-i
    (i = 0..L; the rows i = 0 are w'_0, fixed at 1, as in the cvxpy statement)."""
    n_play, L = play_order + 1, deadzone_order
    size = n_play + 2 * L + 2
    rows = [np.concatenate([np.ones(i + 1), np.zeros(size - i - 1)]) for i in range(n_play)]
    if L > 0:
        for i in range(L + 1):
            row = np.zeros(size)
            row[n_play + L : n_play + L + i + 1] = 1.0  # w'_0 .. w'_i
            rows.append(row)
        for i in range(L + 1):
            row = np.zeros(size)
            row[n_play + L - i : n_play + L + 1] = 1.0  # w'_-i .. w'_0
            rows.append(row)
    return np.array(rows)


#: Clarabel's statuses, as cvxpy names them (the names the fit block and the errors use)
_CLARABEL_STATUS = {
    "Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "user_limit", "MaxTime": "user_limit",
}


class _ClarabelQP:
    """(4.7) posed for Clarabel directly, in its standard form

        minimize 1/2 theta^T P theta + c^T theta   subject to   A theta + s = b,  s in K,

    with theta = (p, w', q), P = 2G (the objective theta^T G theta; the cvxpy statement writes
    it as ||R theta||^2 with R^T R = G, an eigendecomposition that Clarabel does not need and
    that costs more than the solve on the larger orders, where OpenBLAS threads it), c = 0; K
    is the zero cone of w'_0 = 1, then the nonnegative cone of eps <= S theta <= 1/eps (S from
    :func:`_slope_rows`), as -S theta + s = -eps and S theta + s = 1/eps. A, b and the cones
    are built once; every solve is a new solver object, so callers on different threads need
    no lock (Clarabel releases the GIL while it solves).
    """

    def __init__(self, play_order, deadzone_order, epsilon):
        import clarabel

        self._clarabel = clarabel
        n_play, L = play_order + 1, deadzone_order
        size = n_play + 2 * L + 2
        self.n_play, self.order, self.size = n_play, L, size
        slopes = _slope_rows(play_order, deadzone_order)
        normalization = np.zeros((1, size))
        normalization[0, n_play + L] = 1.0
        self._A = _CscMatrix.from_dense(np.vstack([normalization, -slopes, slopes]))
        self._b = np.concatenate([[1.0], np.full(len(slopes), -epsilon),
                                  np.full(len(slopes), 1.0 / epsilon)])
        self._cones = [clarabel.ZeroConeT(1), clarabel.NonnegativeConeT(2 * len(slopes))]
        self._c = np.zeros(size)
        # P's pattern: the whole upper triangle, column by column (CSC); every thread fills
        # its own copy's values (Clarabel copies P when a solver is made)
        rows, columns = np.triu_indices(size)
        order = np.lexsort((rows, columns))
        self._upper = (rows[order], columns[order])
        self._indptr = np.concatenate([[0], np.cumsum(np.arange(1, size + 1))])
        self._local = threading.local()

    def _hessian(self, gram):
        """P = G + G^T (= 2G) as a CSC matrix of this thread."""
        P = getattr(self._local, "hessian", None)
        if P is None:
            P = self._local.hessian = _CscMatrix(
                np.zeros(self._upper[0].size), self._upper[0], self._indptr,
                (self.size, self.size))
        gram = np.asarray(gram, dtype=np.float64)
        P.data[:] = (gram + gram.T)[self._upper]
        return P

    def solve(self, gram):
        clarabel = self._clarabel
        P = self._hessian(gram)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        try:
            solution = clarabel.DefaultSolver(P, self._c, self._A, self._b, self._cones,
                                              settings).solve()
        except Exception as exc:  # noqa: BLE001 - Clarabel raises plain exceptions on bad data
            raise SolverError(f"the identification QP failed in Clarabel: {exc}") from None
        name = str(solution.status)
        status = _CLARABEL_STATUS.get(name)
        value = None if solution.x is None else np.array(solution.x, dtype=np.float64)
        if status not in ("optimal", "optimal_inaccurate") or value is None or \
                value.shape != (self.size,) or not np.all(np.isfinite(value)):
            if status is None:  # NumericalError, InsufficientProgress, Unsolved, ...
                raise SolverError(f"the identification QP failed in Clarabel: status {name}")
            raise SolverError(
                f"the identification QP was not solved (Clarabel status: {status})")
        play_weights = value[: self.n_play]
        inverse_weights = value[self.n_play : self.n_play + 2 * self.order + 1].copy()
        inverse_weights[self.order] = 1.0
        return play_weights, inverse_weights, float(value[-1]), status


class _CscMatrix:
    """A compressed-sparse-column matrix as Clarabel reads one: its ``data``, ``indices``
    (row of each entry), ``indptr`` (where each column starts) and ``shape``, rows sorted and
    unique within each column. The two small matrices of :class:`_ClarabelQP` need no more,
    and scipy.sparse's import (60-130 ms) stays off a fresh identify's path."""

    has_canonical_format = True

    def __init__(self, data, indices, indptr, shape):
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.shape = (int(shape[0]), int(shape[1]))
        if self.indptr.shape != (self.shape[1] + 1,) or self.indptr[-1] != self.data.size \
                or self.indices.shape != self.data.shape:
            raise ValueError("inconsistent compressed-sparse-column arrays")

    @property
    def nnz(self) -> int:
        return int(self.data.size)

    @classmethod
    def from_dense(cls, dense) -> "_CscMatrix":
        """The nonzero entries of a dense (rows, columns) array, column by column."""
        dense = np.asarray(dense, dtype=np.float64)
        columns, rows = np.nonzero(dense.T)  # column-major order, rows ascending
        indptr = np.concatenate([[0], np.cumsum(np.bincount(columns,
                                                            minlength=dense.shape[1]))])
        return cls(dense[rows, columns], rows, indptr, dense.shape)


#: active-set iterations of :class:`_SlopeBoxQP` per variable before it gives up (Clarabel
#: then solves the QP)
_BOX_QP_ITERATIONS_PER_VARIABLE = 6


class _SlopeBoxQP:
    """(4.7) in the refinement's coordinates, solved exactly by a primal active-set method:
    the threshold search's QP (hundreds of solves per candidate, a few tens of microseconds
    each here against half a millisecond in Clarabel's interior-point method).

    With z = (P_0..P_N, W'+_1..W'+_L, W'-_1..W'-_L, q) the partial sums (the layout of
    :class:`~msmatool.hysteresis.output_error.SlopeLayout`, the constant q last), theta =
    (p, w', q) = M z + e is affine (p_j = P_j - P_{j-1}, w'_{±i} = W'±_i - W'±_{i-1} with
    W'±_0 = w'_0 = 1), so theta^T G theta = z^T M^T G M z + 2 e^T G M z + const and the
    constraints eps <= S theta <= 1/eps with w'_0 = 1 become the box eps <= z_i <= 1/eps on
    every slope (q free): a box-constrained convex QP of N + 2L + 2 variables, solved by
    :func:`~msmatool.hysteresis.output_error.box_qp` (no step along a direction the data
    leave undetermined, as a dead zone no sample reaches). Its objective is never above
    Clarabel's (which stops at its interior-point tolerance), and where the QP is strictly
    convex its weights are Clarabel's to 1e-5 of the largest (tested); along undetermined
    directions any value is optimal and the two may differ. :meth:`solve` returns None when
    the iteration does not finish within ``_BOX_QP_ITERATIONS_PER_VARIABLE`` x variables
    steps, and the search then asks Clarabel.
    """

    def __init__(self, play_order, deadzone_order, epsilon):
        n_play, L = play_order + 1, deadzone_order
        size = n_play + 2 * L + 2  # theta = (p, w'_{-L..L}, q)
        self.n_play, self.order, self.size = n_play, L, size
        variables = n_play + 2 * L + 1
        centre = n_play + L
        M = np.zeros((size, variables))
        e = np.zeros(size)
        for j in range(n_play):  # p_j = P_j - P_{j-1}
            M[j, j] = 1.0
            if j > 0:
                M[j, j - 1] = -1.0
        e[centre] = 1.0  # w'_0 = 1
        for side in (1, -1):
            first = n_play + (0 if side == 1 else L)  # z's W'+_1 or W'-_1
            for i in range(1, L + 1):  # w'_{side i} = W'_i - W'_{i-1}
                row = centre + side * i
                M[row, first + i - 1] = 1.0
                if i > 1:
                    M[row, first + i - 2] = -1.0
                else:
                    e[row] = -1.0
        M[size - 1, variables - 1] = 1.0  # q
        self._M, self._e = M, e
        self._lower = np.full(variables, epsilon)
        self._upper = np.full(variables, 1.0 / epsilon)
        self._lower[-1], self._upper[-1] = -np.inf, np.inf
        self._start = np.clip(np.ones(variables), self._lower, self._upper)
        self._start[-1] = 0.0

    def solve(self, gram):
        """(play weights, inverse weights, constant, "optimal") as :meth:`_ClarabelQP.solve`,
        or None if the active-set iteration did not finish."""
        gram = np.asarray(gram, dtype=np.float64)
        gram = 0.5 * (gram + gram.T)
        M, e = self._M, self._e
        hessian = M.T @ gram @ M
        linear = M.T @ (gram @ e)
        z = box_qp(hessian, linear, self._lower, self._upper, self._start,
                   _BOX_QP_ITERATIONS_PER_VARIABLE * linear.size)
        if z is None:
            return None
        theta = M @ z + e
        play_weights = theta[: self.n_play]
        inverse_weights = theta[self.n_play : self.n_play + 2 * self.order + 1].copy()
        inverse_weights[self.order] = 1.0
        return play_weights, inverse_weights, float(theta[-1]), "optimal"


class _LinearInParametersQP:
    """Kuhnen's error model as a cvxpy problem built once and re-solved with new Gram factors:
    the readable statement of (4.7), ``qp_modeler = "cvxpy"`` (:class:`_ClarabelQP` poses the
    same problem for Clarabel directly)."""

    def __init__(self, play_order, deadzone_order, epsilon):
        import cvxpy as cp

        self.cp = cp
        self._lock = threading.Lock()
        n_play = play_order + 1
        L = deadzone_order
        size = n_play + 2 * L + 1 + 1
        self.n_play, self.order, self.size = n_play, L, size
        self.theta = cp.Variable(size)
        self.factor = cp.Parameter((size, size))
        p = self.theta[:n_play]
        w = self.theta[n_play : n_play + 2 * L + 1]
        lower_triangle = np.tril(np.ones((n_play, n_play)))
        slopes_up = np.tril(np.ones((L + 1, L + 1)))
        constraints = [
            lower_triangle @ p >= epsilon,
            lower_triangle @ p <= 1.0 / epsilon,
            w[L] == 1.0,
        ]
        if L > 0:
            upper = slopes_up @ w[L:]
            lower = slopes_up @ w[L::-1]
            constraints += [upper >= epsilon, upper <= 1 / epsilon]
            constraints += [lower >= epsilon, lower <= 1 / epsilon]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.factor @ self.theta)), constraints)

    def solve(self, gram):
        cp = self.cp
        with self._lock:  # one problem object is shared by every caller in the process
            self.factor.value = gram_factor(gram)
            try:
                with catch_warnings():
                    # cvxpy warns of an inaccurate solution; its status says so, and is checked
                    simplefilter("ignore", UserWarning)
                    self.problem.solve(solver=cp.CLARABEL)
            except cp.error.SolverError as exc:
                raise SolverError(f"the identification QP failed in Clarabel: {exc}") from None
            status = self.problem.status
            value = self.theta.value
            if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or value is None:
                raise SolverError(
                    f"the identification QP was not solved (Clarabel status: {status})"
                )
            value = np.array(value)
        theta = value
        play_weights = theta[: self.n_play]
        inverse_weights = theta[self.n_play : self.n_play + 2 * self.order + 1].copy()
        inverse_weights[self.order] = 1.0
        return play_weights, inverse_weights, float(theta[-1]), status


@kernel(nogil=True)
def _scan_log(time, current, displacement):
    """One pass over a log: the first non-finite sample of each signal (-1 if none), the
    first sample whose time does not increase (-1 if none), and the current's min and max."""
    bad = np.full(3, -1, dtype=np.int64)
    not_increasing = -1
    low = np.inf
    high = -np.inf
    for k in range(time.shape[0]):
        if bad[0] < 0 and not np.isfinite(time[k]):
            bad[0] = k
        if bad[1] < 0 and not np.isfinite(current[k]):
            bad[1] = k
        if bad[2] < 0 and not np.isfinite(displacement[k]):
            bad[2] = k
        if not_increasing < 0 and k > 0 and not time[k] > time[k - 1]:
            not_increasing = k
        low = min(low, current[k])
        high = max(high, current[k])
    return bad, not_increasing, low, high


def identify(
    time,
    current,
    displacement,
    settings: IdentificationSettings = IdentificationSettings(),
    progress: Optional[ProgressCallback] = None,
    warm_starts: tuple = (),
) -> IdentificationResult:
    """Identify an MPIM from a log.

    Parameters
    ----------
    time : (n_samples,) array, s, strictly increasing
    current : (n_samples,) array, input units (e.g. A)
    displacement : (n_samples,) array, output units (e.g. um)
    settings : IdentificationSettings
    progress : callable, optional
    warm_starts : tuple of (play thresholds, inverse dead-zone thresholds)
        Under ``optimize`` without given thresholds, further starts of the threshold search
        beside the two placements, in the log's units (input units; output units relative to
        the offset) and of any orders: each is adapted to N and L
        (:func:`~msmatool.hysteresis.thresholds.adapted_thresholds`) and the search starts
        from the best of them all. ``--orders auto`` passes a neighbouring order's optimized
        thresholds. The warm-up stays the placements' (the fitted samples do not depend on
        the warm starts). Ignored by the other methods.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    DataError
        Constant input or output, a falling output, or (TooFewSamplesError) fewer samples
        after the warm-up than parameters.
    SolverError
        The QP failed or was infeasible.
    """
    return identify_logs([(time, current, displacement)], settings, progress, warm_starts)


def identify_logs(
    logs,
    settings: IdentificationSettings = IdentificationSettings(),
    progress: Optional[ProgressCallback] = None,
    warm_starts: tuple = (),
) -> IdentificationResult:
    """Identify one MPIM from several logs of the same actuator at once.

    Every log keeps its own warm-up and its own initial play state (the plays start from the
    zero state at each log's start and never run across the gap between two logs); the QP
    and the refinement sum over all the logs' fitted rows, each log counting by its samples
    or equally (``settings.log_weighting``), with one offset or one per log
    (``settings.offsets``). One log gives exactly :func:`identify`'s result.

    Parameters
    ----------
    logs : sequence of (time, current, displacement)
        Each a tuple of (n_j,) arrays, s, input units, output units (the same units in all).
    settings, progress, warm_starts
        As for :func:`identify`.

    Returns
    -------
    IdentificationResult
        With ``logs`` listing each log's fit when there are several.
    """
    with single_blas_thread():  # small matrices: BLAS threads cost more than they give
        return fit_logs(logs, settings, progress, warm_starts).result


@dataclass(frozen=True, eq=False)
class StartFit:
    """What the fit of one model to every log did, where it is the start of a further
    refinement (the temperature family's): not a model to use.

    Attributes
    ----------
    settings : IdentificationSettings
    status : str
        The QP's final status.
    refinement : RefinementReport or None
    threshold_search : ThresholdSearch or None
    warnings : tuple of str
        What the start's fit has to say (its warm-ups, its samples against its parameters,
        its QP's status, slopes no sample reaches; not its slopes at their bound, which are
        not the model's).
    lag_warnings : tuple of str
        What the lag fitted through has to say against the logs' sampling: true of whatever
        is fitted through it.
    """

    settings: IdentificationSettings
    status: str
    refinement: Optional[RefinementReport]
    threshold_search: Optional[ThresholdSearch]
    warnings: tuple
    lag_warnings: tuple


class LogsFit(NamedTuple):
    """:func:`fit_logs`'s outcome: the result (None for a start, ``polish`` False), or the
    start's record (None otherwise), and what a fit built on it needs (the prepared problem,
    in normalized units, and the fitted candidate)."""

    result: Optional[IdentificationResult]
    start: Optional[StartFit]
    problem: "_Problem"
    fitted: "_Fitted"


def fit_logs(logs, settings: IdentificationSettings, progress: Optional[ProgressCallback],
             warm_starts: tuple = (), polish: bool = True) -> LogsFit:
    """:func:`identify_logs`, keeping the problem and the fitted candidate (the temperature
    family's refinement starts from them, :mod:`msmatool.hysteresis.family_fit`).

    ``polish`` False fits a start for a refinement that follows on the fit rows: the
    refinement's starts are screened on the coarse rows and the best is kept as it is (no
    polish to convergence, no re-estimated Huber threshold), and the model is not evaluated
    on the logs (``result`` None, ``start`` its record). Under ``optimize`` the candidates
    are still polished: they are ranked by their refined fit. A start is fitted at a given
    lag (or none): the lag is searched by whole fits of what is built on it
    (:func:`search_lag`)."""
    if settings.bandwidth_per_s == BANDWIDTH_AUTO:
        if not polish:
            raise ValueError("a start is fitted at a given lag: search the lag by whole fits "
                             "of what is built on it (search_lag)")
        return _fit_searching_bandwidth(list(logs), settings, progress, warm_starts)
    report = progress or (lambda stage, done, total: None)
    problem = _Problem(list(logs), settings, report, warm_starts,
                       polish or settings.threshold_method == "optimize")
    search = None
    if settings.threshold_method == "optimize":
        fitted, search = _search_and_refine(problem)
    else:
        fitted = problem.fit_at(*problem.starts[0], report)
    if not polish:
        return LogsFit(None, problem.start(fitted, search), problem, fitted)
    return LogsFit(problem.result(fitted, search), None, problem, fitted)


def search_lag(logs, fit, progress: Optional[ProgressCallback]) -> tuple:
    """lambda* searched for these logs: one whole identification per candidate, scored by its
    rms output error over the samples after the warm-ups (pooled, each sample counting once
    whatever ``log_weighting`` says), then one without a lag for what the lag is worth.

    Parameters
    ----------
    logs : sequence of (time, current, displacement)
        Checked first (a time that does not increase is the log's error, not the
        search's); ``fit`` then gets the checked arrays.
    fit : callable
        ``fit(logs, bandwidth_per_s)`` -> (rms error, outcome): the identification at a
        lambda* (1/s; None: without a lag). A candidate whose fit fails (its QP, or its data:
        too few samples, a falling output) scores infinity; when every one fails, the last
        failure is raised.
    progress : callable, optional

    Returns
    -------
    (outcome, BandwidthSearch)
        The best candidate's outcome, and the search.
    """
    checked = [_checked_log(*log, name=_log_name(index, len(logs)))
               for index, log in enumerate(logs)]
    if all(log.n < 2 for log in checked):
        raise DataError("a lag cannot be searched on logs of one sample")
    logs = [(log.time, log.current, log.displacement) for log in checked]
    best: list = []  # [rms, outcome] of the best candidate so far
    failures: list = []

    def score(bandwidth_per_s: float) -> float:
        try:
            rms, outcome = fit(logs, bandwidth_per_s)
        except (SolverError, DataError) as exc:  # TooFewSamplesError is a DataError
            failures.append(exc)
            return math.inf
        if not best or rms < best[0]:
            best[:] = [rms, outcome]
        return rms

    search = search_bandwidth(score, _median_step(checked), progress)
    if not best:
        raise failures[-1]
    # what the lag is worth: the same identification without one
    try:
        static_rms, _ = fit(logs, None)
    except (SolverError, DataError):
        static_rms = None
    if static_rms is not None:
        search = replace(search, rms_error_without_lag=static_rms)
    return best[1], search


def _fit_searching_bandwidth(logs, settings, progress, warm_starts) -> LogsFit:
    """:func:`fit_logs` with lambda* searched (:func:`search_lag`): the best candidate's fit,
    with the search."""
    def fit(checked_logs, bandwidth_per_s):
        fitted = fit_logs(checked_logs, replace(settings, bandwidth_per_s=bandwidth_per_s),
                          None, warm_starts)
        return fitted.result.fit.rms_error, fitted

    best, search = search_lag(logs, fit, progress)
    result = replace(best.result, bandwidth_search=search,
                     warnings=best.result.warnings + bandwidth_search_warnings(search))
    return LogsFit(result, None, best.problem, best.fitted)


def bandwidth_search_warnings(search: BandwidthSearch) -> tuple:
    """What a lag search has to say: that the logs fit better with no lag at all than through
    the best lag found, or else that the best lambda* is at the edge of the searched range."""
    without, chosen = search.rms_error_without_lag, search.chosen_rms_error
    if without is not None and without <= chosen:
        return (f"the logs fit better without a lag (rms error {without:.4g} against "
                f"{chosen:.4g} through the best lag found, lambda* = "
                f"{search.chosen_per_s:.4g} 1/s): give --bandwidth-per-s none",)
    if not search.at_edge:
        return ()
    edge = ("faster than a third of a sample" if search.chosen_per_s >= max(
        search.bandwidths_per_s) else "slower than a hundred samples")
    return (f"the best lag found, lambda* = {search.chosen_per_s:.4g} 1/s, is at the edge of "
            f"the searched range (a lag {edge} may fit better): give --bandwidth-per-s",)


def _median_step(logs) -> float:
    """The median sampling step of checked logs (:class:`_Log`), s: the step a lag's time
    constant is counted in."""
    return float(np.median(np.concatenate([np.diff(log.time) for log in logs])))


def _log_name(index: int, count: int) -> str:
    return "the log" if count == 1 else f"log {index + 1}"


class _Log:
    """One log inside :class:`_Problem`: its checked signals, then (set by the problem) its
    normalized signals, warm-up and fitted rows."""

    def __init__(self, name, time, current, displacement, current_min, current_max):
        self.name = name
        self.time, self.current, self.displacement = time, current, displacement
        #: what the metrics score: the displacement as measured (``displacement`` is what the
        #: model is fitted to, the quasi-static output when there is a lag)
        self.measured = displacement
        self.bandwidth_per_s = None
        self.n = current.size
        self.current_min, self.current_max = current_min, current_max
        self.normalized_input = self.normalized_output = None
        self.warmup = 0
        self.fine_rows = slice(0, self.n)

    @property
    def fitted_end(self) -> int:
        """The fitted rows end before this sample: through a lag the last sample has no
        successor to say where the lag was heading, so it is scored but not fitted."""
        return self.n if self.bandwidth_per_s is None else self.n - 1

    @property
    def fitted_input(self) -> np.ndarray:
        """The normalized input up to the last fitted row (the plays there need no more)."""
        if self.fitted_end == self.n:
            return self.normalized_input
        return self.normalized_input[:self.fitted_end]

    def through_lag(self, static_output: np.ndarray) -> np.ndarray:
        """The model's output over this log as the displacement it predicts: through the lag
        when there is one (restarted at the measured displacement where the scoring starts,
        after the warm-up), else unchanged."""
        if self.bandwidth_per_s is None:
            return static_output
        return predicted_through_lag(self.time, static_output, self.bandwidth_per_s,
                                     self.measured, self.warmup)

    def fit_to_quasi_static(self, bandwidth_per_s: float):
        """Fit the model to the lag's input from now on (the measured values kept)."""
        self.bandwidth_per_s = bandwidth_per_s
        self.displacement = quasi_static_output(self.time, self.measured, bandwidth_per_s)


def _checked_log(time, current, displacement, name: str) -> _Log:
    """A log's signals as contiguous float arrays, refused if empty, of unequal lengths, not
    finite or with time not increasing (``name`` prefixes the message for several logs)."""
    prefix = "" if name == "the log" else f"{name}: "
    time, current, displacement = (np.ascontiguousarray(np.asarray(signal, dtype=np.float64))
                                   for signal in (time, current, displacement))
    if not (time.shape == current.shape == displacement.shape) or current.ndim != 1:
        raise DataError(f"{prefix}time, current and displacement must be 1-D arrays of the "
                        "same length")
    if current.size == 0:
        raise DataError(f"{name} is empty")
    bad, not_increasing, current_min, current_max = _scan_log(time, current, displacement)
    for signal_name, signal, index in zip(("time", "current", "displacement"),
                                          (time, current, displacement), bad):
        if index >= 0:
            raise DataError(f"{prefix}the {signal_name} is not finite at sample {index} "
                            f"({signal[index]})")
    if not_increasing >= 0:
        raise DataError(f"{prefix}time does not increase at sample {not_increasing}")
    return _Log(name, time, current, displacement, float(current_min), float(current_max))


class _Problem:
    """One identification's data, prepared: the checks of the logs, the normalization, the
    start thresholds, the warm-ups and the rows fitted; and the steps run on it.

    Several logs are fitted as one: one normalization over all of them, each with its own
    warm-up and its plays from the zero state at its start (they never run across the gap
    between two logs), their fitted rows one after the other. Everything is in normalized
    units (see the module docstring); ``warnings`` collects what the result reports.
    """

    def __init__(self, logs, settings: IdentificationSettings, report, warm_starts=(),
                 polish: bool = True):
        self.settings = settings
        self.report = report
        self.polish = polish
        self.method = settings.threshold_method
        self.warnings = []
        self.logs = [_checked_log(*log, name=_log_name(index, len(logs)))
                     for index, log in enumerate(logs)]
        if not self.logs:
            raise DataError("no log to identify from")
        if settings.bandwidth_per_s is not None:
            for log in self.logs:
                log.fit_to_quasi_static(settings.bandwidth_per_s)
        current_min = min(log.current_min for log in self.logs)
        current_max = max(log.current_max for log in self.logs)
        input_offset = (0.5 * (current_max + current_min) if settings.input_offset is None
                        else settings.input_offset)
        if not current_min <= input_offset <= current_max:
            raise ConfigError(
                f"the input offset {input_offset:g} lies outside the input's range "
                f"[{current_min:g}, {current_max:g}]"
            )
        # max|i - i_0| is reached at an extreme of i (rounding is monotone and symmetric)
        input_scale = float(max(current_max - input_offset, input_offset - current_min))
        if current_max == current_min or input_scale == 0.0:
            raise DataError("the input is constant: there is no hysteresis to identify")
        self.input_offset, self.input_scale = input_offset, input_scale
        for log in self.logs:
            log.normalized_input = (log.current - input_offset) / input_scale
        pooled_input = (self.logs[0].normalized_input if len(self.logs) == 1
                        else np.concatenate([log.normalized_input for log in self.logs]))

        # stage 1: the start thresholds; optimize starts from the better of two placements
        placements = ("uniform", "quantile") if self.method == "optimize" else (self.method,)
        if settings.play_thresholds is not None:
            play_starts = [np.array(settings.play_thresholds) / input_scale]
        else:
            play_starts = [
                uniform_play_thresholds(settings.play_order, 1.0) if placement == "uniform"
                else quantile_play_thresholds(settings.play_order, pooled_input)
                for placement in placements
            ]
        self._choose_warmup(play_starts)

        measured = [log.displacement[log.warmup:] for log in self.logs]
        if len(self.logs) > 1:
            for log, values in zip(self.logs, measured):
                if np.ptp(values) == 0.0:
                    raise DataError(f"{log.name}: the output is constant after the warm-up: "
                                    "there is nothing to fit")
        # per-log offsets: each log's output is first brought to the level of the others (its
        # median to their mean: a glitch does not move it), so that the normalization, the
        # breakpoints and the QP do not spread over the gap between the runs; the refinement
        # then fits the offsets exactly (polish_offsets)
        middles = (np.array([float(np.median(values)) for values in measured])
                   if self.per_log_offsets else np.zeros(len(self.logs)))
        self.aligned = (middles - middles.mean() if self.per_log_offsets
                        else np.zeros(len(self.logs)))
        output_max = max(float(values.max()) - shift
                         for values, shift in zip(measured, self.aligned))
        output_min = min(float(values.min()) - shift
                         for values, shift in zip(measured, self.aligned))
        if output_max == output_min:
            raise DataError("the output is constant after the warm-up: there is nothing to fit")
        self.output_center = 0.5 * (output_max + output_min)
        self.output_scale = 0.5 * (output_max - output_min)
        for log, shift in zip(self.logs, self.aligned):
            log.normalized_output = ((log.displacement - shift - self.output_center)
                                     / self.output_scale)
        if settings.deadzone_thresholds is not None:
            deadzone_starts = [np.array(settings.deadzone_thresholds) / self.output_scale]
        else:
            fitted_output = np.concatenate(
                [log.normalized_output[log.warmup:] for log in self.logs])
            deadzone_starts = [
                uniform_deadzone_thresholds(settings.deadzone_order, 1.0)
                if placement == "uniform"
                else quantile_deadzone_thresholds(settings.deadzone_order, fitted_output)
                for placement in placements
            ]
        self.starts = [(play_starts[min(k, len(play_starts) - 1)],
                        deadzone_starts[min(k, len(deadzone_starts) - 1)])
                       for k in range(max(len(play_starts), len(deadzone_starts)))]
        if self.method == "optimize" and settings.play_thresholds is None and \
                settings.deadzone_thresholds is None:
            for play_start, deadzone_start in warm_starts:
                adapted = adapted_thresholds(
                    np.asarray(play_start, dtype=np.float64) / input_scale,
                    np.asarray(deadzone_start, dtype=np.float64) / self.output_scale,
                    settings.play_order, settings.deadzone_order)
                if adapted is not None:
                    self.starts.append(adapted)

        n_fit = sum(log.fitted_end - log.warmup for log in self.logs)
        self.fit_stride = 1 if settings.max_fit_samples == 0 else max(
            1, int(np.ceil(n_fit / settings.max_fit_samples)))
        for log in self.logs:
            log.fine_rows = slice(log.warmup, log.fitted_end, self.fit_stride)
        fine_counts = [len(range(log.n)[log.fine_rows]) for log in self.logs]
        self.coarse_stride = max(1, int(np.ceil(sum(fine_counts) / _MULTISTART_MAX_ROWS)))
        # every log's coarse rows are its fine rows' every coarse_stride-th
        first_rows = np.concatenate([[0], np.cumsum(fine_counts)[:-1]]).astype(np.int64)
        self.coarse_in_fine = (slice(None, None, self.coarse_stride) if len(self.logs) == 1
                               else np.concatenate([
                                   first + np.arange(0, count, self.coarse_stride)
                                   for first, count in zip(first_rows, fine_counts)]))
        #: the log each fine row belongs to
        self.log_of_fine_row = np.repeat(np.arange(len(self.logs)), fine_counts)
        # the targets: the (aligned) normalized outputs at the fine rows; per-log offsets fitted
        # later shift them (rows(shifts=...))
        self.fine_target = np.ascontiguousarray(np.concatenate(
            [log.normalized_output[log.fine_rows] for log in self.logs]))
        self.coarse_target = np.ascontiguousarray(self.fine_target[self.coarse_in_fine])
        # the inputs reduced to what the plays need to give their outputs at the fine (or the
        # coarse) rows: those rows and the turning points; the same outputs to the bit
        self.fine_input = SampledSignal.concatenate(
            SampledSignal(log.fitted_input, log.fine_rows) for log in self.logs)
        self.coarse_input = SampledSignal.concatenate(
            SampledSignal(log.fitted_input,
                          slice(log.warmup, log.fitted_end,
                                self.fit_stride * self.coarse_stride))
            for log in self.logs)
        # rows weighted so that each log counts by its samples (1) or equally
        if settings.log_weighting == "equal" and len(self.logs) > 1:
            share = sum(fine_counts) / (len(self.logs) * np.array(fine_counts, dtype=float))
            self.fine_row_scale = np.sqrt(share)[self.log_of_fine_row]
            self.coarse_row_scale = self.fine_row_scale[self.coarse_in_fine]
        else:
            self.fine_row_scale = self.coarse_row_scale = None
        # on the fit subsample (the sign of a correlation needs no million samples), log by
        # log: runs at other levels would otherwise correlate across the gap between them
        for log in self.logs:
            sampled_input = log.normalized_input[log.fine_rows]
            sampled_output = log.normalized_output[log.fine_rows]
            if np.ptp(sampled_input) > 0 and np.ptp(sampled_output) > 0:
                correlation = float(np.corrcoef(sampled_input, sampled_output)[0, 1])
                if correlation < 0:
                    prefix = "" if len(self.logs) == 1 else f"{log.name}: "
                    raise DataError(
                        f"{prefix}the output falls as the input rises (correlation "
                        f"{correlation:.2f}), but an MPIM is increasing: is the sensor's sign "
                        "flipped? Negate the output column"
                    )
        self.qp = _linear_in_parameters_qp(settings.play_order, settings.deadzone_order,
                                           settings.epsilon, settings.qp_modeler)
        self.search_qp = _search_qp(settings.play_order, settings.deadzone_order,
                                    settings.epsilon)
        # one pass is enough when the refinement fits sigma again
        self.qp_passes = 1 if settings.refine else _QP_RECENTRING_PASSES
        # the box on the slopes: the same for every candidate's thresholds (read-only, shared)
        self.slope_bounds = SlopeLayout(settings.play_order, settings.deadzone_order,
                                        np.zeros(2 * settings.deadzone_order + 1)
                                        ).bounds(settings.epsilon)
        for bound in self.slope_bounds:
            bound.flags.writeable = False

    def lag_warnings(self) -> list:
        """What the lag fitted through has to say against the logs' sampling: a warning when
        it is so slow that inverting it amplifies the sensor noise more than
        :data:`_LAG_NOISE_GAIN_WARNED`."""
        bandwidth_per_s = self.settings.bandwidth_per_s
        if bandwidth_per_s is None:
            return []
        dt = _median_step(self.logs)
        gain = noise_gain(dt, bandwidth_per_s)
        if not gain > _LAG_NOISE_GAIN_WARNED:
            return []
        return [f"lambda* = {bandwidth_per_s:.4g} 1/s is slow against the sampling (a time "
                f"constant of {1.0 / (bandwidth_per_s * dt):.3g} samples): the quasi-static "
                f"output the model is fitted to amplifies the sensor noise {gain:.3g}x; check "
                "it (msmatool dynamics on a step response)"]

    @property
    def per_log_offsets(self) -> bool:
        return self.settings.offsets == "per-log" and len(self.logs) > 1

    def _choose_warmup(self, play_starts):
        """Each log's warm-up; with two starts (optimize, automatic warm-up) the later of the
        two that forget, and the search then refuses every candidate whose widest play
        forgets later still in any log, so the fitted samples never change and the model has
        forgotten on every one. Refuses too few samples after them."""
        settings = self.settings
        forgetting_everywhere = True
        for log in self.logs:
            resolved = [resolve_warmup(log.time, log.normalized_input, play_start,
                                       settings.warmup_s)
                        for play_start in play_starts]
            forgetting = [entry for entry in resolved if entry[1] is None]
            log.warmup, warning = max(forgetting or resolved, key=lambda entry: entry[0])
            forgetting_everywhere = forgetting_everywhere and bool(forgetting)
            if warning:
                self.warnings.append(warning if len(self.logs) == 1
                                     else f"{log.name}: {warning}")
        self.limit_forgetting = settings.warmup_s is None and forgetting_everywhere
        if len(self.logs) > 1:
            for log in self.logs:
                left = log.fitted_end - log.warmup
                if left < _LEAST_SAMPLES_PER_LOG:
                    elapsed = (settings.warmup_s if settings.warmup_s is not None
                               else log.time[min(log.warmup, log.n - 1)] - log.time[0])
                    raise TooFewSamplesError(
                        f"{log.name}: {left} sample(s) remain after its {elapsed:g} s "
                        f"warm-up; every log fitted needs {_LEAST_SAMPLES_PER_LOG} at least "
                        "(a shorter warm-up, or leave the log out)")
        n_fit = sum(log.fitted_end - log.warmup for log in self.logs)
        if len(self.logs) == 1:
            log = self.logs[0]
            seconds = (settings.warmup_s if settings.warmup_s is not None  # as the user gave it
                       else log.time[min(log.warmup, log.n - 1)] - log.time[0])
            elapsed = f"the {seconds:g} s warm-up"
        else:
            elapsed = "the warm-ups"
        if settings.bandwidth_per_s is not None:
            elapsed += " (and the last sample, which the lag scores but cannot fit)"
        if n_fit < _SAMPLES_PER_PARAMETER * settings.parameter_count:
            self.warnings.append(
                f"only {n_fit} samples remain after {elapsed} for "
                f"{settings.parameter_count} parameters: the model may not generalize "
                "(fewer or narrower plays forget sooner)")
        if n_fit < settings.parameter_count + 1:
            raise TooFewSamplesError(
                f"only {n_fit} samples remain after {elapsed}, fewer than the "
                f"{settings.parameter_count + 1} needed for {settings.parameter_count} "
                "parameters"
            )

    def admissible(self, play_thresholds) -> bool:
        """A play-threshold candidate of the search: its widest play must move (r_N < 1,
        normalized) and, with the automatic warm-up, forget by the fitted samples' start in
        every log."""
        if play_thresholds[-1] >= 1.0:
            return False
        if not self.limit_forgetting:
            return True
        for log in self.logs:
            sample = forgetting_sample(log.normalized_input, play_thresholds)
            if sample is None or sample > log.warmup:
                return False
        return True

    def weights_by_qp(self, play_thresholds, deadzone_thresholds, passes, stage_report=None,
                      fine=True):
        """Stage 2 at these thresholds: the linear-in-the-parameters QP, sigma re-centred from
        its constant term. Returns (layout, theta, status, plays on the fine rows, plays on
        the coarse rows); with ``fine=False`` (the threshold search) only the coarse rows' plays
        are computed, and None stands for the fine ones."""
        settings, target = self.settings, self.coarse_target
        report = stage_report or (lambda stage, done, total: None)
        if fine:
            plays = play_bank_sampled(self.fine_input, play_thresholds)
            coarse_plays = np.ascontiguousarray(plays[self.coarse_in_fine])
        else:
            plays = None
            coarse_plays = play_bank_sampled(self.coarse_input, play_thresholds)
        regressors = np.empty((target.size, coarse_plays.shape[1] + deadzone_thresholds.size + 1))
        sigma = 0.0
        for recentring in range(passes):
            report("QP", recentring, passes)
            # the plays' and the constant's columns stay from the first pass (unless scaled)
            qp_regressors(coarse_plays, target, sigma, deadzone_thresholds, out=regressors,
                          plays_written=recentring > 0 and self.coarse_row_scale is None)
            if self.coarse_row_scale is not None:
                regressors *= self.coarse_row_scale[:, None]
            gram = regressors.T @ regressors / target.size
            # the search's hundreds of solves go to the exact active-set solver (Clarabel if
            # it does not finish); the fitted model's QP to the chosen modeler
            solution = None if fine else self.search_qp.solve(gram)
            if solution is None:
                solution = self.qp.solve(gram)
            play_weights, inverse_weights, constant, status = solution
            sigma -= constant
        report("QP", passes, passes)
        layout = SlopeLayout(settings.play_order, settings.deadzone_order, deadzone_thresholds)
        theta = layout.from_lip(play_weights, inverse_weights, sigma).clip(*self.slope_bounds)
        return layout, theta, status, plays, coarse_plays

    def _log_locations(self, residuals, loss: Loss):
        """Each log's offset of its fine rows' residuals that minimizes the loss: the mean
        under least squares; under Huber's loss its location, by iteratively reweighted
        means (each step lowers the loss). A log's rows share their row scale, so it
        enters only through Huber's threshold."""
        logs = self.log_of_fine_row
        scale = (np.ones(residuals.size) if self.fine_row_scale is None
                 else self.fine_row_scale)
        counts = np.bincount(logs, minlength=len(self.logs))
        location = np.bincount(logs, weights=residuals, minlength=len(self.logs)) / counts
        if loss.kind == "l2" or not np.isfinite(loss.threshold):
            return location
        for _ in range(_HUBER_LOCATION_STEPS):
            distance = np.abs(scale * (residuals - location[logs]))
            weights = np.minimum(1.0, loss.threshold / np.maximum(distance, 1e-300))
            moved = (np.bincount(logs, weights=weights * residuals, minlength=len(self.logs))
                     / np.bincount(logs, weights=weights, minlength=len(self.logs)))
            converged = np.max(np.abs(moved - location)) < _OFFSET_TOLERANCE
            location = moved
            if converged:
                break
        return location

    def rows(self, plays, coarse=False, shifts=None) -> "_Rows":
        """The rows an objective runs on: plays, target (the outputs less each log's offset
        shift, when given: the per-log offsets, normalized) and row scale."""
        if shifts is None:
            target = self.coarse_target if coarse else self.fine_target
        else:
            target = self.fine_target - shifts[self.log_of_fine_row]
            target = np.ascontiguousarray(target[self.coarse_in_fine] if coarse else target)
        return _Rows(plays, target, self.coarse_row_scale if coarse else self.fine_row_scale)

    def polish_offsets(self, fitted: "_Fitted") -> "_Fitted":
        """Under ``offsets = per-log``: alternate each log's offset (the location of its
        residuals under the loss: their mean for least squares) and the slopes
        (Levenberg–Marquardt from the last) until the offsets settle; a block coordinate
        descent of the joint problem, each block lowering the cost."""
        if not self.per_log_offsets or not self.settings.refine:
            return fitted
        settings, slopes, theta = self.settings, fitted.slopes, fitted.theta.copy()
        lower, upper = slopes.bounds(settings.epsilon)
        shifts = fitted.offset_shifts.copy()
        plays = fitted.fine.plays
        for _ in range(_OFFSET_ROUNDS):
            rows = self.rows(plays, shifts=shifts)
            residuals, _ = slopes.residuals(plays, rows.target, theta, want_jacobian=False)
            means = self._log_locations(residuals, fitted.loss)
            if np.max(np.abs(means - means.mean())) < _OFFSET_TOLERANCE:
                break
            shifts = shifts + means - means.mean()
            theta[-1] += means.mean()
            theta, _, _ = bounded_levenberg_marquardt(
                _objective(slopes, self.rows(plays, shifts=shifts), fitted.loss), theta,
                lower, upper, settings.max_iterations)
        return replace(fitted, theta=theta, offset_shifts=shifts,
                       fine=self.rows(plays, shifts=shifts))

    def qp_rms(self, play_thresholds, deadzone_thresholds) -> float:
        """The threshold search's cost: the QP model's output-error rms on the coarse rows
        (infinite for an inadmissible candidate or a QP not solved to optimality)."""
        if not self.admissible(play_thresholds):
            return np.inf
        try:
            layout, theta, status, _, coarse_plays = self.weights_by_qp(
                play_thresholds, deadzone_thresholds, _QP_RECENTRING_PASSES, fine=False)
        except SolverError:
            return np.inf  # this candidate is rejected; the search goes on
        if status != "optimal":
            return np.inf  # nor is a candidate whose QP was solved only inaccurately
        residuals, _ = layout.residuals(coarse_plays, self.coarse_target, theta,
                                        want_jacobian=False)
        if self.coarse_row_scale is not None:
            residuals = residuals * self.coarse_row_scale
        # np.mean's sum and division without its dispatch (this runs at every evaluation)
        return math.sqrt(float(np.add.reduce(residuals**2)) / residuals.size)

    def fit_at(self, play_thresholds, deadzone_thresholds, stage_report) -> "_Fitted":
        """Stages 2-4 from these thresholds: QP, refinement, and under optimize the joint
        refinement of thresholds and slopes."""
        settings = self.settings
        slopes, theta, status, fine_plays, coarse_plays = self.weights_by_qp(
            play_thresholds, deadzone_thresholds, self.qp_passes, stage_report)
        lower, upper = slopes.bounds(settings.epsilon)
        coarse = self.rows(coarse_plays, coarse=True)
        fine = self.rows(fine_plays)
        theta, _ = slopes.hold_unreached(coarse.plays, theta)
        if settings.loss == "huber":
            loss = huber_loss(_residuals(slopes, coarse, theta))
        else:
            loss = Loss("l2")
        refinement, joint_run = None, (0, True)
        if settings.refine:
            theta, refinement = _refine(slopes, coarse, fine, theta, lower, upper, settings,
                                        loss, stage_report, self.polish)
            if settings.loss == "huber" and self.polish:
                theta, loss, more, converged = _rescale_huber(slopes, fine, theta, lower,
                                                              upper, loss, settings)
                residuals = _residuals(slopes, fine, theta)
                refinement = replace(
                    refinement, final_rms=float(np.sqrt(np.mean(residuals**2))),
                    iterations=refinement.iterations + more,
                    converged=refinement.converged if converged is None else converged)
            if self.method == "optimize":
                stage_report("joint refinement", 0, 1)
                joint = JointLayout(settings.play_order, settings.deadzone_order,
                                    self.logs[0].fitted_input, self.logs[0].fine_rows,
                                    sampled=self.fine_input)
                joint_lower, joint_upper = joint.bounds(settings.epsilon, MINIMUM_GAP)
                start = np.clip(joint.pack(theta, play_thresholds, deadzone_thresholds),
                                joint_lower, joint_upper)
                evaluate = joint_objective(joint, fine.target, loss, self.admissible,
                                           row_scale=fine.row_scale)
                joint_theta = None
                if self.admissible(joint.unpack(start)[1]):  # clipping can push r_N out
                    joint_theta, iterations, converged = bounded_levenberg_marquardt(
                        evaluate, start, joint_lower, joint_upper, settings.max_iterations)
                    joint_run = (iterations, converged)
                # against the slopes refined at the searched thresholds themselves (``start``
                # may have been clipped to the increment bounds)
                if joint_theta is not None and evaluate(joint_theta, False)[0] <= \
                        _objective(slopes, fine, loss)(theta, False)[0]:
                    theta, play_thresholds, deadzone_thresholds = joint.unpack(joint_theta)
                    slopes = SlopeLayout(settings.play_order, settings.deadzone_order,
                                         deadzone_thresholds)
                    fine = self.rows(play_bank_sampled(self.fine_input, play_thresholds))
                stage_report("joint refinement", 1, 1)
        fitted = _Fitted(slopes=slopes, theta=theta, play_thresholds=play_thresholds,
                         deadzone_thresholds=deadzone_thresholds, fine=fine, status=status,
                         refinement=refinement, loss=loss, joint_run=joint_run,
                         offset_shifts=np.zeros(len(self.logs)))
        return self.polish_offsets(fitted)

    def start(self, fitted: "_Fitted", search: Optional[ThresholdSearch]) -> StartFit:
        """The record of a fit kept as a start (not evaluated on the logs)."""
        # (its slopes at their bound are not the model's: what is built on it checks its own)
        _, fit_warnings = self.fitted_warnings(fitted, at_bound=False)
        return StartFit(self.settings, fitted.status, fitted.refinement, search,
                        tuple(self.warnings + fit_warnings), tuple(self.lag_warnings()))

    def fitted_warnings(self, fitted: "_Fitted", at_bound: bool = True) -> tuple:
        """(theta with the slopes no sample reaches held, what the fit has to say about
        itself: the QP's status, refinements stopped early, slopes unreached or, with
        ``at_bound``, at their bound)."""
        settings, warnings = self.settings, []
        slopes, theta, fine = fitted.slopes, fitted.theta, fitted.fine
        status, refinement = fitted.status, fitted.refinement
        lower, upper = slopes.bounds(settings.epsilon)
        if status != "optimal":
            warnings.append(f"the QP was solved only to status {status}")
        if refinement is not None and not refinement.converged and self.polish:
            warnings.append(
                f"the refinement stopped at max_iterations = {settings.max_iterations} before "
                "converging"
            )
        if not fitted.joint_run[1]:
            warnings.append(
                f"the joint refinement of thresholds and weights stopped at max_iterations "
                f"= {settings.max_iterations} before converging")
        theta, unreached = slopes.hold_unreached(fine.plays, theta)
        if unreached:
            breaks = ", ".join(f"{self.output_scale * b:g}" for b in unreached)
            warnings.append(
                f"no sample reaches beyond the dead-zone breakpoint(s) {breaks} (output units "
                "relative to the offset): the slopes there copy their inner neighbour's"
            )
        bounded = at_bound_warning(slopes.names, theta[:-1], lower[:-1], upper[:-1],
                                   settings.epsilon)
        if at_bound and bounded:
            warnings.append(bounded)
        return theta, warnings

    def result(self, fitted: "_Fitted", search: Optional[ThresholdSearch]) -> IdentificationResult:
        """The model in the log's units, its metrics on every sample after the warm-up, the
        glitches and every warning."""
        settings, slopes, status = self.settings, fitted.slopes, fitted.status
        theta, fitted_warnings = self.fitted_warnings(fitted)
        warnings = self.warnings + fitted_warnings + self.lag_warnings()
        refinement = fitted.refinement
        play_weights, inverse_weights, sigma = slopes.to_weights(theta)
        # thresholds the user gave and nothing moved are kept exactly, not rescaled with
        # round-off
        kept = self.method != "optimize"
        model_play_thresholds = (np.array(settings.play_thresholds)
                                 if kept and settings.play_thresholds is not None
                                 else fitted.play_thresholds * self.input_scale)
        model_deadzone_thresholds = (np.array(settings.deadzone_thresholds)
                                     if kept and settings.deadzone_thresholds is not None
                                     else fitted.deadzone_thresholds * self.output_scale)
        inverse_so = Superposition(model_deadzone_thresholds, inverse_weights)
        model = MPIM(
            play=PrandtlIshlinskii(model_play_thresholds,
                                   play_weights * self.output_scale / self.input_scale),
            deadzone=inverse_so.inverse(),
            offset=self.output_center + self.output_scale * sigma,
            input_offset=self.input_offset,
        )
        if not model.is_invertible():
            raise SolverError("identification produced a non-invertible model")
        offsets = (self.output_center + self.output_scale * (sigma + fitted.offset_shifts)
                   + self.aligned)
        per_log = []
        for log, offset in zip(self.logs, offsets):
            log_model = replace(model, offset=float(offset)) if self.per_log_offsets else model
            predicted = log.through_lag(log_model.predict(log.current))
            per_log.append(LogFit.of(log, predicted,
                                     float(offset) if self.per_log_offsets else None))
        if len(self.logs) == 1:
            log, only = self.logs[0], per_log[0]
            glitches = find_glitches(log.time, log.measured, only.predicted,
                                     start=log.warmup,
                                     scale_rows=slice(log.warmup, log.n, self.fit_stride))
            return IdentificationResult(
                model=model, fit=only.fit, predicted=only.predicted,
                warmup_samples=only.warmup_samples, warmup_s=only.warmup_s, solver="CLARABEL",
                status=status, refinement=refinement, settings=settings,
                warnings=tuple(warnings), threshold_search=search, glitches=glitches)
        fit, glitches = pooled_fit(self.logs, per_log, self.fit_stride)
        return IdentificationResult(
            model=model, fit=fit,
            predicted=np.concatenate([entry.predicted for entry in per_log]),
            warmup_samples=per_log[0].warmup_samples, warmup_s=per_log[0].warmup_s,
            solver="CLARABEL", status=status, refinement=refinement, settings=settings,
            warnings=tuple(warnings), threshold_search=search, glitches=glitches,
            logs=tuple(per_log))


def at_bound_warning(names, slopes, lower, upper, epsilon: float) -> Optional[str]:
    """The warning for the slopes (named ``names``) that sit at their bound [lower, upper],
    or None."""
    at_bound = np.isclose(slopes, lower, rtol=1e-6) | np.isclose(slopes, upper, rtol=1e-6)
    if not at_bound.any():
        return None
    listed = ", ".join(name for name, bound in zip(names, at_bound) if bound)
    return (f"slope(s) {listed} sit at their bound (epsilon = {epsilon:g}, normalized): the "
            "characteristic is nearly flat or steep there, and the compensator's gain reaches "
            "1/epsilon of the nominal")


def pooled_fit(logs, per_log, fit_stride: int) -> tuple:
    """(FitMetrics, Glitches) of several fitted logs: the metrics over all their samples after
    their warm-ups together, the glitches by sample of the logs one after the other (every
    ``fit_stride``-th row sets their scale, as in the fit)."""
    measured = np.concatenate([log.measured[log.warmup:] for log in logs])
    predicted = np.concatenate([entry.predicted[entry.warmup_samples:] for entry in per_log])
    times = np.concatenate([log.time[log.warmup:] for log in logs])
    glitches = find_glitches(times, measured, predicted, start=0,
                             scale_rows=slice(0, measured.size, fit_stride))
    return fit_metrics(measured, predicted), glitches


def _search_and_refine(problem: _Problem):
    """Stage 1 under optimize: the threshold search (variable projection on the QP), then
    stages 2-4 from each run's best, the best refined one kept. Returns (fitted, search)."""
    settings, report = problem.settings, problem.report
    # the Nelder-Mead runs are independent: side by side on the cores (threads: the QP's and
    # the play bank's kernels release the GIL), collected in run order
    with ThreadPoolExecutor(max_workers=search_workers(_OPTIMIZE_RESTARTS)) as pool:
        outcome = search_thresholds(
            problem.qp_rms, problem.starts, settings.play_order, settings.deadzone_order,
            settings.threshold_evaluations, settings.seed,
            lambda done, total: report("threshold search", done, total),
            restarts=_OPTIMIZE_RESTARTS, run_map=pool.map,
        )
    if not np.isfinite(outcome.start_cost):
        raise SolverError("the identification QP failed at the start thresholds")
    # the search ranks by the QP's error; every run's best is refined (the refinement can
    # reorder them) and the best refined one is kept. The refinements are independent: they
    # run side by side on the cores and are collected in the runs' order
    refined = []
    total = len(outcome.candidates)
    report("refining the best thresholds", 0, total)

    def refine(candidate):
        play_start, deadzone_start, _ = candidate
        return problem.fit_at(play_start, deadzone_start, lambda stage, done, total: None)

    with ThreadPoolExecutor(max_workers=search_workers(total)) as pool:
        for index, fitted in enumerate(pool.map(refine, outcome.candidates), start=1):
            refined.append(fitted)
            report("refining the best thresholds", index, total)
    # compared under one loss (each Huber threshold was re-estimated on its own residuals)
    common = refined[0].loss
    fitted = min(refined, key=lambda candidate: _objective(
        candidate.slopes, candidate.fine, common)(candidate.theta, False)[0])
    search = ThresholdSearch(outcome.evaluations, outcome.start_cost, outcome.cost,
                             *fitted.joint_run, candidates=total)
    return fitted, search


#: rounds of re-estimating Huber's threshold from the refined residuals
_HUBER_ROUNDS = 3


def rescale_huber(weighted_residuals, objective, theta, lower, upper, loss: Loss,
                  max_iterations: int):
    """Re-estimate Huber's threshold from the refined model's residuals and refine again, while
    it shrinks by more than 10 %: the QP's residuals, which set the first threshold, are
    widened by the very glitches the loss is meant to ignore.

    ``weighted_residuals(theta)`` gives the rows' weighted residuals, ``objective(loss)`` the
    refinement's objective under a loss. Returns (theta, loss, iterations, converged): the
    iterations of the rounds refined again, and whether the last of them converged (None
    when none was)."""
    iterations, converged = 0, None
    for _ in range(_HUBER_ROUNDS):
        rescaled = huber_loss(weighted_residuals(theta))
        if not rescaled.threshold < 0.9 * loss.threshold:
            break
        loss = rescaled
        theta, more, converged = bounded_levenberg_marquardt(objective(loss), theta, lower,
                                                             upper, max_iterations)
        iterations += more
    return theta, loss, iterations, converged


def _rescale_huber(slopes, fine, theta, lower, upper, loss, settings):
    """:func:`rescale_huber` of the slopes on the fit rows."""
    return rescale_huber(lambda values: _residuals(slopes, fine, values),
                         lambda rescaled: _objective(slopes, fine, rescaled), theta, lower,
                         upper, loss, settings.max_iterations)


def _refine(slopes, coarse, fine, theta_qp, lower, upper, settings, loss, report,
            polish_best: bool = True):
    """Multi-start output-error refinement at fixed thresholds; returns (theta,
    RefinementReport).

    ``coarse`` and ``fine`` are :class:`_Rows`: the starts run on the coarse rows, the best
    is polished on the fine rows (the same arrays when the log is short). Without
    ``polish_best`` the best screened start is kept as it is (a start for a refinement that
    follows).
    """
    rng = np.random.default_rng(settings.seed)
    starts = [theta_qp]
    linear = theta_qp.copy()
    linear[slopes.n_play : -1] = 1.0
    starts.append(linear)
    while len(starts) < settings.refine_starts:
        perturbed = theta_qp.copy()
        perturbed[:-1] *= np.exp(rng.normal(scale=0.5, size=theta_qp.size - 1))
        starts.append(perturbed)
    starts = starts[: settings.refine_starts]
    on_coarse = _objective(slopes, coarse, loss)
    on_fine = _objective(slopes, fine, loss)

    def rms(residuals):
        return float(np.sqrt(np.mean(residuals**2)))

    polish = polish_best and fine.target.size != coarse.target.size
    total = len(starts) + (1 if polish else 0)

    def screen(start):
        theta, iterations, converged = bounded_levenberg_marquardt(
            on_coarse, start, lower, upper, min(_SCREEN_ITERATIONS, settings.max_iterations))
        return on_coarse(theta, False)[0], theta, iterations, converged

    # every start is screened for a few iterations on the coarse rows (two at a time: their
    # kernels release the GIL), and only the best goes on to convergence: on the fit rows when
    # the log is long, else on the same rows. The best is chosen in start order, so the result
    # does not depend on which thread finishes first.
    report("refinement", 0, total)
    with ThreadPoolExecutor(max_workers=2) as pool:
        outcomes = []
        for index, outcome in enumerate(pool.map(screen, starts), start=1):
            outcomes.append(outcome)
            report("refinement", index, total)
    best = min(range(len(outcomes)), key=lambda index: outcomes[index][0])
    _, theta, iterations, converged = outcomes[best]
    if polish:
        report("refinement", len(starts), total)
        theta, more, converged = bounded_levenberg_marquardt(
            on_fine, theta, lower, upper, settings.max_iterations)
        iterations += more
    elif not converged and polish_best:
        theta, more, converged = bounded_levenberg_marquardt(
            on_coarse, theta, lower, upper, settings.max_iterations - iterations)
        iterations += more
    report("refinement", total, total)
    # the weighted residuals on the fine rows give both the loss (on_fine's) and the rms
    qp_residuals = _residuals(slopes, fine, theta_qp)
    residuals = _residuals(slopes, fine, theta)
    kept_qp = loss.cost(residuals) > loss.cost(qp_residuals)
    if kept_qp:
        theta, iterations, residuals = theta_qp, 0, qp_residuals
    return theta, RefinementReport(
        starts=len(starts),
        samples=int(fine.target.size),
        iterations=iterations,
        initial_rms=rms(qp_residuals),
        final_rms=rms(residuals),
        converged=converged,
        kept_qp_solution=kept_qp,
    )
