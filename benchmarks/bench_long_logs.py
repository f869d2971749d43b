"""predict and compensate on a 10-million-row log: wall time and peak memory, as fresh processes.

    python benchmarks/bench_long_logs.py [--rows 10000000]

Targets (issue 15): each <= 20 s and <= 1 GB peak resident memory on 10M rows. The log is the
demo model's prediction of a slow random walk of the current plus sensor noise, written in
chunks (so making it needs no more memory than reading it).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np


def make_inputs(folder: Path, rows: int):
    from msmatool.demo import demo_data_path
    from msmatool.formats.atomic import write_atomic
    from msmatool.formats.tables import csv_chunks
    from msmatool.workflows.identify import IdentifyOptions, identify_request, run_identify

    model = folder / "model.json"
    run_identify(identify_request(str(demo_data_path("msma_openloop.csv")), IdentifyOptions(),
                                  output_path=str(model)))
    from msmatool.formats.modelfile import read_model

    mpim = read_model(str(model)).model
    rng = np.random.default_rng(0)
    current = np.clip(np.cumsum(rng.normal(scale=0.01, size=rows)), -1.9, 1.9)
    displacement = mpim.predict(current) + 0.3 * rng.standard_normal(rows)
    time_s = np.arange(rows) * 1e-3
    log = folder / "long.csv"
    write_atomic(log, csv_chunks({"time": time_s, "current": current,
                                  "displacement": displacement}))
    trajectory = folder / "trajectory.csv"
    write_atomic(trajectory, csv_chunks({"time": time_s, "displacement": displacement}))
    return model, log, trajectory


def measure(command):
    start = time.perf_counter()
    done = subprocess.run(["/usr/bin/time", "-v", *command], capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, command))} failed:\n{done.stderr[-2000:]}")
    peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr).group(1))
    return wall, peak_kb / 2**20


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000_000)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_long_"))
    start = time.perf_counter()
    model, log, trajectory = make_inputs(folder, args.rows)
    size = log.stat().st_size / 2**20
    print(f"{args.rows:,} rows, {size:.0f} MiB log, made in {time.perf_counter() - start:.0f} s")
    for name, command in (
            ("predict", ["msmatool", "predict", model, log, "-o", folder / "p.csv", "-q"]),
            ("compensate", ["msmatool", "compensate", model, trajectory, "-o",
                            folder / "c.csv", "-q"])):
        wall, peak_gb = measure(command)
        print(f"  {name:10} {wall:6.1f} s (target <= 20 s: {'met' if wall <= 20 else 'NOT met'})"
              f", peak {peak_gb:.2f} GiB (target <= 1 GB: "
              f"{'met' if peak_gb * 2**30 <= 1e9 else 'NOT met'})")


if __name__ == "__main__":
    main()
