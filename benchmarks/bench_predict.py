"""predict of a 10-million-row log in this tree against another checkout (the previous commit,
or main), fresh processes taking turns, and the ratio of their times.

    python benchmarks/bench_predict.py --against ../main [--rows 10000000] [--repeat 5]
        [--folder DIR]

Make the other checkout with ``git worktree add --detach ../predict-base main``. Each run is
``python -m msmatool predict MODEL LOG -o out.csv -q`` with ``PYTHONPATH`` set to one tree,
the two trees alternating so that a change in the machine's load falls on both (on a shared
machine the wall times move by a factor of two or more from one minute to the next; the
ratio of the two in one run is what this measures). One run of each first, not counted,
compiles the kernels a tree has not cached yet. Printed: each tree's runs (wall and CPU
seconds), the best and the median, their ratios (this tree / the other), and whether the two
CSVs are the same bytes.

The log is the one of ``bench_long_logs.py`` (the demo model's prediction of a slow random
walk plus sensor noise), made in ``--folder`` unless an earlier run left it there. Issue 28's
target: this tree's predict in at most half the other's time.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_long_logs import make_inputs  # noqa: E402  (the same log and model)

HERE = Path(__file__).resolve().parents[1]


def run(tree: Path, model: Path, log: Path, out: Path):
    """(wall s, CPU s of the process and its threads) of one fresh ``predict`` in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    # compiled bytecode as an installed msmatool has it (the uncounted first run writes it):
    # without, each run compiles every module it imports again (3 s of this one)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "msmatool", "predict", str(model), str(log),
                           "-o", str(out), "-q"], env=env, capture_output=True, text=True,
                          check=False, cwd=out.parent)  # not a tree: -m imports from the cwd first
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"predict in {tree} failed:\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, required=True,
                        help="the other checkout (e.g. a worktree of main)")
    parser.add_argument("--rows", type=int, default=10_000_000)
    parser.add_argument("--repeat", type=int, default=5, help="counted runs of each tree")
    parser.add_argument("--folder", type=Path, default=None,
                        help="where the inputs are made (and kept for the next run)")
    args = parser.parse_args()
    folder = args.folder or Path(tempfile.mkdtemp(prefix="bench_predict_"))
    folder.mkdir(parents=True, exist_ok=True)
    model, log, _ = make_inputs(folder, args.rows)
    trees = {"this": HERE, "other": args.against.resolve()}
    outs = {name: folder / f"predict-{name}.csv" for name in trees}
    print(f"{args.rows:,} rows ({log.stat().st_size / 2**20:.0f} MiB), {os.cpu_count()} cores, "
          f"this = {trees['this']}, other = {trees['other']}")
    for name, tree in trees.items():  # compiles what a tree has not cached
        run(tree, model, log, outs[name])
    times = {name: [] for name in trees}
    for _ in range(args.repeat):
        for name, tree in trees.items():
            times[name].append(run(tree, model, log, outs[name]))
    for name, runs in times.items():
        print(f"  {name:5} wall {', '.join(f'{w:.1f}' for w, _ in runs)} s; "
              f"CPU {', '.join(f'{c:.1f}' for _, c in runs)} s")
    for label, pick in (("best", min), ("median", statistics.median)):
        walls = {name: pick(w for w, _ in runs) for name, runs in times.items()}
        cpus = {name: pick(c for _, c in runs) for name, runs in times.items()}
        print(f"  {label:6} wall {walls['this']:.1f} s / {walls['other']:.1f} s = "
              f"{walls['this'] / walls['other']:.2f}; CPU {cpus['this']:.1f} s / "
              f"{cpus['other']:.1f} s = {cpus['this'] / cpus['other']:.2f}")
    same = filecmp.cmp(outs["this"], outs["other"], shallow=False)
    print(f"  the two CSVs are {'the same bytes' if same else 'DIFFERENT'}")
    for path in outs.values():
        path.unlink()


if __name__ == "__main__":
    main()
