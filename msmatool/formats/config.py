"""TOML configuration files: the packaged defaults, a user's ``-c`` file, and their merge.

Every section and key is checked against the defaults, so a misspelt key is an error and not a
silently ignored setting.
"""

from __future__ import annotations

import functools
import tomllib
from importlib import resources
from pathlib import Path
from typing import Optional

from msmatool.errors import ConfigError


def default_config() -> dict:
    """The packaged ``configs/default.toml`` as a dict of sections."""
    return _packaged("default.toml")


_OPTIONAL_KEYS = {
    "identify": {"play_thresholds", "deadzone_thresholds"},
    # absolute values in output units, which replace the fractions of the range when given
    "scenario": {"levels_um", "offset_um", "amplitudes_um", "band_um"},
    # the controller's input limits; without them, the plant's (or the model's identified range);
    # lambda_hat(0); without it, the plant's given lambda* or the model's (control.py)
    "controller": {"input_min", "input_max", "lambda_initial_per_s"},
}
#: sections a file may add that the defaults do not have, with their keys (all strings):
#: ``[tuned]``, which ``tune`` writes into a gains file, says what the gains were tuned for
OPTIONAL_SECTIONS = {
    "tuned": ("model", "model_sha256", "plant", "plant_sha256", "input_unit", "output_unit"),
}
#: former names still read (a section's key -> its name now)
ALIASES = {"controller": {"current_min_a": "input_min", "current_max_a": "input_max"}}
#: [scenario] fractions of the plant's output range, and the absolute key that replaces each
_FRACTION_KEYS = {"levels": "levels_um", "offset": "offset_um", "amplitudes": "amplitudes_um",
                  "band": "band_um"}
#: [plant] keys of the temperature drift assumed for a plant that is a single model
DRIFT_KEYS = ("offset_per_kelvin_fraction", "gain_per_kelvin")
#: [plant] key of the temperature sensor's noise (what a family's controller reads)
TEMPERATURE_NOISE_KEY = "temperature_noise_rms_c"


SCENARIO_FILES = {"steps": "scenario1_steps.toml", "sines": "scenario2_sines.toml"}


def _packaged(name: str) -> dict:
    """A packaged TOML file, parsed once per process (a batch resolves every log's settings
    from it): each caller gets its own copy to merge into."""
    import copy

    return copy.deepcopy(_parsed_packaged(name))


@functools.lru_cache(maxsize=None)
def _parsed_packaged(name: str) -> dict:
    text = resources.files("msmatool.configs").joinpath(name).read_text("utf-8")
    return tomllib.loads(text)


def load_config(path: Optional[str], scenario: Optional[str] = None) -> dict:
    """Defaults, overridden by a packaged scenario preset (``steps`` or ``sines``), then by the
    file at ``path`` (if any). The preset's ``kind`` stays: a file can tune a chosen scenario's
    durations and levels, not turn it into the other one.

    Raises
    ------
    ConfigError
        Missing or malformed file, unknown section or key, or a value of the wrong type.
    """
    merged = {section: dict(values) for section, values in default_config().items()}
    if scenario is not None:
        if scenario not in SCENARIO_FILES:
            raise ConfigError(
                f"unknown scenario '{scenario}' (choose from {', '.join(SCENARIO_FILES)})"
            )
        for section, values in _packaged(SCENARIO_FILES[scenario]).items():
            merged[section].update(values)
    if path is not None:
        _merge_file(merged, path)
    if scenario is not None:
        merged["scenario"]["kind"] = scenario
    return merged


def _merge_file(merged: dict, path: str) -> None:
    file = Path(path)
    if file.is_dir():
        raise ConfigError(f"{path}: is a directory, not a configuration file")
    if not file.is_file():
        raise ConfigError(f"{path}: no such configuration file")
    try:
        user = tomllib.loads(file.read_text("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a valid TOML file ({exc})") from None
    for section, values in user.items():
        if isinstance(values, dict) and section in ALIASES:
            values = {ALIASES[section].get(key, key): value for key, value in values.items()}
        if section not in merged and section not in OPTIONAL_SECTIONS:
            known = sorted(set(merged) | set(OPTIONAL_SECTIONS))
            raise ConfigError(f"{path}: unknown section [{section}] (known: {', '.join(known)})")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: '{section}' must be a [section]")
        if section in OPTIONAL_SECTIONS:
            merged[section] = _optional_section(path, section, values)
            continue
        allowed = set(merged[section]) | _OPTIONAL_KEYS.get(section, set())
        for key, value in values.items():
            if key not in allowed:
                raise ConfigError(
                    f"{path}: unknown key '{key}' in [{section}] (known: {', '.join(sorted(allowed))})"
                )
            default = merged[section].get(key)
            if default is not None and not _same_kind(default, value):
                raise ConfigError(
                    f"{path}: [{section}] {key} = {value!r} has the wrong type "
                    f"(expected a value like {default!r})"
                )
            if isinstance(default, dict) and isinstance(value, dict):
                merged[section][key] = {**default, **value}  # a sub-table overrides key by key
            else:
                merged[section][key] = value


def _optional_section(path: str, section: str, values) -> dict:
    keys = OPTIONAL_SECTIONS[section]
    unknown = sorted(set(values) - set(keys))
    if unknown:
        raise ConfigError(f"{path}: unknown key '{unknown[0]}' in [{section}] (known: "
                          f"{', '.join(sorted(keys))})")
    missing = [key for key in keys if key not in values]
    if missing:
        raise ConfigError(f"{path}: [{section}] lacks {', '.join(missing)}")
    for key, value in values.items():
        if not isinstance(value, str):
            raise ConfigError(f"{path}: [{section}] {key} = {value!r} has the wrong type "
                              "(expected a string)")
    return dict(values)


def _same_kind(default, value) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, str):
        # "auto" defaults accept a number too
        return isinstance(value, (str, int, float))
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    return isinstance(value, type(default))


def _auto_or_number(value, key: str):
    if isinstance(value, str):
        if value.strip().lower() == "auto":
            return None
        try:
            return float(value)
        except ValueError:
            raise ConfigError(f"[identify] {key} must be \"auto\" or a number, got {value!r}") from None
    return float(value)


def _lag_setting(value):
    """``bandwidth_per_s``: "none" -> None, "auto" -> "auto", else the number (1/s)."""
    if isinstance(value, str):
        word = value.strip().lower()
        if word in ("none", "auto"):
            return None if word == "none" else "auto"
        raise ConfigError(f"[identify] bandwidth_per_s must be \"none\", \"auto\" or a "
                          f"number of 1/s, got {value!r}")
    return value


def identification_settings(section: dict):
    """IdentificationSettings from a merged ``[identify]`` section."""
    from msmatool.hysteresis.identification import IdentificationSettings

    values = dict(section)
    values["input_offset"] = _auto_or_number(values.get("input_offset", "auto"), "input_offset")
    values["warmup_s"] = _auto_or_number(values.get("warmup_s", "auto"), "warmup_s")
    values["bandwidth_per_s"] = _lag_setting(values.get("bandwidth_per_s", "none"))
    try:
        return IdentificationSettings(**values)
    except TypeError as exc:
        raise ConfigError(f"[identify]: {exc}") from None


def order_bounds(section: dict):
    """(play orders, dead-zone orders, penalty) from the merged ``[orders]`` section."""
    ranges = []
    for key in ("play", "deadzone"):
        bounds = section[key]
        if (not isinstance(bounds, list) or len(bounds) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in bounds)
                or bounds[0] < (1 if key == "play" else 0)):
            raise ConfigError(f"[orders] {key} must be two integers [from, to] with from >= "
                              f"{1 if key == 'play' else 0}, got {bounds!r}")
        ranges.append(range(bounds[0], bounds[1] + 1))
    penalty = section["penalty"]
    if isinstance(penalty, bool) or not isinstance(penalty, (int, float)) or penalty < 0:
        raise ConfigError(f"[orders] penalty must be a number >= 0, got {penalty!r}")
    return ranges[0], ranges[1], float(penalty)


def _build(section_name: str, cls, section: dict):
    try:
        return cls(**section)
    except TypeError as exc:
        raise ConfigError(f"[{section_name}]: {exc}") from None


def controller_gains(configuration: dict):
    """ControllerGains from the merged ``[controller]`` section."""
    from msmatool.control.controller import ControllerGains

    return _build("controller", ControllerGains, configuration["controller"])


def plant_settings(configuration: dict):
    """PlantSettings (the synthetic actuator) from the merged ``[plant]`` section."""
    from msmatool.control.synthetic_plant import PlantSettings

    section = {k: v for k, v in configuration["plant"].items()
               if k not in DRIFT_KEYS and k != TEMPERATURE_NOISE_KEY}
    return _build("plant", PlantSettings, section)


def temperature_noise(configuration: dict) -> float:
    """The temperature sensor's noise rms, °C, from ``[plant] temperature_noise_rms_c``: a
    temperature family's controller reads the true temperature plus white noise of it.

    Raises
    ------
    ConfigError
        Not a finite number >= 0.
    """
    import math

    value = configuration["plant"][TEMPERATURE_NOISE_KEY]
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0:
        raise ConfigError(f"[plant] {TEMPERATURE_NOISE_KEY} must be a finite number >= 0 "
                          f"(degrees C rms), got {value!r}")
    return float(value)


def temperature_drift(configuration: dict):
    """TemperatureDrift of a plant that is a single model, from ``[plant]`` (its drift keys)
    and ``[scenario]`` (the room temperature the model was identified at)."""
    from msmatool.control.model_plant import TemperatureDrift

    section = {k: configuration["plant"][k] for k in DRIFT_KEYS if k in configuration["plant"]}
    section["room_temperature_c"] = configuration["scenario"]["room_temperature_c"]
    return _build("plant", TemperatureDrift, section)


def scenario_settings(configuration: dict):
    """Scenario from the merged ``[scenario]`` section: an absolute value (``levels_um``, ...)
    replaces the fraction of the range it stands for (``levels``, ...)."""
    from msmatool.control.scenarios import Scenario

    section = dict(configuration["scenario"])
    for fraction, absolute in _FRACTION_KEYS.items():
        if absolute in section:
            section.pop(fraction, None)
    return _build("scenario", Scenario, section)


def tune_settings(configuration: dict, budget=None, seed=None, jobs=None):
    """TuneSettings from the merged ``[tune]`` section (flags given override it)."""
    from msmatool.control.gain_search import TuneSettings

    section = {k: v for k, v in configuration["tune"].items() if k != "scenarios"}
    for key, value in (("budget", budget), ("seed", seed), ("jobs", jobs)):
        if value is not None:
            section[key] = value
    return _build("tune", TuneSettings, section)


def gains_toml(gains, note: dict, tuned: Optional[dict] = None) -> str:
    """A ``[controller]`` TOML section of every gain, which ``simulate -c`` accepts, and the
    ``[tuned]`` section (keys of :data:`OPTIONAL_SECTIONS`) that says what they were tuned for.

    ``note`` (cost, scenarios, ...) goes into comments at the top.
    """
    from dataclasses import asdict

    lines = ["# Controller gains tuned by msmatool tune."]
    lines += [f"# {key}: {_one_line(str(value))}" for key, value in note.items()]
    lines += ["", "[controller]"]
    for key, value in asdict(gains).items():
        lines.append(f"{key} = {float(value)!r}")
    if tuned is not None:
        lines += ["", "# what these gains were tuned for: simulate, replay and export-c check it",
                  "[tuned]"]
        lines += [f"{key} = {toml_string(str(tuned[key]))}" for key in OPTIONAL_SECTIONS["tuned"]]
    return "\n".join(lines) + "\n"


def _utf8(text: str) -> str:
    # a file name that was not UTF-8 reaches Python with lone surrogates: "?" for each
    return text.encode("utf-8", "replace").decode("utf-8")


def _one_line(text: str) -> str:
    """Text for a TOML comment: UTF-8, no line breaks or other control characters."""
    return "".join(c if c.isprintable() else " " for c in _utf8(text))


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters (U+007F
    too) escaped, everything else as UTF-8 (which a TOML file is)."""
    escaped = []
    for character in _utf8(text):
        if character in '"\\':
            escaped.append("\\" + character)
        elif ord(character) < 0x20 or ord(character) == 0x7F:
            escaped.append(f"\\u{ord(character):04X}")
        else:
            escaped.append(character)
    return '"' + "".join(escaped) + '"'
