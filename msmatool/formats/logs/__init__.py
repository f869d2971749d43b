"""Lab logs in: CSV, TSV, whitespace-separated .dat/.txt (sniffed, header optional, gzipped or
not), MATLAB .mat, HDF5, TDMS, Parquet and Excel files, turned into 1-D signals with their
units (docs/design.md §6).

Every problem is a :class:`~msmatool.errors.DataError` whose message names the file, and where
it applies the line and the column, so the CLI can print it as it is.

**Where things are**: :mod:`~msmatool.formats.logs.log_files` reads a file (a path, stdin or
bytes) into a :class:`Table` (:mod:`~msmatool.formats.logs.log_table`), through
:mod:`~msmatool.formats.logs.text_logs` (delimiter, header, pandas) and its compiled pass for
plain numbers (:mod:`~msmatool.formats.logs.plain_numbers`), or a binary format's reader
(:mod:`~msmatool.formats.logs.mat_logs`, ``hdf5_logs``, ``tdms_logs``, ``parquet_logs``,
``excel_logs``: their libraries are the optional ``msmatool[formats]``, imported through
:mod:`~msmatool.formats.logs.optional_libraries`);
:mod:`~msmatool.formats.logs.column_headers` splits a
header into names and units; :mod:`~msmatool.formats.logs.column_units` decides each column's
unit (header, name, option, default); :mod:`~msmatool.formats.logs.sampled_signals` takes the
:class:`Signals` from a table (columns by role, time, NaN policy, uniform sampling, units).
"""

from msmatool.formats.logs.column_headers import (
    HEADER_UNIT_REFUSES, is_header_unit, is_number, split_name_unit,
)
from msmatool.formats.logs.column_units import (
    NAME_SUFFIX_UNITS, ColumnUnit, LogColumns, name_suffix_unit, time_unit_key,
)
from msmatool.formats.logs.log_files import read_table
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.sampled_signals import (
    MAX_RESAMPLED, NAN_POLICIES, UNIFORM_TOLERANCE, Signals, extract_signals,
)

__all__ = [
    "Table", "Signals", "read_table", "extract_signals", "split_name_unit", "is_header_unit",
    "is_number", "HEADER_UNIT_REFUSES", "NAN_POLICIES", "UNIFORM_TOLERANCE", "MAX_RESAMPLED",
    "ColumnUnit", "LogColumns", "NAME_SUFFIX_UNITS", "name_suffix_unit", "time_unit_key",
]
