"""``replay``: a recorded run through the controller equations, or re-run in closed loop."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import DataError, ModelError, UsageError
from msmatool.warning_texts import warned
from msmatool.workflows import text
from msmatool.workflows.control import (
    ControlSettings, controller_gains_for, plant_input_limits, resolve_plant,
)
from msmatool.workflows.inputs import (
    check_output, check_units, load_model, model_name, model_sha256, read_table,
    output_size_warnings, require_finite, write_output,
)
from msmatool.workflows.predict import (
    TEMPERATURE_ROLE, check_temperature_options, require_celsius,
    single_model_given_a_temperature,
)
from msmatool.workflows.simulate import (
    PREAMBLE_BYTES, family_controller_note, is_family, is_sha256, read_run_preamble,
    run_csv_text, run_table,
)


#: the column of a run CSV holding the plant's (true) temperature, °C
TEMPERATURE_COLUMN = "temperature"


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
    temperature_column : str, optional
        A column of the run in °C (name or 0-based index). Without ``closed_loop``: the
        measured temperature a temperature family's controller reads at each sample (a run
        simulated with a family records it as ``temperature_measured``). With it: the plant's
        temperature, by default the run's ``temperature`` column when it has one (the true
        temperature a simulated run records).
    temperature_c : float, optional
        One temperature for the whole run instead, °C.

    Without ``closed_loop``, a family's controller needs one of the two and a single model's
    takes neither. With it, the temperature is the re-run plant's, for any model (a family's
    controller reads it with the temperature sensor's noise, as in ``simulate``), so that a
    heated run is re-run heated; a run without a temperature column is re-run at the
    scenario's temperature.
    """

    run_path: str
    model: object  # a model file's path, or a ModelDocument
    settings: ControlSettings
    adapt: bool = True
    closed_loop: bool = False
    output_path: Optional[str] = None
    temperature_column: Optional[str] = None
    temperature_c: Optional[float] = None

    def __post_init__(self):
        # the same refusals, texts and exit codes as predict's and compensate's
        check_temperature_options(self.temperature_c, self.temperature_column)


def check_replay_options(closed_loop: bool, temperature_c: Optional[float],
                         temperature_column: Optional[str], bandwidth_per_s: Optional[float],
                         noise_rms: Optional[float]) -> None:
    """Refuse, before any file is read, a temperature given twice (as :class:`ReplayRequest`
    does) and, without ``closed_loop``, a plant's lambda* or noise: the record's measurements
    stand for the plant."""
    check_temperature_options(temperature_c, temperature_column)
    if not closed_loop:
        for setting, value in (("bandwidth_per_s", bandwidth_per_s), ("noise_rms", noise_rms)):
            if value is not None:
                raise UsageError("is for --closed-loop: without it the record's measurements "
                                 "stand for the plant", setting=setting)


@dataclass(frozen=True, eq=False)
class ReplayOutcome:
    """The replayed run, its metrics (``recorded`` and ``simulated`` blocks in closed loop) and
    the source's name."""

    run: object
    metrics: dict
    source: str
    closed_loop: bool
    output_path: Optional[str]
    model_sha256: str  # of the model replayed with, recorded in the replayed run's CSV
    model_units: dict  # its "input" and "output" units, in the CSV's header
    notes: tuple = ()
    warnings: tuple = ()  # e.g. the run was recorded with another model

    def to_dict(self) -> dict:
        return {"metrics": self.metrics, "output": self.output_path}

    def csv(self) -> str:
        """The replayed run's CSV (:func:`~msmatool.workflows.simulate.run_csv_text`: the
        model's SHA-256, then 17 significant digits)."""
        return run_csv_text(self.run, self.model_sha256, self.model_units)

    def summary(self) -> str:
        if self.closed_loop:
            # both of the measured position, the one the record has (so the re-run's differ
            # from simulate's, which are of its position_true, by the sensor noise)
            return (text.tracking_lines("recorded run (errors of the measured position)",
                                        self.metrics["recorded"], self.model_units) + "\n"
                    + text.tracking_lines("re-run on the simulated actuator (errors of its "
                                          "measured position)", self.metrics["simulated"],
                                          self.model_units))
        # the measured position is what the controller saw and all a lab's record has (a
        # simulated run's metrics in simulate are of its position_true)
        return text.tracking_lines(f"replayed {self.source} (errors of the measured position)",
                                   self.metrics, self.model_units)


def run_replay(request: ReplayRequest, progress=None) -> ReplayOutcome:
    """Replay (or re-run) a recorded run; write the replayed columns if asked."""
    from msmatool.control.simulation import RUN_INPUT_COLUMNS
    from msmatool.formats.logs import extract_signals

    check_output(request.output_path, request.run_path, request.model,
                 request.settings.plant_spec.source, *request.settings.config_paths)
    from msmatool.formats.modelfile import knots_text

    document = load_model(request.model)
    sha256 = model_sha256(request.model)
    table, head = _read_run(request.run_path)
    preamble = read_run_preamble(head, table.source)
    provenance_warnings, provenance_notes = _check_recorded_model(
        preamble.model_sha256, sha256, table.source, model_name(request.model),
        request.closed_loop)
    name = model_name(request.model)
    family = is_family(document)
    lowered = [column.lower() for column in table.names]
    temperature_column = request.temperature_column
    if (request.closed_loop and temperature_column is None and request.temperature_c is None
            and TEMPERATURE_COLUMN in lowered):
        temperature_column = TEMPERATURE_COLUMN  # the record's plant temperature, re-run
    temperature_given = temperature_column is not None or request.temperature_c is not None
    if family and not temperature_given:
        needed = ("re-running it needs the plant's temperature: a column of the run (a "
                  "simulated run's 'temperature')" if request.closed_loop
                  else "replaying it needs the measured temperature: a column of the run")
        raise ModelError(f"{name}: is a temperature family ({knots_text(document.model)}); "
                         f"{needed}, or one temperature for all of it", remedy="temperature")
    if not family and temperature_given and not request.closed_loop:
        raise single_model_given_a_temperature(name, request.temperature_c)
    selectors = {"reference": "reference", "position": "position"}
    for column in RUN_INPUT_COLUMNS:
        if column in lowered:
            selectors["input"] = column
            break
    if temperature_column is not None:
        selectors[TEMPERATURE_ROLE] = temperature_column
    signals = extract_signals(table, selectors)
    for role in ("reference", "position"):
        check_units("output", signals.units[role], document.units["output"], signals.source)
    if "input" in signals.units:
        check_units("input", signals.units["input"], document.units["input"], signals.source)
    if temperature_column is not None:
        require_celsius(signals)
        temperature = signals.values[TEMPERATURE_ROLE]
    elif request.temperature_c is not None:
        temperature = np.full(signals.time.size, float(request.temperature_c))
    else:
        temperature = None
    recorded_lambda = _recorded_initial_lambda(table)
    if request.closed_loop:
        resolved = resolve_plant(request.settings, document, name, sha256, recorded_lambda)
        run, metrics = _closed_loop(request, resolved, document, table, signals, temperature,
                                    progress)
        notes, tuned_warnings = (resolved.plant.describe(),) + resolved.notes, resolved.warnings
    else:  # the recorded measurements drive the controller: no plant is simulated
        tuned_warnings = request.settings.tuned_warnings(document, name, sha256)
        limits = _recording_limits(request.settings, document, name, preamble, table.source)
        run, metrics = _open_loop(request, controller_gains_for(request.settings, document,
                                                                limits, recorded_lambda),
                                  document, signals, temperature)
        notes = ()
    for block_name, block in (metrics.items() if request.closed_loop
                              else [("replay", metrics)]):
        require_finite(block, f"{signals.source}: the {block_name} metrics")
    written = (None if request.output_path is None
               else write_output(request.output_path, run_table(run, sha256, document.units)))
    if family:
        notes += (family_controller_note(
            document.model, name,
            request.settings.temperature_noise_rms_c if request.closed_loop else None,
            temperature),)
    return ReplayOutcome(run, metrics, signals.source, request.closed_loop, written, sha256,
                         document.units,
                         notes + provenance_notes,
                         provenance_warnings + tuned_warnings + output_size_warnings(written))


def _recorded_initial_lambda(table) -> Optional[float]:
    """The lambda_hat a run recorded at its first sample (its controller's lambda_hat(0):
    every recorded estimate is the one used there), or None without a finite one."""
    import math

    names = [name.lower() for name in table.names]
    if "lambda_hat" not in names or table.n_rows == 0:
        return None
    value = float(table.columns[names.index("lambda_hat")][0])
    return value if math.isfinite(value) and value > 0 else None


def _read_run(source: str):
    """The run's table and its first bytes (where its model's SHA-256 is recorded); stdin
    (``-``) is read once, for both."""
    import io
    import sys

    from msmatool.formats.logs import read_table as read_bytes_table
    from msmatool.formats.logs.log_files import table_head

    if source != "-":
        table = read_table(source)  # the file's errors first: missing, a directory, ...
        try:
            return table, table_head(source, PREAMBLE_BYTES)  # a .csv.gz's text, a .parquet's
        except OSError as exc:
            raise DataError(f"{source}: could not be read again ({exc.strerror or exc})") \
                from None
    if sys.stdin is None or sys.stdin.closed:
        raise DataError("-: standard input is closed")
    data = sys.stdin.buffer.read()
    table = read_bytes_table("-", stdin=io.BytesIO(data))
    if data[:2] == b"\x1f\x8b":  # a .csv.gz: its preamble is in the text it holds
        import gzip

        data = gzip.decompress(data)
    return table, data[:PREAMBLE_BYTES]


def _recording_limits(settings: ControlSettings, document, name: str, preamble,
                      source: str) -> Optional[tuple]:
    """The input limits of the plant a run was recorded on, for its replayed controller: those
    of the plant options (``--plant``, ``--current-limits``) when given, else those the run
    recorded, else the model's identified input range."""
    spec = settings.plant_spec
    if spec.source is not None or spec.input_limits is not None \
            or preamble.input_limits is None:
        return plant_input_limits(settings, document, name)
    check_units("input", preamble.input_unit, document.units["input"], source)
    return preamble.input_limits


def _check_recorded_model(recorded: Optional[str], sha256: str, source: str, model: str,
                          closed_loop: bool):
    """(warnings, notes) on whether the run was recorded with the model replayed with:
    ``recorded`` is the run CSV's ``model_sha256`` value (None without one), ``sha256`` the
    model file's."""
    if recorded is None:
        note = (f"{source} records no model SHA-256 (a run CSV of an older msmatool or of "
                f"another tool): whether it was recorded with {model} cannot be checked")
        return (), (note,)
    if not is_sha256(recorded):
        warning = warned("run_sha_unreadable", f"{source}: its model_sha256 line holds no "
                         f"SHA-256 ({recorded[:70]!r}), so whether it was recorded with {model} "
                         "cannot be checked")
        return (warning,), ()
    if recorded != sha256:
        consequence = ("the re-run's controller is not the record's" if closed_loop
                       else "the replayed currents will not match the record's")
        warning = warned("run_other_model", f"{source} was recorded with another model "
                         f"(SHA-256 {recorded[:12]}…, {model} is {sha256[:12]}…), so "
                         f"{consequence}")
        return (warning,), ()
    return (), ()


def _open_loop(request, gains, document, signals, temperature):
    from msmatool.control.simulation import replay

    _check_every_step(signals, gains.dt_s)
    run = replay(document.model, gains, signals.time, signals.values["reference"],
                 signals.values["position"], adapt=request.adapt,
                 temperature=temperature)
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
        every = f"{round(ratio):,}" if ratio < 1e12 else f"{ratio:.3g}"  # one line, even 1e300
        raise DataError(
            f"{signals.source}: its step is {step:g} s, {every} times the controller's "
            f"dt_s ({dt_s:g} s): a run recorded one step in {every} cannot be "
            "replayed, replay needs every step (record_every = 1)")


def _closed_loop(request, resolved, document, table, signals, temperature, progress):
    from msmatool.control.simulation import simulate
    from msmatool.control.tracking import tracking_metrics

    settings = request.settings
    dt = float((signals.time[-1] - signals.time[0]) / (signals.time.size - 1))
    run = simulate(document.model, replace(resolved.gains, dt_s=dt), settings.scenario,
                   resolved.plant, seed=settings.run.seed, adapt=request.adapt,
                   reference=signals.values["reference"], progress=progress,
                   temperature_noise_rms_c=settings.temperature_noise_rms_c,
                   temperature=temperature)
    lowered = [name.lower() for name in table.names]
    recorded_desired = (table.columns[table.find("desired", "desired")]
                        if "desired" in lowered else run.columns["desired"])
    if not np.all(np.isfinite(recorded_desired)):
        row = int(np.argmax(~np.isfinite(recorded_desired)))
        raise DataError(f"{signals.source}: {table.where(row)}, column 'desired': not finite")
    # both on the measured position: the record has no other
    recorded = tracking_metrics(signals.time, recorded_desired, signals.values["position"],
                                None, None)
    recorded.pop("saturation_fraction")  # the record's limits are not known
    simulated = tracking_metrics(run.time, run.columns["desired"], run.columns["position"],
                                 None, run.metrics["saturation_fraction"])
    return run, {"recorded": recorded, "simulated": simulated}
