"""`msmatool demo`: the main job end to end on the shipped demo data.

1. identify an MPIM from the open-loop log, and lambda* from the step-response log
   (``model.json``, with its dynamics block);
2. validate it on a second log it was not fitted to (``validation.csv``);
3. compensate a desired trajectory with the inverse model (``compensated.csv``) and drive the
   simulated actuator that made the demo logs with that current, so the feedforward tracking
   error is measured on the plant and not only through the model;
4. run the adaptive controller with that model on the simulated actuator: scenario 1 (steps)
   and scenario 2 (heating and cooling), the latter also with the fixed compensator
   (``run_*.csv``, every 10th step);
5. write the report of all of it (``report.html``: the paper's figures and the metrics).

This module wires library calls to files; the CLI only formats what it returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from msmatool.control.dynamics import estimate_bandwidth
from msmatool.control.plant import SimulatedActuator
from msmatool.control.simulation import simulate
from msmatool.formats.atomic import write_atomic
from msmatool.formats.config import (
    controller_gains, identification_settings, load_config, plant_settings, scenario_settings,
)
from msmatool.formats.logs import extract_signals, read_table
from msmatool.formats.modelfile import identified_document, with_dynamics
from msmatool.formats.tables import csv_text
from msmatool.hysteresis.identify import identify
from msmatool.hysteresis.validation import validate_log
from msmatool.report.html import ModelEntry, RunEntry, build_report

DEMO_FILES = ("msma_openloop.csv", "msma_validation.csv", "msma_steps.csv",
              "desired_trajectory.csv")


def demo_data_path(name: str) -> Path:
    """Path of a shipped demo file (installed as the package msmatool.demo_data)."""
    if name not in DEMO_FILES:
        raise ValueError(f"no demo file {name!r}")
    return Path(str(resources.files("msmatool.demo_data").joinpath(name)))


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

    def to_dict(self) -> dict:
        return {
            "dynamics": self.dynamics,
            "identification": self.identification,
            "validation": self.validation,
            "compensation": self.compensation,
            "control": self.control,
            "files": self.files,
            "warnings": list(self.warnings),
        }

    def table(self) -> str:
        rows = [
            ("identification (msma_openloop.csv)", self.identification),
            ("validation (msma_validation.csv)", self.validation),
        ]
        lines = [f"{'':38}{'nrmse %':>9}{'max err % range':>17}{'rms um':>9}{'fit %':>8}"]
        for label, fit in rows:
            lines.append(
                f"{label:38}{fit['nrmse_percent']:9.3f}{fit['max_error_percent_of_range']:17.3f}"
                f"{fit['rms_error']:9.3f}{fit['fit_percent']:8.2f}"
            )
        c = self.compensation
        lines.append("")
        lines.append(
            f"dynamics (msma_steps.csv): lambda* = {self.dynamics['lambda_per_s']:.4g} 1/s, "
            f"rms error {self.dynamics['rms_error']:.3f} um with it, "
            f"{self.dynamics['rms_error_static']:.3f} um without"
        )
        lines.append("")
        lines.append(
            f"feedforward on the simulated actuator ({c['samples']} samples): tracking rms "
            f"{c['rms_tracking_error_um']:.3f} um, max {c['max_abs_tracking_error_um']:.3f} um "
            f"({c['rms_tracking_error_percent_of_range']:.2f} % of the trajectory's range); "
            f"a linear drive of the same range: rms {c['linear_drive_rms_error_um']:.3f} um"
        )
        steps, sines, fixed = (self.control["steps"], self.control["sines"],
                               self.control["sines_no_adapt"])
        lines.append("")
        lines.append(
            f"adaptive control, scenario 1 (steps): steady-state band "
            f"{steps['steady_state_band']:.3f} um, rms {steps['rms_tracking_error']:.3f} um"
        )
        lines.append(
            f"scenario 2 (heating 80-140 s) rms um: room / heating / cooling  adaptive "
            f"{sines['rms_room']:.3f} / {sines['rms_heating']:.3f} / {sines['rms_cooling']:.3f}, "
            f"fixed compensator {fixed['rms_room']:.3f} / {fixed['rms_heating']:.3f} / "
            f"{fixed['rms_cooling']:.3f}"
        )
        lines.append("")
        lines.extend(f"wrote {path}" for path in self.files.values())
        return "\n".join(lines)


def _read(name, selectors):
    table = read_table(str(demo_data_path(name)))
    return extract_signals(table, selectors)


def run_demo(folder: Path, progress=None) -> DemoSummary:
    """Run the demo, writing its files into ``folder`` (which must exist)."""
    report = progress or (lambda stage, done, total: None)
    folder = Path(folder)
    configuration = load_config(None)
    settings = identification_settings(configuration["identify"])
    plant_settings_ = plant_settings(configuration)

    log = _read("msma_openloop.csv", {"input": "current", "output": "displacement"})
    result = identify(log.time, log.values["input"], log.values["output"], settings, report)
    report("validation", 0, 1)
    check = _read("msma_validation.csv", {"input": "current", "output": "displacement"})
    # the validation log starts demagnetized at zero current, as the model does: no warm-up
    validation = validate_log(result.model, check.time, check.values["input"],
                              check.values["output"], "msma_validation.csv", warmup_s=0.0)
    document = identified_document(result, log, dict(log.units),
                                   {"identify": settings.to_dict(), "demo": True},
                                   validation=validation)
    fit = document.fit

    # lambda* from the step-response log, into the model file (the controller starts from it)
    report("dynamics", 0, 1)
    steps_log = _read("msma_steps.csv", {"input": "current", "output": "displacement"})
    dynamics = estimate_bandwidth(result.model, steps_log.time, steps_log.values["input"],
                                  steps_log.values["output"])
    document = with_dynamics(document, dynamics, "msma_steps.csv", steps_log.sha256)
    # every file is written at the end, so a run that fails part-way changes nothing
    outputs = {"model": (folder / "model.json", document.to_json())}
    warnings = list(log.warnings) + list(result.warnings)

    outputs["validation"] = (folder / "validation.csv", csv_text({
        "time": check.time,
        "input": check.values["input"],
        "measured": check.values["output"],
        "predicted": validation.predicted,
        "error": check.values["output"] - validation.predicted,
    }))

    report("compensation", 0, 1)
    trajectory = _read("desired_trajectory.csv", {"desired": "displacement"})
    desired = trajectory.values["desired"]
    current = result.model.inverse().compensate(desired)
    plant = SimulatedActuator(plant_settings_)
    # the plant starts from its demagnetized state at zero current, as the demo log did: drive it
    # there first, then along the compensated current
    lead_in = np.linspace(0.0, current[0], 250)
    drive = np.concatenate([lead_in, current])
    drive_time = np.arange(drive.size) / trajectory.sample_rate_hz
    record = plant.open_loop(drive_time, drive, seed=3)
    achieved = record.measured[lead_in.size:]
    tracking = achieved - desired
    # the same trajectory through a straight line from the identified current range to the
    # displacement range: what feedforward without a hysteresis model would do
    in_lo, in_hi = fit["input_range"]
    out_lo, out_hi = fit["output_range"]
    linear = in_lo + (desired - out_lo) * (in_hi - in_lo) / (out_hi - out_lo)
    linear_record = plant.open_loop(drive_time, np.concatenate([np.linspace(0, linear[0], 250),
                                                                linear]), seed=3)
    linear_error = linear_record.measured[lead_in.size:] - desired
    outputs["compensation"] = (folder / "compensated.csv", csv_text({
        "time": trajectory.time,
        "desired": desired,
        "current": current,
        "plant_position": achieved,
        "tracking_error": tracking,
    }))
    spread = float(np.ptp(desired))
    compensation = {
        "samples": int(desired.size),
        "rms_tracking_error_um": float(np.sqrt(np.mean(tracking**2))),
        "max_abs_tracking_error_um": float(np.max(np.abs(tracking))),
        "rms_tracking_error_percent_of_range": 100.0 * float(np.sqrt(np.mean(tracking**2))) / spread,
        "linear_drive_rms_error_um": float(np.sqrt(np.mean(linear_error**2))),
    }
    report("compensation", 1, 1)

    # the loop the product is for: the identified model drives the adaptive controller on the
    # simulated actuator, scenario 1 (steps) and scenario 2 (heating), against the fixed
    # compensator
    gains = controller_gains(configuration)
    control = {}
    run_entries = []
    for name, adapt in (("steps", True), ("sines", True), ("sines", False)):
        report(f"simulate {name}{'' if adapt else ' (fixed)'}", 0, 1)
        scenario = scenario_settings(load_config(None, name))
        run = simulate(result.model, gains, scenario, plant_settings_, adapt=adapt,
                       lambda_initial_per_s=dynamics.lambda_per_s, record_every=10)
        label = name if adapt else f"{name}_no_adapt"
        control[label] = run.metrics
        outputs[f"run_{label}"] = (folder / f"run_{label}.csv", csv_text(run.table()))
        run_entries.append(RunEntry.from_result(f"run_{label}.csv", run))

    # and what a user looks at afterwards: the report of all of it
    report("report", 0, 1)
    page = build_report(
        [ModelEntry(name="model.json", document=document, time=log.time,
                    current=log.values["input"], displacement=log.values["output"])],
        run_entries, title="msmatool demo",
        current_limits=(gains.current_min_a, gains.current_max_a),
    )
    outputs["report"] = (folder / "report.html", page.html())

    for path, text in outputs.values():
        write_atomic(path, text)
    return DemoSummary(
        dynamics=dynamics.to_dict(),
        identification={k: fit[k] for k in ("samples", "nrmse_percent", "max_error_percent_of_range",
                                             "max_error_percent_of_peak", "rms_error", "fit_percent")},
        validation=validation.fit.to_dict(),
        compensation=compensation,
        control=control,
        files={name: str(path) for name, (path, _) in outputs.items()},
        warnings=tuple(warnings),
    )
