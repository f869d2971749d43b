"""What the user of an identification chooses: IdentificationSettings and the choices it names.

Never what is learned: the fitted model and what the fit did are in
:mod:`~msmatool.hysteresis.identification.result_types`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable, Optional, Union

import numpy as np

from msmatool.errors import ConfigError
from msmatool.hysteresis.lagged import check_bandwidth
from msmatool.hysteresis.thresholds import THRESHOLD_METHODS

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


@dataclass(frozen=True)
class IdentificationSettings:
    """Settings of :func:`~msmatool.hysteresis.identification.identify` (what the user
    chooses, never what is learned).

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
        ``optimize`` search's own QP solves use neither
        (:class:`~msmatool.hysteresis.identification.qp_slope_box.SlopeBoxQP`).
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
