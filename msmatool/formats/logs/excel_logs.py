"""Excel logs (``.xlsx``, through openpyxl): the first sheet's columns by their names, another
sheet's as ``sheet!column``; a first row that is not all numbers is the header (``time [s]``),
as in a CSV, and an empty cell is NaN."""

from __future__ import annotations

import io
import numbers

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.column_headers import is_header_row, split_name_unit
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.optional_libraries import optional_library


def read_excel_table(data: bytes, label: str) -> Table:
    """The columns of every sheet of a workbook (sheets may differ in length: the columns a
    command takes must not)."""
    openpyxl = optional_library("openpyxl", "openpyxl", "an Excel file", label)
    try:
        workbook = openpyxl.load_workbook(io.BytesIO(data), read_only=True, data_only=True)
    except Exception as exc:  # zipfile.BadZipFile, KeyError, InvalidFileException...
        raise DataError(f"{label}: not a readable Excel .xlsx file ({exc})") from None
    names, units, columns = [], [], []
    try:
        for number, sheet in enumerate(workbook.worksheets):
            prefix = "" if number == 0 else f"{sheet.title}!"
            for name, unit, column in _sheet_columns(sheet, label):
                names.append(prefix + name)
                units.append(unit)
                columns.append(column)
    finally:
        workbook.close()
    if not columns:
        raise DataError(f"{label}: the workbook holds no numbers")
    return Table(source=label, names=tuple(names), units=tuple(units), columns=tuple(columns),
                 has_header=True, digest="", nested=True)


def _sheet_columns(sheet, label: str):
    """(name, unit, column) of a sheet's columns; none for an empty sheet."""
    rows = [row for row in sheet.iter_rows(values_only=True)]
    while rows and all(cell is None for cell in rows[-1]):
        rows.pop()  # a sheet's used range often reaches beyond its data
    if not rows:
        return []
    width = max(len(row) for row in rows)
    first = [("" if cell is None else str(cell)) for cell in rows[0]] + [""] * (width - len(rows[0]))
    header = is_header_row(first)
    body = rows[1:] if header else rows
    if not body:
        raise DataError(f"{label}: the sheet '{sheet.title}' has a header but no data rows")
    matrix = np.full((len(body), width), np.nan)
    for row_index, row in enumerate(body):
        for column_index, cell in enumerate(row):
            if cell is None or (isinstance(cell, str) and not cell.strip()):
                continue
            if isinstance(cell, numbers.Real) and not isinstance(cell, bool):
                matrix[row_index, column_index] = float(cell)
                continue
            try:
                matrix[row_index, column_index] = float(str(cell))
            except ValueError:
                raise DataError(
                    f"{label}: sheet '{sheet.title}', row {row_index + 1 + header}, column "
                    f"{column_index + 1}: not a number: {str(cell)[:40]!r}") from None
    result = []
    for column_index in range(width):
        name, unit = split_name_unit(first[column_index]) if header else (str(column_index), None)
        result.append((name or str(column_index), unit,
                       np.ascontiguousarray(matrix[:, column_index])))
    return result
