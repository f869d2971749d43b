"""The ``fit`` block of a model file (:class:`FitBlock`) and the blocks of how the fit ran: the
refinement, the threshold search and the glitches found in its residual.

The held-out checks (``fit.validation``, ``fit.orders``) are in
:mod:`~msmatool.formats.modelfile.validation_blocks`; keys a block does not declare (a family's
``fit.family``, the per-log fits ``fit.logs``, ``fit.offsets``, ``fit.log_weighting``) are kept
in its ``extra`` and written back as they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Optional

from msmatool.formats.modelfile.typed_block import TypedBlock, block_key, block_of, list_of
from msmatool.formats.modelfile.validation_blocks import OrdersBlock, ValidationBlock
from msmatool.formats.modelfile.value_checks import (
    duration, flag, integer, nonnegative, number_range, real, text,
)


@dataclass(frozen=True, eq=False, repr=False)
class RefinementBlock(TypedBlock):
    """``fit.refinement``: what the output-error refinement did
    (:class:`~msmatool.hysteresis.identification.RefinementReport`). Every attribute may be None
    (the key is absent); ``initial_rms`` and ``final_rms`` are normalized."""

    PATH: ClassVar[str] = "fit.refinement"
    starts: Optional[int] = block_key(integer)
    samples: Optional[int] = block_key(integer)
    iterations: Optional[int] = block_key(integer)
    initial_rms: Optional[float] = block_key(real)
    final_rms: Optional[float] = block_key(real)
    converged: Optional[bool] = block_key(flag)
    kept_qp_solution: Optional[bool] = block_key(flag)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class ThresholdSearchBlock(TypedBlock):
    """``fit.threshold_search``: what ``--thresholds optimize`` did
    (:class:`~msmatool.hysteresis.identification.ThresholdSearch`); None where absent."""

    PATH: ClassVar[str] = "fit.threshold_search"
    evaluations: Optional[int] = block_key(integer)
    start_rms: Optional[float] = block_key(real)
    best_rms: Optional[float] = block_key(real)
    joint_iterations: Optional[int] = block_key(integer)
    joint_converged: Optional[bool] = block_key(flag)
    candidates: Optional[int] = block_key(integer)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class GlitchBlock(TypedBlock):
    """One entry of ``fit.glitches.samples``: a sample (0-based index in the log) at ``time_s``
    (s) whose residual measured - predicted (output units) is beyond the glitch threshold."""

    PATH: ClassVar[str] = "fit.glitches.samples[]"
    sample: Optional[int] = block_key(integer)
    time_s: Optional[float] = block_key(real)
    measured: Optional[float] = block_key(real)
    residual: Optional[float] = block_key(real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class GlitchesBlock(TypedBlock):
    """``fit.glitches`` (:class:`~msmatool.hysteresis.identification.Glitches`): the robust scale and
    threshold (output units), how many samples are beyond it and the first of them."""

    PATH: ClassVar[str] = "fit.glitches"
    robust_scale: Optional[float] = block_key(real)
    threshold: Optional[float] = block_key(real)
    count: Optional[int] = block_key(integer)
    samples: Optional[tuple] = block_key(list_of(block_of(GlitchBlock)))
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class FitBlock(TypedBlock):
    """A model file's ``fit`` block: the identification metrics and how they were obtained.

    Built by :func:`identified_document` from
    :meth:`~msmatool.hysteresis.identification.IdentificationResult.fit_dict`, the identified input
    and output ranges and the validation and order blocks; read back by :meth:`from_dict`,
    which checks every key's type. Every attribute is None when the file has no such key (a
    file without a fit block reads as ``FitBlock()``). The block also reads as its JSON object
    (``fit["nrmse_percent"]``, ``dict(fit)``: a read-only mapping); new code reads attributes.

    Attributes
    ----------
    samples : int or None
        Samples after the warm-up, the metrics' samples.
    warmup_s : float or None
        Seconds excluded from the fit and the metrics (finite, >= 0).
    max_error_percent_of_peak, max_error_percent_of_range, rms_error, nrmse_percent,
    fit_percent : float or None
        As in :class:`~msmatool.hysteresis.metrics.FitMetrics` (rms_error in output units).
    solver, status : str or None
        The QP solver and its final status.
    thresholds : str or None
        How the thresholds were placed (``uniform``, ``quantile``, ``optimize``).
    loss : str or None
        The refinement's loss (with a refinement only).
    refinement : RefinementBlock or None
    threshold_search : ThresholdSearchBlock or None
    glitches : GlitchesBlock or None
    input_range, output_range : (low, high) or None
        Of the fitted samples, input and output units.
    noise_rms : float or None
        The sensor noise in the fit's residual (the rms of its white part), output units: what
        a plant built from this model adds to its output.
    validation : ValidationBlock or None
    orders : OrdersBlock or None
    extra : dict
        Keys this version does not know, written back unchanged.
    """

    PATH: ClassVar[str] = "fit"
    samples: Optional[int] = block_key(integer)
    warmup_s: Optional[float] = block_key(duration)
    max_error_percent_of_peak: Optional[float] = block_key(real)
    max_error_percent_of_range: Optional[float] = block_key(real)
    rms_error: Optional[float] = block_key(real)
    nrmse_percent: Optional[float] = block_key(real)
    fit_percent: Optional[float] = block_key(real)
    solver: Optional[str] = block_key(text)
    status: Optional[str] = block_key(text)
    thresholds: Optional[str] = block_key(text)
    loss: Optional[str] = block_key(text)
    refinement: Optional[RefinementBlock] = block_key(block_of(RefinementBlock))
    threshold_search: Optional[ThresholdSearchBlock] = block_key(block_of(ThresholdSearchBlock))
    glitches: Optional[GlitchesBlock] = block_key(block_of(GlitchesBlock))
    input_range: Optional[tuple] = block_key(number_range)
    output_range: Optional[tuple] = block_key(number_range)
    noise_rms: Optional[float] = block_key(nonnegative)
    validation: Optional[ValidationBlock] = block_key(block_of(ValidationBlock))
    orders: Optional[OrdersBlock] = block_key(block_of(OrdersBlock))
    extra: dict = field(default_factory=dict)
