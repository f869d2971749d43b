"""Parquet logs and runs (``.parquet``, through pyarrow): every numeric column a column, its
name and unit as a CSV header gives them (``position [um]``, or the field's ``unit``
metadata), and a run's preamble line from the file's metadata."""

from __future__ import annotations

import io

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.column_headers import split_name_unit
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.optional_libraries import optional_library

#: the schema metadata key of the ``#`` comment lines a CSV of the same table starts with
PREAMBLE_KEY = b"msmatool.preamble"
#: the field metadata key of a column's unit
UNIT_KEY = b"unit"


def read_parquet_table(data: bytes, label: str) -> Table:
    """The numeric columns of a Parquet file."""
    optional_library("pyarrow", "pyarrow", "a Parquet file", label)
    import pyarrow.parquet as parquet

    try:
        table = parquet.read_table(io.BytesIO(data))
    except Exception as exc:  # pyarrow.ArrowInvalid, OSError...
        raise DataError(f"{label}: not a readable Parquet file ({exc})") from None
    names, units, columns = [], [], []
    for field, column in zip(table.schema, table.columns):
        kind = field.type
        import pyarrow.types as types

        if not (types.is_floating(kind) or types.is_integer(kind)):
            continue
        name, unit = split_name_unit(field.name)
        metadata = field.metadata or {}
        if unit is None and UNIT_KEY in metadata:
            unit = metadata[UNIT_KEY].decode("utf-8").strip() or None
        names.append(name)
        units.append(unit)
        columns.append(np.ascontiguousarray(
            column.to_numpy(zero_copy_only=False).astype(np.float64, copy=False)))
    if not columns:
        raise DataError(f"{label}: the Parquet file holds no numeric column")
    return Table(source=label, names=tuple(names), units=tuple(units), columns=tuple(columns),
                 has_header=True, digest="")


def parquet_preamble(data: bytes, label: str) -> bytes:
    """The ``#`` comment lines recorded in a Parquet file's metadata (b"" without any)."""
    optional_library("pyarrow", "pyarrow", "a Parquet file", label)
    import pyarrow.parquet as parquet

    try:
        metadata = parquet.read_schema(io.BytesIO(data)).metadata or {}
    except Exception as exc:
        raise DataError(f"{label}: not a readable Parquet file ({exc})") from None
    return metadata.get(PREAMBLE_KEY, b"")
