"""The settings every control workflow shares: gains, simulated actuator, scenario, run options,
merged once (command line over ``-c`` file over defaults, see settings.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional

from msmatool.errors import ConfigError, DataError, UsageError
from msmatool.units import same_unit
from msmatool.warning_texts import warned
from msmatool.workflows.inputs import load_model, model_lambda, model_sha256
from msmatool.workflows.settings import configuration, from_file, resolve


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
class PlantSpec:
    """Which actuator the controller runs on.

    Attributes
    ----------
    source : str, optional
        ``synthetic`` (the demo's simulated MSMA actuator), a model file's path, or None: the
        controller's own model file (the optimistic case).
    bandwidth_per_s : float, optional
        λ*, where the model file has no dynamics block (or to override it), 1/s.
    noise_rms : float, optional
        Sensor noise (output units rms) instead of the one the model file's fit block holds.
    input_limits : (float, float), optional
        Input limits instead of the input range of the model's identification log.
    """

    source: Optional[str] = None
    bandwidth_per_s: Optional[float] = None
    noise_rms: Optional[float] = None
    input_limits: Optional[tuple] = None

    def __post_init__(self):
        import math

        for setting, value, floor in (("bandwidth_per_s", self.bandwidth_per_s, "> 0"),
                                      ("noise_rms", self.noise_rms, ">= 0")):
            if value is not None and not (math.isfinite(value)
                                          and (value > 0 if floor == "> 0" else value >= 0)):
                raise UsageError(f"must be a finite number {floor}, got {value:g}",
                                 setting=setting)
        if self.input_limits is not None:
            low, high = self.input_limits
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise UsageError(f"the input limits leave no room: {low:g} >= {high:g}"
                                 if low >= high else "the input limits must be finite",
                                 setting="input_limits")


@dataclass(frozen=True)
class ControlOptions:
    """What the user gave a control command (None or empty: not given)."""

    plant: PlantSpec = PlantSpec()
    scenario: Optional[str] = None
    gains: Mapping[str, float] = field(default_factory=dict)
    dt_s: Optional[float] = None
    duration_s: Optional[float] = None
    seed: Optional[int] = None
    record_every: Optional[int] = None


@dataclass(frozen=True)
class TunedFor:
    """What the gains of a file written by ``tune`` were tuned for (its ``[tuned]`` section):
    the controller model, the plant (its file's SHA-256, the model's for the model's own
    optimistic plant, ``-`` for the synthetic actuator) and the actuator's units."""

    config_path: str
    model: str
    model_sha256: str
    plant: str
    plant_sha256: str
    input_unit: str
    output_unit: str

    def check(self, controller, controller_name: str, controller_sha256: str,
              plant=None, plant_sha256: Optional[str] = None) -> tuple:
        """Warnings where the gains are used for another model or plant than they were tuned
        for (their input limits are that actuator's).

        Raises
        ------
        DataError
            The controller model's units are not the ones the gains were tuned in: neither the
            gains nor the input limits carry over.
        """
        units = (controller.units["input"], controller.units["output"])
        if not (same_unit(units[0], self.input_unit) and same_unit(units[1], self.output_unit)):
            raise DataError(
                f"{self.config_path}: its gains were tuned for {self.model} on {self.plant}, "
                f"an actuator with its input in {self.input_unit} and its output in "
                f"{self.output_unit}; {controller_name} has them in {units[0]} and {units[1]}: "
                "neither the gains nor the input limits carry over (tune again for it)")
        warnings = []
        if controller_sha256 != self.model_sha256:
            warnings.append(warned(
                "gains_other_model", f"{self.config_path} was tuned for the model "
                f"{self.model}, not {controller_name}, so its gains and input limits are that "
                "model's"))
        if plant is not None:  # its file's SHA-256 (plant_sha256), else its name: synthetic
            tuned = self.plant_sha256 if self.plant_sha256 != "-" else self.plant
            if (plant_sha256 or plant.name) != tuned:
                warnings.append(warned("gains_other_plant", f"{self.config_path} was tuned on "
                                       f"the plant {self.plant}; this run's plant is "
                                       f"{plant.name}"))
        return tuple(warnings)


def tuned_for(configuration: dict, config_path: Optional[str]) -> Optional[TunedFor]:
    """The ``[tuned]`` section of a merged configuration, if its file had one."""
    section = configuration.get("tuned")
    return None if section is None else TunedFor(config_path=str(config_path), **section)


def controller_gains_for(settings: "ControlSettings", document, plant_limits=None,
                         recorded_lambda: Optional[float] = None):
    """The gains for a controller that runs no plant (``export-c``, an open-loop replay): the
    input limits given, else ``plant_limits`` (the plant a run was recorded on), else the
    model's identified input range; lambda_hat(0) by :func:`initial_lambda` (``recorded_lambda``:
    a replayed run's)."""
    from dataclasses import replace

    gains = with_initial_lambda(settings.gains, settings, document, recorded_lambda,
                                plant_given=False)
    if settings.limits_given:
        return gains
    limits = plant_limits if plant_limits is not None else document.fit.input_range
    if limits is not None:
        gains = replace(gains, input_min=limits[0], input_max=limits[1])
    return gains


def plant_input_limits(settings: "ControlSettings", controller,
                       controller_name: str) -> Optional[tuple]:
    """The input limits of the plant ``settings.plant_spec`` names, without building it (a
    plant needs λ* and noise; its limits need neither): ``--current-limits``, the synthetic
    actuator's, or the identified input range of the plant's model file (the controller
    model's without ``--plant``). The plant's units are checked against the controller's, as
    :func:`resolve_plant` checks them."""
    spec = settings.plant_spec
    if spec.source == "synthetic":  # plant_for's refusals of model-file options, then it
        plant, _ = plant_for(settings, controller, controller_name)
        require_plant_units(plant.name, plant.units, controller, controller_name)
        return tuple(plant.input_limits)
    document = controller if spec.source is None else load_model(spec.source)
    if spec.source is not None:
        require_plant_units(spec.source, document.units, controller, controller_name)
    if spec.input_limits is not None:
        return tuple(spec.input_limits)
    return None if document.fit.input_range is None else tuple(document.fit.input_range)


@dataclass(frozen=True)
class ControlSettings:
    """Resolved gains, simulated actuator, scenario and run options (all frozen dataclasses),
    and the merged configuration's ``[tune]`` section for ``tune``."""

    gains: object     # ControllerGains
    plant: object     # PlantSettings of the synthetic actuator
    scenario: object  # Scenario
    run: RunOptions
    tune_section: Mapping = field(default_factory=dict)
    plant_spec: PlantSpec = PlantSpec()
    drift: object = None  # TemperatureDrift assumed for a plant that is one model
    limits_given: bool = False  # the controller's input limits were set (else the plant's)
    config_paths: tuple = ()  # the -c file read (an input no output may overwrite)
    #: [plant] temperature_noise_rms_c: the temperature sensor a family's controller reads, °C
    temperature_noise_rms_c: float = 0.2
    tuned_for: Optional[TunedFor] = None  # the -c file's [tuned] section (a gains file)
    #: [controller] lambda_initial_per_s was set (by the -c file or a gain option): it wins
    lambda_initial_given: bool = False

    def tuned_warnings(self, controller, controller_name: str, controller_sha256: str,
                       plant=None) -> tuple:
        """:meth:`TunedFor.check` of the ``-c`` gains file, if it has a ``[tuned]`` section,
        for this controller model (and the plant, when one is simulated)."""
        if self.tuned_for is None:
            return ()
        plant_sha256 = None if plant is None else plant_file_sha256(self, plant,
                                                                    controller_sha256)
        return self.tuned_for.check(controller, controller_name, controller_sha256, plant,
                                    plant_sha256)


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
    from msmatool.formats.config import (
        controller_gains, plant_settings, scenario_settings, temperature_drift,
        temperature_noise,
    )

    merged = configuration(config_path, options.scenario)
    given = dict(options.gains)
    if options.dt_s is not None:
        given["dt_s"] = options.dt_s
    gains = resolve(lambda values: controller_gains({"controller": values}),
                    merged["controller"], given, config_path, "controller")
    plant = resolve(lambda values: plant_settings({"plant": values}), merged["plant"],
                    source=config_path, section="plant")
    scenario = resolve(lambda values: scenario_settings({"scenario": values}),
                       merged["scenario"], {"duration_s": options.duration_s}, config_path,
                       "scenario")
    run = resolve(lambda values: RunOptions(**values), merged["simulate"],
                  {"seed": options.seed, "record_every": options.record_every}, config_path,
                  "simulate")
    drift = from_file(lambda: temperature_drift(merged), config_path, "plant")
    noise = from_file(lambda: temperature_noise(merged), config_path, "plant")
    limits = ("input_min", "input_max")
    limits_given = any(key in merged["controller"] or key in options.gains for key in limits)
    lambda_given = any("lambda_initial_per_s" in values
                       for values in (merged["controller"], options.gains))
    return ControlSettings(gains=gains, plant=plant, scenario=scenario, run=run,
                           tune_section=dict(merged["tune"]), plant_spec=options.plant,
                           drift=drift, limits_given=limits_given,
                           config_paths=() if config_path is None else (config_path,),
                           temperature_noise_rms_c=noise,
                           tuned_for=tuned_for(merged, config_path),
                           lambda_initial_given=lambda_given)


def initial_lambda(settings: ControlSettings, document, recorded: Optional[float] = None,
                   plant_given: bool = True) -> tuple:
    """lambda_hat(0), the controller's initial estimate of lambda*, and where it comes from.

    In this order: ``[controller] lambda_initial_per_s`` when the ``-c`` file (or a gain
    option) sets it; the plant's lambda* when it is given (``plant_spec.bandwidth_per_s``,
    unless ``plant_given`` is False: no plant is simulated); ``recorded``, the lambda_hat a
    replayed run recorded at its first sample; the model file's dynamics block; the default
    (200 1/s).

    Returns
    -------
    value : float
        1/s.
    source : str
        Words for a message.

    Raises
    ------
    ConfigError
        The value is below ``lambda_min_per_s`` (a UsageError where it is the given lambda*).
    """
    gains = settings.gains
    if settings.lambda_initial_given:
        value, source = gains.lambda_initial_per_s, "the configuration's lambda_initial_per_s"
    elif plant_given and settings.plant_spec.bandwidth_per_s is not None:
        value, source = settings.plant_spec.bandwidth_per_s, "the plant's given lambda*"
    elif recorded is not None:
        value, source = recorded, "the lambda_hat the run recorded at its start"
    elif model_lambda(document) is not None:
        value, source = model_lambda(document), "the model file's dynamics block"
    else:
        value, source = gains.lambda_initial_per_s, "the default lambda_initial_per_s"
    if not value >= gains.lambda_min_per_s:
        message = (f"lambda_hat(0) = {value:g} 1/s ({source}) is below the controller's "
                   f"lambda_min_per_s = {gains.lambda_min_per_s:g} 1/s: lower lambda_min_per_s "
                   "or set lambda_initial_per_s")
        if source == "the plant's given lambda*":
            raise UsageError(message, setting="bandwidth_per_s")
        raise ConfigError(message)
    return float(value), source


def with_initial_lambda(gains, settings: ControlSettings, document,
                        recorded: Optional[float] = None, plant_given: bool = True):
    """``gains`` with ``lambda_initial_per_s`` set to :func:`initial_lambda`'s value."""
    from dataclasses import replace

    value, _ = initial_lambda(settings, document, recorded, plant_given)
    return replace(gains, lambda_initial_per_s=value)


@dataclass(frozen=True, eq=False)
class ResolvedPlant:
    """The plant a run uses, the controller gains for it, and what the user should know."""

    plant: object  # SimulatedActuator or ModelPlant
    gains: object  # ControllerGains with the plant's input limits unless they were given
    notes: tuple
    warnings: tuple = ()  # gains tuned for another model or plant


def resolve_plant(settings: ControlSettings, controller, controller_name: str,
                  controller_sha256: str, recorded_lambda: Optional[float] = None
                  ) -> ResolvedPlant:
    """Build the plant of ``settings.plant_spec`` for the controller's model document; the
    gains' lambda_hat(0) by :func:`initial_lambda` (``recorded_lambda``: a re-run record's).

    Raises
    ------
    DataError
        The plant and the controller model disagree in units, the gains file was tuned for
        other units, or the plant's model file lacks what a plant needs (λ*, noise, input
        limits) and no option gives it.
    UsageError
        Plant options given for the synthetic plant.
    """
    from dataclasses import replace

    plant, notes = plant_for(settings, controller, controller_name)
    require_plant_units(plant.name, plant.units, controller, controller_name)
    warnings = settings.tuned_warnings(controller, controller_name, controller_sha256, plant)
    gains = with_initial_lambda(settings.gains, settings, controller, recorded_lambda)
    if not settings.limits_given:
        low, high = plant.input_limits
        gains = replace(gains, input_min=low, input_max=high)
    return ResolvedPlant(plant, gains, tuple(notes), warnings)


def plant_file_sha256(settings: ControlSettings, plant, controller_sha256: str) -> Optional[str]:
    """The SHA-256 of the plant's model file: ``--plant``'s, or the controller model's when the
    plant is that model; None for the synthetic actuator."""
    if settings.plant_spec.source is None:
        return controller_sha256
    return plant.sha256


def require_plant_units(plant_name: str, plant_units, controller, controller_name: str) -> None:
    """A DataError unless the plant's units (input, output) are the controller model's."""
    for role in ("input", "output"):
        if not same_unit(plant_units[role], controller.units[role]):
            raise DataError(
                f"the plant ({plant_name}) has its {role} in {plant_units[role]} but the "
                f"controller model {controller_name} in {controller.units[role]}")


def plant_for(settings: ControlSettings, default_model, default_name: Optional[str] = None):
    """The plant ``settings.plant_spec`` names: the synthetic actuator, a model file's, or
    (no ``--plant``) ``default_model``'s (a path or a document; the controller's own model).

    Returns
    -------
    plant : SimulatedActuator or ModelPlant
    notes : tuple of str
        What the user should know about the choice.
    """
    from msmatool.control.synthetic_plant import SimulatedActuator
    from msmatool.workflows.inputs import model_name

    spec = settings.plant_spec
    if spec.source == "synthetic":
        for setting in ("bandwidth_per_s", "noise_rms", "input_limits"):
            if getattr(spec, setting) is not None:
                raise UsageError("the synthetic plant takes its settings from [plant] in the "
                                 "configuration, not from a model file", setting=setting)
        return SimulatedActuator(settings.plant), ()
    if spec.source is not None:
        return model_plant(load_model(spec.source), spec.source, spec, settings.drift), ()
    if default_model is None:
        raise UsageError("name the plant: --plant synthetic, --plant MODEL.json, or a model "
                         "with -m", setting="plant")
    name = default_name or model_name(default_model)
    note = (f"the plant is the controller's own start model {name}: the optimistic case; a "
            "richer model of the same logs (more plays, optimized thresholds) as --plant "
            "TWIN.json is the honest one")
    return model_plant(load_model(default_model), name, spec, settings.drift), (note,)


def model_plant(document, name: str, spec: PlantSpec, drift):
    """A ModelPlant from a model document (a single model or a temperature family), with the
    spec's overrides. A family is its own temperature dependence: ``drift`` is not applied to
    it (the plant's description says so)."""
    from msmatool.control.model_plant import ModelPlant

    bandwidth = spec.bandwidth_per_s if spec.bandwidth_per_s is not None else model_lambda(document)
    if bandwidth is None:
        raise DataError(f"{name}: a plant needs lambda* and the model file has no dynamics "
                        "block", remedy="plant_bandwidth")
    fit = document.fit
    noise = spec.noise_rms if spec.noise_rms is not None else fit.noise_rms
    if noise is None:
        raise DataError(f"{name}: a plant needs its sensor noise and the model file's fit block "
                        "has no noise_rms (identified by an older msmatool)",
                        remedy="plant_noise")
    limits = spec.input_limits if spec.input_limits is not None else fit.input_range
    if limits is None:
        raise DataError(f"{name}: a plant needs its input limits and the model file's fit block "
                        "has no input_range", remedy="plant_limits")
    if fit.output_range is None:
        raise DataError(f"{name}: a plant needs the output range of its identification log "
                        "and the model file's fit block has no output_range")
    low, high = limits  # given ones are checked by PlantSpec
    if not low < high:
        raise DataError(f"{name}: its identified input range leaves no room ({low:g} .. "
                        f"{high:g})", remedy="plant_limits")
    return ModelPlant(model=document.model, bandwidth_per_s=float(bandwidth),
                      noise_rms=float(noise), input_limits=(float(low), float(high)),
                      output_range=tuple(fit.output_range), drift=drift,
                      units=dict(document.units), name=name,
                      sha256=model_sha256(spec.source) if spec.source not in (None, "synthetic")
                      else None)


def scenario_named(config_path: Optional[str], name: str):
    """The Scenario of a packaged preset (``steps`` or ``sines``) under the ``-c`` file."""
    from msmatool.formats.config import scenario_settings

    merged = configuration(config_path, name)
    return from_file(lambda: scenario_settings(merged), config_path, "scenario")
