"""Uniformly sampled signals taken from a table (:class:`Signals`, :func:`extract_signals`): the
columns chosen by role, the time from a column or a rate, the NaN policy, the check that the
sampling is uniform (or the resampling) and the units."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from msmatool.errors import DataError, UsageError
from msmatool.formats.logs.column_headers import HEADER_UNIT_REFUSES, is_header_unit
from msmatool.formats.logs.column_units import ColumnUnit, LogColumns, column_unit
from msmatool.formats.logs.log_table import Table, resolved_digest
from msmatool.warning_texts import warned

NAN_POLICIES = ("error", "drop", "interpolate")
#: relative spread of the sampling interval accepted as uniform (printed times are rounded)
UNIFORM_TOLERANCE = 1e-3


@dataclass(frozen=True, eq=False)
class Signals:
    """Named, uniformly sampled 1-D signals taken from a table.

    Attributes
    ----------
    source : str
    digest : str or Future of str
        The table's SHA-256 (read :attr:`sha256`).
    time : (n_samples,) array, s
    values : dict role -> (n_samples,) array
    names, units : dict role -> str (unit may be None where nothing gave one)
    warnings : tuple of str
        What was done to the data on the user's request (rows dropped, interpolated, resampled).
    column_units : dict role -> ColumnUnit
        Each role's unit and where it came from, the time's too (before its conversion to
        seconds) when it is a column.
    time_name : str or None
        The time's column; None when the time comes from the sampling rate.
    rate_hz : float or None
        The sampling rate the time came from (None when it is a column), Hz.
    """

    source: str
    digest: object
    time: np.ndarray
    values: dict
    names: dict
    units: dict
    warnings: tuple = ()
    column_units: dict = field(default_factory=dict)
    time_name: Optional[str] = None
    rate_hz: Optional[float] = None

    @property
    def sha256(self) -> str:
        """SHA-256 of the log's bytes (waits for the hash if it is still running)."""
        return resolved_digest(self.digest, self.source)

    @property
    def sample_rate_hz(self) -> float:
        return float((self.time.size - 1) / (self.time[-1] - self.time[0]))

    def with_default_units(self, defaults) -> "Signals":
        """These signals with ``defaults`` (role -> :class:`ColumnUnit`) for the roles that
        nothing gave a unit (a model's units, once the model is read)."""
        column_units = {role: defaults[role] if unit.unit is None and role in defaults
                        else unit for role, unit in self.column_units.items()}
        units = {role: column_units[role].unit if role in column_units else unit
                 for role, unit in self.units.items()}
        return replace(self, column_units=column_units, units=units)

    def columns(self) -> LogColumns:
        """The columns read and their units, and where those came from (for summaries)."""
        names = dict(self.names) if self.time_name is None else {"time": self.time_name,
                                                                  **self.names}
        return LogColumns(self.source, names, dict(self.column_units), self.rate_hz)


def extract_signals(
    table: Table,
    selectors: dict,
    time: Optional[str] = None,
    rate_hz: Optional[float] = None,
    nan: str = "error",
    resample: bool = False,
    units: Optional[dict] = None,
    defaults: Optional[dict] = None,
) -> Signals:
    """Take uniformly sampled signals from a table.

    Parameters
    ----------
    table : Table
    selectors : dict role -> column name or 0-based index, e.g. ``{"current": "current"}``
    time : str, optional
        The time column (s); default the column named ``time`` if there is one.
    rate_hz : float, optional
        Sampling rate when the table has no time column.
    nan : {"error", "drop", "interpolate"}
        What to do with NaN or infinite cells in the chosen columns.
    resample : bool
        Interpolate onto a uniform grid instead of rejecting non-uniform sampling.
    units : dict role -> str, optional
        Units given for the roles (``"time"`` too): a column whose header or name has none
        is in it (:func:`~msmatool.formats.logs.column_units.column_unit`).
    defaults : dict role -> ColumnUnit, optional
        The unit of a role that neither the column nor ``units`` gives (the time's default
        is seconds).

    Raises
    ------
    DataError
        With ``remedy`` ``"nan_policy"`` for a NaN or infinite cell in a signal column,
        ``"resample"`` for non-uniform sampling and ``"time_source"`` when the table has no
        time column and no rate is given.
    UsageError
        A unit given that differs from the column's header or name.
    """
    if nan not in NAN_POLICIES:
        raise DataError(f"unknown NaN policy '{nan}' (choose from {', '.join(NAN_POLICIES)})")
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise DataError(f"the sampling rate must be > 0 Hz, got {rate_hz:g}")
    chosen, time_index = _choose_columns(table, selectors, time, rate_hz)
    given_units = units or {}
    column_units = _column_units(table, chosen, time_index, given_units, defaults or {})
    checked = dict(chosen)
    if time_index is not None:
        checked["time"] = time_index
    # the table's own arrays (read-only use below; the interpolation copies before it writes)
    values = {role: table.columns[index] for role, index in checked.items()}
    if table.nested:
        _check_lengths(table, checked)
    bad_rows = _non_finite_rows(table, checked, values, nan)
    if time_index is not None:
        scale = _time_scale(table, time_index, column_units["time"])
        column = values.pop("time")
        sample_time = column if scale == 1.0 else column * scale
        time_label = f"column '{table.names[time_index]}'"
    else:
        sample_time = np.arange(next(iter(values.values())).size if values
                                else table.n_rows) / rate_hz
        time_label = f"time from the sampling rate {rate_hz:g} Hz"
    notes = []
    kept_rows = None  # table row of every kept sample once rows are dropped, for messages
    if bad_rows is not None:
        sample_time, values, kept_rows = _apply_nan_policy(
            table, sample_time, values, bad_rows, nan, notes)
    if sample_time.size < 2:
        raise DataError(f"{table.source}: at least two samples are needed, got {sample_time.size}")
    sample_time, values = _uniform_sampling(
        table, sample_time, values, _Where(table, time_label, kept_rows), resample, notes)
    _check_units(table, chosen)
    return Signals(
        source=table.source,
        digest=table.digest,
        time=sample_time,
        values=values,
        names={role: table.names[index] for role, index in chosen.items()},
        units={role: column_units[role].unit for role in chosen},
        warnings=tuple(notes),
        column_units=column_units,
        time_name=None if time_index is None else table.names[time_index],
        rate_hz=rate_hz if time_index is None else None,
    )


def _column_units(table: Table, chosen: dict, time_index: Optional[int], given: dict,
                  defaults: dict) -> dict:
    """role -> ColumnUnit of the time (when it is a column) and each chosen role."""
    if time_index is None and given.get("time"):
        raise UsageError(f"{table.source}: a time unit was given, but the log's time comes "
                         "from the sampling rate (a time unit is a time column's)",
                         setting="time_unit")
    indices = dict(chosen) if time_index is None else {"time": time_index, **chosen}
    defaults = {"time": ColumnUnit("s", "default"), **defaults}
    return {role: column_unit(table.source, table.names[index], table.units[index], role,
                              given.get(role), defaults.get(role))
            for role, index in indices.items()}


def _time_scale(table: Table, index: int, unit: ColumnUnit) -> float:
    """Seconds per unit of the time column, from its unit."""
    try:
        return unit.seconds_per
    except DataError as exc:
        raise DataError(f"{table.source}: column '{table.names[index]}': {exc}") from None


def _choose_columns(table: Table, selectors: dict, time: Optional[str],
                    rate_hz: Optional[float]):
    """(role -> column index, index of the time column or None when the rate makes the time)."""
    chosen = {role: table.find(selector, role) for role, selector in selectors.items()}
    time_index = None
    lowered = [name.lower() for name in table.names]
    if time is not None:
        time_index = table.find(time, "time")
        if rate_hz is not None:
            raise DataError(
                f"{table.source}: both a time column and a sampling rate were given")
    elif table.nested and rate_hz is None:
        time_index = _nested_time(table, chosen)
    elif "time" in lowered:
        if rate_hz is not None:
            raise DataError(f"{table.source}: the log has a 'time' column and a sampling rate "
                            "was given too: the rate is for logs without one")
        time_index = lowered.index("time")
    if time_index is None and rate_hz is None:
        raise DataError(f"{table.source}: no 'time' column", remedy="time_source")
    for role, index in chosen.items():
        if index == time_index:
            raise DataError(f"{table.source}: column '{table.names[index]}' cannot be both "
                            f"the time and the {role}")
    roles = list(chosen)
    for position, role in enumerate(roles):
        for other in roles[position + 1:]:
            if chosen[role] == chosen[other]:
                raise DataError(f"{table.source}: column '{table.names[chosen[role]]}' cannot "
                                f"be both the {role} and the {other}")
    return chosen, time_index


def _nested_time(table: Table, chosen: dict) -> Optional[int]:
    """The default time column of a nested table (groups, sheets): the one named ``time`` in
    the group of the first chosen column, else the only one of that name."""
    from msmatool.formats.logs.log_table import last_part

    times = [index for index, name in enumerate(table.names) if last_part(name).lower() == "time"]
    if chosen and len(times) > 1:
        first = table.names[next(iter(chosen.values()))]
        group = first[:len(first) - len(last_part(first))]
        times = [index for index in times if table.names[index][:len(group)] == group
                 and table.names[index][len(group):].lower() == "time"] or times
    return times[0] if len(times) == 1 else None


def _check_lengths(table: Table, checked: dict) -> None:
    """Refuse columns of different lengths (of different groups of a nested table)."""
    sizes = {role: table.columns[index].size for role, index in checked.items()}
    if len(set(sizes.values())) > 1:
        listing = ", ".join(f"'{table.names[checked[role]]}' {size}"
                            for role, size in sizes.items())
        raise DataError(f"{table.source}: the columns taken have different lengths "
                        f"({listing} rows): take them from one group")


def _non_finite_rows(table: Table, checked: dict, values: dict, nan: str):
    """Rows with a NaN or infinite value in any checked column (None if there is none).

    A non-finite time is always an error, a non-finite signal one unless the policy accepts it.
    """
    bad_rows, first = None, None  # first: (row, role, column index) of the earliest refusal
    for role, index in checked.items():
        finite = np.isfinite(values[role])
        if finite.all():
            continue
        bad = ~finite
        if np.isnan(values[role]).all():  # no --nan policy makes a signal of it
            raise DataError(f"{table.source}: column '{table.names[index]}' (the {role}) is "
                            "empty in every row")
        if nan == "error" or role == "time":
            row = int(np.argmax(bad))
            if first is None or row < first[0]:
                first = (row, role, index)
        bad_rows = bad if bad_rows is None else bad_rows | bad
    if first is not None:  # the one that comes first in the file
        row, role, index = first
        what = "empty or NaN" if np.isnan(values[role][row]) else "infinite"
        raise DataError(
            f"{table.source}: {table.where(row)}, column '{table.names[index]}': {what} value",
            remedy=None if role == "time" else "nan_policy",
        )
    return bad_rows


def _apply_nan_policy(table: Table, sample_time: np.ndarray, values: dict,
                      bad_rows: np.ndarray, nan: str, notes: list):
    """Drop or interpolate the ``bad_rows``: (time, values, kept table rows or None)."""
    count = int(bad_rows.sum())
    if nan == "drop":
        kept_rows = np.nonzero(~bad_rows)[0]
        values = {role: v[~bad_rows] for role, v in values.items()}
        notes.append(warned("nan_dropped", f"dropped {count} rows with NaN or infinite values"))
        return sample_time[~bad_rows], values, kept_rows
    if (~bad_rows).sum() < 2:
        raise DataError(f"{table.source}: fewer than two finite rows to interpolate from")
    filled = {}
    for role, v in values.items():
        finite = np.isfinite(v)
        v = v.copy()
        v[~finite] = np.interp(sample_time[~finite], sample_time[finite], v[finite])
        filled[role] = v
    notes.append(warned("nan_interpolated",
                        f"interpolated {count} rows with NaN or infinite values"))
    return sample_time, filled, None


@dataclass(frozen=True)
class _Where:
    """How a sample is named in a message: its table line or row, and the time it came from."""

    table: Table
    time_label: str
    kept_rows: Optional[np.ndarray]

    def __call__(self, sample: int) -> str:
        row = sample if self.kept_rows is None else int(self.kept_rows[sample])
        return f"{self.table.source}: {self.table.where(row)}, {self.time_label}"


def _uniform_sampling(table: Table, sample_time: np.ndarray, values: dict, where: _Where,
                      resample: bool, notes: list):
    """Check the time increases and is uniform; resample onto a uniform grid if asked to.

    Checked for a rate-made time too: dropped rows leave gaps in it.
    """
    steps = np.diff(sample_time)
    smallest, largest = float(steps.min()), float(steps.max())
    if smallest <= 0:
        sample = int(np.argmax(steps <= 0)) + 1
        raise DataError(
            f"{where(sample)}: time does not increase "
            f"({sample_time[sample - 1]:g} s, then {sample_time[sample]:g} s)"
        )
    mean_step = float(sample_time[-1] - sample_time[0]) / steps.size
    # max|step - mean| is reached at the smallest or the largest step (rounding is monotone)
    uniform = max(largest - mean_step, mean_step - smallest) <= 0.5 * UNIFORM_TOLERANCE * mean_step
    if uniform:
        return sample_time, values
    median = float(np.median(steps))
    deviation = np.abs(steps - median) > UNIFORM_TOLERANCE * median
    if not deviation.any():
        return sample_time, values
    if not resample:
        sample = int(np.argmax(deviation)) + 1
        after_drop = " after dropping rows" if where.kept_rows is not None else ""
        raise DataError(
            f"{where(sample)}: non-uniform sampling{after_drop} "
            f"(step {steps[sample - 1]:g} s, median {median:g} s)",
            remedy="resample",
        )
    # in Python floats: a span of 1e308 over a tiny step is infinitely many, not a warning
    grid_steps = (float(sample_time[-1]) - float(sample_time[0])) / median
    if not math.isfinite(grid_steps) or grid_steps + 1 > MAX_RESAMPLED * sample_time.size:
        made = ("infinitely many" if not math.isfinite(grid_steps) else
                f"{int(grid_steps) + 1:,}" if grid_steps < 1e12 else f"{grid_steps:.3g}")
        raise DataError(f"{table.source}: resampling {sample_time.size:,} samples at the median "
                        f"step {median:g} s would make {made}: the log's time has gaps far "
                        "larger than its steps (check the time column)")
    count = int(math.floor(grid_steps + 1e-9)) + 1
    grid = sample_time[0] + median * np.arange(count)
    values = {role: np.interp(grid, sample_time, v) for role, v in values.items()}
    notes.append(warned("resampled", f"resampled {sample_time.size} samples onto {count} at a "
                                      f"uniform {median:g} s"))
    return grid, values


#: resampling may make at most this many times as many samples as the log has
MAX_RESAMPLED = 10


def _check_units(table: Table, chosen: dict) -> None:
    """A unit in a chosen column's header must be a unit's text."""
    for role, index in chosen.items():
        header_unit = table.units[index]
        if header_unit and not is_header_unit(header_unit):
            # it would go into the model file, and every CSV written from it would break
            raise DataError(
                f"{table.source}: column '{table.names[index]}': its unit {header_unit!r} "
                f"cannot stand in the CSV headers msmatool writes (a {HEADER_UNIT_REFUSES}): "
                "rename it in the header")
