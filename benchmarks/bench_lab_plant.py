"""The controller simulated and tuned on a plant built from lab data (issue 11's targets).

    python benchmarks/bench_lab_plant.py [--budget 24] [--skip-tune] [--skip-demo]

On the shared piezo log (../shared/data/piezo-aye-ang/Model_Vi_Do.dat, 0-3.6 V -> about 49 um):
the controller's model is N = 5, L = 3 with uniform thresholds; the plant is a twin identified
from the same log with optimized thresholds and more plays (N = 8, L = 4), lambda* = 300 1/s
and the sensor noise of its fit. Printed, each beside its target:

- scenario 1 (steps over 25-80 % of the range): the steady-state band, <= 0.5 % of the range;
- scenario 2 with an assumed drift of +0.3 %/K of the range in offset and -0.3 %/K in gain,
  heating by 20 K: adaptive rms_heating <= 1.5 x rms_room and <= 0.5 x the fixed compensator's;
- tune on the twin: the cost lowered by >= 20 % from the default gains;
- the same three on the demo (the synthetic plant with the paper's MSMA values).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path

from msmatool.workflows.demo import demo_data_path
from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
from msmatool.workflows.dynamics import DynamicsRequest, run_dynamics
from msmatool.workflows.identify import IdentifyOptions, LogOptions, identify_request, run_identify
from msmatool.workflows.inputs import LogSpec
from msmatool.workflows.simulate import SimulateRequest, run_simulate
from msmatool.workflows.tune import run_tune, tune_request

PIEZO = Path(__file__).resolve().parents[2] / "shared" / "data" / "piezo-aye-ang" / "Model_Vi_Do.dat"
PIEZO_LOG = LogOptions(input_column="0", output_column="4", rate_hz=200.0, input_unit="V")


def check(label: str, value: float, limit: float, unit: str = "") -> None:
    print(f"  {label:58} {value:8.4g}{unit}  (target <= {limit:g}{unit}: "
          f"{'met' if value <= limit else 'NOT met'})")


def control_targets(model, options: ControlOptions, config: str, span: float, heat_config: str):
    steps = run_simulate(SimulateRequest(model, control_settings(config, replace(
        options, scenario="steps")))).run.metrics
    check("scenario 1 steady-state band, % of the range",
          100 * steps["steady_state_band"] / span, 0.5, " %")
    sines = {}
    for adapt in (True, False):
        settings = control_settings(heat_config, replace(options, scenario="sines"))
        sines[adapt] = run_simulate(SimulateRequest(model, settings, adapt=adapt)).run.metrics
    check("scenario 2 adaptive rms_heating / rms_room",
          sines[True]["rms_heating"] / sines[True]["rms_room"], 1.5)
    check("scenario 2 rms_heating adaptive / fixed compensator",
          sines[True]["rms_heating"] / sines[False]["rms_heating"], 0.5)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=24)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--skip-tune", action="store_true")
    parser.add_argument("--skip-demo", action="store_true")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_lab_plant_"))

    if PIEZO.exists():
        start = time.perf_counter()
        warmup = IdentifyOptions(warmup_s=1.0, log=PIEZO_LOG)
        controller = run_identify(identify_request(str(PIEZO), warmup, output_path=str(
            folder / "piezo.json")))
        twin = run_identify(identify_request(str(PIEZO), replace(
            warmup, play_order=8, deadzone_order=4, threshold_method="optimize"),
            output_path=str(folder / "twin.json")))
        fit = controller.document.fit
        span = fit.output_range[1] - fit.output_range[0]
        print(f"piezo: controller model nrmse {fit.nrmse_percent:.3f} %, twin "
              f"{twin.document.fit.nrmse_percent:.3f} %, twin noise "
              f"{twin.document.fit.noise_rms:.3g} um rms, range {span:.3g} um "
              f"({time.perf_counter() - start:.1f} s)")
        heat = folder / "heat20.toml"
        heat.write_text("[scenario]\npeak_temperature_c = 42.0\n")  # +20 K
        options = ControlOptions(PlantSpec(twin.output_path, bandwidth_per_s=300.0))
        control_targets(controller.output_path, options, None, span, str(heat))
        if not args.skip_tune:
            settings = control_settings(None, options)
            request = tune_request(controller.output_path, settings, None,
                                   str(folder / "gains.toml"), budget=args.budget)
            request = replace(request, tune=replace(request.tune, jobs=args.jobs))
            start = time.perf_counter()
            result = run_tune(request).result
            check(f"tune on the twin ({args.budget} candidates, "
                  f"{time.perf_counter() - start:.0f} s): cost / default cost",
                  result.cost / result.default_cost, 0.8)
            print("  tuned gains:", ", ".join(f"{k} = {v:.4g}"
                                              for k, v in result.to_dict()["gains"].items()))
            tuned = ControlOptions(options.plant)
            control_targets(controller.output_path, tuned, str(folder / "gains.toml"), span,
                            _merged(folder, "gains.toml", heat))
    else:
        print(f"piezo: {PIEZO} is absent; skipped")

    if not args.skip_demo:
        msma = str(resources.files("msmatool.configs").joinpath("msma.toml"))
        identified = run_identify(identify_request(str(demo_data_path("msma_openloop.csv"))))
        model = run_dynamics(DynamicsRequest(identified.document, LogSpec(
            str(demo_data_path("msma_steps.csv")), {"input": "current",
                                                   "output": "displacement"}))).document
        print("demo (--plant synthetic, configs/msma.toml):")
        options = ControlOptions(PlantSpec("synthetic"))
        steps = run_simulate(SimulateRequest(model, control_settings(msma, replace(
            options, scenario="steps")))).run.metrics
        check("scenario 1 steady-state band, um", steps["steady_state_band"], 2.0, " um")
        sines = {adapt: run_simulate(SimulateRequest(model, control_settings(msma, replace(
            options, scenario="sines")), adapt=adapt)).run.metrics for adapt in (True, False)}
        check("scenario 2 adaptive rms_heating / rms_room",
              sines[True]["rms_heating"] / sines[True]["rms_room"], 1.5)
        check("scenario 2 rms_heating adaptive / fixed compensator",
              sines[True]["rms_heating"] / sines[False]["rms_heating"], 0.5)


def _merged(folder: Path, gains: str, heat: Path) -> str:
    """One -c file with the tuned [controller] section and the +20 K [scenario]."""
    path = folder / "tuned_heat20.toml"
    path.write_text((folder / gains).read_text() + "\n" + heat.read_text())
    return str(path)


if __name__ == "__main__":
    main()
