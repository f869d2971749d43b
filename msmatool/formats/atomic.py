"""Atomic output: write beside the target, then rename, so a failing run leaves no partial file
and never clobbers an existing one (docs/design.md §6)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from msmatool.errors import DataError


def check_writable(path) -> Path:
    """Fail early, before any work, when ``path`` cannot be written: it is a directory, or its
    folder does not exist. Returns the folder."""
    target = Path(path)
    if target.is_dir():
        raise DataError(f"{path}: is a directory")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise DataError(f"{path}: the folder {folder} does not exist")
    return folder


def write_atomic(path, content) -> None:
    """Write ``content`` (str or bytes) to ``path`` atomically.

    Raises
    ------
    DataError
        The target is a directory or its folder does not exist or is not writable.
    """
    target = Path(path)
    folder = check_writable(target)
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise DataError(f"{path}: cannot write ({exc.strerror})") from None
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        if target.exists():
            os.chmod(temporary, target.stat().st_mode & 0o777)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, target)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise
