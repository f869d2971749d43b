"""``identify``: a lab log in, a model file out (optionally validated, with chosen orders).

:func:`identify_request` turns what the user gave (:class:`IdentifyOptions`) and the
configuration into a resolved, picklable :class:`IdentifyRequest`; :func:`run_identify` does
the work and returns an :class:`IdentifyOutcome`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Optional, Union

from msmatool.workflows import text
from msmatool.errors import ConfigError, DataError, UsageError
from msmatool.workflows.inputs import (
    DEFAULT_UNITS, LogSpec, check_output, check_units, require_finite, write_output,
)
from msmatool.workflows.settings import configuration, resolve

Auto = str  # the literal "auto"


@dataclass(frozen=True)
class LogOptions:
    """How the user asked for a log to be read (None: not given, the configuration decides)."""

    input_column: Optional[str] = None
    output_column: Optional[str] = None
    time_column: Optional[str] = None
    rate_hz: Optional[float] = None
    nan: Optional[str] = None
    resample: Optional[bool] = None
    input_unit: Optional[str] = None
    output_unit: Optional[str] = None

    def spec(self, source: str, log_section: dict) -> LogSpec:
        """The LogSpec of ``source``, the ``[log]`` section filling what was not given."""
        return LogSpec(
            source=source,
            columns={"input": self.input_column or "current",
                     "output": self.output_column or "displacement"},
            time=self.time_column, rate_hz=self.rate_hz,
            nan=self.nan or log_section["nan"],
            resample=log_section["resample"] if self.resample is None else self.resample,
            units={"input": self.input_unit, "output": self.output_unit},
        )


@dataclass(frozen=True)
class IdentifyOptions:
    """What the user gave identify (None: not given). Values are typed, not text."""

    play_order: Optional[int] = None
    deadzone_order: Optional[int] = None
    play_thresholds: Optional[tuple] = None
    deadzone_thresholds: Optional[tuple] = None
    input_offset: Union[float, Auto, None] = None
    warmup_s: Union[float, Auto, None] = None
    refine: Optional[bool] = None
    threshold_method: Optional[str] = None
    loss: Optional[str] = None
    seed: Optional[int] = None
    qp_modeler: Optional[str] = None
    orders_auto: bool = False
    max_play_order: Optional[int] = None
    max_deadzone_order: Optional[int] = None
    validate: Optional[str] = None
    split: Optional[float] = None
    log: LogOptions = field(default_factory=LogOptions)


@dataclass(frozen=True)
class OrderSearch:
    """The (N, L) candidates of ``--orders auto`` and the score's penalty per parameter."""

    play_orders: tuple
    deadzone_orders: tuple
    penalty: float


@dataclass(frozen=True)
class IdentifyRequest:
    """A resolved identification: everything decided, nothing read yet.

    Attributes
    ----------
    log : LogSpec
    settings : IdentificationSettings
    orders : OrderSearch, optional
        Choose N and L by the validation error.
    validate : LogSpec, optional
        A second log to validate on.
    split : float, optional
        Fit on this first fraction of the log (by time), validate on the rest.
    validation_warmup_s : float, optional
        Seconds of the validation log left out of its metrics; None: as the fit's warm-up.
    output_path : str, optional
        Model file to write (None: write nothing).
    executor : ExecutorSpec, optional
        Where the candidates of the order search run (None: local processes, one per core).
    """

    log: LogSpec
    settings: object
    orders: Optional[OrderSearch] = None
    validate: Optional[LogSpec] = None
    split: Optional[float] = None
    validation_warmup_s: Optional[float] = None
    output_path: Optional[str] = None
    executor: Optional[object] = None  # ExecutorSpec


def identify_request(log: str, options: IdentifyOptions = IdentifyOptions(),
                     config_path: Optional[str] = None,
                     output_path: Optional[str] = None) -> IdentifyRequest:
    """Merge the user's options over the ``-c`` file over the defaults (see settings.py).

    Raises
    ------
    UsageError
        Options that contradict each other, or a refused option value.
    ConfigError
        A refused value in the configuration file.
    """
    from msmatool.formats.config import identification_settings
    from msmatool.hysteresis.validation import DEFAULT_ORDERS_SPLIT

    _check_conflicts(log, options)
    merged = configuration(config_path)
    section = dict(merged["identify"])
    identification_settings(section)  # the file's own values first
    if options.play_thresholds is not None and options.play_order is None:
        section.pop("play_order", None)  # the thresholds say N
    if options.deadzone_thresholds is not None and options.deadzone_order is None:
        section.pop("deadzone_order", None)
    settings = resolve(identification_settings, section, {
        "play_order": options.play_order, "deadzone_order": options.deadzone_order,
        "play_thresholds": options.play_thresholds,
        "deadzone_thresholds": options.deadzone_thresholds,
        "input_offset": options.input_offset, "warmup_s": options.warmup_s,
        "refine": options.refine, "threshold_method": options.threshold_method,
        "loss": options.loss, "seed": options.seed, "qp_modeler": options.qp_modeler,
    })
    _check_orders(settings, options)
    orders, split = None, options.split
    if options.orders_auto:
        orders = _order_search(merged["orders"], options)
        if split is None and options.validate is None:
            split = DEFAULT_ORDERS_SPLIT
    spec = options.log.spec(log, merged["log"])
    return IdentifyRequest(
        log=spec, settings=settings, orders=orders,
        validate=None if options.validate is None else spec.with_source(options.validate),
        split=split, output_path=output_path)


def _check_conflicts(log: str, options: IdentifyOptions) -> None:
    if options.refine is False and options.loss is not None:
        raise UsageError("the loss is the refinement's, which --no-refine skips", setting="loss")
    if options.validate is not None and options.split is not None:
        raise UsageError("give either --validate LOG2 or --split FRACTION, not both",
                         setting="split")
    if options.split is not None and not 0.0 < options.split < 1.0:
        raise UsageError(f"must be a fraction in (0, 1), got {options.split:g}",
                         setting="split")
    if options.validate == "-" and log == "-":
        raise UsageError("the log and the validation log cannot both be stdin",
                         setting="validate")
    if options.orders_auto and any(value is not None for value in (
            options.play_order, options.deadzone_order, options.play_thresholds,
            options.deadzone_thresholds)):
        raise UsageError("--orders auto chooses N and L itself: drop --play-order, "
                         "--deadzone-order and the threshold lists", setting="orders")
    if not options.orders_auto and (options.max_play_order is not None
                                    or options.max_deadzone_order is not None):
        raise UsageError("--max-play-order and --max-deadzone-order bound --orders auto: give "
                         "it too", setting="orders")


def _check_orders(settings, options: IdentifyOptions) -> None:
    for order, thresholds, count, what, setting in (
            (options.play_order, settings.play_thresholds, settings.play_order, "play N",
             "play_order"),
            (options.deadzone_order, settings.deadzone_thresholds, settings.deadzone_order,
             "dead-zone L", "deadzone_order")):
        if order is not None and thresholds is not None and order != count:
            name = setting.replace("_", "-")
            raise UsageError(
                f"--{name} {order} disagrees with the {len(thresholds)} "
                f"{what.split()[0]} thresholds given ({what.split()[1]} = {count})",
                setting=setting)


def _order_search(section: dict, options: IdentifyOptions) -> OrderSearch:
    """The candidates: the file's ``[orders]`` bounds (checked first), the options' maxima
    over them. Bounds that leave no candidate are refused whichever of the two emptied them:
    the range is their combination."""
    from msmatool.formats.config import order_bounds

    order_bounds(section)
    given = {}
    if options.max_play_order is not None:
        given["play"] = [section["play"][0], options.max_play_order]
    if options.max_deadzone_order is not None:
        given["deadzone"] = [section["deadzone"][0], options.max_deadzone_order]
    bounds = {**section, **given}
    play, deadzone, penalty = resolve(order_bounds, section, given)
    if not play or not deadzone:
        raise ConfigError(f"the order bounds leave no candidate: N in {bounds['play']}, "
                          f"L in {bounds['deadzone']}")
    return OrderSearch(tuple(play), tuple(deadzone), penalty)


@dataclass(frozen=True, eq=False)
class IdentifyOutcome:
    """What an identification produced.

    Attributes
    ----------
    document : ModelDocument
        The model file (written to ``output_path`` if one was asked for).
    result : IdentificationResult
    validation : Validation, optional
    selection : OrderSelection, optional
        Every candidate of ``--orders auto``.
    source : str
        The log's name.
    split : float, optional
    warnings : tuple of str
        In the order they arose.
    output_path : str, optional
    """

    document: object
    result: object
    validation: object
    selection: object
    source: str
    split: Optional[float]
    warnings: tuple
    output_path: Optional[str]

    def to_dict(self) -> dict:
        return {"model": self.output_path, "fit": self.document.to_dict()["fit"]}

    def orders_table(self) -> str:
        """The candidates of ``--orders auto`` with the score rule (empty without a search)."""
        if self.selection is None:
            return ""
        return (f"orders tried (score = validation nrmse x (1 + {self.selection.penalty:g} x "
                f"parameters), validated on {text.validation_name(self.validation)}):\n"
                + self.selection.table())

    def summary(self) -> str:
        """The fit (and validation) metrics as text."""
        result, fit = self.result, self.document.fit
        settings = result.settings
        refined = (f", refined in {result.refinement.iterations} iterations"
                   if result.refinement else "")
        cut = f" (first {self.split:g})" if self.split is not None else ""
        lines = [text.metrics_lines(
            f"identified N = {settings.play_order}, L = {settings.deadzone_order} from "
            f"{self.source}{cut} (thresholds {settings.threshold_method}, warm-up "
            f"{result.warmup_s:g} s, QP {result.status}{refined})", fit)]
        if self.validation is not None:
            lines.append(text.metrics_lines(
                f"validated on {text.validation_name(self.validation)}", fit["validation"],
                [text.mean_error_row(self.validation, self.document.units["output"])]))
        return "\n".join(lines)


def run_identify(request: IdentifyRequest, progress=None) -> IdentifyOutcome:
    """Read the log(s), identify (or choose the orders), validate, write the model file."""
    from msmatool.formats.modelfile import identified_document
    from msmatool.hysteresis import validation as held_out
    from msmatool.hysteresis.identify import identify
    from msmatool.hysteresis.noise import sensor_noise_rms

    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, request.log.source,
                 request.validate.source if request.validate is not None else None)
    signals = request.log.read()
    _check_scale(signals)
    warnings = list(signals.warnings)
    units = {role: signals.units[role] or DEFAULT_UNITS[role] for role in ("input", "output")}
    time, current, displacement = signals.time, signals.values["input"], signals.values["output"]
    fit_log = (time, current, displacement)
    check, second = None, None
    if request.validate is not None:
        second = request.validate.read()
        warnings.extend(second.warnings)
        _check_same_signals(signals, second, units)
        warmup_s = (request.settings.warmup_s if request.validation_warmup_s is None
                    else request.validation_warmup_s)
        # picklable validations: the --orders auto candidates may run in other processes
        check = held_out.LogValidation(second.time, second.values["input"],
                                       second.values["output"], second.source, warmup_s)
    elif request.split is not None:
        cut = held_out.split_sample(time, request.split)
        fit_log = (time[:cut], current[:cut], displacement[:cut])
        check = held_out.SplitValidation(time, current, displacement, cut, signals.source,
                                         request.split)
    settings, selection, validation = request.settings, None, None
    if request.orders is not None:
        selection = _select_orders(request, fit_log, check, settings, report)
        result, validation = selection.result, selection.validation
        settings = result.settings
    else:
        result = identify(*fit_log, settings, report)
        if check is not None:
            report("validation", 0, 1)
            validation = check(result.model)
    if validation is not None and validation.warning:
        warnings.append(f"validation: {validation.warning}")
    warnings.extend(result.warnings)
    if result.glitches is not None and result.glitches.message(units["output"]):
        warnings.append(result.glitches.message(units["output"]))
    fitted = slice(result.warmup_samples, fit_log[0].size)
    noise_rms = sensor_noise_rms(fit_log[2][fitted], result.model.predict(fit_log[1])[fitted])
    document = identified_document(result, signals, units, {
        "identify": settings.to_dict(),
        "log": {"source": signals.source, "columns": signals.names,
                "sample_rate_hz": signals.sample_rate_hz},
        "validation": None if check is None else (
            {"split": request.split} if second is None else {"log": second.source,
                                                             "input_sha256": second.sha256}),
    }, validation=validation, orders=selection, fitted_rows=slice(0, fit_log[0].size),
        noise_rms=noise_rms)
    document = replace(document, provenance={
        **document.provenance, "request_sha256": request_fingerprint(
            request, signals.sha256, None if second is None else second.sha256)})
    require_finite(result.fit.to_dict(), f"the identification on {signals.source}")
    if validation is not None:
        require_finite(validation.fit.to_dict(), f"the validation on {validation.source}")
    written = write_output(request.output_path, document.to_json())
    return IdentifyOutcome(document=document, result=result, validation=validation,
                           selection=selection, source=signals.source, split=request.split,
                           warnings=tuple(warnings), output_path=written)


def _select_orders(request: IdentifyRequest, fit_log, check, settings, report):
    """``--orders auto`` on the request's executor: forked local processes (``--jobs``), or
    the workers of a Dask cluster."""
    from msmatool.hysteresis.validation import select_orders
    from msmatool.workflows.executors import DaskExecutor

    search, spec = request.orders, request.executor
    arguments = (fit_log, check, settings, search.play_orders, search.deadzone_orders,
                 search.penalty, report)
    if spec is None or spec.kind == "local":
        return select_orders(*arguments, workers=None if spec is None else spec.jobs)
    with DaskExecutor(spec.scheduler) as cluster:
        try:
            return select_orders(*arguments, cluster=cluster)
        except Exception as exc:
            failure = cluster.failure_of(exc)
            if failure is None:
                raise
            raise failure from None


def request_fingerprint(request: IdentifyRequest, log_sha256: str,
                        validation_sha256: Optional[str] = None) -> str:
    """SHA-256 of everything that decides an identification's result: the logs' bytes, how
    they are read, the resolved settings, the order search, the validation and msmatool's
    version. Stored in the model file's provenance (``request_sha256``): ``batch --resume``
    skips a log whose model file has the fingerprint its request would have."""
    import hashlib
    import json

    from msmatool import __version__

    def reading(spec: LogSpec) -> dict:
        return {"columns": dict(spec.columns), "time": spec.time, "rate_hz": spec.rate_hz,
                "nan": spec.nan, "resample": spec.resample, "units": dict(spec.units)}

    described = {
        "msmatool": __version__, "log_sha256": log_sha256, "log": reading(request.log),
        "settings": request.settings.to_dict(),
        "orders": None if request.orders is None else asdict(request.orders),
        "validation_sha256": validation_sha256, "split": request.split,
        "validation_warmup_s": request.validation_warmup_s,
    }
    text = json.dumps(described, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


#: spans and magnitudes a log's signals may have: beyond them the normalization of the
#: identification (and its squares) leaves double precision
_SCALE_LIMITS = (1e-100, 1e100)


def _check_scale(signals) -> None:
    """Refuse a log whose values cannot be normalized in double precision."""
    import numpy as np

    low, high = _SCALE_LIMITS
    for role in ("input", "output"):
        values = signals.values[role]
        span, peak = float(np.ptp(values)), float(np.max(np.abs(values)))
        if span > 0 and not (low < span and peak < high):
            raise DataError(f"{signals.source}: the {role} spans {span:.3g} (largest "
                            f"|value| {peak:.3g}): values this small or large cannot be "
                            "normalized in double precision; rescale the log (e.g. to um)")
        if 0 < span < 1e4 * np.finfo(np.float64).eps * peak:
            raise DataError(f"{signals.source}: the {role} spans {span:.3g} around {peak:.6g}: "
                            "a range below the precision of its values (subtract the offset "
                            "before logging, or log more digits)")


def _check_same_signals(first, second, units: dict) -> None:
    """A validation log must hold the same signals as the fitted one, in the same units."""
    for role in ("input", "output"):
        check_units(role, second.units[role] or DEFAULT_UNITS[role], units[role],
                    second.source, f"the {role} of {first.source}")
        first_name, second_name = first.names[role], second.names[role]
        if (first_name.lower() != second_name.lower()
                and not (first_name.isdigit() or second_name.isdigit())):
            raise DataError(
                f"{second.source}: the {role} is column '{second_name}' but in "
                f"{first.source} it is '{first_name}': a validation log needs the same "
                "signals (rename the column, or select both by index)")
