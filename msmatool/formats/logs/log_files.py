"""A log file read into a :class:`~msmatool.formats.logs.log_table.Table`: from a path, from
stdin or from bytes already read, UTF-16 turned into UTF-8, a ``.mat`` or a text table by its
suffix and first bytes, and its SHA-256 computed beside the work that follows."""

from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import BinaryIO, Optional

from msmatool.errors import DataError
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.mat_logs import read_mat_table
from msmatool.formats.logs.text_logs import SNIFF_BYTES, read_text_table


#: hashes a log beside the parse and the work after it: pandas' parser and identify use the
#: cores first, the hash waits for a free one only when the provenance needs it
_HASHER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="msmatool-sha256")


def _new_hasher_after_fork() -> None:
    # a forked child (a local pool's worker) inherits the executor but not its thread: work
    # submitted to it there would wait for ever
    global _HASHER
    _HASHER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="msmatool-sha256")


os.register_at_fork(after_in_child=_new_hasher_after_fork)


def read_table(source: str, stdin: Optional[BinaryIO] = None,
               data: Optional[bytes] = None) -> Table:
    """Read a table from a path, or from ``stdin`` when ``source`` is ``-``.

    ``data``, when given, is the file's content already read (a log shipped to a worker on
    another machine): ``source`` then only names it (its suffix says its format).

    Raises
    ------
    DataError
        Missing, empty, binary or malformed file.
    """
    if data is not None:
        label, suffix, path = source, Path(source).suffix.lower(), None
        head = data[:SNIFF_BYTES]

        def content() -> bytes:
            return data
    elif source == "-":
        if stdin is None:
            raise DataError("no standard input to read '-' from")
        data = stdin.read()
        label, suffix, path = "<stdin>", "", None
        head = data[:SNIFF_BYTES]

        def content() -> bytes:
            return data
    else:
        path = Path(source)
        label = source
        if not path.exists():
            raise DataError(f"{label}: no such file")
        if path.is_dir():
            raise DataError(f"{label}: is a directory, not a log file")
        suffix = path.suffix.lower()
        with open(path, "rb") as stream:
            head = stream.read(SNIFF_BYTES)

        def content() -> bytes:
            return path.read_bytes()
    if not head.strip() and not content().strip():
        raise DataError(f"{label}: the file is empty")
    hashed = path if path is not None else data  # the bytes as given, whatever they decode to
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 (a spreadsheet's "Unicode text")
        try:
            utf8 = content().decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataError(f"{label}: not a text table (broken UTF-16 at byte "
                            f"{exc.start})") from None
        head, path = utf8[:SNIFF_BYTES], None

        def content() -> bytes:
            return utf8
    if suffix == ".mat" or head[:6] == b"MATLAB" or head[:8] == b"\x89HDF\r\n\x1a\n":
        table = read_mat_table(content(), label)
    else:
        table = read_text_table(head, content, label, path)
    # hashed after the parse (whose threads use every core), beside what the caller does next
    # (hashlib releases the GIL); the file is read again for it, from the page cache
    return replace(table, digest=_HASHER.submit(_sha256, hashed))


def _sha256(source) -> str:
    if isinstance(source, bytes):
        return hashlib.sha256(source).hexdigest()
    with open(source, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()
