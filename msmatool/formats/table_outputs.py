"""Tables written by their file's suffix: ``.csv`` as text, ``.csv.gz`` the same text
gzip-compressed, ``.parquet`` the columns themselves (pyarrow), named and with units as the
CSV's header names them, and the CSV's ``#`` preamble lines kept in the file's metadata."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator, Mapping, Optional

from msmatool.warning_texts import warned

#: gzip's level for a ``.csv.gz``: on a simulated run's CSV, level 1 writes 0.34 of its size
#: in 2.6 times the plain CSV's write, level 6 writes 0.315 in 7.3 times (levels 2-5 between)
GZIP_LEVEL = 1
#: a plain CSV larger than this says its size and how to write a smaller one
LARGE_CSV_BYTES = 50_000_000
#: the suffixes of the formats written, as messages list them
TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet")


@dataclass(frozen=True, eq=False)
class TableOutput:
    """A table to write: its columns, their units, the digits of its CSV and its preamble.

    Attributes
    ----------
    columns : mapping name -> (n,) float64 array
    units : mapping name -> unit or None
    digits : int
        Significant digits of the CSV's values (17 round-trips every double; a Parquet file
        holds the doubles themselves).
    preamble : str
        ``#`` comment lines that start the CSV (a run's model SHA-256 and input limits), kept
        in a Parquet file's metadata.
    progress : callable, optional
        ``progress("write", rows done, rows)``.
    gzip_level : int
        The level of a ``.csv.gz`` (:data:`GZIP_LEVEL` unless the size matters more).
    """

    columns: Mapping
    units: Mapping = field(default_factory=dict)
    digits: int = 12
    preamble: str = ""
    progress: Optional[Callable] = None
    gzip_level: int = GZIP_LEVEL

    def csv_byte_chunks(self) -> Iterator[bytes]:
        """The CSV's bytes as chunks (:func:`~msmatool.formats.tables.csv_byte_chunks`)."""
        from msmatool.formats.tables import csv_byte_chunks

        if self.preamble:
            yield self.preamble.encode("utf-8")
        yield from csv_byte_chunks(dict(self.columns), self.digits, self.progress,
                                   units=dict(self.units))

    def csv_text(self) -> str:
        """The whole CSV as text (for stdout, for tables that fit in memory)."""
        return b"".join(self.csv_byte_chunks()).decode("utf-8")


def table_format(path: str) -> str:
    """``"csv"``, ``"csv.gz"`` or ``"parquet"`` by the path's suffix (any other is a CSV)."""
    lowered = str(path).lower()
    if lowered.endswith(".parquet"):
        return "parquet"
    if lowered.endswith(".gz"):
        return "csv.gz"
    return "csv"


def table_bytes(path: str, table: TableOutput):
    """The bytes (or their chunks) of ``table`` in the format of ``path``'s suffix."""
    kind = table_format(path)
    if kind == "parquet":
        return parquet_bytes(table, str(path))
    if kind == "csv.gz":
        return gzip_chunks(table.csv_byte_chunks(), table.gzip_level)
    return table.csv_byte_chunks()


def gzip_chunks(chunks, level: int = GZIP_LEVEL) -> Iterator[bytes]:
    """``chunks`` gzip-compressed as they come (a ``.gz`` file's bytes)."""
    import zlib

    packer = zlib.compressobj(level, zlib.DEFLATED, 31)  # 31: a gzip header and trailer
    for chunk in chunks:
        packed = packer.compress(chunk.encode("utf-8") if isinstance(chunk, str) else chunk)
        if packed:
            yield packed
    yield packer.flush()


def parquet_bytes(table: TableOutput, label: str) -> bytes:
    """A Parquet file of ``table``: a float64 column per column named as the CSV's header
    names it (``position [um]``) with its unit in the field's ``unit`` metadata, the preamble
    in the schema's."""
    import io

    import numpy as np

    from msmatool.formats.logs.optional_libraries import optional_library
    from msmatool.formats.logs.parquet_logs import PREAMBLE_KEY, UNIT_KEY
    from msmatool.formats.tables import header_row

    pyarrow = optional_library("pyarrow", "pyarrow", "writing a Parquet file", label)
    import pyarrow.parquet as parquet

    names = list(table.columns)
    headers = header_row(names, dict(table.units)).rstrip("\n").split(",")
    fields, arrays = [], []
    for name, header in zip(names, headers):
        unit = dict(table.units).get(name)
        fields.append(pyarrow.field(header, pyarrow.float64(),
                                    metadata={UNIT_KEY: unit.encode("utf-8")} if unit else None))
        arrays.append(pyarrow.array(np.asarray(table.columns[name], dtype=np.float64)))
    metadata = {PREAMBLE_KEY: table.preamble.encode("utf-8")} if table.preamble else None
    schema = pyarrow.schema(fields, metadata=metadata)
    buffer = io.BytesIO()
    parquet.write_table(pyarrow.Table.from_arrays(arrays, schema=schema), buffer)
    if table.progress is not None:
        rows = len(arrays[0]) if arrays else 0
        table.progress("write", rows, rows)
    return buffer.getvalue()


def large_csv_warning(path: Optional[str]) -> tuple:
    """A warning for a plain CSV written larger than :data:`LARGE_CSV_BYTES`: its size and
    how to write a smaller one; () for any other file."""
    import os

    if path is None or table_format(path) != "csv":
        return ()
    try:
        size = os.stat(path).st_size
    except OSError:
        return ()
    if size <= LARGE_CSV_BYTES:
        return ()
    stem = str(path)[:-4] if str(path).lower().endswith(".csv") else str(path)
    return (warned("large_csv", f"{path}: {size / 1e6:.0f} MB written; -o {stem}.csv.gz "
                   f"(gzip) or -o {stem}.parquet writes the same table in about a third of it"),)
