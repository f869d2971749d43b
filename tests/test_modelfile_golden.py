"""Model files as msmatool wrote them before its model-file code moved into rooms (commit
052441c): read and written back they keep their bytes, and identified again from the demo logs
they come out the same.

``tests/data/model_files/`` holds them, made by these commands from the repository's ``data/``
(given by absolute paths under ``/work/wt/base/data/``, which the files record)::

    identify msma_openloop.csv -o model.json
    identify msma_openloop.csv --validate msma_validation.csv -o model_val.json
    identify msma_openloop.csv --thresholds optimize -o model_opt.json
    identify msma_openloop.csv --bandwidth-per-s auto -o model_lag.json
    dynamics msma_steps.csv -m model.json -o model_dyn.json
    identify msma_22c.csv msma_37c.csv msma_52c.csv --temperature 22,37,52 -o family.json
    identify Model_Vi_Do.dat Test_Vi_Do_Di.dat --input-column 0 --output-column 4 --rate 200 \\
        --input-unit V --warmup 1 --offset per-log -o stage.json      (../shared/data)

What may differ when a file is made again:

- ``provenance.created``, the time it was written. No hash covers it: the provenance's
  ``input_sha256`` (and the validation's, and the dynamics block's) hash the logs' bytes, and
  ``request_sha256`` hashes the logs' bytes, how they are read, the settings and msmatool's
  version, neither the time nor the paths.
- The paths of the logs, recorded as they were given on the command line (not resolved) in
  ``provenance.config`` (``log.source``, ``logs[].source``, ``validation.log``),
  ``fit.validation.source``, ``fit.logs[].source`` and ``dynamics.source``: the commands here
  run in ``data/`` and name the logs by their file names, and the captured files' folder is
  taken out of theirs.

Everything else is compared byte for byte. A change of the file format (or of the numbers an
identification gives, or of msmatool's version, which ``request_sha256`` hashes) on purpose
means capturing these files again.
"""

import re
from pathlib import Path

import pytest

from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import read_model
from tests.cli_helpers import assert_ok, invoke

GOLDEN = Path(__file__).resolve().parent / "data" / "model_files"
DATA = Path(__file__).resolve().parents[1] / "data"
#: the folder the captured files name their logs in
CAPTURED_DATA = "/work/wt/base/data/"
_CREATED = re.compile(r'^    "created": "[^"]*",$', re.MULTILINE)


@pytest.mark.parametrize("name", sorted(path.name for path in GOLDEN.glob("*.json")))
def test_a_model_file_read_and_written_back_keeps_its_bytes(name, tmp_path):
    original = GOLDEN / name
    written = tmp_path / name
    write_atomic(written, read_model(str(original)).to_json())
    assert written.read_bytes() == original.read_bytes()


def _comparable(text: str) -> str:
    """The file's text with its creation time blanked (the one line that holds it)."""
    blanked, count = _CREATED.subn('    "created": "",', text)
    assert count == 1, "a model file has one provenance.created"
    return blanked


def _assert_same_file(made: Path, name: str) -> None:
    expected = (GOLDEN / name).read_text(encoding="utf-8").replace(CAPTURED_DATA, "")
    assert _comparable(made.read_text(encoding="utf-8")) == _comparable(expected)


@pytest.fixture
def in_data(monkeypatch):
    """Commands run in data/, naming the logs by their file names."""
    monkeypatch.chdir(DATA)


def test_identify_with_a_validation_log_writes_the_same_file(in_data, tmp_path):
    made = tmp_path / "model_val.json"
    assert_ok(invoke("identify", "msma_openloop.csv", "--validate", "msma_validation.csv",
                     "-o", made))
    _assert_same_file(made, "model_val.json")


def test_identify_and_dynamics_write_the_same_files(in_data, tmp_path):
    model, dynamics = tmp_path / "model.json", tmp_path / "model_dyn.json"
    assert_ok(invoke("identify", "msma_openloop.csv", "-o", model))
    _assert_same_file(model, "model.json")
    assert_ok(invoke("dynamics", "msma_steps.csv", "-m", model, "-o", dynamics))
    _assert_same_file(dynamics, "model_dyn.json")


def test_a_family_identified_again_writes_the_same_file(in_data, tmp_path):
    made = tmp_path / "family.json"
    assert_ok(invoke("identify", "msma_22c.csv", "msma_37c.csv", "msma_52c.csv",
                     "--temperature", "22,37,52", "-o", made))
    _assert_same_file(made, "family.json")
