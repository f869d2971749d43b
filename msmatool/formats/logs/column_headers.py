"""The header of a log: a column's name and its unit (``displacement [um]``), the units a header
may hold, and the cells that make a first line a header rather than data."""

from __future__ import annotations

import re

from msmatool.errors import DataError
from msmatool.units import UNIT_TEXT_REFUSES, is_unit_text

_UNIT_PATTERN = re.compile(r"^\s*(?P<name>.*?)\s*[\[(]\s*(?P<unit>[^\])]*?)\s*[\])]\s*$")


def split_name_unit(header: str):
    """(name, unit) of a column header: ``displacement [um]`` or ``displacement (um)`` gives
    ("displacement", "um"), a header without a unit (name, None)."""
    match = _UNIT_PATTERN.match(header)
    if match and match.group("name"):
        return match.group("name").strip(), match.group("unit").strip() or None
    return header.strip(), None


#: what a unit written in a header may not hold, as messages say it (:func:`is_header_unit`)
HEADER_UNIT_REFUSES = UNIT_TEXT_REFUSES


def is_header_unit(unit: str) -> bool:
    """Whether ``unit`` can stand in a CSV header as ``name [unit]`` and read back as itself:
    the one check of a unit's text (:func:`msmatool.units.is_unit_text`), which a model
    file's units pass too."""
    return is_unit_text(unit) and split_name_unit(f"x [{unit}]") == ("x", unit)


def whitespace_names(fields):
    """Column names of a whitespace-separated header whose units stand apart
    (``time [s] current [A]``): each ``[unit]`` joins the name before it; None when no field
    is a unit of its own."""
    if not any(field.startswith("[") for field in fields[1:]):
        return None
    names = []
    for field in fields:
        if field.startswith("[") and names:
            names[-1] = f"{names[-1]} {field}"
        else:
            names.append(field)
    return names


def check_unique_names(names, label: str) -> None:
    """Refuse a header that names two columns alike: which is meant cannot be told."""
    seen = set()
    for name in names:
        if name in seen:
            raise DataError(f"{label}: the header names two columns '{name}': rename one (a "
                            "column is chosen by its name)")
        seen.add(name)


def is_header_row(fields) -> bool:
    """Whether a first content line's cells are a header: a line of numbers and empty cells
    (``,0.0002,-1.72,0``, as an export without an index name writes) is data."""
    return not (any(field.strip() for field in fields)
                and all(is_number(field) or not field.strip() for field in fields))


def is_number(text: str) -> bool:
    """Whether ``text`` parses as a float (a header cell does not)."""
    try:
        float(text)
    except ValueError:
        return False
    return True
