"""``identify``: a lab log in, a model file out (optionally validated, with chosen orders).

:func:`run_identify` reads the log(s), identifies, validates and writes the model file. The
request and its resolution are in :mod:`~msmatool.workflows.identify_options`, the outcome in
:mod:`~msmatool.workflows.identify_outcome`; both are re-exported here.
"""

from __future__ import annotations

import copy
from contextlib import contextmanager
from dataclasses import replace

from msmatool.errors import DataError
from msmatool.workflows.identify_options import (  # noqa: F401  (re-exported)
    DEFAULT_KNOT_COUNT, MAX_DISTINCT_KNOTS, Auto, FamilySpec, IdentifyOptions, IdentifyRequest,
    LogOptions, OrderSearch, identify_request, request_fingerprint,
)
from msmatool.workflows.identify_outcome import IdentifyOutcome  # noqa: F401  (re-exported)
from msmatool.workflows.inputs import (
    DEFAULT_UNITS, check_output, check_units, default_column_units, require_finite,
    write_output,
)


def run_identify(request: IdentifyRequest, progress=None) -> IdentifyOutcome:
    """Read the log(s), identify (or choose the orders), validate, write the model file."""
    from msmatool.formats.modelfile import identified_document
    from msmatool.hysteresis import validation as held_out
    from msmatool.hysteresis.identification import (
        BANDWIDTH_AUTO, bandwidth_search_warnings, identify_logs,
    )
    from msmatool.hysteresis.noise import sensor_noise_rms

    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, *(spec.source for spec in request.logs),
                 *(spec.source for spec in request.validations))
    logs = [spec.read(default_column_units(), request.output_path) for spec in request.logs]
    signals = logs[0]
    warnings = []
    for log in logs:
        _check_scale(log)
        warnings.extend(log.warnings)
    units = {role: signals.units[role] or DEFAULT_UNITS[role] for role in ("input", "output")}
    for other in logs[1:]:
        _check_same_signals(signals, other, units, "a log fitted with it")
    if request.family is not None:
        return _run_family(request, logs, units, warnings, report)
    time, current, displacement = signals.time, signals.values["input"], signals.values["output"]
    fit_log = (time, current, displacement)
    fit_logs = [(log.time, log.values["input"], log.values["output"]) for log in logs]
    check, second = None, None
    if request.validate is not None:
        seconds = _read_validations(request, signals, units, warnings)
        second = seconds[0]
        warmup_s = (request.settings.warmup_s if request.validation_warmup_s is None
                    else request.validation_warmup_s)
        # picklable validations: the --orders auto candidates may run in other processes
        checks = tuple(held_out.LogValidation(log.time, log.values["input"],
                                              log.values["output"], log.source, warmup_s)
                       for log in seconds)
        check = checks[0] if len(checks) == 1 else held_out.LogsValidation(checks)
    elif request.split is not None:
        cut = held_out.split_sample(time, request.split)
        fit_log = (time[:cut], current[:cut], displacement[:cut])
        fit_logs = [fit_log]
        check = held_out.SplitValidation(time, current, displacement, cut, signals.source,
                                         request.split)
    settings, selection, validation = request.settings, None, None
    if request.orders is not None:
        lag_search = None
        if settings.bandwidth_per_s == BANDWIDTH_AUTO:
            # the lag first, at the given orders; then the orders, at that lag
            with _naming_logs(logs):
                lagged = identify_logs(fit_logs, settings, report)
            lag_search = lagged.bandwidth_search
            settings = replace(settings, bandwidth_per_s=lagged.settings.bandwidth_per_s)
            # the orders' fit does not repeat what the search said
            warnings.extend(bandwidth_search_warnings(lag_search))
        if check is not None:
            check = check.with_lag(settings.bandwidth_per_s)
        selection = _select_orders(request, fit_logs if len(fit_logs) > 1 else fit_log,
                                   check, settings, report)
        result, validation = selection.result, selection.validation
        if lag_search is not None:
            result = replace(result, bandwidth_search=lag_search)
            selection = replace(selection, result=result)
        settings = replace(result.settings, bandwidth_per_s=request.settings.bandwidth_per_s)
    else:
        with _naming_logs(logs):
            result = identify_logs(fit_logs, settings, report)
        if check is not None:
            report("validation", 0, 1)
            validation = check.with_lag(result.settings.bandwidth_per_s)(result.model)
    if validation is not None and validation.warning:
        warnings.append("validation: " + validation.warning)  # advised already
    warnings.extend(_named(result.warnings, logs))
    if result.glitches is not None and result.glitches.message(units["output"]):
        warnings.append(result.glitches.message(units["output"]))
    if len(logs) == 1:
        fitted = slice(result.warmup_samples, fit_log[0].size)
        noise_rms = sensor_noise_rms(fit_log[2][fitted], result.predicted[fitted])
    else:
        noise_rms = _noise_rms_of_logs(logs, result.logs)
    document = identified_document(result, signals if len(logs) == 1 else logs, units, {
        "identify": settings.to_dict(),
        "log": _log_config(signals),
        **({"logs": [_log_config(log) for log in logs]} if len(logs) > 1 else {}),
        "validation": None if check is None else (
            {"split": request.split} if second is None else _validation_config(seconds)),
    }, validation=validation, orders=selection,
        fitted_rows=slice(0, fit_log[0].size) if len(logs) == 1 else slice(None),
        noise_rms=noise_rms)
    document = _finish_document(document, request, logs, result,
                                seconds if second is not None else ())
    if validation is not None:
        require_finite(validation.fit.to_dict(), f"the validation on {validation.source}")
    written = write_output(request.output_path, document.to_json())
    return IdentifyOutcome(document=document, result=result, validation=validation,
                           selection=selection, source=_sources(logs), split=request.split,
                           warnings=tuple(warnings), output_path=written,
                           log_columns=_columns(logs, seconds if second is not None else ()))


def _columns(logs, validations) -> tuple:
    """The columns and units of every log read, the fitted ones first (LogColumns)."""
    return tuple(log.columns() for log in (*logs, *validations))


def _noise_rms_of_logs(logs, fits) -> float:
    """The sensor noise of several logs' residuals after their warm-ups (each log's
    :class:`~msmatool.hysteresis.identification.PerLogMetrics` in ``fits``), output units."""
    from msmatool.hysteresis.noise import sensor_noise_rms

    import numpy as np

    return sensor_noise_rms(
        np.concatenate([log.values["output"][fit.warmup_samples:]
                        for log, fit in zip(logs, fits)]),
        np.concatenate([fit.predicted[fit.warmup_samples:] for fit in fits]))


def _log_config(signals) -> dict:
    return {"source": signals.source, "columns": signals.names,
            "sample_rate_hz": signals.sample_rate_hz}


def _sources(logs) -> str:
    return logs[0].source if len(logs) == 1 else ", ".join(log.source for log in logs)


def _named(warnings, logs) -> list:
    """The identification's warnings with "log 2" replaced by the log's file name."""
    if len(logs) == 1:
        return list(warnings)
    out = []
    for warning in warnings:
        for index, log in reversed(list(enumerate(logs))):
            warning = warning.replace(f"log {index + 1}:", f"{log.source}:")
        out.append(warning)
    return out


@contextmanager
def _naming_logs(logs):
    """An error of the identification about "log 2" re-raised naming the log's file."""
    from msmatool.errors import MsmaError

    try:
        yield
    except MsmaError as exc:
        if len(logs) == 1:
            raise
        text = _named([str(exc)], logs)[0]
        if text == str(exc):
            raise
        renamed = copy.copy(exc)
        renamed.args = (text,)
        raise renamed from None


def _read_validations(request, signals, units, warnings) -> tuple:
    """Every validation log, read and checked against the fitted log's signals."""
    seconds = tuple(spec.read(default_column_units()) for spec in request.validations)
    for log in seconds:
        warnings.extend(log.warnings)
        _check_same_signals(signals, log, units)
    return seconds


def _validation_config(seconds) -> dict:
    if len(seconds) == 1:
        return {"log": seconds[0].source, "input_sha256": seconds[0].sha256}
    return {"logs": [{"log": log.source, "input_sha256": log.sha256} for log in seconds]}


def _finish_document(document, request, logs, result, seconds):
    """The document with the request's fingerprint, every log's SHA-256 and the fitted
    ranges over all the logs; refuses non-finite metrics."""
    fit = document.fit.to_dict()
    if fit.get("logs"):  # several logs, or a family (even of one log)
        for entry, log in zip(fit["logs"], logs):
            entry["source"] = log.source
            require_finite(entry, f"the identification on {log.source}")
        document = replace(document, fit=fit)
    document = replace(document, provenance={
        **document.provenance, "request_sha256": request_fingerprint(
            request, logs[0].sha256, seconds[0].sha256 if seconds else None,
            further_sha256=tuple(log.sha256 for log in logs[1:]),
            further_validation_sha256=tuple(log.sha256 for log in seconds[1:]))})
    sources = _sources(logs)
    require_finite(result.fit.to_dict(), f"the identification on {sources}")
    return document


def _run_family(request: IdentifyRequest, logs, units, warnings, report) -> IdentifyOutcome:
    """A temperature family from the logs (one temperature per log, or their column)."""
    from msmatool.formats.modelfile import identified_document
    from msmatool.hysteresis.family_fit import identify_family
    from msmatool.hysteresis.validation import combined_validation, validate_family_log

    import numpy as np

    family = request.family
    if family.temperature_column is not None:
        temperatures = [log.values["temperature"] for log in logs]
    else:
        temperatures = [np.full(log.time.size, value)
                        for log, value in zip(logs, family.temperatures_c)]
    knots = family.knots_for(temperatures)
    fit_logs = [(log.time, log.values["input"], log.values["output"]) for log in logs]
    with _naming_logs(logs):
        result = identify_family(fit_logs, temperatures, knots, request.settings,
                                 family.smoothness, report)
    warnings.extend(_named(result.warnings, logs))
    validation, seconds = None, ()
    if request.validate is not None:
        seconds = _read_validations(request, logs[0], units, warnings)
        report("validation", 0, 1)
        warmup_s = (request.settings.warmup_s if request.validation_warmup_s is None
                    else request.validation_warmup_s)
        parts = [(validate_family_log(
            result.model, log.time, log.values["input"], log.values["output"],
            log.values["temperature"], log.source, warmup_s,
            bandwidth_per_s=result.settings.bandwidth_per_s), log.values["output"])
            for log in seconds]
        validation = parts[0][0] if len(parts) == 1 else combined_validation(parts)
        if validation.warning:
            warnings.append("validation: " + validation.warning)  # advised already
    document = identified_document(result, logs if len(logs) > 1 else logs[0], units, {
        "identify": request.settings.to_dict(),
        "family": {"temperatures_c": family.temperatures_c,
                   "temperature_column": family.temperature_column, "knots_c": list(knots),
                   "smoothness": family.smoothness},
        "log": _log_config(logs[0]),
        "logs": [_log_config(log) for log in logs],
        "validation": None if not seconds else _validation_config(seconds),
    }, validation=validation, fitted_rows=slice(None),
        noise_rms=_noise_rms_of_logs(logs, result.logs))
    document = _finish_document(document, request, logs, result, seconds)
    written = write_output(request.output_path, document.to_json())
    return IdentifyOutcome(document=document, result=result, validation=validation,
                           selection=None, source=_sources(logs), split=None,
                           warnings=tuple(warnings), output_path=written,
                           log_columns=_columns(logs, seconds))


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


_SCALE_LIMITS = (1e-100, 1e100)


def _check_scale(signals) -> None:
    """Refuse a log whose values cannot be normalized in double precision."""
    import numpy as np

    low, high = _SCALE_LIMITS
    for role in ("input", "output"):
        values = signals.values[role]
        # in Python floats: a span beyond the double range is inf without numpy's warning
        span = float(np.max(values)) - float(np.min(values))
        peak = float(np.max(np.abs(values)))
        if span > 0 and not (low < span and peak < high):
            raise DataError(f"{signals.source}: the {role} spans {span:.3g} (largest "
                            f"|value| {peak:.3g}): values this small or large cannot be "
                            "normalized in double precision; rescale the log (e.g. to um)")
        if 0 < span < 1e4 * np.finfo(np.float64).eps * peak:
            raise DataError(f"{signals.source}: the {role} spans {span:.3g} around {peak:.6g}: "
                            "a range below the precision of its values (subtract the offset "
                            "before logging, or log more digits)")


def _check_same_signals(first, second, units: dict, what: str = "a validation log") -> None:
    """A validation log (or another log fitted with it) must hold the same signals as the
    fitted one, in the same units."""
    for role in ("input", "output"):
        check_units(role, second.units[role] or DEFAULT_UNITS[role], units[role],
                    second.source, f"the {role} of {first.source}")
        first_name, second_name = first.names[role], second.names[role]
        if (first_name.lower() != second_name.lower()
                and not (first_name.isdigit() or second_name.isdigit())):
            raise DataError(
                f"{second.source}: the {role} is column '{second_name}' but in "
                f"{first.source} it is '{first_name}': {what} needs the same "
                "signals (rename the column so that both headers agree)")
