from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def piezo_dir():
    """../shared/data/piezo-aye-ang beside the project; the tests skip where it is absent."""
    folder = SHARED_DATA / "piezo-aye-ang"
    if not (folder / "Model_Vi_Do.dat").is_file():
        pytest.skip("../shared/data/piezo-aye-ang is not present")
    return folder
