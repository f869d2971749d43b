"""What the user asks ``identify`` for, and its resolution into an :class:`IdentifyRequest`.

:func:`identify_request` turns what the user gave (:class:`IdentifyOptions`) and the
configuration into a resolved, picklable :class:`IdentifyRequest` (flags over a ``-c`` file over
the defaults); :func:`request_fingerprint` is the SHA-256 of what decides its result.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Optional, Union

from msmatool.errors import ConfigError, DataError, UsageError
from msmatool.workflows.inputs import LogSpec
from msmatool.workflows.settings import configuration, from_file, resolve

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
    time_unit: Optional[str] = None  # None: the time column's header or name, else s
    decimal: Optional[str] = None  # a text log's decimal mark, "." or "," (None: told)

    def spec(self, source: str, log_section: dict) -> LogSpec:
        """The LogSpec of ``source``, the ``[log]`` section filling what was not given."""
        return self._spec(
            source, {"input": self.input_column or "current",
                     "output": self.output_column or "displacement"},
            {"input": self.input_unit, "output": self.output_unit,
             # only when given: the fingerprints of a log read without it stay
             **({"time": self.time_unit} if self.time_unit is not None else {})},
            log_section)

    def spec_of_roles(self, source: str, columns: dict, units: dict,
                      log_section: dict) -> LogSpec:
        """The LogSpec of a log read for other roles than a lab log's input and output (a
        trajectory's desired displacement, a reference, an excitation's input): ``columns``
        role -> selector, ``units`` role -> the unit given (None: not given, left out, as the
        time unit when it was not given)."""
        given = {role: unit for role, unit in {**units, "time": self.time_unit}.items()
                 if unit is not None}
        return self._spec(source, columns, given, log_section)

    def _spec(self, source: str, columns: dict, units: dict, log_section: dict) -> LogSpec:
        return LogSpec(
            source=source, columns=columns, time=self.time_column, rate_hz=self.rate_hz,
            nan=self.nan or log_section["nan"],
            resample=log_section["resample"] if self.resample is None else self.resample,
            units=units, decimal=self.decimal)

    def check(self) -> None:
        """Refuse what these options contradict by themselves, before any file is read: a
        time column and a rate, one column for the input and the output."""
        from msmatool.workflows.inputs import check_time_source

        check_time_source(self.time_column, self.rate_hz)
        if self.decimal not in (None, ".", ","):
            raise UsageError(f"the decimal mark is . or , (got {self.decimal!r})",
                             setting="decimal")
        if self.input_column is not None and self.input_column == self.output_column:
            raise UsageError(f"column {self.input_column} is the --input-column too",
                             setting="output_column")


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
    bandwidth_per_s: Union[float, str, None] = None  # a number of 1/s, "auto" or "none"
    orders_auto: bool = False
    max_play_order: Optional[int] = None
    max_deadzone_order: Optional[int] = None
    validate: Optional[str] = None
    split: Optional[float] = None
    log: LogOptions = field(default_factory=LogOptions)
    offsets: Optional[str] = None
    log_weighting: Optional[str] = None
    temperatures_c: Optional[tuple] = None
    temperature_column: Optional[str] = None
    knots: Union[tuple, Auto, None] = None
    knot_count: Optional[int] = None
    smoothness: Optional[float] = None

    @property
    def family(self) -> bool:
        """Whether a temperature family was asked for."""
        return self.temperatures_c is not None or self.temperature_column is not None


#: knots of ``--knots auto``, equally spaced over the temperatures seen
DEFAULT_KNOT_COUNT = 3
#: without --knots: logs at this many distinct temperatures at most are a knot each
MAX_DISTINCT_KNOTS = 8


@dataclass(frozen=True)
class FamilySpec:
    """How a temperature family is identified.

    Attributes
    ----------
    temperatures_c : tuple of float, optional
        One temperature per log, °C.
    temperature_column : str, optional
        Or the logs' temperature column (°C).
    knots_c : tuple of float, optional
        The knot temperatures given.
    auto_knots : bool
        ``--knots auto``: ``knot_count`` (default 3) knots equally spaced over the
        temperatures seen.
    knot_count : int, optional
    smoothness : float
        λ of the penalty on the weights' second differences across knots.

    With neither knots nor ``auto_knots``, the knots are the distinct temperatures seen when
    there are at most :data:`MAX_DISTINCT_KNOTS` of them (logs each at one temperature),
    else as ``auto``.
    """

    temperatures_c: Optional[tuple] = None
    temperature_column: Optional[str] = None
    knots_c: Optional[tuple] = None
    knot_count: Optional[int] = None
    smoothness: float = 0.0
    auto_knots: bool = False

    def knots_for(self, temperatures) -> tuple:
        """The knots, given every log's temperatures (arrays, °C)."""
        import numpy as np

        if self.knots_c is not None:
            return self.knots_c
        if not self.auto_knots:
            distinct = np.unique(np.concatenate([np.asarray(values, dtype=np.float64)
                                                 for values in temperatures]))
            if 1 < distinct.size <= MAX_DISTINCT_KNOTS:
                return tuple(float(value) for value in distinct)
        low = min(float(np.min(values)) for values in temperatures)
        high = max(float(np.max(values)) for values in temperatures)
        if not high > low:
            raise DataError(f"every temperature is {low:g} °C: a family needs data at two "
                            "temperatures at least")
        count = self.knot_count or DEFAULT_KNOT_COUNT
        return tuple(float(value) for value in np.linspace(low, high, count))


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
    further_logs: tuple = ()
    family: Optional[FamilySpec] = None
    further_validations: tuple = ()

    @property
    def logs(self) -> tuple:
        """Every log fitted (the first, then the further ones)."""
        return (self.log,) + tuple(self.further_logs)

    @property
    def validations(self) -> tuple:
        """Every validation log (none, or the first and the further ones)."""
        if self.validate is None:
            return ()
        return (self.validate,) + tuple(self.further_validations)


def identify_request(log, options: IdentifyOptions = IdentifyOptions(),
                     config_path: Optional[str] = None,
                     output_path: Optional[str] = None, executor=None) -> IdentifyRequest:
    """Merge the user's options over the ``-c`` file over the defaults (see settings.py).

    Raises
    ------
    UsageError
        Options that contradict each other, or a refused option value.
    ConfigError
        A refused value in the configuration file.

    ``log`` is one log's path, or a list of paths fitted as one model (or family);
    ``executor`` (an ExecutorSpec) is where the order search's candidates run.
    """
    from msmatool.formats.config import identification_settings
    from msmatool.hysteresis.validation import DEFAULT_ORDERS_SPLIT

    sources = [log] if isinstance(log, str) else list(log)
    if not sources:
        raise UsageError("give a log to identify from")
    _check_executor(executor, options)
    log = sources[0]
    _check_conflicts(log, options)
    _check_several(sources, options)
    merged = configuration(config_path)
    section = dict(merged["identify"])
    from_file(lambda: identification_settings(section), config_path,
              "identify")  # the file's own values first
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
        "offsets": options.offsets, "log_weighting": options.log_weighting,
        "bandwidth_per_s": options.bandwidth_per_s,
    })
    _check_orders(settings, options)
    orders, split = None, options.split
    if options.orders_auto:
        orders = _order_search(merged["orders"], options, config_path)
        if split is None and options.validate is None:
            split = DEFAULT_ORDERS_SPLIT
    spec = options.log.spec(log, merged["log"])
    validations = ((options.validate,) if isinstance(options.validate, str)
                   else tuple(options.validate or ()))
    family = None
    if options.family:
        if options.temperature_column is not None:
            spec = replace(spec, columns={**spec.columns,
                                          "temperature": options.temperature_column})
        family = FamilySpec(
            temperatures_c=options.temperatures_c,
            temperature_column=options.temperature_column,
            knots_c=None if options.knots in (None, "auto") else tuple(options.knots),
            knot_count=options.knot_count, auto_knots=options.knots == "auto",
            smoothness=0.0 if options.smoothness is None else float(options.smoothness))
    return IdentifyRequest(
        log=spec, settings=settings, orders=orders,
        validate=None if not validations else spec.with_source(validations[0]),
        split=split, output_path=output_path,
        further_validations=tuple(spec.with_source(source) for source in validations[1:]),
        further_logs=tuple(spec.with_source(source) for source in sources[1:]),
        family=family, executor=executor)


def _check_executor(executor, options: IdentifyOptions) -> None:
    """Where the work runs is for the order search's candidates."""
    if executor is None or options.orders_auto or (executor.kind == "local"
                                                   and executor.jobs is None):
        return
    raise UsageError("where the work runs is for --orders auto's candidates (one fit's "
                     "--thresholds optimize runs its searches on this machine's cores by "
                     "itself; many logs: msmatool batch identify)",
                     setting="executor" if executor.kind != "local" else "jobs")


def _check_several(sources: list, options: IdentifyOptions) -> None:
    """What several logs and a family allow."""
    several = len(sources) > 1
    if "-" in sources and several:
        raise UsageError("stdin (-) can be only one log: give the logs as files")
    if several and options.split is not None:
        raise UsageError("--split cuts one log: with several, validate on --validate LOG",
                         setting="split")
    if options.orders_auto and options.family:
        raise UsageError("--orders auto chooses the orders of one model: give a family "
                         "--play-order and --deadzone-order", setting="orders")
    if several and options.orders_auto and options.validate is None:
        raise UsageError("--orders auto with several logs validates on a held-out log: give "
                         "--validate LOG", setting="orders")
    if not several and (options.offsets == "per-log" or options.log_weighting == "equal"):
        per_log = options.offsets == "per-log"
        raise UsageError(f"--{'offset per-log' if per_log else 'weight equal'} is for several "
                         "logs: give more than one",
                         setting="offsets" if per_log else "log_weighting")
    if options.temperatures_c is not None and options.temperature_column is not None:
        raise UsageError("give the temperature either per log (--temperature) or as a column "
                         "(--temperature-column), not both", setting="temperature")
    if len(set(sources)) != len(sources):
        twice = next(source for source in sources if sources.count(source) > 1)
        raise UsageError(f"{twice} is given twice: each log is fitted once")
    if options.temperatures_c is not None and not all(
            math.isfinite(value) for value in options.temperatures_c):
        raise UsageError("each log's temperature must be a finite number of °C, got "
                         + ",".join(f"{value:g}" for value in options.temperatures_c),
                         setting="temperature")
    if options.temperatures_c is not None and len(options.temperatures_c) != len(sources):
        raise UsageError(f"{len(options.temperatures_c)} temperature(s) for {len(sources)} "
                         "log(s): give one per log, in the logs' order", setting="temperature")
    if not options.family:
        for value, name in ((options.knots, "knots"), (options.knot_count, "knots"),
                            (options.smoothness, "smoothness")):
            if value is not None:
                raise UsageError(f"--{name} shapes a temperature family: give --temperature "
                                 "or --temperature-column too", setting=name)
        return
    if options.split is not None:
        raise UsageError("--split cuts one log: validate a family on --validate LOG",
                         setting="split")
    if options.validate is not None and options.temperature_column is None:
        raise UsageError("the validation log's temperature comes from its column: give "
                         "--temperature-column to validate a family", setting="validate")
    if options.offsets == "per-log":
        raise UsageError("a family's offset moves with the temperature: --offset per-log "
                         "does not apply", setting="offsets")
    if options.smoothness is not None and not options.smoothness >= 0:
        raise UsageError(f"must be a number >= 0, got {options.smoothness:g}",
                         setting="smoothness")
    if options.knot_count is not None and options.knot_count < 2:
        raise UsageError(f"a family needs 2 knots at least, got {options.knot_count}",
                         setting="knots")
    if isinstance(options.knots, tuple):
        from msmatool.hysteresis.family import knots_problem

        problem = knots_problem(options.knots)
        if problem is not None:
            raise UsageError(problem, setting="knots")


def _check_conflicts(log: str, options: IdentifyOptions) -> None:
    if options.refine is False and options.loss is not None:
        raise UsageError("the loss is the refinement's, which --no-refine skips", setting="loss")
    if options.validate is not None and options.split is not None:
        raise UsageError("give either --validate LOG2 or --split FRACTION, not both",
                         setting="split")
    if options.split is not None and not 0.0 < options.split < 1.0:
        raise UsageError(f"must be a fraction in (0, 1), got {options.split:g}",
                         setting="split")
    validations = ((options.validate,) if isinstance(options.validate, str)
                   else tuple(options.validate or ()))
    if "-" in validations and (log == "-" or len(validations) > 1):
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


def _order_search(section: dict, options: IdentifyOptions,
                  config_path: Optional[str]) -> OrderSearch:
    """The candidates: the file's ``[orders]`` bounds (checked first), the options' maxima
    over them. Bounds that leave no candidate are refused whichever of the two emptied them:
    the range is their combination."""
    from msmatool.formats.config import order_bounds

    from_file(lambda: order_bounds(section), config_path, "orders")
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


def request_fingerprint(request: IdentifyRequest, log_sha256: str,
                        validation_sha256: Optional[str] = None,
                        further_sha256: tuple = (),
                        further_validation_sha256: tuple = ()) -> str:
    """SHA-256 of everything that decides an identification's result: the logs' bytes, how
    they are read, the resolved settings, the order search, the validation and msmatool's
    version. Stored in the model file's provenance (``request_sha256``): ``batch --resume``
    skips a log whose model file has the fingerprint its request would have."""
    import hashlib
    import json

    from msmatool import __version__

    def reading(spec: LogSpec) -> dict:
        return {"columns": dict(spec.columns), "time": spec.time, "rate_hz": spec.rate_hz,
                "nan": spec.nan, "resample": spec.resample, "units": dict(spec.units),
                # only when given: the fingerprints of the requests before it stay as they were
                **({"decimal": spec.decimal} if spec.decimal else {})}

    described = {
        "msmatool": __version__, "log_sha256": log_sha256, "log": reading(request.log),
        "settings": request.settings.to_dict(),
        "orders": None if request.orders is None else asdict(request.orders),
        "validation_sha256": validation_sha256, "split": request.split,
        "validation_warmup_s": request.validation_warmup_s,
    }
    if request.further_logs:  # (absent for one log: the fingerprints of one log stay)
        described["further_logs"] = [{"sha256": sha, "log": reading(spec)}
                                     for sha, spec in zip(further_sha256, request.further_logs)]
    if request.family is not None:
        described["family"] = asdict(request.family)
    if request.further_validations:
        described["further_validations"] = list(further_validation_sha256)
    text = json.dumps(described, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


