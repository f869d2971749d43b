"""LabVIEW TDMS logs (``.tdms``, through npTDMS): every numeric channel a column named
``group/channel``, its unit from the channel's ``unit_string`` property."""

from __future__ import annotations

import io

import numpy as np

from msmatool.errors import DataError
from msmatool.formats.logs.log_table import Table
from msmatool.formats.logs.optional_libraries import optional_library


def read_tdms_table(data: bytes, label: str) -> Table:
    """The columns of a TDMS file's channels (channels of different groups may differ in
    length: the ones a command takes must not)."""
    nptdms = optional_library("nptdms", "npTDMS", "a TDMS file", label)
    try:
        tdms = nptdms.TdmsFile.read(io.BytesIO(data))
    except Exception as exc:  # npTDMS raises ValueError, KeyError, struct.error... on a bad file
        raise DataError(f"{label}: not a readable TDMS file ({exc})") from None
    names, units, columns = [], [], []
    for group in tdms.groups():
        for channel in group.channels():
            values = channel[:]
            if not np.issubdtype(np.asarray(values).dtype, np.number):
                continue  # strings, timestamps
            if np.iscomplexobj(values):
                raise DataError(f"{label}: the channel '{group.name}/{channel.name}' is "
                                "complex; store its real part (or magnitude)")
            unit = channel.properties.get("unit_string")
            names.append(f"{group.name}/{channel.name}")
            units.append(str(unit).strip() or None if unit is not None else None)
            columns.append(np.ascontiguousarray(values, dtype=np.float64))
    if not columns:
        raise DataError(f"{label}: the TDMS file holds no numeric channel")
    return Table(source=label, names=tuple(names), units=tuple(units), columns=tuple(columns),
                 has_header=True, digest="", nested=True)
