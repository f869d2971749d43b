"""A log file read into a :class:`~msmatool.formats.logs.log_table.Table`: from a path, from
stdin or from bytes already read, gzip unpacked and UTF-16 turned into UTF-8, a binary format
(``.mat``, HDF5, TDMS, Parquet, Excel) or a text table by its suffix and first bytes, and its
SHA-256 computed beside the work that follows."""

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
               data: Optional[bytes] = None, decimal: Optional[str] = None) -> Table:
    """Read a table from a path, or from ``stdin`` when ``source`` is ``-``.

    ``data``, when given, is the file's content already read (a log shipped to a worker on
    another machine): ``source`` then only names it (its suffix says its format).
    ``decimal`` is a text table's decimal mark, ``"."`` or ``","`` (None: told from the file,
    :func:`~msmatool.formats.logs.text_logs.read_text_table`).

    The format is told by the suffix, else by the first bytes (:func:`binary_reader`): HDF5,
    TDMS, Parquet, Excel and MATLAB files, else a text table; a gzip-compressed file
    (``.csv.gz``) is read as the file it holds.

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
    if head[:2] == GZIP_MAGIC:  # a .csv.gz (a run written compressed): its text within
        unpacked = _gunzip(content(), label)
        head, path, suffix = unpacked[:SNIFF_BYTES], None, Path(Path(label).stem).suffix.lower()

        def content() -> bytes:
            return unpacked
    if head[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 (a spreadsheet's "Unicode text")
        try:
            utf8 = content().decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataError(f"{label}: not a text table (broken UTF-16 at byte "
                            f"{exc.start})") from None
        head, path = utf8[:SNIFF_BYTES], None

        def content() -> bytes:
            return utf8
    reader = binary_reader(suffix, head)
    if reader is not None:
        table = reader(content(), label)
    else:
        table = read_text_table(head, content, label, path, decimal)
    # hashed after the parse (whose threads use every core), beside what the caller does next
    # (hashlib releases the GIL); the file is read again for it, from the page cache
    return replace(table, digest=_HASHER.submit(_sha256, hashed))


GZIP_MAGIC = b"\x1f\x8b"
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _reader(module: str, function: str):
    """A reader of a binary format, its module (and library) imported when a file needs it."""
    def read(data: bytes, label: str) -> Table:
        import importlib

        return getattr(importlib.import_module(module), function)(data, label)
    return read


#: the binary formats by suffix (and the HDF5 of a MATLAB v7.3 file, which mat_logs refuses)
BINARY_READERS = {
    ".mat": read_mat_table,
    ".h5": _reader("msmatool.formats.logs.hdf5_logs", "read_hdf5_table"),
    ".hdf5": _reader("msmatool.formats.logs.hdf5_logs", "read_hdf5_table"),
    ".tdms": _reader("msmatool.formats.logs.tdms_logs", "read_tdms_table"),
    ".parquet": _reader("msmatool.formats.logs.parquet_logs", "read_parquet_table"),
    ".xlsx": _reader("msmatool.formats.logs.excel_logs", "read_excel_table"),
}
#: first bytes of the binary formats, for a file whose suffix says nothing (stdin)
_MAGIC = ((b"MATLAB", ".mat"), (_HDF5_MAGIC, ".h5"), (b"TDSm", ".tdms"), (b"PAR1", ".parquet"),
          (b"PK\x03\x04", ".xlsx"))


def binary_reader(suffix: str, head: bytes):
    """The reader of a binary table by its file's suffix or first bytes, None for text."""
    if suffix in BINARY_READERS:
        return BINARY_READERS[suffix]
    for magic, known in _MAGIC:
        if head.startswith(magic):
            return BINARY_READERS[known]
    return None


def _gunzip(data: bytes, label: str) -> bytes:
    import gzip
    import zlib

    try:
        return gzip.decompress(data)
    except (OSError, EOFError, zlib.error) as exc:
        raise DataError(f"{label}: not a readable gzip file ({exc})") from None


def table_head(source: str, size: int) -> bytes:
    """The first ``size`` bytes of a table file's text, where a run records its preamble: of
    the text a ``.csv.gz`` holds, the preamble a Parquet file keeps in its metadata."""
    with open(source, "rb") as stream:
        head = stream.read(size)
        if head[:2] == GZIP_MAGIC:
            import gzip

            stream.seek(0)
            with gzip.GzipFile(fileobj=stream) as unpacked:
                return unpacked.read(size)
    if Path(source).suffix.lower() == ".parquet" or head[:4] == b"PAR1":
        from msmatool.formats.logs.parquet_logs import parquet_preamble

        return parquet_preamble(Path(source).read_bytes(), source)[:size]
    return head


def _sha256(source) -> str:
    if isinstance(source, bytes):
        return hashlib.sha256(source).hexdigest()
    with open(source, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()
