"""``simulate --open-loop``: the lab log an open-loop experiment on a plant would record.

The plant is the one ``simulate`` would use (``--plant synthetic``, ``--plant MODEL.json``, or
the ``-m`` model), held at a temperature (``--temperature``, default the scenario's room
temperature). The excitation is
the built-in decaying sine over the plant's input range, or a file's input column (with its
time, or ``--rate``). The CSV is ``time [s], current [unit], displacement [unit],
temperature [C]``: what ``identify`` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional

import numpy as np

from msmatool.errors import DataError, UsageError
from msmatool.workflows.control import ControlSettings
from msmatool.workflows import text
from msmatool.workflows.inputs import LogSpec, check_output, check_units, write_output

#: the built-in excitation's name (anything else is a file)
DECAYING_SINE = "decaying-sine"
ABSOLUTE_ZERO_C = -273.15


@dataclass(frozen=True)
class OpenLoopRequest:
    """Drive a plant open loop.

    Attributes
    ----------
    settings : ControlSettings
        The plant (its spec, the drift), ``[controller] dt_s`` (the sampling period), the
        scenario's duration and room temperature, the run's seed.
    model : str, optional
        The ``-m`` model file: the plant when ``settings.plant_spec`` names none.
    excitation : str
        ``decaying-sine`` or a log whose input column drives the plant.
    excitation_log : LogSpec, optional
        How to read the excitation file (its ``input`` column, time, rate).
    temperature_c : float, optional
        The plant's temperature; None: the scenario's room temperature.
    frequency_hz : float
        Of the decaying sine.
    dt_s : float, optional
        The decaying sine's sampling period, s (None: ``[controller] dt_s``).
    output_path : str, optional
        CSV to write (None: the caller prints it).
    """

    settings: ControlSettings
    model: Optional[str] = None
    excitation: str = DECAYING_SINE
    excitation_log: Optional[LogSpec] = None
    temperature_c: Optional[float] = None
    frequency_hz: float = 0.5
    dt_s: Optional[float] = None
    output_path: Optional[str] = None

    def __post_init__(self):
        import math

        if self.temperature_c is not None and not (math.isfinite(self.temperature_c)
                                                   and self.temperature_c >= ABSOLUTE_ZERO_C):
            raise UsageError(f"must be a finite temperature >= {ABSOLUTE_ZERO_C:g} °C, got "
                             f"{self.temperature_c:g}", setting="temperature")
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise UsageError(f"must be a finite number > 0 Hz, got {self.frequency_hz:g}",
                             setting="frequency_hz")
        if self.dt_s is not None and not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise UsageError(f"must be a finite number > 0 s, got {self.dt_s:g}",
                             setting="dt_s")
        if self.excitation != DECAYING_SINE and self.excitation_log is None:
            raise UsageError("an excitation file needs the columns to read", setting="excitation")


def check_open_loop_options(controller_given: Mapping[str, bool], model: Optional[str],
                            plant: Optional[str], excitation: str,
                            columns_given: Mapping[str, bool], dt_s: Optional[float],
                            duration_s: Optional[float]) -> None:
    """Refuse, before any file is read, what an open-loop run cannot take.

    Parameters
    ----------
    controller_given : mapping setting -> bool
        Which of the controller's settings (scenario, reference, gains…) were given.
    model, plant : str, optional
        The ``-m`` model and the plant given: the model is the plant, so not both.
    excitation : str
    columns_given : mapping setting -> bool
        Which of the options of an excitation file's reading were given (``input_column``,
        ``time_column``, ``rate``, ...; besides ``temperature`` and ``excitation``).
    dt_s, duration_s : float, optional
        The decaying sine's sampling and duration (a file's own time gives them).

    Raises
    ------
    UsageError
    """
    for setting, given in controller_given.items():
        if given:
            raise UsageError("an open-loop run has no controller", setting=setting)
    if model is not None and plant is not None:
        raise UsageError("with --open-loop the -m model is the plant: give -m or --plant, not "
                         "both", setting="plant")
    if excitation == DECAYING_SINE:
        for setting, given in columns_given.items():
            if given and setting not in ("temperature", "excitation"):
                raise UsageError("is for an --excitation file", setting=setting)
    for setting, value in (("dt_s", dt_s), ("duration_s", duration_s)):
        if value is not None and excitation != DECAYING_SINE:
            raise UsageError("the excitation file's own time gives the sampling and the "
                             "duration", setting=setting)


@dataclass(frozen=True, eq=False)
class OpenLoopOutcome:
    """The drive, the plant it ran on, and what was written."""

    run: object  # OpenLoopRun
    units: dict
    plant_description: str
    output_path: Optional[str]
    log_columns: tuple = ()  # the excitation log's LogColumns, when one was read

    def csv(self) -> str:
        return self.table().csv_text()

    def table(self):
        """The log to write (:class:`~msmatool.formats.table_outputs.TableOutput`)."""
        from msmatool.formats.table_outputs import TableOutput

        return TableOutput(self.run.columns(), self.run.column_units(self.units))

    def to_dict(self) -> dict:
        run = self.run
        return {"samples": int(run.time_s.size), "duration_s": float(run.time_s[-1]),
                "input_range": [float(run.current.min()), float(run.current.max())],
                "output_range": [float(run.measured.min()), float(run.measured.max())],
                "temperature_range_c": [float(run.temperature_c.min()),
                                        float(run.temperature_c.max())],
                "output": self.output_path, **text.columns_entries(self.log_columns)}

    def summary(self) -> str:
        values = self.to_dict()
        return "".join(line + "\n" for line in text.columns_lines(self.log_columns)) + (
                f"open loop on {self.plant_description}: {values['samples']} samples over "
                f"{values['duration_s']:g} s, input {values['input_range'][0]:.4g} .. "
                f"{values['input_range'][1]:.4g} {self.units['input']}, output "
                f"{values['output_range'][0]:.4g} .. {values['output_range'][1]:.4g} "
                f"{self.units['output']}")


def _check_stroke(plant, temperature_c: float) -> None:
    """Refuse a temperature at which the plant's drift model turns its stroke over: the gain
    factor (1 + g ΔT) must stay > 0, beyond which the assumed drift means nothing."""
    from msmatool.control.model_plant import ModelPlant

    if isinstance(plant, ModelPlant):
        drift = plant.drift
        gain, room = drift.gain_per_kelvin, drift.room_temperature_c
    else:  # the synthetic actuator
        gain = plant.settings.amplitude_per_kelvin
        room = plant.settings.room_temperature_c
    factor = 1.0 + gain * (temperature_c - room)
    if not factor > 0:
        raise UsageError(f"at {temperature_c:g} °C the plant's assumed drift ({gain:+g}/K from "
                         f"{room:g} °C) leaves a stroke factor of {factor:.3g}: the drift model "
                         "means nothing there", setting="temperature")


def run_open_loop(request: OpenLoopRequest) -> OpenLoopOutcome:
    """Build the plant, the excitation and the temperature; drive; write the CSV."""
    from msmatool.control.open_loop_drive import decaying_sine, drive
    from msmatool.workflows.control import plant_for
    from msmatool.formats.logs import ColumnUnit

    settings = request.settings
    inputs = [request.model, settings.plant_spec.source, *settings.config_paths]
    if request.excitation != DECAYING_SINE:
        inputs.append(request.excitation)
    check_output(request.output_path, *inputs)
    plant, _notes = plant_for(settings, request.model)
    units = dict(plant.units)
    room = settings.scenario.room_temperature_c
    temperature = room if request.temperature_c is None else request.temperature_c
    _check_stroke(plant, temperature)
    log_columns = ()
    if request.excitation == DECAYING_SINE:
        dt = settings.gains.dt_s if request.dt_s is None else request.dt_s
        samples = int(round(settings.scenario.duration_s / dt)) + 1
        if samples < 2:
            raise UsageError(f"a {settings.scenario.duration_s:g} s run sampled every {dt:g} s "
                             "has fewer than 2 samples", setting="dt_s")
        time_s = np.arange(samples) * dt
        current = decaying_sine(time_s, plant.input_limits, request.frequency_hz)
    else:
        signals = request.excitation_log.read({"input": ColumnUnit(units["input"], "plant")})
        log_columns = (signals.columns(),)
        check_units("input", signals.units["input"], units["input"], signals.source,
                    "the plant's input")
        time_s, current = signals.time - signals.time[0], signals.values["input"]
    low, high = plant.input_limits
    if request.excitation != DECAYING_SINE and (current.min() < low or current.max() > high):
        raise DataError(f"{request.excitation}: the input spans {current.min():g} .. "
                        f"{current.max():g} {units['input']}, beyond the plant's limits "
                        f"{low:g} .. {high:g} (it would saturate)")
    run = drive(plant, time_s, current, temperature, seed=settings.run.seed)
    if not np.all(np.isfinite(run.measured)):
        raise DataError("the plant's output is not finite at this temperature and drive "
                        "(check --temperature and the plant's drift)")
    outcome = OpenLoopOutcome(run, units, plant.describe(), request.output_path, log_columns)
    write_output(request.output_path, outcome.table())
    return outcome
