"""Closed-loop simulation speed and the control targets of issue 3.

    python benchmarks/bench_simulate.py [--python-steps 20000]

1. Speed: scenario 2 (200 s) at dt = 1e-4 s, 2,000,000 steps, through the compiled loop, against
   the plain-Python reference step (`msmatool.control.controller_twin.reference_step`) on the same
   steps (timed on --python-steps of them and scaled; the plant is the compiled one in both).
   Target: >= 50x.
2. Targets, with the model `identify` gives from the shipped demo log, lambda_hat(0) from
   `dynamics` on the shipped step log, and the default gains:
   scenario 1 steady-state band <= 2 um (0.3 um rms sensor noise); scenario 2 adaptive
   rms_heating <= 1.5 x rms_room and <= 0.5 x the --no-adapt baseline's rms_heating.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from msmatool.control.controller import ControllerGains
from msmatool.control.controller_arrays import controller_setup
from msmatool.control.controller_twin import reference_step
from msmatool.control.step_response import estimate_bandwidth
from msmatool.control.synthetic_plant import (
    PlantSettings, SimulatedActuator, plant_constants, plant_step,
)
from msmatool.control.simulation import simulate
from msmatool.workflows.demo import demo_data_path
from msmatool.formats.config import load_config, scenario_settings
from msmatool.formats.logs import extract_signals, read_table
from msmatool.hysteresis.identification import identify


def python_loop(model, gains, scenario, steps):
    """The same closed loop with the controller step in plain Python."""
    setup = controller_setup(model, gains)
    plant = SimulatedActuator(PlantSettings())
    constants = plant_constants(plant, gains.dt_s)
    t = np.arange(steps) * gains.dt_s
    scenario = scenario.in_range(*plant.output_range)  # as simulate() resolves it
    reference, temperature = scenario.reference(t), scenario.temperature(t)
    noise = PlantSettings().noise_rms_um * np.random.default_rng(0).standard_normal(steps)
    position = float(plant.static_displacement(0.0, temperature[0]))
    scalars, p, w, h = setup.initial_state(position + noise[0])
    state = {"scalars": scalars, "p": p, "w": w, "h": h}
    plant_state = np.zeros(plant.thresholds.size)
    start = time.perf_counter()
    for k in range(steps):
        out = reference_step(state, setup, reference[k], position + noise[k])
        position = plant_step(plant_state, position, out["current"], temperature[k], constants,
                              plant.thresholds, plant.play_weights)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python-steps", type=int, default=20_000)
    args = parser.parse_args()

    log = extract_signals(read_table(str(demo_data_path("msma_openloop.csv"))),
                          {"input": "current", "output": "displacement"})
    model = identify(log.time, log.values["input"], log.values["output"]).model
    steps_log = extract_signals(read_table(str(demo_data_path("msma_steps.csv"))),
                                {"input": "current", "output": "displacement"})
    lam = estimate_bandwidth(model, steps_log.time, steps_log.values["input"],
                             steps_log.values["output"]).lambda_per_s
    print(f"lambda* from msma_steps.csv: {lam:.4g} 1/s (the plant's: 250)")
    gains = ControllerGains()
    steps_scenario = scenario_settings(load_config(None, "steps"))
    sines_scenario = scenario_settings(load_config(None, "sines"))

    fine = replace(gains, dt_s=1e-4)
    simulate(model, fine, replace(sines_scenario, duration_s=1.0))  # load the compiled kernels
    start = time.perf_counter()
    simulate(model, fine, sines_scenario, record_every=100)
    compiled_s = time.perf_counter() - start
    n = int(round(sines_scenario.duration_s / fine.dt_s))
    python_s = python_loop(model, fine, sines_scenario, args.python_steps) * n / args.python_steps
    print(f"scenario 2, {n} steps at dt = 1e-4 s")
    print(f"  compiled loop          {compiled_s:8.2f} s  ({1e9 * compiled_s / n:6.0f} ns/step)")
    print(f"  plain-Python step loop {python_s:8.1f} s  ({1e9 * python_s / n:6.0f} ns/step, "
          f"timed on {args.python_steps} steps)")
    print(f"  speed-up               {python_s / compiled_s:8.0f} x   (target >= 50x)")

    run = simulate(model, gains, steps_scenario, lambda_initial_per_s=lam)
    print(f"scenario 1: steady_state_band {run.metrics['steady_state_band']:.3f} um "
          f"(target <= 2 um), rms {run.metrics['rms_tracking_error']:.3f} um")
    adaptive = simulate(model, gains, sines_scenario, record_every=10,
                        lambda_initial_per_s=lam).metrics
    frozen = simulate(model, gains, sines_scenario, adapt=False, record_every=10,
                      lambda_initial_per_s=lam).metrics
    for label, m in (("adaptive", adaptive), ("--no-adapt", frozen)):
        print(f"scenario 2 {label:10s}: rms room {m['rms_room']:.3f}, heating "
              f"{m['rms_heating']:.3f}, cooling {m['rms_cooling']:.3f} um")
    print(f"  rms_heating / rms_room (adaptive)        {adaptive['rms_heating'] / adaptive['rms_room']:.2f}"
          "  (target <= 1.5)")
    print(f"  rms_heating adaptive / --no-adapt         {adaptive['rms_heating'] / frozen['rms_heating']:.2f}"
          "  (target <= 0.5)")


if __name__ == "__main__":
    main()
