"""The documentation: the generated pages match what they are generated from, the README's links
resolve, and the mkdocs site builds with ``--strict`` (a broken link, an unknown anchor, a page
missing from the nav or a docstring griffe cannot parse fails it).

Where mkdocs is missing the site test skips, except under ``CI=true`` (``.ci/run``), where it
fails: the ``[test]`` extra brings ``[docs]``, so CI always has it.
"""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNDER_CI = os.environ.get("CI", "").strip().lower() in {"1", "true", "yes"}


def _generator(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["gen_reference", "gen_layout"])
def test_a_generated_page_is_what_its_generator_writes(name):
    generator = _generator(name)
    page = generator.TARGET.relative_to(ROOT)
    committed = generator.TARGET.read_text(encoding="utf-8") if generator.TARGET.is_file() else ""
    assert generator.render() == committed, (
        f"{page} is out of date: run `{generator.COMMAND}` from the repository root and commit "
        f"{page}")


def test_the_generators_are_deterministic():
    for name in ("gen_reference", "gen_layout"):
        generator = _generator(name)
        assert generator.render() == generator.render()


def test_the_readme_links_resolve_and_it_stays_short():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 200
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme)
    assert targets
    missing = [target for target in targets
               if "://" not in target and not (ROOT / target).exists()]
    assert missing == []


def test_ci_runs_the_readme_s_test_command_verbatim():
    command = "python -m pip install -e '.[test]' && python -m pytest"
    assert f"\n{command}\n" in (ROOT / "README.md").read_text(encoding="utf-8")
    assert f"\n{command}\n" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


@pytest.mark.heavy
def test_the_site_builds_strictly(tmp_path):
    if importlib.util.find_spec("mkdocs") is None:
        if UNDER_CI:
            pytest.fail("mkdocs is not installed, and under CI=true the site must be built: "
                        "install the docs extra (python -m pip install -e '.[docs]')")
        pytest.skip("mkdocs is not installed (python -m pip install -e '.[docs]')")
    environment = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, env=environment, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    for page in ("index.html", "reference/index.html", "layout/index.html",
                 "api/hysteresis/index.html"):
        assert (tmp_path / "site" / page).is_file()
