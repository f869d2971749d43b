"""HDF5 logs (``.h5``, ``.hdf5``, through h5py): every numeric 1-D dataset a column named by
its path (``run1/current``), every field of a compound dataset one too (``run1/table/current``),
its unit from the dataset's ``unit``, ``units`` or ``unit_string`` attribute."""

from __future__ import annotations

import io

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.optional_libraries import optional_library

#: the attributes a dataset's unit is read from, the first present wins
UNIT_ATTRIBUTES = ("unit", "units", "unit_string")


def read_hdf5_table(data: bytes, label: str) -> Table:
    """The columns of an HDF5 file's datasets (columns of different groups may differ in
    length: the ones a command takes must not)."""
    h5py = optional_library("h5py", "h5py", "an HDF5 file", label)
    names, units, columns = [], [], []
    try:
        with h5py.File(io.BytesIO(data), "r") as handle:
            def visit(path, item):
                if not isinstance(item, h5py.Dataset):
                    return
                shape = tuple(size for size in item.shape if size != 1)
                if len(shape) != 1:
                    return  # a scalar or a matrix: not a signal
                unit = _unit(item)
                if item.dtype.names:  # a compound dataset (a table): a column per field
                    values = item[()].reshape(-1)
                    for field in item.dtype.names:
                        if np.issubdtype(values.dtype[field], np.number):
                            names.append(f"{path}/{field}")
                            units.append(None)
                            columns.append(_real(values[field], f"{path}/{field}", label))
                elif np.issubdtype(item.dtype, np.number):
                    names.append(path)
                    units.append(unit)
                    columns.append(_real(item[()].reshape(-1), path, label))

            handle.visititems(visit)
    except OSError as exc:
        raise DataError(f"{label}: not a readable HDF5 file ({exc})") from None
    if not columns:
        raise DataError(f"{label}: the HDF5 file holds no numeric 1-D dataset")
    return Table(source=label, names=tuple(names), units=tuple(units), columns=tuple(columns),
                 has_header=True, digest="", nested=True)


def _unit(dataset):
    for key in UNIT_ATTRIBUTES:
        if key in dataset.attrs:
            value = dataset.attrs[key]
            if isinstance(value, np.ndarray) and value.size == 1:
                value = value.reshape(-1)[0]
            if isinstance(value, bytes):
                value = value.decode("utf-8", errors="replace")
            return str(value).strip() or None
    return None


def _real(values, path: str, label: str) -> np.ndarray:
    if np.iscomplexobj(values):
        raise DataError(f"{label}: the dataset '{path}' is complex; store its real part "
                        "(or magnitude) as a real dataset")
    return np.ascontiguousarray(values, dtype=np.float64)
