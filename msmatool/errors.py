"""Exceptions shared by every layer; the CLI turns each into a one-line message and exit code."""


class MsmaError(Exception):
    """Base class: an error the user can act on (exit code 1 in the CLI)."""

    exit_code = 1


class DataError(MsmaError):
    """A log, trajectory or run file that cannot be used as it is."""


class TooFewSamplesError(DataError):
    """Fewer samples than a model of the asked orders has parameters."""


class ModelError(MsmaError):
    """Model parameters that break a structural rule (ordering, invertibility, schema)."""


class ConfigError(MsmaError):
    """Settings that are out of range or unknown."""


class SolverError(MsmaError):
    """A numerical solve that failed or was infeasible (exit code 3)."""

    exit_code = 3
