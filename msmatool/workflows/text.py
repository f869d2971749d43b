"""Plain-text summaries of workflow results (what the CLI prints on stderr)."""

from __future__ import annotations


def rows(title: str, entries) -> str:
    """``title`` then one indented, aligned ``name  value`` line per entry."""
    width = max(len(name) for name, _ in entries)
    return "\n".join([title] + [f"  {name:<{width}}  {value}" for name, value in entries])


def metrics_lines(title: str, fit, output_unit: str, extra=()) -> str:
    """A fit block's (or FitMetrics dict's) metrics, one per line (the rms error in
    ``output_unit``)."""
    return rows(title, [
        ("samples", f"{fit['samples']}"),
        ("nrmse", f"{fit['nrmse_percent']:.3f} % of range"),
        ("max error", f"{fit['max_error_percent_of_range']:.3f} % of range, "
                      f"{fit['max_error_percent_of_peak']:.3f} % of peak"),
        ("rms error", f"{fit['rms_error']:.4g} {output_unit}"),
        ("fit", f"{fit['fit_percent']:.2f} %"),
        *extra,
    ])


def mean_error_row(validation, output_unit: str) -> tuple:
    """The mean error between runs of a Validation, and the nrmse without it."""
    return ("mean error", f"{validation.mean_error:+.4g} {output_unit} (nrmse "
                          f"{validation.nrmse_without_mean_error_percent:.3f} % without it: an "
                          "offset between runs is not hysteresis)")


def validation_name(validation) -> str:
    """Where a Validation's samples came from."""
    if validation.kind == "split":
        return f"{validation.source} after the cut at {validation.start_s:g} s"
    if validation.kind == "logs":
        return f"{len(validation.parts)} logs ({validation.source}), each after its warm-up"
    return f"{validation.source} (after its {validation.start_s:g} s warm-up)"


def tracking_lines(title: str, metrics: dict, units: dict) -> str:
    """Tracking metrics, one per line, each in its unit (``units``: the model's "input" and
    "output"; the saturation as a percentage; a phase the run does not reach: "-")."""
    def value_text(name, value):
        if value is None:
            return "-"
        if name == "saturation_fraction":
            return f"{100.0 * value:.3g} % of the steps at an input limit"
        number = f"{value:.4g}" if isinstance(value, float) else f"{value}"
        unit = units["input"] if name.endswith("input_difference") else units["output"]
        return f"{number} {unit}"

    return rows(title, [(name, value_text(name, value)) for name, value in metrics.items()])


def columns_lines(columns) -> list:
    """The summary's lines of the logs' columns and units (LogColumns): one ``columns: ...``
    for one log, one ``columns of LOG: ...`` per log for several."""
    return [entry.line(named=len(columns) > 1) for entry in columns]


def columns_entries(columns) -> dict:
    """``--json``'s entries of the logs' columns and units: ``columns`` (the first log's,
    role -> column, unit, from), and ``columns_of_logs`` (every log's) for several logs."""
    if not columns:
        return {}
    out = {"columns": columns[0].to_dict()}
    if len(columns) > 1:
        out["columns_of_logs"] = [{"log": entry.source, **entry.to_dict()}
                                  for entry in columns]
    return out
