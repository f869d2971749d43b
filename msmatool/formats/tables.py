"""CSV tables out (results of predict, compensate, simulate and the demo).

Long tables are formatted in chunks of rows, so that writing one never holds its whole text in
memory (a 10-million-row prediction is about 600 MB of text).
"""

from __future__ import annotations

import io
from typing import Callable, Iterator, Optional

import numpy as np

#: rows formatted at a time
CHUNK_ROWS = 200_000


def csv_chunks(columns: dict, digits: int = 12,
               progress: Optional[Callable[[str, int, int], None]] = None) -> Iterator[str]:
    """The CSV text of ``name -> (n,) array`` (every array the same length) as chunks: the
    header row, then :data:`CHUNK_ROWS` rows at a time.

    Floats are written with ``digits`` significant digits: 12 is more than a lab log holds; 17
    round-trips every double exactly (run files, which replay must reproduce to 1e-9).
    ``progress("write", rows done, rows)`` follows the rows.
    """
    names = list(columns)
    arrays = [np.asarray(columns[name], dtype=np.float64) for name in names]
    rows = arrays[0].size if arrays else 0
    yield ",".join(names) + "\n"
    fmt = f"%.{digits}g"
    for start in range(0, rows, CHUNK_ROWS):
        stop = min(rows, start + CHUNK_ROWS)
        if progress is not None:
            progress("write", start, rows)
        buffer = io.StringIO()
        np.savetxt(buffer, np.column_stack([array[start:stop] for array in arrays]),
                   delimiter=",", fmt=fmt)
        yield buffer.getvalue()
    if progress is not None:
        progress("write", rows, rows)


def csv_text(columns: dict, digits: int = 12) -> str:
    """The whole CSV text of :func:`csv_chunks` (for tables that fit in memory)."""
    return "".join(csv_chunks(columns, digits))
