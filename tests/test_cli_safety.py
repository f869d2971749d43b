"""No input is ever overwritten, and outputs land where the user pointed: through symlinks
(atomically, in the target's folder), into FIFOs and devices directly (issue 15, data safety)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from msmatool.workflows.demo import demo_data_path

from .cli_helpers import assert_data_error, assert_ok, invoke

OPENLOOP = demo_data_path("msma_openloop.csv")
SMALL = ("--play-order", 2, "--deadzone-order", 1)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("safety")
    log = folder / "log.csv"
    log.write_text("".join(OPENLOOP.read_text().splitlines(keepends=True)[:2001]))
    model = folder / "model.json"
    assert_ok(invoke("identify", log, *SMALL, "-o", model, "-q"))
    run = folder / "run.csv"
    assert_ok(invoke("simulate", "-m", model, "--plant", "synthetic", "--duration", 0.3,
                     "-o", run, "-q"))
    gains = folder / "gains.toml"
    gains.write_text("[controller]\nk_per_s = 25.0\n")
    return {"folder": folder, "log": log, "model": model, "run": run, "gains": gains}


CASES = [
    ("identify", lambda f: ["identify", f["log"], *SMALL, "-o", f["log"]], "log"),
    ("identify-validate", lambda f: ["identify", f["log"], *SMALL, "--validate", f["run"],
                                     "-o", f["run"]], "run"),
    ("predict", lambda f: ["predict", f["model"], f["log"], "-o", f["log"]], "log"),
    ("predict-model", lambda f: ["predict", f["model"], f["log"], "-o", f["model"]], "model"),
    ("compensate", lambda f: ["compensate", f["model"], f["log"], "-o", f["model"]], "model"),
    ("dynamics", lambda f: ["dynamics", f["log"], "-m", f["model"], "-o", f["model"]], "model"),
    ("simulate-reference", lambda f: ["simulate", "-m", f["model"], "--plant", "synthetic",
                                      "--reference", f["run"], "-o", f["run"]], "run"),
    ("simulate-config", lambda f: ["simulate", "-m", f["model"], "--plant", "synthetic",
                                   "-c", f["gains"], "-o", f["gains"]], "gains"),
    ("replay", lambda f: ["replay", f["run"], "-m", f["model"], "--plant", "synthetic",
                          "-o", f["run"]], "run"),
    ("tune", lambda f: ["tune", "-m", f["model"], "--plant", "synthetic", "-c", f["gains"],
                        "-o", f["gains"]], "gains"),
    ("report", lambda f: ["report", f["model"], f["run"], "-o", f["run"]], "run"),
]


@pytest.mark.parametrize("arguments, victim", [case[1:] for case in CASES],
                         ids=[case[0] for case in CASES])
def test_an_output_that_is_an_input_is_refused(files, arguments, victim):
    before = files[victim].read_bytes()
    result = invoke(*arguments(files))
    line = assert_data_error(result)
    assert f"{files[victim]}: is also an input of this command" in line
    assert files[victim].read_bytes() == before


def test_through_a_symlink_to_an_input_too(files, tmp_path):
    link = tmp_path / "link.csv"
    link.symlink_to(files["log"])
    before = files["log"].read_bytes()
    line = assert_data_error(invoke("identify", files["log"], *SMALL, "-o", link))
    assert "is also an input of this command" in line
    assert files["log"].read_bytes() == before and link.is_symlink()


def test_writes_through_a_symlink_and_keeps_it(files, tmp_path):
    elsewhere = tmp_path / "models"
    elsewhere.mkdir()
    target = elsewhere / "real.json"
    target.write_text("old\n")
    link = tmp_path / "current.json"
    link.symlink_to(target)
    assert_ok(invoke("identify", files["log"], *SMALL, "-o", link, "-q"))
    assert link.is_symlink() and link.resolve() == target.resolve()
    assert target.read_text().startswith("{")
    assert sorted(p.name for p in elsewhere.iterdir()) == ["real.json"]  # no temporary left


def test_a_symlink_loop_is_one_line(files, tmp_path):
    loop = tmp_path / "loop.json"
    loop.symlink_to(tmp_path / "loop.json")
    line = assert_data_error(invoke("identify", files["log"], *SMALL, "-o", loop))
    assert line == f"Error: {loop}: is a symlink loop"


def test_a_fifo_is_written_directly(files, tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    received = []
    reader = threading.Thread(target=lambda: received.append(Path(fifo).read_text()))
    reader.start()
    try:
        result = invoke("predict", files["model"], files["log"], "-o", fifo, "-q")
    finally:
        reader.join(timeout=30)
    assert_ok(result)
    assert received and received[0].startswith(
        "time [s],input [A],measured [um],predicted [um],error [um]")
    assert fifo.is_fifo()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_fails_before_the_work(files, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        line = assert_data_error(invoke("identify", files["log"], *SMALL,
                                        "-o", locked / "m.json"))
        assert "cannot write into the folder" in line
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize("command, lines", [
    ("predict", 1), ("compensate", 2),
    ("simulate", 3),  # one string of 1.8 MB: written a pipe's size at a time
    ("replay", 3)])
def test_a_reader_that_stops_reading_ends_the_command_quietly(files, command, lines):
    # `msmatool predict … | head -1`: the pipe closes under the CSV; like a filter that SIGPIPE
    # stops, the command ends with status 141 and no "Error:" line (a large write cut short
    # ended with status 0 and the output silently cut)
    import subprocess
    import sys

    given = {"predict": [files["model"], OPENLOOP],
             "compensate": [files["model"], OPENLOOP, "--check"],
             "simulate": ["-m", files["model"], "--plant", "synthetic", "--duration", 2,
                          "-o", "-"],
             "replay": [files["run"], "-m", files["model"], "--plant", "synthetic", "-o", "-"]}
    arguments = [sys.executable, "-m", "msmatool", command, *map(str, given[command]), "-q"]
    process = subprocess.Popen(arguments, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for _ in range(lines):
            first = process.stdout.readline()
        process.stdout.close()
        stderr = process.stderr.read()
        status = process.wait(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert first[:1].isdigit() or first.startswith(b"time [s],"), first
    assert status == 141, stderr
    assert b"Error" not in stderr and b"Traceback" not in stderr


@pytest.mark.skipif(not hasattr(os, "posix_fadvise"), reason="no posix_fadvise here")
def test_a_long_output_is_sent_to_the_disk_while_it_is_written(tmp_path, monkeypatch):
    # the fsync of a 570 MB prediction waited 0.6 s for what the disk could have written
    # while the CSV was being formatted
    from msmatool.formats import atomic

    started = []
    monkeypatch.setattr(atomic, "_WRITE_BACK_BYTES", 10)
    monkeypatch.setattr(os, "posix_fadvise", lambda fd, offset, length, advice: started.append(
        (offset, length, advice, os.fstat(fd).st_size)))
    atomic.write_atomic(tmp_path / "out.csv", [b"0123456789", b"abcde", b"fghij", b"k"])
    assert (tmp_path / "out.csv").read_bytes() == b"0123456789abcdefghijk"
    assert started == [(0, 10, os.POSIX_FADV_DONTNEED, 10), (10, 10, os.POSIX_FADV_DONTNEED, 20)]
