"""CSV tables out (results of predict, compensate, simulate and the demo).

Long tables are formatted in chunks of rows, so that writing one never holds its whole text in
memory (a 10-million-row prediction is about 600 MB of text), and a table of more than
:data:`PARALLEL_ROWS` rows is formatted on every core (float formatting is what costs: about
0.4 µs a value).
"""

from __future__ import annotations

import os
from collections import deque
from typing import Callable, Iterator, Optional

import numpy as np

#: rows formatted at a time
CHUNK_ROWS = 200_000
#: tables longer than this are formatted by worker processes, chunk by chunk
PARALLEL_ROWS = 2_000_000
#: chunks in flight per worker (bounds the memory of the pipeline)
_AHEAD = 2


def format_rows(matrix: np.ndarray, digits: int) -> str:
    """``matrix`` (rows, columns) as CSV lines, every value with ``digits`` significant digits
    (``%.{digits}g``, as ``numpy.savetxt`` writes them, in one formatting operation)."""
    rows, columns = matrix.shape
    line = ",".join([f"%.{digits}g"] * columns) + "\n"
    return (line * rows) % tuple(matrix.ravel().tolist())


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
    starts = range(0, rows, CHUNK_ROWS)

    def chunk(start):
        return np.column_stack([array[start:start + CHUNK_ROWS] for array in arrays])

    workers = os.cpu_count() or 1
    if rows <= PARALLEL_ROWS or workers < 2:
        texts = (format_rows(chunk(start), digits) for start in starts)
    else:
        texts = _formatted_in_parallel((chunk(start) for start in starts), digits, workers)
    for start, text in zip(starts, texts):
        if progress is not None:
            progress("write", start, rows)
        yield text
    if progress is not None:
        progress("write", rows, rows)


def _formatted_in_parallel(chunks, digits: int, workers: int) -> Iterator[str]:
    """The chunks formatted by worker processes, in order, a few at a time."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # a fresh interpreter per worker: forking this process could copy a held lock
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        pending = deque()
        for matrix in chunks:
            pending.append(pool.submit(format_rows, matrix, digits))
            if len(pending) >= workers * _AHEAD:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def csv_text(columns: dict, digits: int = 12) -> str:
    """The whole CSV text of :func:`csv_chunks` (for tables that fit in memory)."""
    return "".join(csv_chunks(columns, digits))
