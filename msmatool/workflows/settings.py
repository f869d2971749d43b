"""The one merge of settings: command-line values over a ``-c`` file over the defaults.

The rule for who is at fault, used by every workflow:

- a value read from a file (the packaged defaults or the user's ``-c`` file) that its
  settings object refuses is a :class:`~msmatool.errors.ConfigError` (exit 1);
- a value given on the command line that its settings object refuses is a
  :class:`~msmatool.errors.UsageError` (exit 2) naming the setting, which the CLI turns into
  the option that set it.

The file's values are checked first, on their own, so a bad file is never blamed on a flag
(its message names the file and the section: the packaged defaults are valid, so a value
refused there is the file's); then the command-line values are applied one at a time, so the
first one that breaks a rule is the one named.
"""

from __future__ import annotations

from typing import Callable, Mapping, Optional, TypeVar

from msmatool.errors import ConfigError, UsageError
from msmatool.formats.config import load_config
from msmatool.formats.logs import is_number

Built = TypeVar("Built")


def from_file(build: Callable[[], Built], source: Optional[str], section: str) -> Built:
    """``build()`` of a section's values as the defaults and the ``-c`` file ``source`` make
    them; a ConfigError it raises names the file and the section (None: no file, the
    message as it is).

    Raises
    ------
    ConfigError
        ``source``: [``section``] and what was refused.
    """
    try:
        return build()
    except ConfigError as exc:
        if source is None:
            raise
        message = str(exc)
        for lead in (f"[{section}]: ", f"[{section}] ", f"{section} "):
            if message.startswith(lead):
                message = message[len(lead):]
                break
        raise ConfigError(f"{source}: [{section}] {message}") from None


def resolve(build: Callable[[dict], Built], file_values: Mapping,
            given: Optional[Mapping] = None, source: Optional[str] = None,
            section: str = "") -> Built:
    """``build(values)`` with the given (command-line) values over the file's.

    Parameters
    ----------
    build : callable
        Makes the settings object from a section's values; raises ConfigError on a bad value.
    file_values : mapping
        The section as the defaults and the ``-c`` file make it.
    given : mapping, optional
        setting name -> value from the command line; None values are not given.
    source, section : str, optional
        The ``-c`` file and the section's name, for the message of a refused file value
        (:func:`from_file`).

    Raises
    ------
    ConfigError
        The file's values alone are refused.
    UsageError
        A given value is refused (``setting`` names it).
    """
    values = dict(file_values)
    built = from_file(lambda: build(values), source, section)
    for key, value in (given or {}).items():
        if value is None:
            continue
        values[key] = value
        try:
            built = build(values)
        except ConfigError as exc:
            raise UsageError(str(exc), setting=key) from None
    return built


def configuration(config_path: Optional[str], scenario: Optional[str] = None) -> dict:
    """The merged configuration (defaults, a scenario preset, the ``-c`` file).

    An unknown scenario name was given on the command line: a UsageError naming ``scenario``.
    """
    from msmatool.formats.config import SCENARIO_FILES

    if scenario is not None and scenario not in SCENARIO_FILES:
        raise UsageError(f"unknown scenario '{scenario}' (choose from "
                         f"{', '.join(SCENARIO_FILES)})", setting="scenario")
    return load_config(config_path, scenario)


# ----------------------------------------------------------------------------- option texts
def number_list(text: Optional[str], setting: str) -> Optional[tuple]:
    """``"0,0.5,1"`` → (0.0, 0.5, 1.0); None stays None; a UsageError naming ``setting``."""
    if text is None:
        return None
    for entry in text.split(","):
        if not is_number(entry):
            raise UsageError(f"'{entry.strip()}' is not a number (expected e.g. 0,0.5,1)",
                             setting=setting)
    return tuple(float(entry) for entry in text.split(","))


def number_or_auto(text: Optional[str], setting: str, minimum: Optional[float] = None):
    """None for an absent value, ``"auto"`` for auto, else the finite number (>= minimum)."""
    import math

    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    if not is_number(text):
        raise UsageError(f"'{text}' is neither a number nor auto", setting=setting)
    value = float(text)
    if not math.isfinite(value) or (minimum is not None and value < minimum):
        raise UsageError(f"must be a finite number >= {minimum:g}, got {text}"
                         if minimum is not None else f"must be finite, got {text}",
                         setting=setting)
    return value


def bandwidth_choice(text: Optional[str], setting: str):
    """``--bandwidth-per-s`` (and the manifest column): None when absent, ``"none"``,
    ``"auto"``, or lambda* > 0 in 1/s."""
    import math

    if text is None:
        return None
    word = text.strip().lower()
    if word in ("none", "auto"):
        return word
    if not is_number(text) or not (math.isfinite(float(text)) and float(text) > 0):
        raise UsageError(f"must be a number of 1/s > 0, auto or none, got '{text}'",
                         setting=setting)
    return float(text)


def seconds(text: Optional[str], setting: str = "warmup_s") -> Optional[float]:
    """A number of seconds >= 0, or None for absent or ``auto``."""
    value = number_or_auto(text, setting, minimum=0.0)
    return None if value in (None, "auto") else value


def gain_overrides(assignments) -> dict:
    """``["alpha_per_s=120", ...]`` → {"alpha_per_s": 120.0, ...} (UsageError ``gain``)."""
    from msmatool.control.controller import ControllerGains
    from msmatool.formats.config import ALIASES

    known = list(ControllerGains.__dataclass_fields__)
    out = {}
    for assignment in assignments or []:
        name, _, text = assignment.partition("=")
        name = ALIASES["controller"].get(name.strip(), name.strip())
        if name not in known:
            raise UsageError(f"unknown gain '{name}' (known: {', '.join(known)})", setting="gain")
        if not is_number(text):
            raise UsageError(f"'{assignment}' is not NAME=NUMBER", setting="gain")
        out[name] = float(text)
    return out
