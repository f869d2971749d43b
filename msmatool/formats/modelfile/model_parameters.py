"""Versioned JSON model files (``"schema": "msmatool.mpim/2"``), never pickle (docs/design.md §6).

A model file carries the forward MPIM, its analytic inverse, the fit metrics, units and
provenance. Reading one checks the schema, rebuilds the model from the forward parameters and
checks that the stored inverse still matches the analytic one (a hand-edited forward model with
a stale inverse is refused rather than used).

**Schemas.** Files are written as ``msmatool.mpim/2``; files of ``msmatool.mpim/1`` (which
hold a single model, in the same layout as a single model of version 2) are still read. A
version 2 file holds either a single model or a temperature family
(:class:`~msmatool.hysteresis.family.MPIMFamily`, docs/design.md §7).

**A single model** (both versions)::

    "units":        {"input": "A", "output": "um"}
    "input_offset": i_0                               (input units)
    "play":         {"thresholds": (N+1,), "weights": (N+1,), "initial_state": (N+1,)}
    "deadzone":     {"thresholds": (2L+1,), "weights": (2L+1,)}
    "offset":       sigma                             (output units)
    "inverse":      {"deadzone": {"thresholds", "weights"},
                     "play": {"thresholds", "weights", "initial_state"}}

**A family** of K >= 2 knots (version 2 only) is marked by a ``family`` block; what the knots
share keeps its single-model place and shape, what each knot has becomes one entry per knot, in
the order of ``family.temperatures_c``::

    "family":       {"temperatures_c": (K,) strictly increasing, "temperature_unit": "C"}
    "units", "input_offset"                           shared, as for a single model
    "play":         {"thresholds": (N+1,) shared, "initial_state": (N+1,) shared,
                     "weights": K lists of N+1}
    "deadzone":     {"thresholds": (2L+1,) shared, "weights": K lists of 2L+1}
    "offset":       K numbers
    "inverse":      {"knots": K objects {"temperature_c": T_k, "deadzone": {...},
                                         "play": {...}}}

each entry of ``inverse.knots`` being the analytic inverse of the model at that knot, in the
layout of a single model's ``inverse`` block (checked on reading like one). Between the knots
a reader interpolates the weights and the offset linearly, and holds the nearest knot's outside
them; every interpolated model is invertible when the knots are (docs/design.md §7).

Both layouts share the ``fit`` and ``provenance`` blocks and keep further top-level blocks
(e.g. ``dynamics``) when a file is rewritten. Commands that need a single model call
:func:`require_single`, which refuses a family with one line saying so.

The fit block is typed (:class:`FitBlock`, with its :class:`ValidationBlock`,
:class:`OrdersBlock`, :class:`RefinementBlock`, :class:`ThresholdSearchBlock` and
:class:`GlitchesBlock`): every key is checked when the file is read, so a hand-edited value of
the wrong type fails there, naming the key, and no consumer checks types again.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from datetime import datetime, timezone
from math import isfinite
from pathlib import Path
from typing import ClassVar, Optional

import numpy as np

from msmatool import __version__
from msmatool.errors import DataError, ModelError
from msmatool.hysteresis.family import MIN_KNOTS, MPIMFamily
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

#: the schema files are written with
SCHEMA = "msmatool.mpim/2"
#: the first schema, single models only: still read
SCHEMA_V1 = "msmatool.mpim/1"
#: every schema this version reads
READABLE_SCHEMAS = (SCHEMA_V1, SCHEMA)
#: the unit of a family's knot temperatures (``family.temperature_unit``)
TEMPERATURE_UNIT = "C"
_INVERSE_TOLERANCE = 1e-9


# --------------------------------------------------------------------------- the fit block


def _shown(value) -> str:
    """A value for a message: its repr, cut short (a hand-edited value may be a list nested
    1000 levels deep, or an integer of 400 digits)."""
    return _SHORT_REPR.repr(value)


def _short_repr():
    import reprlib

    short = reprlib.Repr()
    short.maxlevel, short.maxlist, short.maxdict = 2, 4, 3
    short.maxstring, short.maxlong, short.maxother = 40, 24, 40
    return short


_SHORT_REPR = _short_repr()


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _python(value):
    """A numpy scalar as the Python number it holds (anything else as it is)."""
    return value.item() if isinstance(value, np.generic) else value


def _integer(value, where: str) -> int:
    value = _python(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelError(f"'{where}' must be an integer, got {_shown(value)}")
    return value


def _finite(value) -> bool:
    """A finite number within double precision (a JSON integer may exceed it)."""
    try:
        return isfinite(value)
    except OverflowError:
        return False


def _real(value, where: str) -> float:
    """A number as it is (an int stays an int, so a rewritten file keeps its bytes)."""
    value = _python(value)
    if not _is_number(value) or not _finite(value):
        raise ModelError(f"'{where}' must be a finite number, got {_shown(value)}")
    return value


def _duration(value, where: str) -> float:
    value = _python(value)
    if not _is_number(value) or not _finite(value) or value < 0:
        raise ModelError(f"'{where}' must be a finite number of seconds >= 0, got {_shown(value)}")
    return value


def _nonnegative(value, where: str) -> float:
    value = _python(value)
    if not _is_number(value) or not _finite(value) or value < 0:
        raise ModelError(f"'{where}' must be a finite number >= 0, got {_shown(value)}")
    return value


def _text(value, where: str) -> str:
    if not isinstance(value, str):
        raise ModelError(f"'{where}' must be a string, got {_shown(value)}")
    return value


def _flag(value, where: str) -> bool:
    value = _python(value)
    if not isinstance(value, bool):
        raise ModelError(f"'{where}' must be true or false, got {_shown(value)}")
    return value


def _range(value, where: str) -> tuple:
    if isinstance(value, (list, tuple)):
        value = [_python(v) for v in value]
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(_is_number(v) and _finite(v) for v in value) or value[0] > value[1]):
        raise ModelError(f"'{where}' must be two finite numbers [low, high] with low <= high, "
                         f"got {_shown(value)}")
    return tuple(value)


def _block(kind):
    def parse(value, where: str):
        return value if isinstance(value, kind) else kind.from_dict(value, where)
    return parse


def _list_of(parse_item):
    def parse(value, where: str) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise ModelError(f"'{where}' must be a list, got {_shown(value)}")
        return tuple(parse_item(item, f"{where}[{index}]") for index, item in enumerate(value))
    return parse


def _key(parse):
    """A block's key, checked by ``parse(value, where)`` when read; None when absent."""
    return field(default=None, metadata={"parse": parse})


def _json_value(value):
    if isinstance(value, _Block):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_json_value(item) for item in value]
    return value


class _Block(Mapping):
    """A typed JSON object of a model file.

    Subclasses are frozen dataclasses whose fields are the object's keys, in the order they
    are written, each declared with :func:`_key` (None: the key is absent), and a last field
    ``extra``: the keys the class does not know, kept so that rewriting a file loses nothing.
    The block also reads like its JSON object (a read-only :class:`~collections.abc.Mapping`:
    ``block["key"]`` is ``block.to_dict()["key"]``, a fresh copy).
    """

    #: where the block sits in a model file, for the messages of :meth:`from_dict`
    PATH: ClassVar[str] = ""

    def __post_init__(self):
        for name, parse in self._parsers().items():
            value = getattr(self, name)
            if value is not None:  # a block built directly is checked as one read from a file
                object.__setattr__(self, name, parse(value, f"{self.PATH}.{name}"))
        if not isinstance(self.extra, Mapping):
            raise ModelError(f"'{self.PATH}': extra must be a mapping, got {_shown(self.extra)}")
        known = set(self._parsers())
        clash = sorted(key for key in self.extra if key in known)
        if clash:
            raise ModelError(f"'{self.PATH}': extra repeats the typed key(s) {', '.join(clash)}")
        object.__setattr__(self, "extra", {str(k): _plain(v) for k, v in self.extra.items()})

    @classmethod
    def _parsers(cls) -> dict:
        return {f.name: f.metadata["parse"] for f in fields(cls) if "parse" in f.metadata}

    @classmethod
    def from_dict(cls, block, where: Optional[str] = None):
        """The block of a parsed model file, every known key's type checked.

        Parameters
        ----------
        block : mapping
            The JSON object (a dict, or a block: it reads as one).
        where : str, optional
            Its path in the file, for the messages (default: the class's ``PATH``).

        Raises
        ------
        ModelError
            ``block`` is not an object, or a key holds a value of the wrong type (the message
            names the key, e.g. ``'fit.validation.samples' must be an integer``).
        """
        where = cls.PATH if where is None else where
        if not isinstance(block, Mapping):
            raise ModelError(f"'{where}' must be an object, got {_shown(block)}")
        parsers = cls._parsers()
        values, extra = {}, {}
        for key, value in block.items():
            if key in parsers:
                values[key] = parsers[key](_plain(value), f"{where}.{key}")
            else:
                extra[str(key)] = value
        return cls(**values, extra=extra)

    def to_dict(self) -> dict:
        """The JSON object: the keys that are set, in file order, then the ``extra`` ones."""
        out = {name: _json_value(getattr(self, name)) for name in self._parsers()
               if getattr(self, name) is not None}
        out.update(_plain(self.extra))
        return out

    def __getitem__(self, key):
        return self.to_dict()[key]

    def __iter__(self):
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    def __repr__(self) -> str:
        shown = [f"{name}={getattr(self, name)!r}" for name in self._parsers()
                 if getattr(self, name) is not None]
        if self.extra:
            shown.append(f"extra={self.extra!r}")
        return f"{type(self).__name__}({', '.join(shown)})"


@dataclass(frozen=True, eq=False, repr=False)
class RefinementBlock(_Block):
    """``fit.refinement``: what the output-error refinement did
    (:class:`~msmatool.hysteresis.identify.RefinementReport`). Every attribute may be None
    (the key is absent); ``initial_rms`` and ``final_rms`` are normalized."""

    PATH: ClassVar[str] = "fit.refinement"
    starts: Optional[int] = _key(_integer)
    samples: Optional[int] = _key(_integer)
    iterations: Optional[int] = _key(_integer)
    initial_rms: Optional[float] = _key(_real)
    final_rms: Optional[float] = _key(_real)
    converged: Optional[bool] = _key(_flag)
    kept_qp_solution: Optional[bool] = _key(_flag)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class ThresholdSearchBlock(_Block):
    """``fit.threshold_search``: what ``--thresholds optimize`` did
    (:class:`~msmatool.hysteresis.identify.ThresholdSearch`); None where absent."""

    PATH: ClassVar[str] = "fit.threshold_search"
    evaluations: Optional[int] = _key(_integer)
    start_rms: Optional[float] = _key(_real)
    best_rms: Optional[float] = _key(_real)
    joint_iterations: Optional[int] = _key(_integer)
    joint_converged: Optional[bool] = _key(_flag)
    candidates: Optional[int] = _key(_integer)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class GlitchBlock(_Block):
    """One entry of ``fit.glitches.samples``: a sample (0-based index in the log) at ``time_s``
    (s) whose residual measured - predicted (output units) is beyond the glitch threshold."""

    PATH: ClassVar[str] = "fit.glitches.samples[]"
    sample: Optional[int] = _key(_integer)
    time_s: Optional[float] = _key(_real)
    measured: Optional[float] = _key(_real)
    residual: Optional[float] = _key(_real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class GlitchesBlock(_Block):
    """``fit.glitches`` (:class:`~msmatool.hysteresis.identify.Glitches`): the robust scale and
    threshold (output units), how many samples are beyond it and the first of them."""

    PATH: ClassVar[str] = "fit.glitches"
    robust_scale: Optional[float] = _key(_real)
    threshold: Optional[float] = _key(_real)
    count: Optional[int] = _key(_integer)
    samples: Optional[tuple] = _key(_list_of(_block(GlitchBlock)))
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class ValidationBlock(_Block):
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
    kind: Optional[str] = _key(_text)
    source: Optional[str] = _key(_text)
    samples: Optional[int] = _key(_integer)
    start_s: Optional[float] = _key(_real)
    split: Optional[float] = _key(_real)
    max_error_percent_of_peak: Optional[float] = _key(_real)
    max_error_percent_of_range: Optional[float] = _key(_real)
    rms_error: Optional[float] = _key(_real)
    nrmse_percent: Optional[float] = _key(_real)
    fit_percent: Optional[float] = _key(_real)
    mean_error: Optional[float] = _key(_real)
    nrmse_without_mean_error_percent: Optional[float] = _key(_real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class ChosenOrdersBlock(_Block):
    """``fit.orders.chosen``: the orders N (plays) and L (dead zones per side) kept."""

    PATH: ClassVar[str] = "fit.orders.chosen"
    play_order: Optional[int] = _key(_integer)
    deadzone_order: Optional[int] = _key(_integer)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class OrderCandidateBlock(_Block):
    """One entry of ``fit.orders.candidates``
    (:class:`~msmatool.hysteresis.validation.OrderCandidate`): nrmse in % of the range."""

    PATH: ClassVar[str] = "fit.orders.candidates[]"
    play_order: Optional[int] = _key(_integer)
    deadzone_order: Optional[int] = _key(_integer)
    parameters: Optional[int] = _key(_integer)
    fit_nrmse_percent: Optional[float] = _key(_real)
    validation_nrmse_percent: Optional[float] = _key(_real)
    score: Optional[float] = _key(_real)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class SkippedOrderBlock(_Block):
    """One entry of ``fit.orders.skipped``: orders not tried, and why."""

    PATH: ClassVar[str] = "fit.orders.skipped[]"
    play_order: Optional[int] = _key(_integer)
    deadzone_order: Optional[int] = _key(_integer)
    reason: Optional[str] = _key(_text)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class OrdersBlock(_Block):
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
    penalty_per_parameter: Optional[float] = _key(_real)
    chosen: Optional[ChosenOrdersBlock] = _key(_block(ChosenOrdersBlock))
    candidates: Optional[tuple] = _key(_list_of(_block(OrderCandidateBlock)))
    skipped: Optional[tuple] = _key(_list_of(_block(SkippedOrderBlock)))
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False, repr=False)
class FitBlock(_Block):
    """A model file's ``fit`` block: the identification metrics and how they were obtained.

    Built by :func:`identified_document` from
    :meth:`~msmatool.hysteresis.identify.IdentificationResult.fit_dict`, the identified input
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
    samples: Optional[int] = _key(_integer)
    warmup_s: Optional[float] = _key(_duration)
    max_error_percent_of_peak: Optional[float] = _key(_real)
    max_error_percent_of_range: Optional[float] = _key(_real)
    rms_error: Optional[float] = _key(_real)
    nrmse_percent: Optional[float] = _key(_real)
    fit_percent: Optional[float] = _key(_real)
    solver: Optional[str] = _key(_text)
    status: Optional[str] = _key(_text)
    thresholds: Optional[str] = _key(_text)
    loss: Optional[str] = _key(_text)
    refinement: Optional[RefinementBlock] = _key(_block(RefinementBlock))
    threshold_search: Optional[ThresholdSearchBlock] = _key(_block(ThresholdSearchBlock))
    glitches: Optional[GlitchesBlock] = _key(_block(GlitchesBlock))
    input_range: Optional[tuple] = _key(_range)
    output_range: Optional[tuple] = _key(_range)
    noise_rms: Optional[float] = _key(_nonnegative)
    validation: Optional[ValidationBlock] = _key(_block(ValidationBlock))
    orders: Optional[OrdersBlock] = _key(_block(OrdersBlock))
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class ModelDocument:
    """A model with everything its file says about it.

    Attributes
    ----------
    model : MPIM or MPIMFamily
        A single model, or a temperature family (``family`` block of a version 2 file).
    units : dict with "input" and "output"
    fit : FitBlock
        The identification metrics (may hold a ``validation`` block). A mapping given here
        (e.g. a plain dict) is read with :meth:`FitBlock.from_dict`.
    provenance : dict
        msmatool version, input SHA-256 (a list of them, one per knot, for a family identified
        from several logs), resolved configuration, creation time.
    extra : dict
        Further top-level blocks (e.g. ``dynamics``), kept so that rewriting a file loses nothing.
    """

    model: MPIM | MPIMFamily
    units: dict
    fit: FitBlock = field(default_factory=FitBlock)
    provenance: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.model, (MPIM, MPIMFamily)):
            raise ModelError(f"a model document holds an MPIM or an MPIMFamily, got "
                             f"{type(self.model).__name__}")
        if not isinstance(self.fit, FitBlock):
            object.__setattr__(self, "fit", FitBlock.from_dict(self.fit))

    @property
    def is_family(self) -> bool:
        """True when the document holds a temperature family."""
        return isinstance(self.model, MPIMFamily)

    def to_dict(self) -> dict:
        """The model file as JSON-ready data (schema :data:`SCHEMA`; layout in the module
        docstring)."""
        parameters = (_family_parameters(self.model) if self.is_family
                      else _single_parameters(self.model))
        document = {
            "schema": SCHEMA,
            **({"family": parameters.pop("family")} if self.is_family else {}),
            "units": dict(self.units),
            **parameters,
            "fit": self.fit.to_dict(),
            "provenance": _plain(self.provenance),
        }
        for key, value in self.extra.items():
            document.setdefault(key, _plain(value))
        return document

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def _inverse_block(model: MPIM) -> dict:
    """A single model's ``inverse`` block: its analytic inverse (3.2)–(3.4)."""
    inverse = model.inverse()
    return {
        "deadzone": {
            "thresholds": inverse.deadzone.thresholds.tolist(),
            "weights": inverse.deadzone.weights.tolist(),
        },
        "play": {
            "thresholds": inverse.play.thresholds.tolist(),
            "weights": inverse.play.weights.tolist(),
            "initial_state": inverse.play.initial_state.tolist(),
        },
    }


def _single_parameters(model: MPIM) -> dict:
    """The parameter keys of a single model's file, in file order."""
    return {
        "input_offset": model.input_offset,
        "play": {
            "thresholds": model.play.thresholds.tolist(),
            "weights": model.play.weights.tolist(),
            "initial_state": model.play.initial_state.tolist(),
        },
        "deadzone": {
            "thresholds": model.deadzone.thresholds.tolist(),
            "weights": model.deadzone.weights.tolist(),
        },
        "offset": model.offset,
        "inverse": _inverse_block(model),
    }


def _family_parameters(family: MPIMFamily) -> dict:
    """The ``family`` block and the parameter keys of a family's file, in file order."""
    knots = [family.knot(k) for k in range(family.knots)]
    return {
        "family": {"temperatures_c": family.temperatures_c.tolist(),
                   "temperature_unit": TEMPERATURE_UNIT},
        "input_offset": family.input_offset,
        "play": {
            "thresholds": family.play_thresholds.tolist(),
            "weights": family.play_weights.tolist(),
            "initial_state": family.initial_state.tolist(),
        },
        "deadzone": {
            "thresholds": family.deadzone_thresholds.tolist(),
            "weights": family.deadzone_weights.tolist(),
        },
        "offset": family.offsets.tolist(),
        "inverse": {"knots": [{"temperature_c": float(temperature), **_inverse_block(model)}
                              for temperature, model in zip(family.temperatures_c, knots)]},
    }


def knots_text(family: MPIMFamily) -> str:
    """The knots of a family for a message, e.g. ``3 knots at 22, 37, 52 °C``."""
    temperatures = ", ".join(f"{value:g}" for value in family.temperatures_c)
    return f"{family.knots} knots at {temperatures} °C"


def require_single(document: ModelDocument, command: str, source: str,
                   remedy: str = "a model file identified from one log") -> MPIM:
    """The document's single model, or a ModelError when it holds a temperature family.

    Parameters
    ----------
    document : ModelDocument
    command : str
        What needs the single model, for the message (e.g. ``"export-c"``).
    source : str
        How the message names the model file (its path).
    remedy : str
        What to give instead, completing "(give ...)".

    Returns
    -------
    MPIM

    Raises
    ------
    ModelError
        ``{source}: is a temperature family (3 knots at 22, 37, 52 °C); {command} needs a
        single model (give {remedy})``.
    """
    if isinstance(document.model, MPIMFamily):
        raise ModelError(f"{source}: is a temperature family ({knots_text(document.model)}); "
                         f"{command} needs a single model (give {remedy})")
    return document.model


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays become Python numbers and lists, mappings
    (and blocks) dicts."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def identified_document(result, log, units: dict, config: dict, validation=None,
                        orders=None, fitted_rows=slice(None),
                        noise_rms: Optional[float] = None) -> ModelDocument:
    """The model file of an identification: a single model, or a temperature family.

    Parameters
    ----------
    result : IdentificationResult or FamilyResult
        Its ``model`` is an MPIM or an MPIMFamily; its ``fit_dict()`` gives the fit block.
    log : msmatool.formats.logs.Signals, or a sequence of them
        The log it was identified from (roles ``input`` and ``output``), or the logs (of a
        model or a family identified from several).
    units : dict with "input" and "output"
    config : dict
        The resolved configuration, stored in the provenance.
    validation : msmatool.hysteresis.validation.Validation, optional
        Becomes the fit block's ``validation`` block.
    orders : msmatool.hysteresis.validation.OrderSelection, optional
        Becomes the fit block's ``orders`` block (every candidate tried).
    fitted_rows : slice, or a sequence of slices (one per log)
        The samples of each log the model was fitted on (the first part of a split): the
        ``input_range`` and ``output_range`` are theirs (over every log, for several).
    noise_rms : float, optional
        The sensor noise in the fit's residual (:func:`msmatool.hysteresis.noise.
        sensor_noise_rms`), output units.

    Returns
    -------
    ModelDocument
        Its provenance's ``input_sha256`` is the log's SHA-256, or the list of the logs', in
        their order.

    Raises
    ------
    ModelError
        No log, or a number of fitted-row slices that is not the number of logs.
    """
    several = isinstance(log, (list, tuple))
    logs = list(log) if several else [log]
    if not logs:
        raise ModelError("a model file needs the log (or logs) it was identified from")
    rows = (list(fitted_rows) if isinstance(fitted_rows, (list, tuple))
            else [fitted_rows] * len(logs))
    if len(rows) != len(logs):
        raise ModelError(f"{len(logs)} logs but {len(rows)} fitted-row slices")
    fit = result.fit_dict()
    for role in ("input", "output"):
        pieces = [signals.values[role][part] for signals, part in zip(logs, rows)]
        fit[f"{role}_range"] = [float(min(piece.min() for piece in pieces)),
                                float(max(piece.max() for piece in pieces))]
    if noise_rms is not None:
        fit["noise_rms"] = float(noise_rms)
    if validation is not None:
        fit["validation"] = validation.to_dict()
    if orders is not None:
        fit["orders"] = orders.to_dict()
    sha256 = [signals.sha256 for signals in logs] if several else log.sha256
    extra = {}
    bandwidth = result.settings.bandwidth_per_s
    if bandwidth is not None:
        search = result.bandwidth_search
        extra["dynamics"] = {
            "lambda": float(bandwidth), "unit": "1/s", "source": "identify",
            "input_sha256": sha256, QUASI_STATIC_KEY: True,
            "fit": {"chosen_by": "given" if search is None else "search",
                    **({} if search is None else {"search": search.to_dict()})}}
    return ModelDocument(model=result.model, units=units, fit=FitBlock.from_dict(fit),
                         provenance=provenance(sha256, config), extra=extra)


#: the dynamics block's flag of a model identified *through* its lag (``identify
#: --bandwidth-per-s``): the MPIM is the quasi-static characteristic, and the displacement it
#: predicts is its output through the lag. Without it (``msmatool dynamics`` on a model fitted
#: to the displacement itself) the MPIM predicts the displacement, and the lag is the plant's.
QUASI_STATIC_KEY = "quasi_static_model"


def with_dynamics(document: ModelDocument, fit, source: str,
                  input_sha256: Optional[str]) -> ModelDocument:
    """The document with a ``dynamics`` block (added or replaced) from an identified lambda*.

    A model identified through a lag stays quasi-static (the block keeps its flag): the new
    lambda* replaces the old one in its predictions.

    Parameters
    ----------
    fit : msmatool.control.dynamics.DynamicsFit
    source, input_sha256 : the step-response log it came from
    """
    block = {"lambda": fit.lambda_per_s, "unit": "1/s", "source": source,
             "input_sha256": input_sha256,
             "fit": {k: v for k, v in fit.to_dict().items() if k != "lambda_per_s"}}
    if quasi_static_lambda(document) is not None:
        block[QUASI_STATIC_KEY] = True
    return replace(document, extra={**document.extra, "dynamics": block})


def provenance(input_sha256, config: dict) -> dict:
    """The provenance block: msmatool's version, the input's SHA-256 (str, a list of them, or
    None), the resolved configuration and the creation time (UTC)."""
    return {
        "msmatool": __version__,
        "input_sha256": input_sha256,
        "config": _plain(config),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _numbers(block, key: str, where: str):
    if not isinstance(block, dict):
        raise ModelError(f"'{where}' must be an object")
    if key not in block:
        raise ModelError(f"the model file has no '{where}.{key}'")
    values = block[key]
    if not isinstance(values, list) or not all(_is_number(v) for v in values):
        raise ModelError(f"'{where}.{key}' must be a list of numbers")
    try:
        array = np.array(values, dtype=np.float64)
    except OverflowError:  # an integer beyond double precision
        raise ModelError(f"'{where}.{key}' holds a number too large for double precision") \
            from None
    if not np.all(np.isfinite(array)):
        raise ModelError(f"'{where}.{key}' holds a number too large for double precision")
    return array


def _number(document: dict, key: str) -> float:
    if key not in document:
        raise ModelError(f"the model file has no '{key}'")
    if not _is_number(document[key]):
        raise ModelError(f"'{key}' must be a number, got {_shown(document[key])}")
    try:
        value = float(document[key])
    except OverflowError:  # an integer beyond double precision
        raise ModelError(f"'{key}' is too large for double precision") from None
    return value


def model_from_dict(document: dict, source: str = "model") -> ModelDocument:
    """Rebuild a :class:`ModelDocument` from a parsed model file (either schema of
    :data:`READABLE_SCHEMAS`; a single model or, in version 2, a family).

    Raises
    ------
    ModelError
        Wrong or missing schema, missing or malformed parameters, a non-invertible model (or
        knot), an inverse block that does not match the analytic inverse of the forward
        parameters, a malformed family (fewer than two knots, knots not strictly increasing,
        per-knot parameters of the wrong shape, values that are not finite), or a fit block
        key of the wrong type (:meth:`FitBlock.from_dict`).
    """
    if not isinstance(document, dict) or "schema" not in document:
        raise ModelError(f"{source}: not an msmatool model file (no 'schema' key)")
    schema = document["schema"]
    if schema not in READABLE_SCHEMAS:
        raise ModelError(
            f"{source}: unsupported schema '{schema}' (this msmatool {__version__} reads "
            f"{' and '.join(READABLE_SCHEMAS)})"
        )
    try:
        if "family" in document and schema == SCHEMA_V1:
            raise ModelError(f"a 'family' block needs the schema {SCHEMA}, the file says "
                             f"{SCHEMA_V1}")
        return _document(document)
    except ModelError as exc:
        raise ModelError(f"{source}: {exc}") from None


_KNOWN_KEYS = {"schema", "units", "input_offset", "play", "deadzone", "offset", "inverse", "fit",
               "provenance"}


def _document(document: dict) -> ModelDocument:
    for key in ("play", "deadzone", "units"):
        if key not in document:
            raise ModelError(f"the model file has no '{key}' block")
    units = document["units"]
    if not isinstance(units, dict) or not all(
        isinstance(units.get(role), str) for role in ("input", "output")
    ):
        raise ModelError("'units' must be an object with string 'input' and 'output'")
    for key in ("fit", "provenance", "inverse"):
        if key in document and not isinstance(document[key], dict):
            raise ModelError(f"'{key}' must be an object")
    if "family" in document:
        model = _family_model(document)
        known = _KNOWN_KEYS | {"family"}
    else:
        model = _single_model(document)
        known = _KNOWN_KEYS
    return ModelDocument(
        model=model,
        units={"input": units["input"], "output": units["output"]},
        fit=FitBlock.from_dict(document.get("fit", {})),
        provenance=document.get("provenance", {}),
        extra={k: v for k, v in document.items() if k not in known},
    )


def _single_model(document: dict) -> MPIM:
    play_block, deadzone_block = document["play"], document["deadzone"]
    model = MPIM(
        play=PrandtlIshlinskii(
            _numbers(play_block, "thresholds", "play"),
            _numbers(play_block, "weights", "play"),
            _numbers(play_block, "initial_state", "play"),
        ),
        deadzone=Superposition(
            _numbers(deadzone_block, "thresholds", "deadzone"),
            _numbers(deadzone_block, "weights", "deadzone"),
        ),
        offset=_number(document, "offset"),
        input_offset=_number(document, "input_offset"),
    )
    if not model.is_invertible():
        raise ModelError("the model is not invertible")
    _check_representable(model)
    if "inverse" in document:
        _check_inverse(model, document["inverse"])
    return model


def _knot_temperatures(block) -> np.ndarray:
    """``family.temperatures_c``, checked: K >= 2 finite knots, strictly increasing, in °C."""
    if not isinstance(block, dict):
        raise ModelError(f"'family' must be an object, got {_shown(block)}")
    if "temperature_unit" not in block:
        raise ModelError("the model file has no 'family.temperature_unit'")
    if block["temperature_unit"] != TEMPERATURE_UNIT:
        raise ModelError(f"'family.temperature_unit' must be \"{TEMPERATURE_UNIT}\" (knot "
                         f"temperatures in °C), got {_shown(block['temperature_unit'])}")
    temperatures = _finite_numbers(block, "temperatures_c", "family")
    if temperatures.size < MIN_KNOTS:
        raise ModelError(f"'family.temperatures_c' needs at least {MIN_KNOTS} knot "
                         f"temperatures (one knot is a single model), got {temperatures.size}")
    if np.any(np.diff(temperatures) <= 0):
        raise ModelError("'family.temperatures_c' must be strictly increasing, got "
                         f"{_shown(temperatures.tolist())}")
    return temperatures


def _finite_numbers(block: dict, key: str, where: str) -> np.ndarray:
    """:func:`_numbers`, with a message for NaN and infinity (a document built in Python may
    hold them; JSON cannot)."""
    if isinstance(block, dict) and isinstance(block.get(key), list) and any(
            isinstance(value, float) and not isfinite(value) for value in block[key]):
        raise ModelError(f"'{where}.{key}' holds a value that is not finite "
                         f"({_shown(block[key])})")
    return _numbers(block, key, where)


def _all_finite_doubles(values: list) -> bool:
    """Whether every number of ``values`` is a finite double (not NaN, not infinite, not an
    integer beyond double precision)."""
    try:
        return bool(np.all(np.isfinite(np.array(values, dtype=np.float64))))
    except OverflowError:  # an integer beyond double precision
        return False


def _per_knot_rows(block: dict, key: str, where: str, knots: int, size: int,
                   each: str) -> np.ndarray:
    """A (knots, size) array from ``block[key]``: one list of ``size`` numbers per knot."""
    if key not in block:
        raise ModelError(f"the model file has no '{where}.{key}'")
    rows = block[key]
    if not isinstance(rows, list) or len(rows) != knots or not all(
            isinstance(row, list) for row in rows):
        raise ModelError(f"'{where}.{key}' of a family must be {knots} lists (one per knot "
                         f"temperature), got {_shown(rows)}")
    for index, row in enumerate(rows):
        if len(row) != size or not all(_is_number(value) for value in row):
            raise ModelError(f"'{where}.{key}[{index}]' must be a list of {size} numbers (one "
                             f"per {each}), got {_shown(row)}")
        if not _all_finite_doubles(row):
            raise ModelError(f"'{where}.{key}[{index}]' holds a value that is not finite in "
                             f"double precision ({_shown(row)})")
    return np.array(rows, dtype=np.float64)


def _knot_offsets(document: dict, knots: int) -> np.ndarray:
    if "offset" not in document:
        raise ModelError("the model file has no 'offset'")
    offsets = document["offset"]
    if (not isinstance(offsets, list) or len(offsets) != knots
            or not all(_is_number(value) for value in offsets)):
        raise ModelError(f"'offset' of a family must be a list of {knots} numbers (one per knot "
                         f"temperature), got {_shown(offsets)}")
    if not _all_finite_doubles(offsets):
        raise ModelError(f"'offset' holds a value that is not finite in double precision "
                         f"({_shown(offsets)})")
    return np.array(offsets, dtype=np.float64)


def _family_model(document: dict) -> MPIMFamily:
    """The family of a version 2 file (layout in the module docstring), checked."""
    temperatures = _knot_temperatures(document["family"])
    knots = temperatures.size
    play_block, deadzone_block = document["play"], document["deadzone"]
    for name, block in (("play", play_block), ("deadzone", deadzone_block)):
        if not isinstance(block, dict):
            raise ModelError(f"'{name}' must be an object")
    play_thresholds = _finite_numbers(play_block, "thresholds", "play")
    deadzone_thresholds = _finite_numbers(deadzone_block, "thresholds", "deadzone")
    family = MPIMFamily(
        temperatures_c=temperatures,
        play_thresholds=play_thresholds,
        play_weights=_per_knot_rows(play_block, "weights", "play", knots, play_thresholds.size,
                                    "play threshold"),
        deadzone_thresholds=deadzone_thresholds,
        deadzone_weights=_per_knot_rows(deadzone_block, "weights", "deadzone", knots,
                                        deadzone_thresholds.size, "dead-zone threshold"),
        offsets=_knot_offsets(document, knots),
        input_offset=_number(document, "input_offset"),
        initial_state=_finite_numbers(play_block, "initial_state", "play"),
    )
    for k in range(knots):
        _check_representable(family.knot(k), f" at {temperatures[k]:g} °C")
    if "inverse" in document:
        _check_family_inverse(family, document["inverse"])
    return family


def _check_family_inverse(family: MPIMFamily, block: dict) -> None:
    """``inverse.knots``: the analytic inverse at every knot, each checked as
    :func:`_check_inverse` checks a single model's."""
    if "knots" not in block:
        raise ModelError("the model file has no 'inverse.knots' (a family's inverse holds one "
                         "inverse model per knot)")
    entries = block["knots"]
    if not isinstance(entries, list) or len(entries) != family.knots:
        raise ModelError(f"'inverse.knots' must be a list of {family.knots} inverse models (one "
                         f"per knot temperature), got {_shown(entries)}")
    for k, entry in enumerate(entries):
        where = f"inverse.knots[{k}]"
        if not isinstance(entry, dict):
            raise ModelError(f"'{where}' must be an object, got {_shown(entry)}")
        temperature = float(family.temperatures_c[k])
        if "temperature_c" not in entry:
            raise ModelError(f"the model file has no '{where}.temperature_c'")
        stored = entry["temperature_c"]
        if not _is_number(stored) or stored != temperature:
            raise ModelError(f"'{where}.temperature_c' must be the knot temperature "
                             f"{temperature:g}, got {_shown(stored)}")
        _check_inverse(family.knot(k), entry, where, f" at {temperature:g} °C")


def _check_representable(model: MPIM, where: str = "") -> None:
    """Refuse parameters whose outputs overflow double precision (e.g. an offset of 1e308);
    ``where`` completes the messages (a family's knot: `` at 37 °C``)."""
    # in Python floats, which overflow to inf without a warning: checked before use
    widest = float(np.max(np.abs(model.play.thresholds)))
    reach = 2.0 * widest + 1.0
    offset = model.input_offset
    probe = np.array([offset, offset + reach, offset - reach, offset + reach])
    if not np.all(np.isfinite(probe)):
        raise ModelError(f"the play thresholds (largest {widest:.3g}) and the input offset "
                         f"({offset:.3g}) reach beyond double precision: no current in double "
                         "precision runs the model over its widest play")
    # the forward output may overflow, and x - sigma in the inverse: both checked below
    with np.errstate(over="ignore", invalid="ignore"):
        forward = model.predict(probe)
        inverse = model.inverse().compensate(forward) if np.all(np.isfinite(forward)) else forward
    # the metrics square the outputs: beyond 1e150 they overflow
    if not (np.all(np.isfinite(forward)) and np.all(np.isfinite(inverse))
            and np.max(np.abs(forward)) < 1e150):
        raise ModelError(f"the model's output{where} is not finite (or beyond 1e150) over its "
                         "input range: its parameters cannot be represented in double precision")


def _check_inverse(model: MPIM, block: dict, where: str = "inverse", at: str = ""):
    """The stored inverse ``block`` (at ``where`` in the file) against the analytic inverse of
    ``model``; ``at`` completes the message (a family's knot: `` at 37 °C``)."""
    inverse = model.inverse()
    expected = {
        "deadzone.thresholds": inverse.deadzone.thresholds,
        "deadzone.weights": inverse.deadzone.weights,
        "play.thresholds": inverse.play.thresholds,
        "play.weights": inverse.play.weights,
        "play.initial_state": inverse.play.initial_state,
    }
    for name, values in expected.items():
        part, key = name.split(".")
        stored = _numbers(block.get(part, {}), key, f"{where}.{part}")
        scale = max(1.0, float(np.max(np.abs(values))) if values.size else 1.0)
        with np.errstate(over="ignore"):  # a difference beyond double precision is inf: refused
            mismatch = (stored.shape != values.shape
                        or np.max(np.abs(stored - values)) > _INVERSE_TOLERANCE * scale)
        if mismatch:
            raise ModelError(
                f"'{where}.{name}' does not match the analytic inverse of the forward "
                f"parameters{at} (was the file edited by hand?)"
            )


def read_model(path: str) -> ModelDocument:
    """Read and check a model file."""
    file = Path(path)
    if path == "-" and not file.exists():
        raise DataError("-: a model is read from its file, not from stdin (which a command's "
                        "log may take): write it with -o FILE and name the file")
    if not file.exists():
        raise DataError(f"{path}: no such model file")
    if file.is_dir():
        raise DataError(f"{path}: is a directory, not a model file")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ModelError(f"{path}: not a JSON model file ({exc})") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read the model file ({exc.strerror})") from None
    def refuse(constant):
        raise ModelError(f"{path}: not a JSON model file ({constant} is not a JSON number)")

    try:
        document = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not a JSON model file ({exc})") from None
    except RecursionError:
        raise ModelError(f"{path}: not a model file (its JSON is nested too deeply)") from None
    try:
        return model_from_dict(document, path)
    except RecursionError:
        raise ModelError(f"{path}: not a model file (its JSON is nested too deeply)") from None


def quasi_static_lambda(document: ModelDocument) -> Optional[float]:
    """lambda* (1/s) of the lag a model was identified through, or None when its MPIM predicts
    the displacement itself (no dynamics block, or one without :data:`QUASI_STATIC_KEY`).

    Raises
    ------
    ModelError
        A dynamics block whose flag is not true or false.
    DataError
        Its lambda is not a finite number > 0 when the flag is set (:func:`dynamics_lambda`).
    """
    block = document.extra.get("dynamics")
    if not isinstance(block, Mapping) or QUASI_STATIC_KEY not in block:
        return None
    flag = block[QUASI_STATIC_KEY]
    if not isinstance(flag, bool):
        raise ModelError(f"'dynamics.{QUASI_STATIC_KEY}' must be true or false, got "
                         f"{_shown(flag)}")
    return dynamics_lambda(document) if flag else None


def dynamics_lambda(document: ModelDocument) -> Optional[float]:
    """lambda* (1/s) from a model file's dynamics block, or None without one.

    Raises
    ------
    DataError
        A dynamics block whose lambda is not a finite number > 0.
    """
    dynamics = document.extra.get("dynamics")
    if dynamics is None:
        return None
    value = dynamics.get("lambda") if isinstance(dynamics, dict) else None
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0
            or not value < 1e300):  # a JSON integer may exceed double precision
        raise DataError(f"the model file's dynamics.lambda must be a finite number > 0, got "
                        f"{value!r}")
    return float(value)
