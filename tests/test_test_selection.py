"""What the README's test command runs (issue 28, "Test time"): every case but the heavy ones,
which ``python -m pytest -m heavy`` runs and .ci/run runs as a step of its own."""

from __future__ import annotations

import importlib
import shlex
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: heavy-class cases, one of each kind: a Dask cluster, a browser, a C compiler, a site
#: build, a large fuzzing profile
HEAVY = ("test_distributed::test_local_cluster_gives_the_local_batch_summary_and_models",
         "test_report_browser::test_page_renders_in_headless_chromium",
         "test_report_browser::test_the_network_log_sees_a_page_that_loads_from_outside",
         "test_export_c::test_forward_and_inverse_match_python",
         "test_codegen_family::test_forward_and_inverse_match_the_family",
         "test_docs::test_the_site_builds_strictly",
         "test_cli_fuzz::test_mutated_logs_heavy")


def _marks(test) -> set:
    module_name, name = test.split("::")
    module = importlib.import_module(f"tests.{module_name}")
    module_marks = getattr(module, "pytestmark", [])
    module_marks = module_marks if isinstance(module_marks, list) else [module_marks]
    return {mark.name for mark in [*module_marks, *getattr(getattr(module, name), "pytestmark",
                                                             [])]}


def test_the_readme_s_command_leaves_the_heavy_cases_out():
    options = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    addopts = shlex.split(options["tool"]["pytest"]["ini_options"]["addopts"])
    assert addopts[addopts.index("-m") + 1] == "not heavy"
    assert {test: "heavy" in _marks(test) for test in HEAVY} == {test: True for test in HEAVY}


def test_ci_runs_the_heavy_step_after_the_readme_s_command():
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    readme = script.index("python -m pip install -e '.[test]' && python -m pytest")
    assert "python -m pytest -m heavy -n 0" in script[readme + 1:]


def test_the_readme_s_command_runs_on_every_core():
    # pytest-xdist: two workers on this project's 2-core machine, 3 minutes instead of 5
    options = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    addopts = shlex.split(options["tool"]["pytest"]["ini_options"]["addopts"])
    assert addopts[addopts.index("-n") + 1] == "auto"
