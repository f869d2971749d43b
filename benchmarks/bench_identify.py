"""Identify's wall time on a 1,000,000-sample log next to pandas alone reading the same file.

    python benchmarks/bench_identify.py [--samples 1000000] [--repeat 3]

Target (issue 2): identify <= 3x the pandas read time. Three numbers are printed:
- pandas.read_csv of the file (best of --repeat);
- identify in-process: read + check the log, identify (QP + refinement), write the model file
  (best of --repeat, after one warm-up run so numba's cache and cvxpy's imports are loaded),
  then the two alternated (the median ratio of the pairs) and identify's stages;
- both as fresh processes (best of --repeat): `python -c "import pandas; pandas.read_csv(f)"`
  against `msmatool identify f -o model.json`, which adds the imports of numba, scipy and cvxpy
  (cvxpy alone imports scipy.stats, about 1 s) and loading the cached numba kernels.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_log(path: Path, samples: int) -> None:
    from msmatool.control.plant import SimulatedActuator
    from msmatool.formats.tables import csv_text

    rate = 1000.0
    t = np.arange(samples) / rate
    duration = samples / rate
    envelope = 0.55 + 0.45 * np.cos(2 * np.pi * t / duration)
    current = 1.8 * envelope * np.sin(2 * np.pi * 0.5 * t) + 0.2 * np.sin(2 * np.pi * 2.3 * t)
    record = SimulatedActuator().open_loop(t, current, seed=1)
    path.write_text(csv_text({"time": t, "current": record.current,
                              "displacement": record.measured}))


def best_of(repeat, function):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    import pandas as pd

    from msmatool.formats.atomic import write_atomic
    from msmatool.formats.config import identification_settings, load_config
    from msmatool.formats.logs import extract_signals, read_table
    from msmatool.formats.modelfile import ModelDocument, provenance
    from msmatool.hysteresis.identify import identify

    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "log.csv"
        make_log(log, args.samples)
        size_mb = log.stat().st_size / 1e6
        settings = identification_settings(load_config(None)["identify"])
        fit = {}
        runs = []  # (total, stages) of every in-process run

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
            write_atomic(Path(folder) / "model.json", document.to_json())
            marks.append(time.perf_counter())
            fit.update(result.fit_dict())
            runs.append((marks[-1] - marks[0], np.diff(marks)))

        identify_in_process()  # warm-up: numba cache, cvxpy problem compilation paths
        runs.clear()
        read_s = best_of(args.repeat, lambda: pd.read_csv(log))
        identify_s = best_of(args.repeat, identify_in_process)
        stages = min(runs, key=lambda run: run[0])[1]
        # the same two, alternated, so that both see the same state of a noisy machine
        paired = []
        for _ in range(args.repeat):
            pair = [best_of(1, lambda: pd.read_csv(log)), best_of(1, identify_in_process)]
            paired.append(pair[1] / pair[0])

        def fresh_process(arguments):
            start = time.perf_counter()
            subprocess.run([sys.executable, *arguments], check=True)
            return time.perf_counter() - start

        pandas_process_s = min(
            fresh_process(["-c", f"import pandas; pandas.read_csv({str(log)!r})"])
            for _ in range(args.repeat)
        )
        cli_s = min(
            fresh_process(["-m", "msmatool", "identify", str(log), "-o",
                           str(Path(folder) / "cli.json"), "--quiet"])
            for _ in range(args.repeat)
        )

    print(f"log: {args.samples} samples, {size_mb:.1f} MB CSV")
    print(f"pandas.read_csv alone           {read_s:7.3f} s")
    print(f"identify (in-process)           {identify_s:7.3f} s   = {identify_s / read_s:5.2f} x read "
          f"(target <= 3x)")
    print(f"  alternated with the read: median {np.median(paired):.2f} x, range "
          f"{min(paired):.2f}-{max(paired):.2f} x over {len(paired)} pairs")
    print("  stages of the best run: " + ", ".join(
        f"{name} {seconds:.3f} s"
        for name, seconds in zip(("read + check", "identify", "hash wait + write"), stages)))
    print(f"pandas read (new process)       {pandas_process_s:7.3f} s")
    print(f"msmatool identify (new process) {cli_s:7.3f} s   = {cli_s / pandas_process_s:5.2f} x "
          "pandas' new process")
    print(f"fit: nrmse {fit['nrmse_percent']:.3f} %, max error "
          f"{fit['max_error_percent_of_range']:.3f} % of range, "
          f"{fit['refinement']['iterations']} refinement iterations")


if __name__ == "__main__":
    main()
