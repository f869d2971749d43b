"""predict and compensate on a 10-million-row log: wall time, peak memory and where the time
goes, each as a fresh process under ``/usr/bin/time -v``.

    python benchmarks/bench_long_logs.py [--rows 10000000] [--repeat 3] [--folder DIR]

Targets (issue 15): each command <= 20 s wall and <= 1 GB (1e9 bytes) peak resident memory on
10M rows. The log is the demo model's prediction of a slow random walk of the current plus
sensor noise, written in chunks (so making it needs no more memory than reading it); with
``--folder`` the inputs made there by an earlier run are used again.

Printed: the best wall time of ``--repeat`` runs of each command and the highest peak memory
seen, met or not met against the targets, the load average before and after, then the
breakdown of one more fresh process per command that makes the same library calls as the
command, stage by stage (read the model, read the CSV, run the model, warm-up and metrics,
glitches, format the CSV, format and write it). Formatting runs ahead of the writes on a thread
per core, so "write" is the time the write adds to the formatting.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: issue 15's targets
WALL_TARGET_S = 20.0
PEAK_TARGET_BYTES = 1e9


def make_inputs(folder: Path, rows: int):
    """(model, log, trajectory) in ``folder``, made unless an earlier run left them there."""
    model, log, trajectory = folder / "model.json", folder / "long.csv", folder / "trajectory.csv"
    made = folder / f"made-{rows}"
    if made.exists() and all(path.exists() for path in (model, log, trajectory)):
        return model, log, trajectory
    from msmatool.workflows.demo import demo_data_path
    from msmatool.formats.atomic import write_atomic
    from msmatool.formats.modelfile import read_model
    from msmatool.formats.tables import csv_byte_chunks
    from msmatool.workflows.identify import IdentifyOptions, identify_request, run_identify

    run_identify(identify_request(str(demo_data_path("msma_openloop.csv")), IdentifyOptions(),
                                  output_path=str(model)))
    mpim = read_model(str(model)).model
    rng = np.random.default_rng(0)
    current = np.clip(np.cumsum(rng.normal(scale=0.01, size=rows)), -1.9, 1.9)
    displacement = mpim.predict(current) + 0.3 * rng.standard_normal(rows)
    time_s = np.arange(rows) * 1e-3
    write_atomic(log, csv_byte_chunks({"time": time_s, "current": current,
                                       "displacement": displacement}))
    write_atomic(trajectory, csv_byte_chunks({"time": time_s, "displacement": displacement}))
    made.touch()
    return model, log, trajectory


def timed(command):
    """(wall s, CPU s (user + system), peak resident bytes, stdout) of ``command`` under
    /usr/bin/time -v."""
    start = time.perf_counter()
    done = subprocess.run(["/usr/bin/time", "-v", *map(str, command)], capture_output=True,
                          text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, command))} failed:\n{done.stderr[-2000:]}")

    def number(label: str) -> float:
        return float(re.search(rf"{label}: ([0-9.]+)", done.stderr).group(1))

    cpu = number(r"User time \(seconds\)") + number(r"System time \(seconds\)")
    return wall, cpu, number(r"Maximum resident set size \(kbytes\)") * 1024, done.stdout


def load() -> str:
    return " ".join(f"{value:.2f}" for value in os.getloadavg())


def _verdict(met: bool) -> str:
    return "met" if met else "NOT met"


def stages(command: str, folder: Path) -> None:
    """The library calls of ``command`` stage by stage, each line ``stage<TAB>seconds``
    (run in a fresh process by :func:`main`)."""
    clock = [time.perf_counter()]

    def mark(stage: str, minus: float = 0.0) -> float:
        now = time.perf_counter()
        seconds = now - clock[0]
        print(f"{stage}\t{seconds - minus:.3f}", flush=True)
        clock[0] = now
        return seconds

    from msmatool.workflows.inputs import LogSpec, load_model, write_output

    mark("import the workflows' inputs")
    output = folder / "stages.csv"
    # in the commands' order: the log, then the model and the evaluation's modules
    if command == "predict":
        signals = LogSpec(str(folder / "long.csv"),
                          {"input": "current", "output": "displacement"}).read()
        mark("read the CSV")
        document = load_model(str(folder / "model.json"))
        from msmatool.hysteresis.identification import find_glitches
        from msmatool.hysteresis.validation import validate_log

        mark("read the model")
        current, measured = signals.values["input"], signals.values["output"]
        document.model.predict(current)
        model_run = mark("run the model (numba)")
        # validate_log runs the model again: its stage is what it adds to that run
        evaluation = validate_log(document.model, signals.time, current, measured,
                                  signals.source, warmup_s=None)
        mark("warm-up + metrics", minus=model_run)
        find_glitches(signals.time, measured, evaluation.predicted,
                      start=evaluation.start_sample)
        mark("glitches")
        columns = {"time": signals.time, "input": current, "measured": measured,
                   "predicted": evaluation.predicted, "error": measured - evaluation.predicted}
    else:
        signals = LogSpec(str(folder / "trajectory.csv"), {"desired": "displacement"}).read()
        mark("read the CSV")
        document = load_model(str(folder / "model.json"))
        mark("read the model")
        current = document.model.inverse().compensate(signals.values["desired"])
        mark("run the inverse model (numba)")
        columns = {"time": signals.time, "desired": signals.values["desired"], "input": current}
    from msmatool.formats.tables import csv_byte_chunks

    for _ in csv_byte_chunks(columns):
        pass
    mark("format the CSV (in memory)")
    write_output(str(output), csv_byte_chunks(columns))
    mark("format + write the CSV")
    output.unlink()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=10_000_000)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each command")
    parser.add_argument("--folder", type=Path, default=None,
                        help="where the inputs are made (and kept for the next run)")
    parser.add_argument("--stages", choices=["predict", "compensate"], default=None,
                        help=argparse.SUPPRESS)  # the child of the breakdown
    args = parser.parse_args()
    if args.stages is not None:
        stages(args.stages, args.folder)
        return
    folder = args.folder or Path(tempfile.mkdtemp(prefix="bench_long_"))
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    model, log, trajectory = make_inputs(folder, args.rows)
    print(f"{args.rows:,} rows, {log.stat().st_size / 2**20:.0f} MiB log, "
          f"{trajectory.stat().st_size / 2**20:.0f} MiB trajectory (ready in "
          f"{time.perf_counter() - start:.0f} s), {os.cpu_count()} cores")
    commands = {
        "predict": ["msmatool", "predict", model, log, "-o", folder / "p.csv", "-q"],
        "compensate": ["msmatool", "compensate", model, trajectory, "-o", folder / "c.csv", "-q"],
    }
    for name, command in commands.items():
        before = load()
        runs = [timed(command)[:3] for _ in range(args.repeat)]
        wall, cpu, _ = min(runs)
        peak = max(peak for _, _, peak in runs)
        print(f"  {name:10} best {wall:5.1f} s of {args.repeat} "
              f"({', '.join(f'{w:.1f}' for w, _, _ in runs)}; target <= {WALL_TARGET_S:g} s: "
              f"{_verdict(wall <= WALL_TARGET_S)}; CPU {cpu:.1f} s), peak {peak / 1e9:.3f} GB "
              f"(target <= {PEAK_TARGET_BYTES / 1e9:g} GB: {_verdict(peak <= PEAK_TARGET_BYTES)})"
              f"; load {before} -> {load()}")
    for name in commands:
        wall, cpu, peak, out = timed([sys.executable, __file__, "--stages", name,
                                      "--folder", folder])
        print(f"  {name} stage by stage ({wall:.1f} s with the interpreter's start, CPU "
              f"{cpu:.1f} s, peak {peak / 1e9:.3f} GB):")
        seconds = dict(line.split("\t") for line in out.splitlines())
        for stage, value in seconds.items():
            print(f"    {stage:34} {float(value):6.2f} s")
        written = float(seconds["format + write the CSV"])
        formatted = float(seconds["format the CSV (in memory)"])
        print(f"    {'(the write adds)':34} {written - formatted:6.2f} s")


if __name__ == "__main__":
    main()
