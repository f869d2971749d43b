"""The demo's own pieces: the feedforward check on the simulated actuator, and the summary.

The demo itself (``msmatool.demo.run_demo``) is a list of workflow calls; what is here is what
no other command does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    from msmatool.control.plant import SimulatedActuator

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
