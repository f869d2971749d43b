"""The settings every control workflow shares: gains, simulated actuator, scenario, run options,
merged once (command line over ``-c`` file over defaults, see settings.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional

from msmatool.errors import ConfigError
from msmatool.workflows.settings import configuration, resolve


@dataclass(frozen=True)
class RunOptions:
    """How a simulation is run and recorded.

    Attributes
    ----------
    seed : int
        Seed of the sensor noise (>= 0).
    record_every : int
        Record one step in this many (>= 1; replay needs every step).
    """

    seed: int = 0
    record_every: int = 1

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"the seed must be an integer >= 0, got {self.seed!r}")
        if (isinstance(self.record_every, bool) or not isinstance(self.record_every, int)
                or self.record_every < 1):
            raise ConfigError(f"record_every must be an integer >= 1, got {self.record_every}")


@dataclass(frozen=True)
class ControlOptions:
    """What the user gave a control command (None or empty: not given)."""

    scenario: Optional[str] = None
    gains: Mapping[str, float] = field(default_factory=dict)
    dt_s: Optional[float] = None
    duration_s: Optional[float] = None
    seed: Optional[int] = None
    record_every: Optional[int] = None


@dataclass(frozen=True)
class ControlSettings:
    """Resolved gains, simulated actuator, scenario and run options (all frozen dataclasses),
    and the merged configuration's ``[tune]`` section for ``tune``."""

    gains: object     # ControllerGains
    plant: object     # PlantSettings
    scenario: object  # Scenario
    run: RunOptions
    tune_section: Mapping = field(default_factory=dict)


def control_settings(config_path: Optional[str],
                     options: ControlOptions = ControlOptions()) -> ControlSettings:
    """Merge the options over the configuration file over the defaults.

    Raises
    ------
    ConfigError
        A refused value in the file.
    UsageError
        A refused option value (``setting`` names it: a gain's name, ``dt_s``, ...).
    """
    from msmatool.formats.config import controller_gains, plant_settings, scenario_settings

    merged = configuration(config_path, options.scenario)
    gains = resolve(lambda values: controller_gains({"controller": values}),
                    merged["controller"], {**dict(options.gains), "dt_s": options.dt_s})
    plant = resolve(lambda values: plant_settings({"plant": values}), merged["plant"])
    scenario = resolve(lambda values: scenario_settings({"scenario": values}),
                       merged["scenario"], {"duration_s": options.duration_s})
    run = resolve(lambda values: RunOptions(**values), merged["simulate"],
                  {"seed": options.seed, "record_every": options.record_every})
    return ControlSettings(gains=gains, plant=plant, scenario=scenario, run=run,
                           tune_section=dict(merged["tune"]))


def scenario_named(config_path: Optional[str], name: str):
    """The Scenario of a packaged preset (``steps`` or ``sines``) under the ``-c`` file."""
    from msmatool.formats.config import scenario_settings

    return scenario_settings(configuration(config_path, name))
