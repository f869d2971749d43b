"""``predict``: a model's prediction of a log, with the evaluation ``identify --validate`` makes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


from msmatool.workflows import text
from msmatool.workflows.inputs import (
    LogSpec, check_output, check_units, load_model, require_finite, write_output,
)


@dataclass(frozen=True)
class PredictRequest:
    """Predict ``log`` with a model.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
    log : LogSpec
    warmup_s : float, optional
        Seconds excluded from the metrics; None: until every play has forgotten its state.
    output_path : str, optional
        CSV ``time,input,measured,predicted,error`` to write.
    """

    model: object  # a model file's path, or a ModelDocument
    log: LogSpec
    warmup_s: Optional[float] = None
    output_path: Optional[str] = None


@dataclass(frozen=True, eq=False)
class PredictOutcome:
    """The evaluation (:class:`~msmatool.hysteresis.validation.Validation`), the glitches, the
    prediction's columns and what was written."""

    document: object
    source: str
    evaluation: object
    glitches: object
    columns: dict
    warnings: tuple
    output_path: Optional[str]

    def to_dict(self) -> dict:
        evaluation = self.evaluation
        return {"warmup_s": evaluation.start_s, "metrics": evaluation.fit.to_dict(),
                "mean_error": evaluation.mean_error,
                "nrmse_without_mean_error_percent": evaluation.nrmse_without_mean_error_percent,
                "glitches": self.glitches.to_dict()}

    def csv(self, progress=None):
        """The CSV text as chunks (:func:`~msmatool.formats.tables.csv_chunks`)."""
        from msmatool.formats.tables import csv_chunks

        return csv_chunks(self.columns, progress=progress)

    def csv_bytes(self, progress=None):
        """The CSV as chunks of bytes, for a file
        (:func:`~msmatool.formats.tables.csv_byte_chunks`: no text to encode again)."""
        from msmatool.formats.tables import csv_byte_chunks

        return csv_byte_chunks(self.columns, progress=progress)

    def summary(self, model_name: str) -> str:
        evaluation = self.evaluation
        return text.metrics_lines(
            f"{self.source} with {model_name} (warm-up {evaluation.start_s:g} s)",
            evaluation.fit.to_dict(),
            [text.mean_error_row(evaluation, self.document.units["output"])])


def run_predict(request: PredictRequest, progress=None) -> PredictOutcome:
    """The model's prediction of the log and its metrics after the warm-up."""
    report = progress or (lambda stage, done, total: None)
    check_output(request.output_path, request.model, request.log.source)
    # the log before the model: the model and the evaluation bring numba and its compiled
    # kernels, which would otherwise be resident under the CSV parser's peak (a 10-million-row
    # log: 0.84 GB at most resident instead of 1.01 GB)
    signals = request.log.read()
    document = load_model(request.model)
    for role in ("input", "output"):
        check_units(role, signals.units[role], document.units[role], signals.source)
    report("predict", 0, 1)
    from msmatool.hysteresis.identify import find_glitches
    from msmatool.hysteresis.validation import validate_log

    measured = signals.values["output"]
    evaluation = validate_log(document.model, signals.time, signals.values["input"], measured,
                              signals.source, warmup_s=request.warmup_s)
    require_finite({**evaluation.fit.to_dict(), "mean_error": evaluation.mean_error},
                   f"{signals.source} with the model")
    warnings = list(signals.warnings)
    if evaluation.warning:
        warnings.append(evaluation.warning)
    glitches = find_glitches(signals.time, measured, evaluation.predicted,
                             start=evaluation.start_sample)
    message = glitches.message(document.units.get("output", ""))
    if message:
        warnings.append(message)
    columns = {"time": signals.time, "input": signals.values["input"], "measured": measured,
               "predicted": evaluation.predicted, "error": measured - evaluation.predicted}
    outcome = PredictOutcome(document=document, source=signals.source, evaluation=evaluation,
                             glitches=glitches, columns=columns, warnings=tuple(warnings),
                             output_path=None)
    if request.output_path is None:
        return outcome
    write_output(request.output_path, outcome.csv_bytes(report))
    return PredictOutcome(document, signals.source, evaluation, glitches, columns, tuple(warnings),
                          request.output_path)
