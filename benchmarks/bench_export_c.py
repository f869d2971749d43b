"""Nanoseconds per `msma_controller_step` call of the generated C, on this machine.

    python benchmarks/bench_export_c.py [--steps 2000000] [--cc gcc]

Identifies the model from the shipped demo log, exports it with the default gains, compiles
the C with -O2 (double and -DMSMA_FLOAT) and times the step on a recorded-like trajectory.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

from typer.testing import CliRunner

from msmatool.cli import app
from msmatool.workflows.demo import demo_data_path

TIMER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "msma_model.h"

int main(int argc, char **argv)
{
    long steps = atol(argv[1]);
    long k;
    double sink = 0.0;
    double *reference = malloc(steps * sizeof(double));
    double *position = malloc(steps * sizeof(double));
    struct timespec start, stop;
    msma_controller c;
    if (!reference || !position) {
        return 1;
    }
    for (k = 0; k < steps; ++k) {  /* inputs made beforehand: only the step is timed */
        double t = k * MSMA_DT_S;
        reference[k] = 300.0 + 55.0 * sin(0.6283 * t);
        position[k] = reference[k] + 0.5 * sin(11.0 * t);
    }
    msma_controller_init(&c, 260.0);
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (k = 0; k < steps; ++k) {
        sink += msma_controller_step(&c, reference[k], position[k]);
    }
    clock_gettime(CLOCK_MONOTONIC, &stop);
    free(reference);
    free(position);
    printf("%.1f %g\n", ((stop.tv_sec - start.tv_sec) * 1e9 + (stop.tv_nsec - start.tv_nsec))
           / (double)steps, sink);
    return 0;
}
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2_000_000)
    parser.add_argument("--cc", default=shutil.which("gcc") or "cc")
    args = parser.parse_args()
    runner = CliRunner()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        result = runner.invoke(app, ["identify", str(demo_data_path("msma_openloop.csv")),
                                     "-o", str(folder / "model.json"), "-q"])
        assert result.exit_code == 0, result.stderr
        result = runner.invoke(app, ["export-c", str(folder / "model.json"), "-o",
                                     str(folder / "c"), "-q"])
        assert result.exit_code == 0, result.stderr
        (folder / "timer.c").write_text(TIMER)
        for label, flags in (("double", []), ("float (-DMSMA_FLOAT)", ["-DMSMA_FLOAT"])):
            binary = folder / "timer"
            subprocess.run([args.cc, "-std=c99", "-O2", *flags, "-D_POSIX_C_SOURCE=199309L",
                            "-I", str(folder / "c"), str(folder / "c" / "msma_model.c"),
                            str(folder / "timer.c"), "-o", str(binary), "-lm"], check=True)
            output = subprocess.run([str(binary), str(args.steps)], check=True,
                                    capture_output=True, text=True).stdout.split()
            print(f"msma_controller_step, {label:22s} {float(output[0]):7.1f} ns/call "
                  f"({args.steps} calls, N = 5, L = 3, -O2)")


if __name__ == "__main__":
    main()
