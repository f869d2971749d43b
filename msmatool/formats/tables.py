"""CSV tables out (results of predict, compensate and the demo)."""

from __future__ import annotations

import io

import numpy as np


def csv_text(columns: dict, digits: int = 12) -> str:
    """CSV text with a header row, from ``name -> (n,) array`` (every array the same length).

    Floats are written with ``digits`` significant digits: 12 is more than a lab log holds; 17
    round-trips every double exactly (run files, which replay must reproduce to 1e-9).
    """
    names = list(columns)
    matrix = np.column_stack([np.asarray(columns[name], dtype=np.float64) for name in names])
    buffer = io.StringIO()
    buffer.write(",".join(names) + "\n")
    np.savetxt(buffer, matrix, delimiter=",", fmt=f"%.{digits}g")
    return buffer.getvalue()
