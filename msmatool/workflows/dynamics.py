"""``dynamics``: lambda* of the first-order dynamics from a step response, into the model file."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from msmatool.warning_texts import warned
from msmatool.workflows import text
from msmatool.workflows.inputs import LogSpec, check_output, require_finite, write_output


@dataclass(frozen=True)
class DynamicsRequest:
    """Fit lambda* of P(s) = lambda*/(s + lambda*) to ``step_log`` with the model file's model.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
    step_log : LogSpec
    warmup_s : float
        Seconds at the start left out of the fit.
    output_path : str, optional
        The model file with its ``dynamics`` block.
    temperature_c, temperature_column : optional
        A temperature family's temperature along the step log, as for
        :class:`~msmatool.workflows.predict.PredictRequest`.
    """

    model: object  # a model file's path, or a ModelDocument
    step_log: LogSpec
    warmup_s: float = 0.0
    output_path: Optional[str] = None
    temperature_c: Optional[float] = None
    temperature_column: Optional[str] = None

    def __post_init__(self):
        from msmatool.workflows.predict import check_temperature_options

        check_temperature_options(self.temperature_c, self.temperature_column)


@dataclass(frozen=True, eq=False)
class DynamicsOutcome:
    document: object  # the model file with the dynamics block
    fit: object       # DynamicsFit
    source: str
    warnings: tuple
    output_path: Optional[str]
    log_columns: tuple = ()  # the step log's LogColumns: its columns and their units

    def to_dict(self) -> dict:
        return {"lambda": self.fit.lambda_per_s, "unit": "1/s",
                "fit": self.document.extra["dynamics"]["fit"], "model": self.output_path,
                **text.columns_entries(self.log_columns)}

    def summary(self) -> str:
        fit, unit = self.fit, self.document.units["output"]
        return "".join(line + "\n" for line in text.columns_lines(self.log_columns)) + (
                f"lambda* = {fit.lambda_per_s:.4g} 1/s (time constant "
                f"{1e3 / fit.lambda_per_s:.3g} ms) from {self.source}: rms error "
                f"{fit.rms_error:.4g} {unit} with dynamics, {fit.rms_error_static:.4g} without")


def run_dynamics(request: DynamicsRequest) -> DynamicsOutcome:
    """Estimate lambda* and add it to the model file's ``dynamics`` block (a temperature
    family's static model is taken along the step log's temperature).

    Raises
    ------
    UsageError
        A temperature for a single model.
    ModelError
        A family without a temperature.
    """
    from msmatool.control.step_response import estimate_bandwidth
    from msmatool.formats.modelfile import quasi_static_lambda, with_dynamics
    from msmatool.workflows.predict import FamilyAlongTemperature, read_log_and_model

    check_output(request.output_path, request.model, request.step_log.source)
    signals, document, temperature = read_log_and_model(
        request.step_log, request.model, "dynamics", request.temperature_c,
        request.temperature_column, request.output_path)
    current = signals.values["input"]
    model = (document.model if temperature is None
             else FamilyAlongTemperature(document.model, temperature.values))
    fit = estimate_bandwidth(model, signals.time, current, signals.values["output"],
                             warmup_s=request.warmup_s)
    require_finite(fit.to_dict(), f"the dynamics fit on {signals.source}")
    updated = with_dynamics(document, fit, signals.source, signals.sha256)
    written = write_output(request.output_path, updated.to_json())
    warnings = tuple(signals.warnings) + (
        (temperature.warning,) if temperature is not None and temperature.warning else ())
    identified_through = quasi_static_lambda(document)
    if identified_through is not None:
        warnings += (warned(
            "dynamics_other_lag", f"the model was identified through a lag of lambda* = "
            f"{identified_through:.4g} 1/s, and its fit block scores that lag; its predictions "
            f"now run through {fit.lambda_per_s:.4g} 1/s (identify again with "
            f"--bandwidth-per-s {fit.lambda_per_s:.4g} to fit its loops through this one)"),)
    return DynamicsOutcome(updated, fit, signals.source, warnings, written,
                           (signals.columns(),))
