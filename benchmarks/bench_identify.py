"""Identify's speed as a user feels it (issue 14), every target printed as measured in one run.

    python benchmarks/bench_identify.py [--samples 1000000] [--repeat 3] [--data DIR]
                                        [--skip-search] [--skip-orders] [--skip-long]
                                        [--long-samples 50000] [--skip-in-process]

Fresh processes (what a user runs; each command once untimed first, so that numba's cache and
Python's bytecode cache are warm as after ``pip install``; the child processes may write
bytecode even where PYTHONDONTWRITEBYTECODE is set), best of --repeat:

1. ``msmatool identify LOG`` on the --samples log (1,000,000 samples, 37 MB CSV) against
   ``python -c "import pandas; pandas.read_csv(LOG)"``: target <= 3x;
2. ``msmatool identify`` on the 8,000-sample shared piezo log (Model_Vi_Do.dat, input column
   0, output column 4, 200 Hz, input unit V, warm-up 1 s), beside ``python -c pass``: target
   <= 1.0 s wall;
3. ``msmatool --help``: target <= 0.3 s;
4. the searches, one run each (--skip-search skips them all, --skip-orders the order searches):
   ``--thresholds optimize --orders auto`` on the piezo log (a) with issue 6's bounds (N <= 8,
   L <= 3, validated on Test_Vi_Do_Di.dat: 59 s before issue 14) and (b) with the default
   bounds (N <= 12, L <= 6: 84 candidates, validated on the last 30 % of the log: 127 s before
   issue 14), target <= 15 s each, with the in-sample nrmse and the cross-run nrmse of the
   chosen model on Test_Vi_Do_Di.dat (``msmatool predict``, warm-up 1 s);
5. ``--thresholds optimize`` (N = 5, L = 3) on the --samples log, target <= 5 s;
6. ``--thresholds optimize --orders auto`` (default bounds, validated on the last 30 %) on a
   --long-samples (50,000) piezo-like log, target <= 60 s (--skip-long skips it). The log is
   made here, seeded: the MPIM identified from the shared piezo log (N = 5, L = 3; the
   simulated actuator where the shared data is missing) driven at 200 Hz by a 1 Hz command
   of 0-3.6 V whose amplitude and centre wander, with minor loops, plus 0.03 um of sensor
   noise.

Then, unless --skip-in-process, the in-process figures of issue 2: read + identify + write
against pandas alone in one warm process, alternated, and identify's stages. The last lines
list every target again, measured value and met / NOT met.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "piezo-aye-ang"
PIEZO_COLUMNS = ["--input-column", "0", "--output-column", "4", "--rate", "200", "--warmup", "1"]


def make_log(path: Path, samples: int) -> None:
    from msmatool.control.synthetic_plant import SimulatedActuator
    from msmatool.formats.tables import csv_text

    rate = 1000.0
    t = np.arange(samples) / rate
    duration = samples / rate
    envelope = 0.55 + 0.45 * np.cos(2 * np.pi * t / duration)
    current = 1.8 * envelope * np.sin(2 * np.pi * 0.5 * t) + 0.2 * np.sin(2 * np.pi * 2.3 * t)
    record = SimulatedActuator().open_loop(t, current, seed=1)
    path.write_text(csv_text({"time": t, "current": record.current,
                              "displacement": record.measured}))


def make_piezo_like_log(path: Path, samples: int, data: Path) -> str:
    """A --long-samples log like the shared piezo one (see the module docstring); returns what
    made it."""
    rate = 200.0
    t = np.arange(samples) / rate
    rng = np.random.default_rng(14)
    wander = np.cumsum(rng.normal(size=samples)) / np.sqrt(samples)  # a slow random walk
    amplitude = 0.55 + 0.4 * np.sin(2 * np.pi * t / 97.0 + 1.0) * np.cos(2 * np.pi * t / 31.0)
    centre = 1.8 + 0.25 * np.tanh(wander)
    command = centre + amplitude * (1.8 - 0.25) * np.sin(2 * np.pi * 1.0 * t) \
        + 0.2 * np.sin(2 * np.pi * 4.7 * t) * (t % 20.0 < 8.0)  # bursts of minor loops
    command = np.clip(command, 0.0, 3.6)
    piezo = data / "Model_Vi_Do.dat"
    if piezo.is_file():
        from msmatool.formats.logs import extract_signals, read_table
        from msmatool.hysteresis.identification import IdentificationSettings, identify

        log = extract_signals(read_table(str(piezo)), {"input": "0", "output": "4"},
                              rate_hz=200.0)
        model = identify(log.time, log.values["input"], log.values["output"],
                         IdentificationSettings(warmup_s=1.0)).model
        displacement = model.predict(command) + rng.normal(scale=0.03, size=samples)
        origin = "the MPIM identified from Model_Vi_Do.dat"
    else:
        from msmatool.control.synthetic_plant import SimulatedActuator

        record = SimulatedActuator().open_loop(t, command - 1.8, seed=14)
        command, displacement = record.current + 1.8, record.measured
        origin = "the simulated actuator"
    from msmatool.formats.tables import csv_text

    path.write_text(csv_text({"time": t, "current": command, "displacement": displacement}))
    return origin


def best_of(repeat, function):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def child_environment() -> dict:
    """The environment of the fresh processes: bytecode may be cached, as after an install."""
    environment = dict(os.environ)
    environment.pop("PYTHONDONTWRITEBYTECODE", None)
    return environment


def fresh(arguments, repeat=1, warm=True, capture=False):
    """Best wall time of ``python ARGUMENTS`` in new processes (after one untimed run when
    ``warm``), and the last run's stdout when ``capture``."""
    environment = child_environment()
    command = [sys.executable, *arguments]
    output = None

    def run():
        nonlocal output
        done = subprocess.run(command, check=True, env=environment,
                              stdout=subprocess.PIPE if capture else subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL if capture else None, text=True)
        output = done.stdout

    if warm:
        run()
    return best_of(repeat, run), output


def verdict(value, target, unit="") -> str:
    return f"(target <= {target:g}{unit}: {'met' if value <= target else 'NOT met'})"


def in_process(log: Path, folder: Path, repeat: int) -> None:
    import pandas as pd

    from msmatool.formats.atomic import write_atomic
    from msmatool.formats.config import identification_settings, load_config
    from msmatool.formats.logs import extract_signals, read_table
    from msmatool.formats.modelfile import ModelDocument, provenance
    from msmatool.hysteresis.identification import identify

    settings = identification_settings(load_config(None)["identify"])
    fit, runs = {}, []

    def identify_in_process():
        marks = [time.perf_counter()]
        signals = extract_signals(read_table(str(log)),
                                  {"input": "current", "output": "displacement"})
        marks.append(time.perf_counter())
        result = identify(signals.time, signals.values["input"], signals.values["output"],
                          settings)
        marks.append(time.perf_counter())
        document = ModelDocument(result.model, {"input": "A", "output": "um"},
                                 result.fit_dict(), provenance(signals.sha256, {}))
        write_atomic(folder / "model.json", document.to_json())
        marks.append(time.perf_counter())
        fit.update(result.fit_dict())
        runs.append((marks[-1] - marks[0], np.diff(marks)))

    identify_in_process()  # warm-up: numba's cache, the first-call paths
    runs.clear()
    read_s = best_of(repeat, lambda: pd.read_csv(log))
    identify_s = best_of(repeat, identify_in_process)
    stages = min(runs, key=lambda run: run[0])[1]
    paired = []
    for _ in range(repeat):
        pair = [best_of(1, lambda: pd.read_csv(log)), best_of(1, identify_in_process)]
        paired.append(pair[1] / pair[0])
    print("\nin one warm process (issue 2):")
    print(f"  pandas.read_csv alone           {read_s:7.3f} s")
    print(f"  identify (read, fit, write)     {identify_s:7.3f} s   = {identify_s / read_s:5.2f} x "
          "read (target <= 3x)")
    print(f"  alternated with the read: median {np.median(paired):.2f} x, range "
          f"{min(paired):.2f}-{max(paired):.2f} x over {len(paired)} pairs")
    print("  stages of the best run: " + ", ".join(
        f"{name} {seconds:.3f} s"
        for name, seconds in zip(("read + check", "identify", "hash wait + write"), stages)))
    print(f"  fit: nrmse {fit['nrmse_percent']:.3f} %, max error "
          f"{fit['max_error_percent_of_range']:.3f} % of range, "
          f"{fit['refinement']['iterations']} refinement iterations")


MSMATOOL = ["-m", "msmatool"]


def _arguments():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1_000_000)
    parser.add_argument("--long-samples", type=int, default=50_000,
                        help="samples of the piezo-like log of target 6")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="folder of Model_Vi_Do.dat and Test_Vi_Do_Di.dat")
    parser.add_argument("--skip-search", action="store_true",
                        help="skip every search timing (the slow part)")
    parser.add_argument("--skip-orders", action="store_true",
                        help="skip --thresholds optimize --orders auto on the piezo log")
    parser.add_argument("--skip-long", action="store_true",
                        help="skip --thresholds optimize --orders auto on the long log")
    parser.add_argument("--skip-in-process", action="store_true",
                        help="skip the in-process comparison with pandas")
    return parser.parse_args()


class Targets(list):
    """The issue's targets measured so far: (what, measured text, met, limit text)."""

    def add(self, what, value, limit, unit, text=None):
        self.append((what, text or f"{value:.3g}{unit}", value <= limit, f"<= {limit:g}{unit}"))


def _startup_timings(args, folder, log, piezo, have_piezo, targets):
    """Targets 1-3: fresh identify of the long log and of the piezo log, and --help."""
    pandas_s, _ = fresh(["-c", f"import pandas; pandas.read_csv({str(log)!r})"], args.repeat)
    cli_s, _ = fresh([*MSMATOOL, "identify", str(log), "-o", str(folder / "m.json"), "--quiet"],
                     args.repeat)
    print(f"1. msmatool identify (1M log)   {cli_s:7.3f} s   = {cli_s / pandas_s:5.2f} x a "
          f"fresh pandas read ({pandas_s:.3f} s) {verdict(cli_s / pandas_s, 3, 'x')}")
    targets.add("1. fresh identify, 1M log / fresh pandas read", cli_s / pandas_s, 3, "x",
                f"{cli_s / pandas_s:.2f}x ({cli_s:.2f} s / {pandas_s:.2f} s)")
    pass_s, _ = fresh(["-c", "pass"], args.repeat)
    if have_piezo:
        piezo_s, _ = fresh([*MSMATOOL, "identify", str(piezo), *PIEZO_COLUMNS, "--input-unit",
                            "V", "-o", str(folder / "p.json"), "--quiet"], args.repeat)
        print(f"2. msmatool identify (piezo)    {piezo_s:7.3f} s   beside python -c pass "
              f"{pass_s:.3f} s ({piezo_s / pass_s:.0f}x) {verdict(piezo_s, 1.0, ' s')}")
        targets.add("2. fresh identify, 8k piezo log", piezo_s, 1.0, " s",
                    f"{piezo_s:.2f} s ({piezo_s / pass_s:.0f}x python -c pass, {pass_s:.3f} s)")
    else:
        print(f"2. (skipped: {piezo} not found)")
    help_s, _ = fresh([*MSMATOOL, "--help"], args.repeat)
    print(f"3. msmatool --help              {help_s:7.3f} s   {verdict(help_s, 0.3, ' s')}")
    targets.add("3. msmatool --help", help_s, 0.3, " s")


def _order_search_timings(folder, piezo, piezo_test, targets):
    """Targets 4a and 4b: --thresholds optimize --orders auto on the piezo log."""
    runs = [("a", "N <= 8, L <= 3, --validate Test_Vi_Do_Di.dat",
             ["--validate", str(piezo_test), "--max-play-order", "8", "--max-deadzone-order", "3"]),
            ("b", "default bounds N <= 12, L <= 6, last 30 %", [])]
    for letter, label, extra in runs:
        model = folder / "auto.json"
        orders_s, output = fresh(
            [*MSMATOOL, "identify", str(piezo), *PIEZO_COLUMNS, "--input-unit", "V",
             "--thresholds", "optimize", "--orders", "auto", *extra, "-o", str(model), "--json",
             "--quiet"], warm=False, capture=True)
        fit = json.loads(output)["fit"]
        chosen = fit["orders"]["chosen"]
        _, predicted = fresh([*MSMATOOL, "predict", str(model), str(piezo_test), *PIEZO_COLUMNS,
                              "--json"], warm=False, capture=True)
        cross = json.loads(predicted)["metrics"]["nrmse_percent"]
        screened = sum(1 for c in fit["orders"]["candidates"] if c.get("screened"))
        print(f"4{letter}. --thresholds optimize --orders auto (piezo; {label}) "
              f"{orders_s:6.1f} s {verdict(orders_s, 15, ' s')}: N = "
              f"{chosen['play_order']}, L = {chosen['deadzone_order']} of "
              f"{len(fit['orders']['candidates'])} candidates ({screened} rejected "
              f"early), in-sample nrmse {fit['nrmse_percent']:.3f} %, validation "
              f"{fit['validation']['nrmse_percent']:.3f} %, cross-run on "
              f"Test_Vi_Do_Di.dat (msmatool predict) {cross:.3f} %")
        targets.add(f"4{letter}. optimize + orders auto, piezo ({label})", orders_s, 15, " s",
                    f"{orders_s:.1f} s (N = {chosen['play_order']}, L = "
                    f"{chosen['deadzone_order']}, in-sample {fit['nrmse_percent']:.3f} %,"
                    f" cross-run {cross:.3f} %)")


def _long_search_timing(args, folder, targets):
    """Target 6: --thresholds optimize --orders auto on a long piezo-like log."""
    long_log = folder / "long.csv"
    origin = make_piezo_like_log(long_log, args.long_samples, args.data)
    long_s, output = fresh(
        [*MSMATOOL, "identify", str(long_log), "--thresholds", "optimize", "--orders", "auto",
         "-o", str(folder / "long.json"), "--json", "--quiet"], warm=False, capture=True)
    fit = json.loads(output)["fit"]
    chosen = fit["orders"]["chosen"]
    screened = sum(1 for c in fit["orders"]["candidates"] if c.get("screened"))
    print(f"6. --thresholds optimize --orders auto ({args.long_samples} samples from "
          f"{origin}; default bounds, last 30 %) {long_s:6.1f} s "
          f"{verdict(long_s, 60, ' s')}: N = {chosen['play_order']}, L = "
          f"{chosen['deadzone_order']} of {len(fit['orders']['candidates'])} "
          f"candidates ({screened} rejected early), in-sample nrmse "
          f"{fit['nrmse_percent']:.3f} %, validation "
          f"{fit['validation']['nrmse_percent']:.3f} %")
    targets.add(f"6. optimize + orders auto, {args.long_samples}-sample log", long_s, 60, " s",
                f"{long_s:.1f} s (N = {chosen['play_order']}, L = {chosen['deadzone_order']}, "
                f"validation {fit['validation']['nrmse_percent']:.3f} %)")


def main():
    args = _arguments()
    piezo, piezo_test = args.data / "Model_Vi_Do.dat", args.data / "Test_Vi_Do_Di.dat"
    have_piezo = piezo.is_file() and piezo_test.is_file()
    targets = Targets()
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        log = folder / "log.csv"
        make_log(log, args.samples)
        print(f"log: {args.samples} samples, {log.stat().st_size / 1e6:.1f} MB CSV; "
              f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}; fresh processes, "
              f"best of {args.repeat} after a warm-up")
        # the machine's speed at this moment, for comparing runs of other days: a shared
        # machine's speed moves by up to 2x from one day to the next
        loop_s, _ = fresh(["-c", "s = 0\nfor i in range(10_000_000):\n    s += i"], args.repeat)
        numpy_s, _ = fresh(["-c", "import numpy"], args.repeat)
        print(f"machine now: a pure-Python loop of 10M additions {loop_s:.2f} s, a fresh "
              f"python -c 'import numpy' {numpy_s:.3f} s")
        _startup_timings(args, folder, log, piezo, have_piezo, targets)
        if not args.skip_search:
            if have_piezo and not args.skip_orders:
                _order_search_timings(folder, piezo, piezo_test, targets)
            optimize_s, _ = fresh([*MSMATOOL, "identify", str(log), "--thresholds", "optimize",
                                   "-o", str(folder / "o.json"), "--quiet"], warm=False)
            print(f"5. --thresholds optimize N = 5, L = 3 (1M log)  {optimize_s:6.1f} s "
                  f"{verdict(optimize_s, 5, ' s')}")
            targets.add("5. optimize N = 5, L = 3, 1M log", optimize_s, 5, " s")
            if not args.skip_long:
                _long_search_timing(args, folder, targets)
        if not args.skip_in_process:
            in_process(log, folder, args.repeat)

    print(f"\nissue 14's targets (load average now {os.getloadavg()[0]:.2f}; the 10M-addition loop "
          f"{loop_s:.2f} s):")
    for what, measured, met, limit in targets:
        print(f"  {what:<62} {measured:<58} target {limit}: {'met' if met else 'NOT met'}")


if __name__ == "__main__":
    main()
