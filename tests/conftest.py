from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def demo_output(tmp_path_factory):
    """``run_demo`` once per session: (its folder, its summary), for tests that read the
    demo's files (each demo costs ~15 s); a test may add files beside them, never change one."""
    from msmatool.workflows.demo import run_demo

    folder = tmp_path_factory.mktemp("shared-demo")
    return folder, run_demo(folder)


@pytest.fixture(scope="session")
def piezo_dir():
    """../shared/data/piezo-aye-ang beside the project; the tests skip where it is absent."""
    folder = SHARED_DATA / "piezo-aye-ang"
    if not (folder / "Model_Vi_Do.dat").is_file():
        pytest.skip("../shared/data/piezo-aye-ang is not present")
    return folder
