"""What a report is made of: identified models (with their logs) and runs, each checked.

A model comes with the log it is compared with; each entry is checked when it is built, so the
rest of the report can trust them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from msmatool.control.simulation import RUN_COLUMN_ALIASES, RunResult
from msmatool.errors import DataError
from msmatool.formats.modelfile import ModelDocument

__all__ = ["REQUIRED_RUN_COLUMNS", "ModelEntry", "RunEntry", "finite_signal", "sample_times"]

#: columns every run needs (besides its time)
REQUIRED_RUN_COLUMNS = ("reference", "desired", "position", "input")


def finite_signal(values, what: str, size: Optional[int] = None) -> np.ndarray:
    """A read-only finite 1-D float64 copy of ``values``.

    Parameters
    ----------
    values : array-like
    what : str
        How the messages name it (e.g. ``run 'r.csv': column 'position'``).
    size : int, optional
        The length it must have (the time's).

    Returns
    -------
    (n,) float64 array, read-only

    Raises
    ------
    DataError
        Not numeric, not 1-D, not ``size`` long, or not finite (naming the first bad sample).
    """
    try:
        array = np.array(values, dtype=np.float64, copy=True)
    except (TypeError, ValueError):
        raise DataError(f"{what} is not numeric") from None
    if array.ndim != 1:
        raise DataError(f"{what} must be 1-D, got shape {array.shape}")
    if size is not None and array.size != size:
        raise DataError(f"{what} has {array.size} samples, the time {size}")
    if not np.all(np.isfinite(array)):
        index = int(np.argmax(~np.isfinite(array)))
        raise DataError(f"{what} is not finite at sample {index} ({array[index]})")
    array.setflags(write=False)
    return array


def sample_times(values, what: str) -> np.ndarray:
    """:func:`finite_signal` of at least two strictly increasing samples (s).

    Raises
    ------
    DataError
        Fewer than two samples, or a sample not after the previous one.
    """
    time = finite_signal(values, what)
    if time.size < 2:
        raise DataError(f"{what} needs at least two samples, got {time.size}")
    steps = np.diff(time)
    if np.any(steps <= 0):
        index = int(np.argmax(steps <= 0)) + 1
        raise DataError(f"{what} is not strictly increasing at sample {index} "
                        f"({time[index - 1]} then {time[index]})")
    return time


@dataclass(frozen=True, eq=False)
class ModelEntry:
    """An identified model, optionally with a log to compare it against.

    Attributes
    ----------
    name : str
        How the report names it (e.g. the model file's name).
    document : ModelDocument
    time, current, displacement : (n,) arrays, optional
        The log (s, input units, output units): all three or none.
    log_name : str, optional
        The log's file name: the captions name it, and the identification table gives the
        model's metrics on it unless ``log_sha256`` shows it is the identification log.
    log_sha256 : str, optional
        The SHA-256 of the log's bytes, compared with the model's provenance.

    Raises
    ------
    DataError
        Only part of the log is given, or it is not three finite signals of one length with a
        strictly increasing time.
    """

    name: str
    document: ModelDocument
    time: Optional[np.ndarray] = None
    current: Optional[np.ndarray] = None
    displacement: Optional[np.ndarray] = None
    log_name: Optional[str] = None
    log_sha256: Optional[str] = None

    def __post_init__(self):
        if not isinstance(self.document, ModelDocument):
            raise DataError(f"model {self.name!r}: document must be a ModelDocument, got "
                            f"{type(self.document).__name__}")
        log = {"time": self.time, "current": self.current, "displacement": self.displacement}
        given = [key for key, value in log.items() if value is not None]
        if given and len(given) != 3:
            missing = [key for key in log if key not in given]
            raise DataError(f"model {self.name!r}: a log needs time, current and displacement "
                            f"together; {', '.join(missing)} missing")
        if given:
            time = sample_times(self.time, f"model {self.name!r}: the log's time")
            object.__setattr__(self, "time", time)
            for key in ("current", "displacement"):
                object.__setattr__(self, key, finite_signal(
                    log[key], f"model {self.name!r}: the log's {key}", time.size))

    @property
    def has_log(self) -> bool:
        """True when the entry carries a log."""
        return self.time is not None

    @property
    def log_is_identification_log(self) -> Optional[bool]:
        """Whether the log is (one of) the model's identification log(s), by the SHA-256 its
        provenance records; None where either SHA-256 is unknown."""
        if not self.has_log or self.log_sha256 is None:
            return None
        recorded = self.document.provenance.get("input_sha256")
        if isinstance(recorded, str):
            return recorded == self.log_sha256
        if isinstance(recorded, (list, tuple)) and recorded:
            return self.log_sha256 in recorded
        return None


@dataclass(frozen=True, eq=False)
class RunEntry:
    """A simulated or recorded run: a run CSV as columns.

    Attributes
    ----------
    name : str
    time : (n,) array, s
    columns : dict name -> (n,) array
        At least ``reference``, ``desired``, ``position`` and ``input`` (the commanded current
        or voltage; ``current``, its name before msmatool 0.2, is read as it); the report also uses
        ``position_true``, ``temperature``, ``sigma_hat``, ``lambda_hat``, ``b_L``, ``b_U``,
        ``p_hat_*`` and ``w_hat_*`` where present
        (:data:`msmatool.control.simulation.BASE_COLUMNS`).
    adapted : bool, optional
        Whether the run's estimates adapted, as its CSV's preamble (or the simulation's
        settings) records it: False is the fixed compensator, whose estimates may still move
        (a temperature family's follow the measured temperature). None: not recorded, the
        report infers it (constant estimates are the fixed compensator's).
    model_sha256 : str, optional
        The SHA-256 of the controller's model file: only runs of one model are compared as
        adaptive against fixed.

    Raises
    ------
    DataError
        A required column is missing or not finite, a column is not numeric or not as long as
        the time, or the time is not strictly increasing.
    """

    name: str
    time: np.ndarray
    columns: dict
    adapted: Optional[bool] = None
    model_sha256: Optional[str] = None

    def __post_init__(self):
        if self.adapted is not None and not isinstance(self.adapted, bool):
            raise DataError(f"run {self.name!r}: adapted must be True, False or None, got "
                            f"{self.adapted!r}")
        time = sample_times(self.time, f"run {self.name!r}: time")
        try:
            names = list(self.columns)
        except TypeError:
            raise DataError(f"run {self.name!r}: columns must map names to arrays") from None
        renamed = {old: new for old, new in RUN_COLUMN_ALIASES.items()
                   if old in names and new not in names}
        names = [renamed.get(name, name) for name in names]
        source = {renamed.get(name, name): name for name in self.columns}
        missing = [name for name in REQUIRED_RUN_COLUMNS if name not in names]
        if missing:
            present = ", ".join(map(str, names)) or "none"
            raise DataError(
                f"run {self.name!r}: no {', '.join(repr(m) for m in missing)} column (a run "
                f"needs {', '.join(REQUIRED_RUN_COLUMNS)}; it has {present})"
            )
        columns = {}
        for name in names:
            values = np.array(self.columns[source[name]], copy=True)
            what = f"run {self.name!r}: column {name!r}"
            if values.dtype.kind not in "biuf":
                raise DataError(f"{what} is not numeric")
            values = values.astype(np.float64)
            if values.shape != time.shape:
                raise DataError(f"{what} has shape {values.shape}, the time ({time.size},)")
            if name in REQUIRED_RUN_COLUMNS:
                values = finite_signal(values, what)
            values.setflags(write=False)
            columns[str(name)] = values
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "columns", columns)

    @classmethod
    def from_table(cls, name: str, table) -> "RunEntry":
        """A run from a table holding a ``time`` column and the run's columns.

        Parameters
        ----------
        name : str
        table : mapping name -> array, or a pandas DataFrame
            E.g. ``pandas.read_csv("run.csv", comment="#")`` (a run CSV starts with a comment);
            names may carry their units, as a run CSV's header has them (``time [s]``).

        Returns
        -------
        RunEntry
        """
        from msmatool.formats.logs import split_name_unit

        headers = [str(column) for column in table]
        names = [split_name_unit(header)[0] for header in headers]
        if "time" not in names:
            raise DataError(f"run {name!r}: no 'time' column (it has "
                            f"{', '.join(headers) or 'none'})")
        if len(set(names)) < len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise DataError(f"run {name!r}: column {twice[0]!r} is given twice")
        columns = {column: np.asarray(table[header]) for column, header in zip(names, headers)}
        time = columns.pop("time")
        return cls(name=name, time=time, columns=columns)

    @classmethod
    def from_result(cls, name: str, result: RunResult,
                    model_sha256: Optional[str] = None) -> "RunEntry":
        """A run from :func:`msmatool.control.simulation.simulate` or ``replay`` (whether it
        adapted from its settings), of the model file whose SHA-256 is ``model_sha256``."""
        adapt = result.settings.get("adapt")
        return cls(name=name, time=result.time, columns=dict(result.columns),
                   adapted=None if adapt is None else bool(adapt), model_sha256=model_sha256)
