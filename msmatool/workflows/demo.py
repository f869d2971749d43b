"""`msmatool demo`: the main job end to end on the shipped demo data, as workflow calls.

1. identify an MPIM from the open-loop log, validated on a second log (``model.json``), and
   lambda* from the step-response log (into the model file's dynamics block);
2. the validation log's prediction (``validation.csv``, as ``msmatool predict`` writes it);
3. compensate a desired trajectory with the inverse model and drive the simulated actuator
   with that current (``compensated.csv``): the feedforward error measured on the plant;
4. the adaptive controller on the synthetic actuator that made the demo logs (``--plant
   synthetic``, the paper's MSMA values of configs/msma.toml): scenario 1 (steps) and scenario 2
   (heating and cooling), the latter also with the fixed compensator (``run_*.csv.gz``, every
   10th step);
5. a temperature family identified from the logs at 22, 37 and 52 °C, validated on the log at
   45 °C (``family.json``), and scenario 2 again with the family as the controller's model,
   adapting and fixed (``run_sines_family*.csv.gz``);
6. the report of all of it (``report.html``).

Every file is written at the end, so a demo that fails part-way changes nothing. The demo is a
list of workflow calls; its own pieces are the shipped data's paths, the feedforward check on
the simulated actuator (step 3: what no other command does) and the summary it prints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Optional

import numpy as np

from msmatool.formats.modelfile import with_dynamics
from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
from msmatool.workflows.dynamics import DynamicsRequest, run_dynamics
from msmatool.workflows.identify import identify_request, run_identify
from msmatool.workflows.inputs import LogSpec, make_folder, write_output
from msmatool.workflows.predict import PredictRequest, run_predict
from msmatool.workflows.simulate import SimulateRequest, run_simulate

DEMO_FILES = ("msma_openloop.csv", "msma_validation.csv", "msma_steps.csv",
              "desired_trajectory.csv", "msma_22c.csv", "msma_37c.csv", "msma_52c.csv",
              "msma_45c.csv")
#: the family's logs and knots, and the log it is validated on
FAMILY_LOGS = ("msma_22c.csv", "msma_37c.csv", "msma_52c.csv")
FAMILY_KNOTS_C = (22.0, 37.0, 52.0)
FAMILY_VALIDATION = "msma_45c.csv"
#: the suffix of the demo's run files: gzip-compressed CSVs (a third of the plain CSV's size)
RUN_SUFFIX = ".csv.gz"
#: their significant digits: 12, as predict's; a demo run records every 10th step, so replay
#: cannot take it and the 17 digits that make replay exact buy nothing (with 17 the folder is
#: 31.9 MB at gzip's level 1, and under 30 MB only at level 6, which takes 10 s longer)
RUN_DIGITS = 12
_LOG_COLUMNS = {"input": "current", "output": "displacement"}


def demo_data_path(name: str) -> Path:
    """Path of a shipped demo file (installed as the package msmatool.demo_data)."""
    if name not in DEMO_FILES:
        raise ValueError(f"no demo file {name!r}")
    return Path(str(resources.files("msmatool.demo_data").joinpath(name)))


def _log(name: str, columns=None) -> LogSpec:
    return LogSpec(str(demo_data_path(name)), columns or _LOG_COLUMNS)


@dataclass(frozen=True)
class DemoSummary:
    """Numbers the demo reports, and the files it wrote."""

    dynamics: dict
    identification: dict
    validation: dict
    compensation: dict
    control: dict
    files: dict
    warnings: tuple = ()
    family: dict = None

    def to_dict(self) -> dict:
        return {
            "dynamics": self.dynamics,
            "identification": self.identification,
            "validation": self.validation,
            "compensation": self.compensation,
            "control": self.control,
            "files": self.files,
            "warnings": list(self.warnings),
            "family": self.family,
        }

    def table(self) -> str:
        """The summary as the text the demo prints."""
        lines = [f"{'':38}{'nrmse %':>9}{'max err % range':>17}{'rms um':>9}{'fit %':>8}"]
        for label, fit in (("identification (msma_openloop.csv)", self.identification),
                           ("validation (msma_validation.csv)", self.validation)):
            lines.append(
                f"{label:38}{fit['nrmse_percent']:9.3f}{fit['max_error_percent_of_range']:17.3f}"
                f"{fit['rms_error']:9.3f}{fit['fit_percent']:8.2f}")
        c, d = self.compensation, self.dynamics
        steps, sines, fixed = (self.control["steps"], self.control["sines"],
                               self.control["sines_no_adapt"])
        lines += [
            "",
            f"dynamics (msma_steps.csv): lambda* = {d['lambda_per_s']:.4g} 1/s, rms error "
            f"{d['rms_error']:.3f} um with it, {d['rms_error_static']:.3f} um without",
            "",
            f"feedforward on the simulated actuator ({c['samples']} samples): tracking rms "
            f"{c['rms_tracking_error_um']:.3f} um, max {c['max_abs_tracking_error_um']:.3f} um "
            f"({c['rms_tracking_error_percent_of_range']:.2f} % of the trajectory's range); "
            f"a linear drive of the same range: rms {c['linear_drive_rms_error_um']:.3f} um",
            "",
            f"adaptive control, scenario 1 (steps): steady-state band "
            f"{steps['steady_state_band']:.3f} um, rms {steps['rms_tracking_error']:.3f} um",
            f"scenario 2 (heating 80-140 s) rms um: room / heating / cooling  adaptive "
            f"{sines['rms_room']:.3f} / {sines['rms_heating']:.3f} / {sines['rms_cooling']:.3f}, "
            f"fixed compensator {fixed['rms_room']:.3f} / {fixed['rms_heating']:.3f} / "
            f"{fixed['rms_cooling']:.3f}",
        ]
        if self.family is not None:
            family = self.control["sines_family"]
            family_fixed = self.control["sines_family_no_adapt"]
            knots = ", ".join(f"{value:g}" for value in self.family["knots_c"])
            lines += [
                f"temperature family (knots {knots} °C): fit nrmse "
                f"{self.family['fit']['nrmse_percent']:.3f} %, on the 45 °C log "
                f"{self.family['validation']['nrmse_percent']:.3f} %",
                f"scenario 2 with the family rms um: room / heating / cooling  adaptive "
                f"{family['rms_room']:.3f} / {family['rms_heating']:.3f} / "
                f"{family['rms_cooling']:.3f}, fixed compensator {family_fixed['rms_room']:.3f}"
                f" / {family_fixed['rms_heating']:.3f} / {family_fixed['rms_cooling']:.3f}",
            ]
        lines.append("")
        lines.extend(f"wrote {path}" for path in self.files.values())
        return "\n".join(lines)


def run_demo(folder: Path, progress=None,
             control_duration_s: Optional[float] = None) -> DemoSummary:
    """Run the demo, writing its files into ``folder`` (created if missing);
    ``control_duration_s`` shortens its closed-loop runs (the warm-up's: it needs every
    compiled kernel once, not the runs' metrics)."""
    from msmatool.errors import DataError
    from msmatool.formats.tables import csv_text
    from msmatool.report import ModelEntry, RunEntry, build_report

    report = progress or (lambda stage, done, total: None)
    folder = Path(folder)
    if not str(folder) or str(folder) == ".":
        raise DataError("the demo needs a folder of its own for its files, not the current one")
    if folder.exists() and not folder.is_dir():
        raise DataError(f"{folder}: exists and is not a folder")
    make_folder(folder)
    # the validation log starts demagnetized at zero current, as the model does: no warm-up
    request = replace(identify_request(str(demo_data_path("msma_openloop.csv"))),
                      validate=_log("msma_validation.csv"), validation_warmup_s=0.0)
    identified = run_identify(request, report)
    report("dynamics", 0, 1)
    dynamics = run_dynamics(DynamicsRequest(identified.document, _log("msma_steps.csv")))
    document = dynamics.document
    report("validation", 0, 1)
    prediction = run_predict(PredictRequest(document, _log("msma_validation.csv"), warmup_s=0.0))
    outputs = {"model": (folder / "model.json", document.to_json()),
               "validation": (folder / "validation.csv", prediction.csv())}

    report("compensation", 0, 1)
    trajectory = _log("desired_trajectory.csv", {"desired": "displacement"}).read()
    msma = str(resources.files("msmatool.configs").joinpath("msma.toml"))
    synthetic = ControlOptions(plant=PlantSpec("synthetic"))
    settings = control_settings(msma, synthetic)
    columns, compensation = feedforward_on_plant(
        document.model, document.fit, trajectory.values["desired"], trajectory.sample_rate_hz,
        settings.plant)
    units = document.units
    outputs["compensation"] = (folder / "compensated.csv", csv_text(
        {"time": trajectory.time, **columns},
        units={"time": "s", "desired": units["output"], "input": units["input"],
               "plant_position": units["output"], "tracking_error": units["output"]}))

    control, runs = {}, []
    for name, adapt in (("steps", True), ("sines", True), ("sines", False)):
        report(f"simulate {name}{'' if adapt else ' (fixed)'}", 0, 1)
        label = name if adapt else f"{name}_no_adapt"
        control[label], outputs[f"run_{label}"], entry = _demo_run(
            folder, label, document, control_settings(
                msma, replace(synthetic, scenario=name, record_every=10,
                                       duration_s=control_duration_s)), adapt)
        runs.append(entry)

    report("family", 0, 1)
    family = _identify_family(report)
    # lambda* is the actuator's, not the model's: the family carries the step log's too, so
    # that both controllers start from the same lambda_hat(0)
    steps = dynamics.document.extra["dynamics"]
    family_document = with_dynamics(family.document, dynamics.fit, steps["source"],
                                    steps["input_sha256"])
    outputs["family"] = (folder / "family.json", family_document.to_json())
    for adapt in (True, False):
        label = "sines_family" if adapt else "sines_family_no_adapt"
        report(f"simulate sines with the family{'' if adapt else ' (fixed)'}", 0, 1)
        control[label], outputs[f"run_{label}"], entry = _demo_run(
            folder, label, family_document, control_settings(
                msma, replace(synthetic, scenario="sines", record_every=10,
                                       duration_s=control_duration_s)), adapt)
        runs.append(entry)

    report("report", 0, 1)
    log = _log("msma_openloop.csv").read()
    page = build_report([ModelEntry(name="model.json", document=document, time=log.time,
                                    current=log.values["input"],
                                    displacement=log.values["output"],
                                    log_name="msma_openloop.csv", log_sha256=log.sha256),
                         ModelEntry(name="family.json", document=family_document)],
                        runs, title="msmatool demo",
                        current_limits=(settings.gains.input_min, settings.gains.input_max),
                        error_band=settings.scenario.band_um)
    outputs["report"] = (folder / "report.html", page.html())
    for path, text in outputs.values():
        write_output(str(path), text)  # a run's table as its suffix says
    fit = document.fit
    return DemoSummary(
        dynamics=dynamics.fit.to_dict(),
        identification={key: fit[key] for key in ("samples", "nrmse_percent",
                                                  "max_error_percent_of_range",
                                                  "max_error_percent_of_peak", "rms_error",
                                                  "fit_percent")},
        validation=prediction.evaluation.fit.to_dict(),
        compensation=compensation,
        control=control,
        files={name: str(path) for name, (path, _) in outputs.items()},
        warnings=identified.warnings + family.warnings,
        family={"fit": {key: family.document.fit[key] for key in ("nrmse_percent",
                                                                  "max_error_percent_of_range")},
                "validation": family.validation.fit.to_dict(),
                "knots_c": list(FAMILY_KNOTS_C)})


def _demo_run(folder: Path, label: str, document, settings, adapt: bool):
    """One simulated run of the demo: its metrics, its file (name and table) and its report
    entry."""
    from msmatool.report import RunEntry

    simulated = run_simulate(SimulateRequest(document, settings, adapt=adapt))
    name = f"run_{label}{RUN_SUFFIX}"
    # as simulate -o writes it (the model's SHA-256 first, which replay checks), gzipped and
    # with 12 digits: the folder was 84 MB of CSVs
    output = (folder / name, replace(simulated.table(), digits=RUN_DIGITS))
    return (simulated.run.metrics, output,
            RunEntry.from_result(name, simulated.run, simulated.model_sha256))


def _identify_family(report):
    """The family from the logs at 22, 37 and 52 °C, validated on the one at 45 °C (each
    log's temperature from its column)."""
    from msmatool.workflows.identify import IdentifyOptions

    options = IdentifyOptions(temperature_column="temperature", knots=FAMILY_KNOTS_C,
                              validate=str(demo_data_path(FAMILY_VALIDATION)))
    request = identify_request([str(demo_data_path(name)) for name in FAMILY_LOGS], options)
    return run_identify(request, report)


def feedforward_on_plant(model, fit, desired, sample_rate_hz: float, plant_settings,
                         seed: int = 3):
    """Drive the simulated actuator with the inverse model's current for ``desired``.

    The plant starts demagnetized at zero current, as the demo logs did: it is led to the
    first compensated current over 250 samples first. The same trajectory through a straight
    line from the identified current range to the displacement range is what feedforward
    without a hysteresis model would do; its error is the comparison.

    Parameters
    ----------
    model : MPIM
    fit : FitBlock
        The model file's fit block (its ``input_range`` and ``output_range``).
    desired : (n,) array, um
    sample_rate_hz : float
    plant_settings : PlantSettings

    Returns
    -------
    columns : dict of (n,) arrays
        ``desired``, ``current``, ``plant_position``, ``tracking_error``.
    metrics : dict
    """
    from msmatool.control.synthetic_plant import SimulatedActuator

    current = model.inverse().compensate(desired)
    plant = SimulatedActuator(plant_settings)
    lead_in = np.linspace(0.0, current[0], 250)
    drive_time = np.arange(lead_in.size + current.size) / sample_rate_hz
    achieved = plant.open_loop(drive_time, np.concatenate([lead_in, current]),
                               seed=seed).measured[lead_in.size:]
    (in_lo, in_hi), (out_lo, out_hi) = fit.input_range, fit.output_range
    linear = in_lo + (desired - out_lo) * (in_hi - in_lo) / (out_hi - out_lo)
    linear_drive = np.concatenate([np.linspace(0, linear[0], 250), linear])
    linear_error = plant.open_loop(drive_time, linear_drive, seed=seed).measured[lead_in.size:] \
        - desired
    tracking = achieved - desired
    rms = float(np.sqrt(np.mean(tracking**2)))
    metrics = {
        "samples": int(desired.size),
        "rms_tracking_error_um": rms,
        "max_abs_tracking_error_um": float(np.max(np.abs(tracking))),
        "rms_tracking_error_percent_of_range": 100.0 * rms / float(np.ptp(desired)),
        "linear_drive_rms_error_um": float(np.sqrt(np.mean(linear_error**2))),
    }
    columns = {"desired": desired, "input": current, "plant_position": achieved,
               "tracking_error": tracking}
    return columns, metrics
