"""What an identification produced (:class:`IdentifyOutcome`) and its text summary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from msmatool.workflows import text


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
    log_columns : tuple of LogColumns
        The columns of every log read and their units (the fitted logs first, then the
        validation logs).
    """

    document: object
    result: object
    validation: object
    selection: object
    source: str
    split: Optional[float]
    warnings: tuple
    output_path: Optional[str]
    log_columns: tuple = ()

    def to_dict(self) -> dict:
        document = self.document.to_dict()
        out = {"model": self.output_path, "fit": document["fit"],
               **text.columns_entries(self.log_columns)}
        if "dynamics" in document:  # the lag the model was identified through
            out["dynamics"] = document["dynamics"]
        return out

    def orders_table(self) -> str:
        """The candidates of ``--orders auto`` with the score rule (empty without a search)."""
        if self.selection is None:
            return ""
        return (f"orders tried (score = validation nrmse x (1 + {self.selection.penalty:g} x "
                f"parameters), validated on {text.validation_name(self.validation)}):\n"
                + self.selection.table())

    def _per_log_lines(self) -> list:
        """With several logs: one line per log (nrmse, max error, its offset), and for a
        family its knots."""
        entries = self.document.fit.to_dict().get("logs") or []
        unit = self.document.units["output"]
        lines = []
        model = self.result.model
        if hasattr(model, "temperatures_c"):
            lines.append("  family   knots at " + ", ".join(
                f"{value:g}" for value in model.temperatures_c) + " °C, offsets " + ", ".join(
                f"{value:.6g}" for value in model.offsets) + f" {unit}")
        for entry in entries:
            offset = (f", offset {entry['offset']:.6g} {unit}" if entry.get("offset") is not None
                      else "")
            lines.append(f"  {entry.get('source', entry.get('name', 'log'))}: nrmse "
                         f"{entry['nrmse_percent']:.3f} %, max error "
                         f"{entry['max_error_percent_of_range']:.3f} % of range{offset}")
        return lines

    def _lag_line(self) -> str:
        """The lag the model was identified through ("" without one)."""
        bandwidth = self.result.settings.bandwidth_per_s
        if bandwidth is None:
            return ""
        search = self.result.bandwidth_search
        how = ("given" if search is None else
               f"searched over {len(search.bandwidths_per_s)} candidates")
        if search is not None and search.rms_error_without_lag is not None:
            unit = self.document.units["output"]
            how += (f"; rms error {self.result.fit.rms_error:.4g} {unit}, "
                    f"{search.rms_error_without_lag:.4g} {unit} without the lag")
        return (f"  lag        lambda* = {bandwidth:.4g} 1/s (time constant "
                f"{1e3 / bandwidth:.4g} ms, {how}): the model is the quasi-static "
                "characteristic, its predictions run through the lag")

    def summary(self) -> str:
        """The fit (and validation) metrics as text."""
        result, fit = self.result, self.document.fit
        settings = result.settings
        if hasattr(result, "knot_samples"):  # a family: its own refinement over the knots
            refined = f", the knots refined together in {result.iterations} iterations"
        else:
            refined = (f", refined in {result.refinement.iterations} iterations"
                       if result.refinement else "")
        cut = f" (first {self.split:g})" if self.split is not None else ""
        knots = getattr(result.model, "temperatures_c", None)
        what = "" if knots is None else f"a temperature family at {knots.size} knots, "
        lines = [text.metrics_lines(
            f"identified {what}N = {settings.play_order}, L = {settings.deadzone_order} from "
            f"{self.source}{cut} (thresholds {settings.threshold_placement}, warm-up "
            f"{result.warmup_s:g} s, QP {result.status}{refined})", fit,
            self.document.units["output"])]
        lines[:0] = text.columns_lines(self.log_columns)
        lines.extend(self._per_log_lines())
        lag = self._lag_line()
        if lag:
            lines.append(lag)
        if self.validation is not None:
            lines.append(text.metrics_lines(
                f"validated on {text.validation_name(self.validation)}", fit["validation"],
                self.document.units["output"],
                [text.mean_error_row(self.validation, self.document.units["output"])]))
            for part in self.validation.parts:
                lines.append(f"  {part.source}: nrmse {part.fit.nrmse_percent:.3f} %, max "
                             f"error {part.fit.max_error_percent_of_range:.3f} % of range, "
                             f"mean error {part.mean_error:+.4g} "
                             f"{self.document.units['output']}")
        return "\n".join(lines)
