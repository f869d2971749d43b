"""What a first run compiles (issue 28, item 6): each kernel once per argument layout, and no
array slice assignment inside a kernel.

numba compiles a kernel once per argument type, and an array's read-only flag is part of its
type, so a kernel fed a model's (read-only) arrays in one call and computed ones in the next
compiled twice; and a slice assignment from an array brings numba's shape-mismatch message,
whose string formatting cost a first ``msmatool demo`` ~9 s of its ~27 s of compiling.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "msmatool"


def _is_kernel(function: ast.FunctionDef) -> bool:
    return any("kernel" in ast.unparse(decorator) for decorator in function.decorator_list)


def test_no_kernel_assigns_an_array_into_a_slice():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for function in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(function, ast.FunctionDef) and _is_kernel(function)):
                continue
            for node in ast.walk(function):
                if not isinstance(node, ast.Assign):
                    continue
                sliced = [target for target in node.targets if isinstance(target, ast.Subscript)
                          and any(isinstance(part, ast.Slice) for part in ast.walk(target.slice))]
                # a constant fill (state[:] = 0.0) compiles no shape check
                if sliced and not isinstance(node.value, ast.Constant):
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} "
                                 f"{ast.unparse(node)}")
    assert found == []


# a single model and a family through the closed loop, a model's (read-only) arrays and
# computed ones through the same kernels: each kernel's signatures, printed as JSON
_SCRIPT = r"""
import json
import numpy as np
from msmatool.control.controller import ControllerGains, family_values_into
from msmatool.control.scenarios import Scenario
from msmatool.control.simulation import simulate, _closed_loop_kernel
from msmatool.hysteresis import metrics, operators
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

def model(scale, offset):
    return MPIM(PrandtlIshlinskii([0.0, 0.3, 0.7], np.array([1.0, 0.4, 0.3]) * scale),
                Superposition([-0.8, 0.0, 0.9], [0.1, 1.0, 0.2]), offset, 0.0)

single = model(1.0, 0.0)
family = MPIMFamily.from_models([20.0, 50.0], [model(1.0, 0.0), model(1.2, 0.1)])
scenario = Scenario(duration_s=0.05)
simulate(single, ControllerGains(), scenario, seed=1)
simulate(family, ControllerGains(), scenario, seed=1)
signal = np.sin(np.linspace(0.0, 6.0, 200))
frozen = signal.copy()
frozen.setflags(write=False)
for values in (signal, frozen):
    operators.forgetting_sample(values, single.play.thresholds)
    operators.forgetting_sample(values, np.array([0.0, 0.3]))
    single.predict(values)
    operators.pim_then_superposition(values, [0.0, 0.3], [1.0, 0.2], [0.0, 0.0],
                                     [0.0], [1.0])
    operators.superposition_fast(values, [0.0, 0.5], [1.0, 0.1])
    metrics.fit_metrics(values, signal)
    metrics.fit_metrics(signal, values)
# each called from Python (a kernel that only other kernels call is not loaded where their
# cached code holds it)
kernels = {"_closed_loop_kernel": _closed_loop_kernel, "family_values_into": family_values_into,
           "_forgetting_kernel": operators._forgetting_kernel,
           "_pim_so_kernel": operators._pim_so_kernel,
           "_superposition_kernel": operators._superposition_kernel,
           "_summary_kernel": metrics._summary_kernel}
print(json.dumps({name: [str(s) for s in k.signatures] for name, k in kernels.items()}))
"""


def test_each_kernel_compiles_once_for_read_only_and_writable_arrays():
    done = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                          cwd=PACKAGE.parent, timeout=600)
    assert done.returncode == 0, done.stderr
    signatures = json.loads(done.stdout.strip().splitlines()[-1])
    assert {name: len(found) for name, found in signatures.items()} == {
        name: 1 for name in signatures}, signatures
