"""What an identification returns: the result, each log's share, the records of its stages.

:class:`IdentificationResult` is the model with its fit; :class:`PerLogMetrics` one log's share
of a fit of several logs; :class:`ScreenedStart` the record of a fit kept only as the start
of a further refinement (the temperature family's); :class:`RefinementReport` and
:class:`ThresholdSearch` what the refinement and the ``optimize`` search did.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

from msmatool.hysteresis.identification.fit_settings import IdentificationSettings
from msmatool.hysteresis.identification.glitches import Glitches
from msmatool.hysteresis.lagged import BandwidthSearch
from msmatool.hysteresis.metrics import FitMetrics, fit_metrics
from msmatool.hysteresis.mpim import MPIM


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


def fit_block(fit: FitMetrics, warmup_s: float) -> dict:
    """The start of a model file's fit block (or of one log's entry): samples, warm-up, then
    the metrics."""
    out = {"samples": fit.samples, "warmup_s": warmup_s}
    out.update({k: v for k, v in fit.to_dict().items() if k != "samples"})
    return out


@dataclass(frozen=True, eq=False)
class PerLogMetrics:
    """One log's share of an identification from several logs (or of a family's): its name,
    metrics, prediction, warm-up and own offset.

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
    def of(cls, log, predicted: np.ndarray, offset: Optional[float] = None) -> "PerLogMetrics":
        """A fitted log's share: ``predicted`` scored on its samples after its warm-up (``log``
        a :class:`~msmatool.hysteresis.identification.prepared_log.PreparedLog`)."""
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
    logs : tuple of PerLogMetrics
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


@dataclass(frozen=True, eq=False)
class ScreenedStart:
    """What the fit of one model to every log did, where it is the start of a further
    refinement (the temperature family's): not a model to use. Its refinement's starts were
    screened on the coarse rows and the best kept as it is (polished only under ``optimize``,
    where the candidates are ranked by their refined fit).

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
