"""The unit of a log's column and where it came from (:class:`ColumnUnit`): its header's unit,
else a unit at the end of its name (``t_ms``, ``U_V``, ``disp_um``), else the unit given for
its role, else a default; and the time units converted to seconds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Optional

from msmatool.errors import DataError, UsageError

#: where a column's unit came from, as :meth:`ColumnUnit.describe` says it
UNIT_SOURCES = {"header": "from the header", "name": "from the name", "option": "from the option",
                "default": "default", "model": "the model's", "plant": "the plant's",
                "none": "none"}

#: seconds per time unit, by the unit's text (a header's is matched without its case)
SECONDS_PER = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6,
               "ns": 1e-9, "min": 60.0}
#: the units a column's name may end in (``_unit``), by the quantity its role is; a suffix
#: that is not one of them is part of the name (``pos_x``). Case matters: ``_MS`` is no unit.
NAME_SUFFIX_UNITS = {
    "time": ("s", "ms", "us", "µs", "μs", "ns", "min"),
    "input": ("A", "mA", "uA", "µA", "μA", "nA", "V", "mV", "uV", "µV", "μV", "kV"),
    "length": ("m", "mm", "um", "µm", "μm", "nm"),
}
#: the quantity of each role whose name may carry its unit (others never do)
ROLE_QUANTITIES = {"time": "time", "input": "input", "output": "length",
                   "desired": "length", "reference": "length"}


@dataclass(frozen=True)
class ColumnUnit:
    """A column's unit and where it came from.

    Attributes
    ----------
    unit : str or None
        As the header, the name or the option wrote it (a time column's before its conversion
        to seconds); None where nothing gave one (``source`` "none").
    source : {"header", "name", "option", "default", "model", "plant", "none"}
        The column's header (``t [ms]``), the end of its name (``t_ms``), the unit given for
        its role, the default unit of its role, the model's or the plant's unit, or none.
    """

    unit: Optional[str]
    source: str

    def __post_init__(self):
        if self.source not in UNIT_SOURCES:
            raise ValueError(f"unknown unit source {self.source!r}")

    @property
    def seconds_per(self) -> float:
        """Seconds per unit of a time column (1 for seconds).

        Raises
        ------
        DataError
            A unit that is not a time unit.
        """
        return SECONDS_PER[time_unit_key(self.unit)]

    def describe(self, time: bool = False) -> str:
        """``ms → s, from the name``, ``V, given``, ``um, default``, ``no unit``."""
        if self.unit is None:
            return "no unit"
        unit = self.unit
        if time and self.seconds_per != 1.0:
            unit = f"{unit} → s"
        return f"{unit}, {UNIT_SOURCES[self.source]}"

    def to_dict(self) -> dict:
        return {"unit": self.unit, "from": self.source}


def time_unit_key(unit: Optional[str]) -> str:
    """The key of :data:`SECONDS_PER` that ``unit`` names (case aside; None is seconds).

    Raises
    ------
    DataError
        A unit that is not a time unit (the caller adds where it came from).
    """
    if unit is None:
        return "s"
    for key in (unit, unit.lower()):
        if key in SECONDS_PER:
            return key
    raise DataError(f"unknown time unit '{unit}' (known: s, ms, us, ns, min)")


def name_suffix_unit(name: str, role: str) -> Optional[str]:
    """The unit that ends a column's ``name`` after an underscore (``t_ms`` gives ``ms``), if
    it is a unit of the role's quantity (:data:`NAME_SUFFIX_UNITS`); else None."""
    quantity = ROLE_QUANTITIES.get(role)
    stem, underscore, suffix = name.rpartition("_")
    if quantity is None or not underscore or not stem.strip("_"):
        return None
    return suffix if suffix in NAME_SUFFIX_UNITS[quantity] else None


def column_unit(source: str, name: str, header_unit: Optional[str], role: str,
                given: Optional[str], default: Optional[ColumnUnit]) -> ColumnUnit:
    """The unit of the column ``name`` (of the log ``source``) read for ``role``: its header's
    unit, else its name's, else the unit given, else ``default`` (else none).

    Raises
    ------
    UsageError
        A unit given for the role that differs from the header's or the name's (``setting``
        ``<role>_unit``).
    """
    found = ColumnUnit(header_unit, "header") if header_unit else None
    if found is None:
        suffix = name_suffix_unit(name, role)
        found = ColumnUnit(suffix, "name") if suffix else None
    if found is not None:
        if given and not _same_unit(role, given, found.unit):
            by = "its header" if found.source == "header" else "its name"
            raise UsageError(f"{source}: column '{name}' is in {found.unit} by {by}, but the "
                             f"{role} unit given is {given}", setting=f"{role}_unit")
        return found
    if given:
        return ColumnUnit(given, "option")
    return default if default is not None else ColumnUnit(None, "none")


def _same_unit(role: str, first: str, second: str) -> bool:
    """Whether two units of a role are one: a time's by its seconds (``sec`` is ``s``)."""
    from msmatool.units import same_unit

    if role == "time":
        try:
            return SECONDS_PER[time_unit_key(first)] == SECONDS_PER[time_unit_key(second)]
        except DataError:
            pass
    return same_unit(first, second)


@dataclass(frozen=True)
class LogColumns:
    """The columns a log was read from and their units: what a summary and ``--json`` say.

    Attributes
    ----------
    source : str
        The log's name.
    names : dict role -> str
        Each role's column (``time`` too, when the time is a column).
    units : dict role -> ColumnUnit
        Each role's unit and where it came from (the time's before its conversion to s).
    rate_hz : float or None
        The sampling rate that made the time, when it is not a column.
    """

    source: str
    names: Mapping[str, str]
    units: Mapping[str, ColumnUnit]
    rate_hz: Optional[float] = None

    def line(self, named: bool = False) -> str:
        """``columns: time t_ms [ms → s, from the name], input U_V [V, from the name], output
        disp [um, default]`` (``columns of LOG: ...`` when ``named``)."""
        parts = [] if self.rate_hz is None else [
            f"time from the sampling rate {self.rate_hz:g} Hz"]
        for role, unit in self.units.items():
            parts.append(f"{role} {self.names[role]} [{unit.describe(time=role == 'time')}]")
        return (f"columns of {self.source}: " if named else "columns: ") + ", ".join(parts)

    def to_dict(self) -> dict:
        """``{"time": {"column": "t_ms", "unit": "ms", "from": "name"}, "input": ...}``; a time
        made by the rate is ``{"column": None, "unit": "s", "from": "rate", "rate_hz": ...}``."""
        out = {} if self.rate_hz is None else {
            "time": {"column": None, "unit": "s", "from": "rate", "rate_hz": self.rate_hz}}
        for role, unit in self.units.items():
            out[role] = {"column": self.names[role], **unit.to_dict()}
        return out
