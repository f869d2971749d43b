"""The table type of a log as read from its file (:class:`Table`): its columns, their names and
units, the line of every row (for messages) and the SHA-256 of the bytes read."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Optional

from msmatool.errors import DataError


@dataclass(frozen=True, eq=False)
class Table:
    """A numeric table as read from a file: one column per signal.

    Attributes
    ----------
    source : str
        File name as the user gave it (``<stdin>`` for ``-``).
    names : tuple of str
        Column names without units (``"0"``, ``"1"``, ... for a headerless file).
    units : tuple of (str or None)
        Units parsed from ``name [unit]`` headers.
    columns : tuple of arrays
        The values of each column, float64 (NaN where a cell was empty or ``nan``).
    has_header : bool
    digest : str or Future of str
        SHA-256 of the bytes read, or its computation still running beside the work that
        follows (read :attr:`sha256`).
    line_numbers : callable or None
        Maps a 0-based data row to its 1-based line in the file (text tables only).
    nested : bool
        The names are paths (``group/channel`` of an HDF5 or TDMS file, ``sheet!column`` of
        a workbook's other sheets): a column is also found by its last part where that is
        unique, and columns of different groups may differ in length.
    """

    source: str
    names: tuple
    units: tuple
    columns: tuple
    has_header: bool
    digest: object
    line_numbers: Optional[object] = None
    nested: bool = False

    @property
    def sha256(self) -> str:
        """SHA-256 of the bytes read (waits for the hash if it is still running)."""
        return resolved_digest(self.digest, self.source)

    @property
    def n_rows(self) -> int:
        return self.columns[0].size if self.columns else 0

    def where(self, row: int) -> str:
        """'line N' for a text table, 'row N' (1-based) otherwise."""
        if self.line_numbers is not None:
            return f"line {self.line_numbers(row)}"
        return f"row {row + 1}"

    def find(self, selector, role: str) -> int:
        """Index of the column chosen by name (case-insensitive, units ignored) or 0-based index."""
        text = str(selector).strip()
        lowered = [name.lower() for name in self.names]
        if text.lower() in lowered:
            return lowered.index(text.lower())
        if self.nested:
            found = self._find_nested(text, lowered, role)
            if found is not None:
                return found
        if re.fullmatch(r"\d+", text):
            index = int(text)
            if index < len(self.names):
                return index
            raise DataError(
                f"{self.source}: no column {index} for the {role} "
                f"(the file has {len(self.names)} columns, numbered from 0)"
            )
        listing = ", ".join(self.names)
        hint = "" if self.has_header else "; the file has no header, so give a 0-based index"
        raise DataError(
            f"{self.source}: no column '{text}' for the {role} (columns: {listing}){hint}"
        )


    def _find_nested(self, text: str, lowered: list, role: str) -> Optional[int]:
        """The column of a path written from the root (``/run1/current``) or of a last part
        (``current``) that one column alone has; None when none has it."""
        key = text.lower().lstrip("/")
        if key in lowered:
            return lowered.index(key)
        matches = [index for index, name in enumerate(lowered) if last_part(name) == key]
        if len(matches) > 1:
            listing = ", ".join(self.names[index] for index in matches)
            raise DataError(f"{self.source}: '{text}' names several columns for the {role} "
                            f"({listing}): give its path")
        return matches[0] if matches else None


def last_part(name: str) -> str:
    """A nested column's own name: after its group's ``/`` or its sheet's ``!``."""
    return re.split(r"[/!]", name)[-1]


def resolved_digest(digest, source: str) -> str:
    """The SHA-256 of ``digest``: itself, or its computation's result once it has run."""
    if isinstance(digest, str):
        return digest
    try:
        return digest.result()
    except OSError as exc:  # the file went away or changed permissions after the parse
        raise DataError(f"{source}: could not be read again for its SHA-256 "
                        f"({exc.strerror or exc})") from None
