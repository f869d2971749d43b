"""A new user's first `msmatool demo`: a fresh virtual environment, `pip install .`, the demo twice.

    python benchmarks/bench_first_run.py [--tree PATH] [--keep]

Makes a virtual environment in a temporary folder (``python3 -m venv``), installs the tree
into it (``pip install TREE``, with pip's own cache, so the dependencies come from wheels
already downloaded), then runs ``msmatool demo`` twice from that environment's console
script, each into its own folder. The first demo compiles the kernels it uses (numba,
``cache=True``); the second loads them from the cache. An installed msmatool keeps that cache
in the user's cache folder (``$XDG_CACHE_HOME/numba``, see msmatool/hysteresis/_jit.py): the
demos run with ``XDG_CACHE_HOME`` pointed at an empty folder of the temporary one, so the
first demo really is a first run whatever this machine ran before, and without
``NUMBA_CACHE_DIR`` or ``PYTHONPATH``.

Printed for each step: its wall time and the CPU time of its processes (user + system, from
the children's resource usage: on a shared machine the wall time moves with the load, the CPU
time much less), the load average around it, and the ratio first demo / second demo
(target: <= 1.3).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TREE = Path(__file__).resolve().parents[1]


def timed(label: str, command: list, env: dict, cwd: Path) -> tuple:
    """Run ``command``; print and return (wall s, CPU s)."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        sys.exit(f"{label} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    print(f"{label:28} wall {wall:6.1f} s   CPU {cpu:6.1f} s   "
          f"(load {load:.1f} before, {os.getloadavg()[0]:.1f} after)", flush=True)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, default=TREE, help="the tree to install")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="msmatool-first-run-"))
    try:
        print(f"{os.cpu_count()} cores; tree {args.tree}; in {folder}")
        env = {key: value for key, value in os.environ.items()
               if key not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "VIRTUAL_ENV",
                              "PYTHONPYCACHEPREFIX")}
        venv = folder / "venv"
        timed("python3 -m venv", ["python3", "-m", "venv", str(venv)], env, folder)
        python = venv / "bin" / "python"
        install = timed("pip install TREE", [str(python), "-m", "pip", "install", "--quiet",
                                             str(args.tree)], env, folder)
        run_env = dict(env, XDG_CACHE_HOME=str(folder / "cache"))
        msmatool = str(venv / "bin" / "msmatool")
        first = timed("msmatool demo (first)", [msmatool, "demo", "-o", "first"], run_env,
                      folder)
        second = timed("msmatool demo (second)", [msmatool, "demo", "-o", "second"],
                       run_env, folder)
        # the README's way: the install command runs msmatool warmup, into another empty cache
        warm_env = dict(env, XDG_CACHE_HOME=str(folder / "cache-warmup"))
        warmup = timed("msmatool warmup", [msmatool, "warmup"], warm_env, folder)
        after = timed("msmatool demo (first, after the warm-up)",
                      [msmatool, "demo", "-o", "after-warmup"], warm_env, folder)
        print(f"after the warm-up, first / second demo: wall {after[0] / second[0]:.2f} x, "
              f"CPU {after[1] / second[1]:.2f} x; install + warm-up + first demo "
              f"{install[0] + warmup[0] + after[0]:.1f} s wall")
        cached = sorted((folder / "cache").rglob("*.nbi"))
        print(f"numba cache: {len(cached)} kernels' index files under $XDG_CACHE_HOME/numba")
        print(f"first / second demo: wall {first[0] / second[0]:.2f} x, "
              f"CPU {first[1] / second[1]:.2f} x (target <= 1.3); install + first demo "
              f"{install[0] + first[0]:.1f} s wall")
    finally:
        if args.keep:
            print(f"kept {folder}")
        else:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
