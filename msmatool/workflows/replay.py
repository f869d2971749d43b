"""``replay``: a recorded run through the controller equations, or re-run in closed loop."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import DataError
from msmatool.workflows import text
from msmatool.workflows.control import ControlSettings, resolve_plant
from msmatool.workflows.inputs import (
    check_output, check_units, load_model, model_lambda, model_name, read_table, require_finite,
    write_output,
)


@dataclass(frozen=True)
class ReplayRequest:
    """Replay the run CSV ``run_path`` (columns ``reference``, ``position``, optionally
    ``current`` and ``desired``) with the model file's controller.

    Attributes
    ----------
    closed_loop : bool
        Re-run the recorded reference on the simulated actuator (at the run's own step) and
        compare the tracking with the record's, instead of feeding the recorded positions
        through the controller.
    """

    run_path: str
    model: object  # a model file's path, or a ModelDocument
    settings: ControlSettings
    adapt: bool = True
    closed_loop: bool = False
    output_path: Optional[str] = None


@dataclass(frozen=True, eq=False)
class ReplayOutcome:
    """The replayed run, its metrics (``recorded`` and ``simulated`` blocks in closed loop) and
    the source's name."""

    run: object
    metrics: dict
    source: str
    closed_loop: bool
    output_path: Optional[str]
    notes: tuple = ()

    def to_dict(self) -> dict:
        return {"metrics": self.metrics, "output": self.output_path}

    def csv(self) -> str:
        """The run CSV (17 significant digits: replay reproduces the currents exactly)."""
        from msmatool.formats.tables import csv_text

        return csv_text(self.run.table(), digits=17)

    def summary(self) -> str:
        if self.closed_loop:
            return (text.tracking_lines("recorded run", self.metrics["recorded"]) + "\n"
                    + text.tracking_lines("re-run on the simulated actuator",
                                          self.metrics["simulated"]))
        return text.tracking_lines(f"replayed {self.source}", self.metrics)


def run_replay(request: ReplayRequest, progress=None) -> ReplayOutcome:
    """Replay (or re-run) a recorded run; write the replayed columns if asked."""
    from msmatool.formats.logs import extract_signals
    from msmatool.formats.tables import csv_text

    check_output(request.output_path, request.run_path, request.model,
                 request.settings.plant_spec.source, *request.settings.config_paths)
    document = load_model(request.model)
    table = read_table(request.run_path)
    lowered = [name.lower() for name in table.names]
    selectors = {"reference": "reference", "position": "position"}
    for name in ("input", "current"):  # "current": the name before 0.2, still read
        if name in lowered:
            selectors["input"] = name
            break
    signals = extract_signals(table, selectors)
    for role in ("reference", "position"):
        check_units("output", signals.units[role], document.units["output"], signals.source)
    resolved = resolve_plant(request.settings, document, model_name(request.model))
    if request.closed_loop:
        run, metrics = _closed_loop(request, resolved, document, table, signals, progress)
    else:
        run, metrics = _open_loop(request, resolved.gains, document, signals)
    for name, block in (metrics.items() if request.closed_loop else [("replay", metrics)]):
        require_finite(block, f"{signals.source}: the {name} metrics")
    written = write_output(request.output_path, csv_text(run.table(), digits=17))
    notes = (resolved.plant.describe(),) + resolved.notes if request.closed_loop else ()
    return ReplayOutcome(run, metrics, signals.source, request.closed_loop, written, notes)


def _open_loop(request, gains, document, signals):
    from msmatool.control.simulation import replay

    _check_every_step(signals, gains.dt_s)
    run = replay(document.model, gains, signals.time, signals.values["reference"],
                 signals.values["position"], adapt=request.adapt,
                 lambda_initial_per_s=model_lambda(document))
    metrics = dict(run.metrics)
    if "input" in signals.values:
        difference = run.columns["input"] - signals.values["input"]
        run.columns["recorded_input"] = signals.values["input"]
        run.columns["input_difference"] = difference
        metrics["max_abs_input_difference"] = float(np.max(np.abs(difference)))
    return run, metrics


def _check_every_step(signals, dt_s: float) -> None:
    """A run thinned when it was recorded (one step in k) cannot be replayed: say so."""
    step = float((signals.time[-1] - signals.time[0]) / (signals.time.size - 1))
    ratio = step / dt_s
    if ratio > 1.5 and abs(ratio - round(ratio)) < 1e-6 * ratio:
        raise DataError(
            f"{signals.source}: its step is {step:g} s, {round(ratio)} times the controller's "
            f"dt_s ({dt_s:g} s): a run recorded one step in {round(ratio)} cannot be "
            "replayed, replay needs every step (record_every = 1)")


def _closed_loop(request, resolved, document, table, signals, progress):
    from msmatool.control.simulation import simulate
    from msmatool.control.tracking import tracking_metrics

    settings = request.settings
    dt = float((signals.time[-1] - signals.time[0]) / (signals.time.size - 1))
    run = simulate(document.model, replace(resolved.gains, dt_s=dt), settings.scenario,
                   resolved.plant, seed=settings.run.seed, adapt=request.adapt,
                   lambda_initial_per_s=model_lambda(document),
                   reference=signals.values["reference"], progress=progress)
    lowered = [name.lower() for name in table.names]
    recorded_desired = (table.columns[table.find("desired", "desired")]
                        if "desired" in lowered else run.columns["desired"])
    if not np.all(np.isfinite(recorded_desired)):
        row = int(np.argmax(~np.isfinite(recorded_desired)))
        raise DataError(f"{signals.source}: {table.where(row)}, column 'desired': not finite")
    # both on the measured position: the record has no other
    recorded = tracking_metrics(signals.time, recorded_desired, signals.values["position"],
                                None, float("nan"))
    recorded.pop("saturation_fraction")
    simulated = tracking_metrics(run.time, run.columns["desired"], run.columns["position"],
                                 None, run.metrics["saturation_fraction"])
    return run, {"recorded": recorded, "simulated": simulated}
