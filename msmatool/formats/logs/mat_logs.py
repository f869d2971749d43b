"""MATLAB ``.mat`` logs (up to v7; v7.3, an HDF5 file, is refused): every numeric vector a
column, every matrix one column per signal."""

from __future__ import annotations

import io

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.log_table import Table


def read_mat_table(data: bytes, label: str) -> Table:
    import scipy.io

    if data[:8] == b"\x89HDF\r\n\x1a\n" or b"MATLAB 7.3" in data[:128]:
        raise DataError(
            f"{label}: MATLAB v7.3 (HDF5) files are not supported; save with -v7 in MATLAB"
        )
    try:
        contents = scipy.io.loadmat(io.BytesIO(data), squeeze_me=True)
    except Exception as exc:  # scipy raises several unrelated types for corrupt files
        raise DataError(f"{label}: not a readable MATLAB .mat file ({exc})") from None
    names, columns = [], []
    for key, value in contents.items():
        if key.startswith("__"):
            continue
        array = np.asarray(value)
        if not np.issubdtype(array.dtype, np.number):
            continue
        if np.iscomplexobj(array):  # refuse, don't guess: the real part, or the magnitude?
            raise DataError(f"{label}: the variable '{key}' is complex; save its real part "
                            "(or magnitude) as a real variable")
        if array.ndim == 1:
            names.append(key)
            columns.append(array.astype(np.float64))
        elif array.ndim == 2:
            # a matrix of signals: one column per signal, named variable[column]
            matrix = array if array.shape[0] >= array.shape[1] else array.T
            for index in range(matrix.shape[1]):
                names.append(f"{key}[{index}]")
                columns.append(matrix[:, index].astype(np.float64))
    if not columns:
        raise DataError(f"{label}: the .mat file holds no numeric vector or matrix")
    lengths = {column.size for column in columns}
    if len(lengths) != 1:
        by_length = ", ".join(f"{n}={c.size}" for n, c in zip(names, columns))
        raise DataError(f"{label}: the .mat variables have different lengths ({by_length})")
    return Table(
        source=label,
        names=tuple(names),
        units=tuple([None] * len(names)),
        columns=tuple(columns),
        has_header=True,
        digest="",
    )
