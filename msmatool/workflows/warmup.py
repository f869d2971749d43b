"""The warm-up: every compiled kernel the commands use, compiled once into numba's cache.

numba compiles a kernel the first time a process calls it and keeps the machine code in its
cache (``cache=True``), so the first command after an install waits for the compiler (about
20 s on a 2-core machine) and every later one loads the code (docs/benchmarks.md). The
warm-up pays that wait once, where the install does: it runs the demo's workflows on the
shipped demo data with short closed-loop runs into a temporary folder, then an identification
with the options the demo does not use (optimized thresholds, the Huber loss, a searched lag),
an open-loop run and a replay, and keeps nothing but the cache.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: the closed-loop runs' length in the warm-up, s: the kernels are the same for any length
WARMUP_CONTROL_S = 0.2
#: the rows of the log the warm-up's second identification reads
WARMUP_LOG_ROWS = 3000


@dataclass(frozen=True)
class WarmupOutcome:
    """What the warm-up did.

    Attributes
    ----------
    seconds : float
        Its wall time (mostly compiling, the first time; loading the cache, after).
    stages : tuple of str
        The workflows it ran, in order.
    """

    seconds: float
    stages: tuple

    def summary(self) -> str:
        return (f"warmed up in {self.seconds:.1f} s ({', '.join(self.stages)}): later commands "
                "load their compiled kernels from numba's cache")


def run_warmup(progress=None) -> WarmupOutcome:
    """Compile every kernel the commands use into numba's cache (see the module's docstring)."""
    from dataclasses import replace

    from msmatool.workflows.control import ControlOptions, PlantSpec, control_settings
    from msmatool.workflows.demo import demo_data_path, run_demo
    from msmatool.workflows.identify import IdentifyOptions, identify_request, run_identify
    from msmatool.workflows.openloop import OpenLoopRequest, run_open_loop
    from msmatool.workflows.replay import ReplayRequest, run_replay
    from msmatool.workflows.simulate import SimulateRequest, run_simulate

    report = progress or (lambda stage, done, total: None)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="msmatool-warmup-") as folder:
        folder = Path(folder)
        run_demo(folder / "demo", report, control_duration_s=WARMUP_CONTROL_S)
        report("identify --thresholds optimize --loss huber --bandwidth-per-s auto", 0, 1)
        options = IdentifyOptions(threshold_method="optimize", loss="huber",
                                  bandwidth_per_s="auto")
        model_path, short_log = folder / "model.json", folder / "short_log.csv"
        # the validation log's first rows: the kernels are the same for any length
        lines = demo_data_path("msma_validation.csv").read_text().splitlines(keepends=True)
        short_log.write_text("".join(lines[:WARMUP_LOG_ROWS + 1]))
        run_identify(identify_request(str(short_log), options, None, str(model_path)), report)
        report("simulate --open-loop", 0, 1)
        synthetic = ControlOptions(plant=PlantSpec("synthetic"), duration_s=WARMUP_CONTROL_S)
        run_open_loop(OpenLoopRequest(control_settings(None, synthetic), str(model_path)))
        report("replay", 0, 1)
        run_path = folder / "run.csv"
        run_simulate(SimulateRequest(str(model_path), control_settings(
            None, replace(synthetic, scenario="steps")), output_path=str(run_path)))
        run_replay(ReplayRequest(str(run_path), str(model_path), control_settings(None, synthetic)))
    stages = ("demo", "identify", "open loop", "replay")
    return WarmupOutcome(time.perf_counter() - start, stages)
