"""Exceptions shared by every layer; the CLI turns each into a one-line message and exit code.

A library message says what is wrong, never which command-line option would fix it: the
layers below the CLI do not know its flags. Where a setting would fix it, the error names
that setting by a ``remedy`` key (one of :data:`REMEDIES`) and the CLI appends the hint of
the option that sets it, when the command has one.
"""

from typing import Optional

#: the settings a remedy key names (what the CLI's hints are keyed on)
REMEDIES = (
    "nan_policy",   # accept NaN or infinite cells (drop or interpolate them)
    "resample",     # interpolate non-uniform sampling onto a uniform grid
    "time_source",  # name a time column or give a sampling rate
    "plant_bandwidth",  # give a plant's lambda* (or identify it from a step response)
    "plant_noise",  # give a plant's sensor noise
    "plant_limits",  # give a plant's input limits
    "run_size",  # record fewer steps of a simulation, or shorten it
    "temperature",  # give a temperature family its temperature (a column, or one value)
)


class MsmaError(Exception):
    """Base class: an error the user can act on (exit code 1 in the CLI).

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    remedy : str, optional
        One of :data:`REMEDIES`: the setting that would accept this input.
    """

    exit_code = 1

    def __init__(self, message: str, *, remedy: Optional[str] = None):
        if remedy is not None and remedy not in REMEDIES:
            raise ValueError(f"unknown remedy {remedy!r}")
        super().__init__(message)
        self.remedy = remedy


class DataError(MsmaError):
    """A log, trajectory or run file that cannot be used as it is."""


class TooFewSamplesError(DataError):
    """Fewer samples than a model of the asked orders has parameters."""


class ModelError(MsmaError):
    """Model parameters that break a structural rule (ordering, invertibility, schema)."""


class ConfigError(MsmaError):
    """Settings that are out of range or unknown."""


class UsageError(MsmaError):
    """Settings that contradict each other or the command's other arguments (exit code 2):
    raised by the workflows, where the CLI's own parsing cannot see the conflict."""

    exit_code = 2

    def __init__(self, message: str, *, setting: Optional[str] = None):
        super().__init__(message)
        self.setting = setting


class SolverError(MsmaError):
    """A numerical solve that failed or was infeasible (exit code 3)."""

    exit_code = 3
