"""Atomic output: write beside the target, then rename, so a failing run leaves no partial file
and never clobbers an existing one (docs/design.md §6).

A symlink is written through (atomically, in its target's folder: the link stays a link); a
target that is not a regular file (a device such as /dev/stdout, a FIFO) is written directly,
since it cannot be replaced.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from msmatool.errors import DataError


def _resolved(path) -> Path:
    """The file a write to ``path`` lands in: symlinks followed (a loop is an error)."""
    target = Path(path)
    if not target.is_symlink():
        return target
    try:
        return target.resolve(strict=False)
    except (RuntimeError, OSError):  # RuntimeError: a symlink loop (Python < 3.13)
        raise DataError(f"{path}: is a symlink loop") from None


def _is_special(target: Path) -> bool:
    """An existing target that is not a regular file or a directory (device, FIFO, socket)."""
    try:
        mode = target.stat().st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def check_writable(path) -> Path:
    """Fail early, before any work, when ``path`` cannot be written: it is a directory, its
    folder does not exist, or the folder is not writable. Returns the folder."""
    target = _resolved(path)
    if target.is_dir():
        raise DataError(f"{path}: is a directory")
    if _is_special(target):
        return target.parent
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise DataError(f"{path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise DataError(f"{path}: cannot write into the folder {folder} (permission denied)")
    return folder


def same_file(first, second) -> bool:
    """Whether two paths name one file (the same resolved path, or the same inode)."""
    a, b = Path(first), Path(second)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    try:
        return a.resolve() == b.resolve()
    except (RuntimeError, OSError):
        return False


def _pieces(content):
    """``content`` as bytes pieces: one str or bytes, or an iterable of them (a stream)."""
    if isinstance(content, (str, bytes)):
        content = (content,)
    for piece in content:
        yield piece.encode("utf-8") if isinstance(piece, str) else piece


#: bytes written between two starts of their write-back to the disk (by :func:`_write_flushing`)
_WRITE_BACK_BYTES = 32 * 2**20


def _write_flushing(stream, pieces) -> None:
    """Write ``pieces`` to ``stream``, starting the write-back of every
    :data:`_WRITE_BACK_BYTES` written without waiting for it, so that the disk writes while
    the pieces are made and the final fsync has little left to wait for (0.6 s of a 570 MB
    prediction otherwise); Linux starts it on ``POSIX_FADV_DONTNEED``."""
    advise = getattr(os, "posix_fadvise", None)
    written = started = 0
    for piece in pieces:
        stream.write(piece)
        written += len(piece)
        if advise is not None and written - started >= _WRITE_BACK_BYTES:
            stream.flush()
            advise(stream.fileno(), started, written - started, os.POSIX_FADV_DONTNEED)
            started = written
    stream.flush()


def write_atomic(path, content) -> None:
    """Write ``content`` (str or bytes, or an iterable of them written as they come) to
    ``path`` atomically.

    Raises
    ------
    DataError
        The target is a directory or its folder does not exist or is not writable.
    """
    target = _resolved(path)
    folder = check_writable(path)
    if _is_special(target):
        try:
            with open(target, "wb") as stream:
                for piece in _pieces(content):
                    stream.write(piece)
        except OSError as exc:
            raise DataError(f"{path}: cannot write ({exc.strerror})") from None
        return
    try:
        handle, temporary = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise DataError(f"{path}: cannot write ({exc.strerror})") from None
    try:
        with os.fdopen(handle, "wb") as stream:
            _write_flushing(stream, _pieces(content))
            os.fsync(stream.fileno())
        if target.exists():
            os.chmod(temporary, target.stat().st_mode & 0o777)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, target)
    except OSError as exc:
        _remove(temporary)
        raise DataError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        _remove(temporary)
        raise


def _remove(temporary: str) -> None:
    try:
        os.unlink(temporary)
    except FileNotFoundError:
        pass
