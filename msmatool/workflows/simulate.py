"""``simulate``: the adaptive controller in closed loop on the simulated actuator."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from msmatool.errors import DataError, UsageError
from msmatool.warning_texts import warned
from msmatool.workflows import text
from msmatool.workflows.control import ControlSettings, resolve_plant
from msmatool.workflows.inputs import (
    LogSpec, check_output, check_units, load_model, model_name, model_sha256,
    output_size_warnings, require_finite, write_output,
)

#: the first line of a run CSV, a ``#`` comment that msmatool's reader skips (pandas:
#: ``read_csv(path, comment="#")``; numpy: ``genfromtxt(path, delimiter=",", names=True,
#: skip_header=1)``): the SHA-256 of the controller's model file and the controller's input
#: limits, ``; ``-separated ``name: value`` fields (an older msmatool wrote the first alone),
#: then whether its estimates adapted (``adapt: true``, ``false`` for ``--no-adapt``)
RUN_PREAMBLE = ("# model_sha256: {sha256}; input_min [{unit}]: {low!r}; "
                "input_max [{unit}]: {high!r}{adapt}\n")
#: a run CSV's leading comment lines are searched in this many bytes
PREAMBLE_BYTES = 8192
_PREAMBLE_FIELD = re.compile(r"(?P<name>[A-Za-z_][A-Za-z0-9_]*)\s*(?:\[(?P<unit>[^\]]*)\])?\s*:\s*"
                             r"(?P<value>.*?)\s*")
_SHA256_HEX = re.compile(r"[0-9a-f]{64}")


def run_csv_text(run, sha256: str, units: dict) -> str:
    """A run CSV's text (:func:`run_table`'s)."""
    return run_table(run, sha256, units).csv_text()


def run_table(run, sha256: str, units: dict):
    """A run's table: its preamble line (:data:`RUN_PREAMBLE`: the model's SHA-256 and the
    controller's input limits), then every column of the run with 17 significant digits (so
    that replay reproduces the currents exactly).

    Parameters
    ----------
    run : RunResult
        A simulated or replayed run (:mod:`msmatool.control.simulation`); its settings'
        ``controller`` block holds the input limits.
    sha256 : str
        SHA-256 of the controller's model file (64 hex digits,
        :func:`~msmatool.workflows.inputs.model_sha256`).
    units : dict with "input" and "output"
        The model's units, written in the header (``input [V]``, ``position [um]``: see
        :func:`~msmatool.control.simulation.run_column_units`).

    Returns
    -------
    TableOutput
        Written as a CSV, a ``.csv.gz`` or a ``.parquet`` by the output's suffix
        (:mod:`~msmatool.formats.table_outputs`); all three replay alike.
    """
    from msmatool.control.simulation import run_column_units
    from msmatool.formats.table_outputs import TableOutput

    gains = run.settings["controller"]
    adapt = run.settings.get("adapt")
    preamble = RUN_PREAMBLE.format(sha256=sha256, unit=units["input"],
                                   low=float(gains["input_min"]), high=float(gains["input_max"]),
                                   adapt="" if adapt is None else
                                   f"; adapt: {'true' if adapt else 'false'}")
    table = run.table()
    return TableOutput(table, run_column_units(units["input"], units["output"], table),
                       digits=17, preamble=preamble)


@dataclass(frozen=True)
class RunPreamble:
    """What a run CSV's preamble line records (:data:`RUN_PREAMBLE`).

    Attributes
    ----------
    model_sha256 : str or None
        The text of its ``model_sha256`` field, as written (check it with :func:`is_sha256`);
        None without a preamble line (a run of an older msmatool or of another tool).
    input_limits : (low, high) or None
        The controller's input limits, in ``input_unit``; None where not recorded.
    input_unit : str or None
    adapt : bool or None
        Whether the run's estimates adapted (False: ``--no-adapt``, the fixed compensator);
        None where not recorded (a run of an older msmatool).
    """

    model_sha256: Optional[str] = None
    input_limits: Optional[tuple] = None
    input_unit: Optional[str] = None
    adapt: Optional[bool] = None


def read_run_preamble(head: bytes, source: str) -> RunPreamble:
    """The preamble line of a run CSV, searched among the comment and blank lines before its
    header.

    Parameters
    ----------
    head : bytes
        The file's first bytes (:data:`PREAMBLE_BYTES` suffice).
    source : str
        The file's name, for messages.

    Raises
    ------
    DataError
        Input limits that are not two finite numbers in increasing order, in one unit.
    """
    head = head[:PREAMBLE_BYTES]
    encoding = "utf-16" if head[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8"
    text = head.decode(encoding, errors="replace").removeprefix("\ufeff")
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            continue
        if not stripped.startswith("#"):
            return RunPreamble()  # the header: no preamble line names the model
        fields = [_PREAMBLE_FIELD.fullmatch(field.strip())
                  for field in stripped[1:].split(";")]
        if not fields[0] or fields[0].group("name") != "model_sha256":
            continue
        limits = {match.group("name"): match for match in fields[1:] if match}
        adapt = _recorded_adapt(limits.pop("adapt", None), source)
        if "input_min" not in limits and "input_max" not in limits:
            return RunPreamble(fields[0].group("value"), adapt=adapt)
        return RunPreamble(fields[0].group("value"), *_recorded_limits(limits, source),
                           adapt=adapt)
    return RunPreamble()


def _recorded_adapt(match, source: str) -> Optional[bool]:
    """A preamble's ``adapt: true|false`` (None without the field)."""
    if match is None:
        return None
    value = match.group("value").strip().lower()
    if value not in ("true", "false"):
        raise DataError(f"{source}: its preamble's adapt must be true or false, got "
                        f"{match.group('value')[:40]!r}")
    return value == "true"


def _recorded_limits(fields: dict, source: str) -> tuple:
    """((low, high), unit) from a preamble's ``input_min [unit]`` and ``input_max [unit]``."""
    import math

    values, units = [], set()
    for name in ("input_min", "input_max"):
        match = fields.get(name)
        try:
            value = float(match.group("value")) if match else math.nan
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise DataError(f"{source}: its preamble's {name} must be a finite number, got "
                            f"{match.group('value')[:40] if match else 'none'!r}")
        values.append(value)
        units.add((match.group("unit") or "").strip())
    if not values[0] < values[1]:
        raise DataError(f"{source}: its preamble's input limits must increase, got "
                        f"{values[0]:g} and {values[1]:g}")
    if len(units) != 1 or not next(iter(units)):
        raise DataError(f"{source}: its preamble's input limits need one unit, "
                        "'input_min [A]: …; input_max [A]: …'")
    return (values[0], values[1]), units.pop()


def is_sha256(value: str) -> bool:
    """Whether ``value`` is a SHA-256 as run CSVs record it (64 lower-case hex digits)."""
    return _SHA256_HEX.fullmatch(value) is not None


@dataclass(frozen=True)
class SimulateRequest:
    """A closed-loop run.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
        The identified model: the controller's start (and lambda_hat(0) from its dynamics).
    settings : ControlSettings
    adapt : bool
        False freezes every estimate (the fixed-compensator baseline).
    reference : LogSpec, optional
        A recorded reference (role ``reference``) instead of the scenario's.
    duration_limited : bool
        The duration was given explicitly: a recorded reference is cut to it.
    output_path : str, optional
        Run CSV to write (:func:`run_csv_text`: the model's SHA-256, then the run with 17
        significant digits, so that replay reproduces the currents).
    """

    model: object  # a model file's path, or a ModelDocument
    settings: ControlSettings
    adapt: bool = True
    reference: Optional[LogSpec] = None
    duration_limited: bool = False
    output_path: Optional[str] = None


#: the options of a log's reading that a --reference file takes
READ_WITH_A_REFERENCE = ("time_column", "rate", "nan", "resample", "time_unit")


def check_closed_loop_options(model: Optional[str], scenario: Optional[str],
                              reference: Optional[str], open_loop_given: Mapping[str, bool],
                              time: Optional[str], rate_hz: Optional[float]) -> None:
    """Refuse, before any file is read, what a closed-loop run cannot take.

    Parameters
    ----------
    model : str, optional
        The controller's model file: required.
    scenario, reference : str, optional
        The scenario and a recorded reference's file: one gives the reference, not both.
    open_loop_given : mapping setting -> bool
        Which of an open-loop run's settings were given (temperature, excitation, and the
        excitation file's reading: input_column, time_column, rate, ...); a reference file is
        read with those of :data:`READ_WITH_A_REFERENCE`.
    time : str, optional
    rate_hz : float, optional
        The reference file's time column or sampling rate.

    Raises
    ------
    UsageError
    """
    from msmatool.workflows.inputs import check_time_source

    if reference is not None:
        check_time_source(time, rate_hz)
    for setting, given in open_loop_given.items():
        if not given or (reference is not None and setting in READ_WITH_A_REFERENCE):
            continue  # a headerless reference file takes them as an excitation file does
        raise UsageError("is for --open-loop" if setting not in READ_WITH_A_REFERENCE else
                         "is for --open-loop or a --reference file", setting=setting)
    if model is None:
        raise UsageError("the controller's model is required (or give --open-loop)",
                         setting="model")
    if scenario is not None and reference is not None:
        raise UsageError("a recorded reference replaces the scenario's: give one of "
                         "--scenario and --reference", setting="reference")


@dataclass(frozen=True, eq=False)
class SimulateOutcome:
    """The run (:class:`~msmatool.control.simulation.RunResult`) and what it ran on."""

    run: object
    label: str  # the scenario's kind, or the reference file
    settings: ControlSettings
    adapt: bool
    output_path: Optional[str]
    model_sha256: str  # of the controller's model file, recorded in the run CSV
    model_units: dict  # the model's "input" and "output" units, in the run CSV's header
    notes: tuple = ()  # about the plant: what it is, what was assumed
    warnings: tuple = ()  # gains tuned for another model or plant
    log_columns: tuple = ()  # a recorded reference's LogColumns: its columns and units

    def to_dict(self) -> dict:
        return {"metrics": self.run.metrics, "output": self.output_path,
                **text.columns_entries(self.log_columns)}

    def csv(self) -> str:
        """The run CSV (:func:`run_csv_text`)."""
        return run_csv_text(self.run, self.model_sha256, self.model_units)

    def table(self):
        """The run's table (:func:`run_table`), for a ``.csv``, ``.csv.gz`` or ``.parquet``."""
        return run_table(self.run, self.model_sha256, self.model_units)

    def summary(self) -> str:
        kind = "adaptive" if self.adapt else "fixed compensator"
        return "".join(line + "\n" for line in text.columns_lines(self.log_columns)) + \
            text.tracking_lines(
            f"{kind} controller, {self.label}, {self.run.settings['steps']} steps of "
            f"{self.run.settings['controller']['dt_s']:g} s", self.run.metrics, self.model_units)


def reference_reach_warnings(reference: np.ndarray, source: str, plant) -> tuple:
    """A warning when a recorded reference leaves what the plant reaches. Not an error, as a
    scenario's level outside it is: a lab's measured trajectory leaves its own model's reach
    by its sensor noise and its model error."""
    low, high = plant.reachable_range()
    outside = (reference < low) | (reference > high)
    if not outside.any():
        return ()
    unit = plant.units["output"]
    lowest, highest = float(np.min(reference)), float(np.max(reference))
    return (warned("reference_unreachable", f"{source}: the reference ({lowest:.4g} .. "
                   f"{highest:.4g} {unit}) leaves what {plant.name} reaches ({low:.4g} .. "
                   f"{high:.4g} {unit}) at {100.0 * outside.mean():.3g} % of its steps, where "
                   "it cannot be tracked"),)


def reference_on_grid(spec: LogSpec, output_unit: str, dt_s: float,
                      duration_s: Optional[float]):
    """A recorded reference interpolated onto the controller's step, cut to ``duration_s``,
    and the file's columns and units: ((n,) array, LogColumns)."""
    from msmatool.control.simulation import check_steps
    from msmatool.formats.logs import ColumnUnit

    signals = spec.read({"reference": ColumnUnit(output_unit, "model")})
    check_units("output", signals.units["reference"], output_unit, signals.source)
    span = float(signals.time[-1] - signals.time[0])
    if duration_s is not None:
        span = min(span, duration_s)
    check_steps(int(span / dt_s) + 1, dt_s)  # before the grid is made
    grid = np.arange(signals.time[0], signals.time[0] + span + 0.5 * dt_s, dt_s)
    if duration_s is not None:
        grid = grid[grid - grid[0] < duration_s]
    return np.interp(grid, signals.time, signals.values["reference"]), signals.columns()


def run_simulate(request: SimulateRequest, progress=None) -> SimulateOutcome:
    """Run the controller with the model file's model on the simulated actuator."""
    from msmatool.control.simulation import simulate

    check_output(request.output_path, request.model, request.settings.plant_spec.source,
                 request.reference.source if request.reference is not None else None,
                 *request.settings.config_paths)
    document = load_model(request.model)
    sha256 = model_sha256(request.model)
    settings = request.settings
    resolved = resolve_plant(settings, document, model_name(request.model), sha256)
    reference, log_columns = None, ()
    if request.reference is not None:
        duration = settings.scenario.duration_s if request.duration_limited else None
        reference, columns = reference_on_grid(request.reference, document.units["output"],
                                      settings.gains.dt_s, duration)
        reach = reference_reach_warnings(reference, request.reference.source, resolved.plant)
        log_columns = (columns,)
    else:
        reach = ()
    run = simulate(document.model, resolved.gains, settings.scenario, resolved.plant,
                   seed=settings.run.seed, adapt=request.adapt,
                   reference=reference,
                   record_every=settings.run.record_every, progress=progress,
                   temperature_noise_rms_c=settings.temperature_noise_rms_c)
    require_finite(run.metrics, "the run's metrics")
    written = (None if request.output_path is None  # a long run's text only when it is wanted
               else write_output(request.output_path, run_table(run, sha256, document.units)))
    label = settings.scenario.kind if reference is None else request.reference.source
    notes = (resolved.plant.describe(),) + resolved.notes
    if is_family(document):
        notes += (family_controller_note(document.model, model_name(request.model),
                                         settings.temperature_noise_rms_c,
                                         run.columns["temperature"]),)
    return SimulateOutcome(run, label, settings, request.adapt, written, sha256, document.units,
                           notes, resolved.warnings + reach + output_size_warnings(written),
                           log_columns)


def is_family(document) -> bool:
    """Whether a model document holds a temperature family."""
    from msmatool.hysteresis.family import MPIMFamily

    return isinstance(document.model, MPIMFamily)


def family_controller_note(family, name: str, noise_rms_c: Optional[float],
                           temperatures_c) -> str:
    """What a run with a family's controller should say: its knots, what it reads, and
    where the run's temperatures leave the knots (the family is held there).

    Parameters
    ----------
    family : MPIMFamily
    name : str
        The model file, for the message.
    noise_rms_c : float, optional
        The temperature sensor's noise (None: a recorded temperature, read as it is).
    temperatures_c : array
        Temperatures the run visits, °C (their extremes are compared with the knots).
    """
    knots = family.temperatures_c
    temperatures = np.asarray(temperatures_c, dtype=np.float64)
    reads = ("the recorded temperature" if noise_rms_c is None else
             f"the measured temperature (the true one + {noise_rms_c:g} °C rms noise)")
    text = (f"the controller's model {name} is a temperature family of {knots.size} knots "
            f"({', '.join(f'{value:g}' for value in knots)} °C): it follows {reads}")
    low, high = float(np.min(temperatures)), float(np.max(temperatures))
    if low < knots[0] or high > knots[-1]:
        text += (f"; the run's temperatures ({low:g} .. {high:g} °C) leave the knots, where "
                 "the family is held at the nearest one")
    return text
