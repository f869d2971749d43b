"""CSV tables out (results of predict, compensate and the demo)."""

from __future__ import annotations

import io

import numpy as np


def csv_text(columns: dict) -> str:
    """CSV text with a header row, from ``name -> (n,) array`` (every array the same length).

    Floats are written with 12 significant digits, enough to round-trip what a lab log holds.
    """
    names = list(columns)
    matrix = np.column_stack([np.asarray(columns[name], dtype=np.float64) for name in names])
    buffer = io.StringIO()
    buffer.write(",".join(names) + "\n")
    np.savetxt(buffer, matrix, delimiter=",", fmt="%.12g")
    return buffer.getvalue()
