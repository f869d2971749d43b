"""msmatool warmup (issue 28, item 6): after it, no command compiles a kernel."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.heavy  # two fresh processes, one of them compiling every kernel


def _msmatool(arguments, cache, cwd):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_DEBUG_CACHE="1")
    return subprocess.run([sys.executable, "-m", "msmatool", *arguments], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900)


def test_after_the_warm_up_the_demo_compiles_nothing(tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    warmed = _msmatool(["warmup"], cache, root)
    assert warmed.returncode == 0, warmed.stderr
    assert "data saved" in warmed.stdout  # it compiled into the empty cache
    assert warmed.stderr.splitlines()[-1].startswith("warmed up in ")
    demo = _msmatool(["demo", "-o", str(tmp_path / "demo"), "-q"], cache, root)
    assert demo.returncode == 0, demo.stderr
    assert "data loaded" in demo.stdout
    saved = [line for line in demo.stdout.splitlines() if "data saved" in line]
    assert saved == [], saved  # every kernel the demo calls was compiled by the warm-up
