"""Temperature families and several logs (issue 12's targets), each printed beside its target.

    python benchmarks/bench_family.py [--skip-closed-loop] [--skip-speed]

1. Interpolation: the family identified from data/msma_{22,37,52}c.csv predicts
   data/msma_45c.csv with an nrmse <= 1.3 x that of a model identified on the 45 °C log itself
   and <= 0.3 x that of the 37 °C single model.
2. Closed loop, scenario 2 (heating 80-140 s) on the synthetic actuator: the family with
   --no-adapt against the 22 °C single model with --no-adapt (rms in the heating phase
   <= 0.5 x), and both adapting (<= 0.8 x in the heating phase, and never worse in any phase).
3. Several logs on real data: both shared piezo logs identified as one model with --offset
   per-log, nrmse on each log against that log's own single-log model (within 10 %): fitted
   to the displacement itself, and through a searched first-order lag (--bandwidth-per-s
   auto) for the joint model and each own model alike.
   2b (not a target): the same scenario with each model's inverse alone, no controller.
4. Speed: a family from 3 logs of 100,000 samples against one model from one 300,000-sample
   log (<= 2 x), best of three after a warm-up run: in this process, and as fresh processes
   reading the logs from CSV files.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from msmatool.hysteresis.family_fit import identify_family
from msmatool.hysteresis.identification import IdentificationSettings, identify, identify_logs
from msmatool.hysteresis.validation import validate_family_log, validate_log
from msmatool.workflows.inputs import LogSpec

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"
PIEZO = ROOT.parent / "shared" / "data" / "piezo-aye-ang"
KNOTS_C = (22.0, 37.0, 52.0)


def _read(path, columns=None, rate_hz=None):
    spec = LogSpec(str(path), columns or {"input": "current", "output": "displacement"},
                   rate_hz=rate_hz)
    return spec.read()


def _arrays(signals):
    return signals.time, signals.values["input"], signals.values["output"]


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def interpolation() -> None:
    print("1. interpolation to 45 °C")
    logs = [_read(DATA / f"msma_{value:g}c.csv") for value in KNOTS_C]
    family = identify_family([_arrays(log) for log in logs], list(KNOTS_C), KNOTS_C).model
    held = _read(DATA / "msma_45c.csv", {"input": "current", "output": "displacement",
                                          "temperature": "temperature"})
    family_nrmse = validate_family_log(family, *_arrays(held), held.values["temperature"],
                                       "45 C", None).fit.nrmse_percent
    own = identify(*_arrays(held)).fit.nrmse_percent
    single_37 = identify(*_arrays(logs[1])).model
    nrmse_37 = validate_log(single_37, *_arrays(held), "45 C", None).fit.nrmse_percent
    print(f"   family from 22/37/52 °C on the 45 °C log: nrmse {family_nrmse:.3f} %")
    print(f"   model identified on the 45 °C log itself:  nrmse {own:.3f} %  -> "
          f"{family_nrmse / own:.2f} x (target <= 1.3 x: {_verdict(family_nrmse <= 1.3 * own)})")
    print(f"   37 °C single model on the 45 °C log:       nrmse {nrmse_37:.3f} %  -> "
          f"{family_nrmse / nrmse_37:.2f} x (target <= 0.3 x: "
          f"{_verdict(family_nrmse <= 0.3 * nrmse_37)})")


def _simulate(model: str, adapt: bool, folder: str) -> dict:
    # the demo's setting: the paper's MSMA values, scenario 2
    command = [sys.executable, "-m", "msmatool", "simulate", "-m", model, "--plant",
               "synthetic", "-c", str(ROOT / "configs" / "msma.toml"), "--scenario", "sines",
               "--json", "-q"]
    if not adapt:
        command.append("--no-adapt")
    done = subprocess.run(command, capture_output=True, text=True, cwd=folder)
    if done.returncode != 0:
        raise RuntimeError(f"simulate failed: {done.stderr.strip()}")
    return json.loads(done.stdout)


def _phases(outcome: dict) -> dict:
    """rms error per phase from simulate --json."""
    metrics = outcome["metrics"]
    return {key[len("rms_"):].removesuffix("_um"): value for key, value in metrics.items()
            if key.startswith("rms_") and key != "rms_um"}


def closed_loop(lag: tuple = ()) -> None:
    """Scenario 2's ratios; ``lag`` (e.g. ("--bandwidth-per-s", "auto")) is given to every
    identification, the family's and the single models' alike."""
    print("2. closed loop, scenario 2 (heating 80-140 s), --plant synthetic"
          + (f", every model identified with {' '.join(lag)}" if lag else ""))
    with tempfile.TemporaryDirectory() as folder:
        files = {name: str(Path(folder) / f"{name}.json")
                 for name in ("family", "demo model", "22 °C model")}
        logs = [str(DATA / f"msma_{value:g}c.csv") for value in KNOTS_C]
        for name, arguments in (
                ("family", [*logs, "--temperature", ",".join(f"{v:g}" for v in KNOTS_C)]),
                ("demo model", [str(DATA / "msma_openloop.csv")]),
                ("22 °C model", [logs[0]])):
            subprocess.run([sys.executable, "-m", "msmatool", "identify", *arguments, *lag,
                            "-o", files[name], "-q"], check=True, cwd=folder)
        rows = {(name, adapt): _phases(_simulate(path, adapt, folder))
                for name, path in files.items() for adapt in (False, True)}
    for single_name in ("demo model", "22 °C model"):
        for adapt, target in ((False, 0.5), (True, 0.8)):
            family, single = rows["family", adapt], rows[single_name, adapt]
            label = "adapting" if adapt else "--no-adapt"
            phases = ", ".join(f"{phase} {family[phase]:.3g} vs {single[phase]:.3g}"
                               for phase in family)
            ratio = family["heating"] / single["heating"]
            never_worse = all(family[phase] <= single[phase] for phase in family)
            print(f"   {label}, family vs the {single_name}: rms um {phases}")
            verdict = ratio <= target and (never_worse or not adapt)
            extra = f", never worse in any phase: {never_worse}" if adapt else ""
            print(f"     heating ratio {ratio:.2f} x (target <= {target} x{extra}: "
                  f"{_verdict(verdict)})")


def feedforward_alone() -> None:
    """What the family buys without feedback: scenario 2's reference through each model's
    inverse (compensate), driving the synthetic actuator open loop along the scenario's
    temperature. Not an issue target: the closed loop's feedback removes most of this."""
    from msmatool.control.synthetic_plant import SimulatedActuator
    from msmatool.formats.config import load_config, plant_settings, scenario_settings

    print("2b. feedforward alone (compensate, no controller), scenario 2 on the synthetic "
          "actuator")
    config = load_config(str(ROOT / "configs" / "msma.toml"), "sines")
    scenario = scenario_settings(config)
    plant = SimulatedActuator(plant_settings(config))
    time_s = np.arange(0.0, scenario.duration_s, 2e-3)
    desired = scenario.reference(time_s)
    temperature = scenario.temperature(time_s)
    logs = [_read(DATA / f"msma_{value:g}c.csv") for value in KNOTS_C]
    family = identify_family([_arrays(log) for log in logs], list(KNOTS_C), KNOTS_C).model
    single = identify(*_arrays(_read(DATA / "msma_openloop.csv"))).model
    currents = {"family": family.compensate(desired, temperature)[0],
                "demo model": single.inverse().compensate(desired)}
    masks = scenario.phase_masks(time_s)
    rms = {}
    for name, current in currents.items():
        position = plant.open_loop(time_s, current, temperature_c=temperature, seed=0).position
        error = position - desired
        rms[name] = {phase: float(np.sqrt(np.mean(error[mask] ** 2)))
                     for phase, mask in masks.items()}
    for phase in masks:
        print(f"   {phase:8s} rms um: family {rms['family'][phase]:.3g}, demo model "
              f"{rms['demo model'][phase]:.3g} -> {rms['family'][phase] / rms['demo model'][phase]:.2f} x")


def piezo() -> None:
    print("3. both shared piezo logs, one model with --offset per-log")
    files = [PIEZO / "Model_Vi_Do.dat", PIEZO / "Test_Vi_Do_Di.dat"]
    if not all(path.exists() for path in files):
        print(f"   skipped: {PIEZO} is absent")
        return
    logs = [_arrays(_read(path, {"input": "0", "output": "4"}, rate_hz=200.0))
            for path in files]
    for lag in (None, "auto"):
        for method in ("uniform", "optimize"):
            settings = IdentificationSettings(warmup_s=1.0, threshold_method=method,
                                              bandwidth_per_s=lag)
            started = time.perf_counter()
            joint = identify_logs(logs, replace(settings, offsets="per-log"))
            seconds = time.perf_counter() - started
            how = ("no lag" if lag is None else
                   f"lag {joint.settings.bandwidth_per_s:.4g} 1/s, {seconds:.1f} s")
            print(f"   {method}, {how}:")
            for path, log, entry in zip(files, logs, joint.logs):
                own = identify(*log, settings)
                ratio = entry.fit.nrmse_percent / own.fit.nrmse_percent
                own_lag = ("" if lag is None else
                           f", its lag {own.settings.bandwidth_per_s:.4g} 1/s")
                print(f"     {path.name}: joint {entry.fit.nrmse_percent:.3f} % (offset "
                      f"{entry.offset:.4g} um), own model {own.fit.nrmse_percent:.3f} %"
                      f"{own_lag} -> {ratio:.2f} x (target <= 1.10 x: "
                      f"{_verdict(ratio <= 1.10)})")


def _sweep(samples: int, rate_hz: float, seed: int):
    rng = np.random.default_rng(seed)
    time_s = np.arange(samples) / rate_hz
    frequency = rng.uniform(0.3, 0.8)
    envelope = np.minimum(1.0, time_s / 2.0) * (0.6 + 0.4 * np.cos(
        2 * np.pi * 7 * time_s / time_s[-1]))
    return time_s, 1.8 * envelope * np.sin(2 * np.pi * frequency * time_s)


def speed() -> None:
    from msmatool.control.open_loop_drive import drive
    from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator

    print("4. speed: a 3-log family of 3 x 100,000 samples vs one 300,000-sample log")
    plant = SimulatedActuator(PlantSettings())
    rate = 500.0
    family_logs = []
    for seed, temperature in enumerate(KNOTS_C):
        time_s, current = _sweep(100_000, rate, seed)
        run = drive(plant, time_s, current, temperature, seed=seed)
        family_logs.append((run.time_s, run.current, run.measured))
    time_s, current = _sweep(300_000, rate, 7)
    run = drive(plant, time_s, current, 22.0, seed=7)
    long_log = (run.time_s, run.current, run.measured)

    def best(work, repeats=3):
        work()  # compile and warm the caches
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            work()
            times.append(time.perf_counter() - start)
        return min(times)

    family_s = best(lambda: identify_family(family_logs, list(KNOTS_C), KNOTS_C))
    single_s = best(lambda: identify(*long_log))
    print(f"   in this process: family {family_s:.3f} s, one log {single_s:.3f} s -> "
          f"{family_s / single_s:.2f} x (target <= 2 x: {_verdict(family_s <= 2 * single_s)}); "
          f"load {os.getloadavg()[0]:.2f}")
    # as a user runs it: fresh processes reading the logs from CSV files
    from msmatool.formats.tables import csv_text

    with tempfile.TemporaryDirectory() as folder:
        names = []
        for index, (time_s, current, measured) in enumerate(family_logs):
            names.append(str(Path(folder) / f"family{index}.csv"))
            Path(names[-1]).write_text(csv_text({"time": time_s, "current": current,
                                                 "displacement": measured}))
        long_name = str(Path(folder) / "long.csv")
        Path(long_name).write_text(csv_text({"time": long_log[0], "current": long_log[1],
                                             "displacement": long_log[2]}))
        knots = ",".join(f"{value:g}" for value in KNOTS_C)

        def run(*arguments):
            subprocess.run([sys.executable, "-m", "msmatool", "identify", *arguments, "-q",
                            "-o", str(Path(folder) / "out.json")], check=True, cwd=folder)

        family_cli = best(lambda: run(*names, "--temperature", knots))
        single_cli = best(lambda: run(long_name))
    print(f"   fresh processes: family {family_cli:.2f} s, one log {single_cli:.2f} s -> "
          f"{family_cli / single_cli:.2f} x (target <= 2 x: "
          f"{_verdict(family_cli <= 2 * single_cli)})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-closed-loop", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    arguments = parser.parse_args()
    interpolation()
    if not arguments.skip_closed_loop:
        closed_loop()
        closed_loop(("--bandwidth-per-s", "auto"))
        feedforward_alone()
    piezo()
    if not arguments.skip_speed:
        speed()


if __name__ == "__main__":
    main()
