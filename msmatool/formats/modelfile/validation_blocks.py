"""The held-out checks in a model file's ``fit`` block: ``fit.validation`` (the metrics on
samples not fitted) and ``fit.orders`` (every (N, L) ``--orders auto`` tried, and the one kept).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Optional

from msmatool.formats.modelfile.typed_block import TypedBlock, block_key, block_of, list_of
from msmatool.formats.modelfile.value_checks import integer, real, text


@dataclass(frozen=True, eq=False, repr=False)
class ValidationBlock(TypedBlock):
    """``fit.validation`` (:meth:`~msmatool.hysteresis.validation.Validation.to_dict`): the
    metrics of the model on held-out samples and where they come from.

    Attributes
    ----------
    kind : {"log", "split"} or None
    source : str or None
        The validation log's name.
    samples : int or None
    start_s : float or None
        The first sample compared (s from the log's start).
    split : float or None
        The fraction fitted, for a split.
    max_error_percent_of_peak, max_error_percent_of_range, rms_error, nrmse_percent,
    fit_percent : float or None
        As in :class:`~msmatool.hysteresis.metrics.FitMetrics` (rms_error in output units).
    mean_error, nrmse_without_mean_error_percent : float or None
    extra : dict
        Keys this version does not know.
    """

    PATH: ClassVar[str] = "fit.validation"
    kind: Optional[str] = block_key(text)
    source: Optional[str] = block_key(text)
    samples: Optional[int] = block_key(integer)
    start_s: Optional[float] = block_key(real)
    split: Optional[float] = block_key(real)
    max_error_percent_of_peak: Optional[float] = block_key(real)
    max_error_percent_of_range: Optional[float] = block_key(real)
    rms_error: Optional[float] = block_key(real)
    nrmse_percent: Optional[float] = block_key(real)
    fit_percent: Optional[float] = block_key(real)
    mean_error: Optional[float] = block_key(real)
    nrmse_without_mean_error_percent: Optional[float] = block_key(real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class ChosenOrdersBlock(TypedBlock):
    """``fit.orders.chosen``: the orders N (plays) and L (dead zones per side) kept."""

    PATH: ClassVar[str] = "fit.orders.chosen"
    play_order: Optional[int] = block_key(integer)
    deadzone_order: Optional[int] = block_key(integer)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class OrderCandidateBlock(TypedBlock):
    """One entry of ``fit.orders.candidates``
    (:class:`~msmatool.hysteresis.validation.OrderCandidate`): nrmse in % of the range."""

    PATH: ClassVar[str] = "fit.orders.candidates[]"
    play_order: Optional[int] = block_key(integer)
    deadzone_order: Optional[int] = block_key(integer)
    parameters: Optional[int] = block_key(integer)
    fit_nrmse_percent: Optional[float] = block_key(real)
    validation_nrmse_percent: Optional[float] = block_key(real)
    score: Optional[float] = block_key(real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class SkippedOrderBlock(TypedBlock):
    """One entry of ``fit.orders.skipped``: orders not tried, and why."""

    PATH: ClassVar[str] = "fit.orders.skipped[]"
    play_order: Optional[int] = block_key(integer)
    deadzone_order: Optional[int] = block_key(integer)
    reason: Optional[str] = block_key(text)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class OrdersBlock(TypedBlock):
    """``fit.orders`` (:meth:`~msmatool.hysteresis.validation.OrderSelection.to_dict`): every
    (N, L) ``--orders auto`` tried, the penalty of its score and the orders chosen.

    Attributes
    ----------
    penalty_per_parameter : float or None
    chosen : ChosenOrdersBlock or None
    candidates : tuple of OrderCandidateBlock, or None
    skipped : tuple of SkippedOrderBlock, or None
    extra : dict
    """

    PATH: ClassVar[str] = "fit.orders"
    penalty_per_parameter: Optional[float] = block_key(real)
    chosen: Optional[ChosenOrdersBlock] = block_key(block_of(ChosenOrdersBlock))
    candidates: Optional[tuple] = block_key(list_of(block_of(OrderCandidateBlock)))
    skipped: Optional[tuple] = block_key(list_of(block_of(SkippedOrderBlock)))
    extra: dict = field(default_factory=dict)
