"""The wheel that `pip install .` builds holds every file of the package.

An editable install reads the source tree, so a sub-package or a data file left out of the wheel
shows only after a plain install. This test builds the wheel as the Quickstart's
``pip install .`` does (pip, with build isolation) and compares its contents with the files git
tracks under ``msmatool/``.
"""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: files under msmatool/ that are not meant for the wheel
NOT_SHIPPED_SUFFIXES = (".pyc", ".nbi", ".nbc")


def _tracked_package_files() -> list[str]:
    try:
        listed = subprocess.run(["git", "ls-files", "msmatool"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        listed = [str(path.relative_to(ROOT)) for path in (ROOT / "msmatool").rglob("*")
                  if path.is_file() and "__pycache__" not in path.parts]
    return sorted(name for name in listed if not name.endswith(NOT_SHIPPED_SUFFIXES))


@pytest.fixture(scope="module")
def wheel_names(tmp_path_factory) -> set[str]:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out),
                    str(ROOT)], check=True, capture_output=True)
    (wheel,) = out.glob("msmatool-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        return set(archive.namelist())


def test_the_wheel_holds_every_tracked_file_of_the_package(wheel_names):
    tracked = _tracked_package_files()
    assert len(tracked) > 50
    missing = [name for name in tracked if name not in wheel_names]
    assert missing == [], f"not in the wheel: {missing}"


def test_the_wheel_holds_every_sub_package_and_nothing_outside_the_package(wheel_names):
    packages = sorted(str(init.parent.relative_to(ROOT)) for init in
                      (ROOT / "msmatool").rglob("__init__.py") if "__pycache__" not in init.parts)
    assert {"msmatool/demo_data", "msmatool/configs", "msmatool/codegen"} <= set(packages)
    for package in packages:
        assert f"{package}/__init__.py" in wheel_names, package
    top_level = {name.split("/")[0] for name in wheel_names}
    assert all(name == "msmatool" or name.endswith(".dist-info") for name in top_level), top_level
    assert not [name for name in wheel_names if name.endswith(NOT_SHIPPED_SUFFIXES)]


def test_the_top_level_data_and_configs_are_the_package_s_own():
    assert (ROOT / "data").resolve() == (ROOT / "msmatool" / "demo_data").resolve()
    assert (ROOT / "configs").resolve() == (ROOT / "msmatool" / "configs").resolve()


def test_the_wheel_holds_the_piezo_logs_and_their_licence(wheel_names):
    for name in ("Model_Vi_Do.dat", "Test_Vi_Do_Di.dat", "LICENSE", "README.md"):
        assert f"msmatool/demo_data/piezo-aye-ang/{name}" in wheel_names, name
