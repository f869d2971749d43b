"""``tune``: a seeded search of the controller gains on the simulated actuator."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.workflows.control import (
    ControlSettings, plant_file_sha256, resolve_plant, scenario_named,
)
from msmatool.workflows.inputs import (
    check_output, load_model, model_name, model_sha256, write_output,
)
from msmatool.workflows.executors import ExecutorSpec, open_executor
from msmatool.workflows.settings import resolve
from msmatool.workflows.simulate import family_controller_note, is_family


@dataclass(frozen=True)
class TuneRequest:
    """Tune the gains for the model file's model.

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read.
    settings : ControlSettings
        The gains the search starts from (its first candidate) and the plant.
    tune : TuneSettings
    scenarios : tuple of Scenario
    scenario_names : tuple of str
    output_path : str
        TOML file of the tuned ``[controller]`` section.
    executor : ExecutorSpec
        Where the candidates run (a local pool of ``tune.jobs`` processes by default).
    """

    model: object  # a model file's path, or a ModelDocument
    settings: ControlSettings
    tune: object
    scenarios: tuple
    scenario_names: tuple
    output_path: Optional[str]  # None: the caller prints the outcome's text
    executor: ExecutorSpec = ExecutorSpec(jobs=1)


def tune_request(model, settings: ControlSettings, config_path: Optional[str],
                 output_path: Optional[str], scenario: Optional[str] = None,
                 budget: Optional[int] = None,
                 seed: Optional[int] = None,
                 executor: ExecutorSpec = ExecutorSpec()) -> TuneRequest:
    """Resolve the search: the ``[tune]`` section under the options given (a local
    executor's ``jobs`` over ``[tune] jobs``)."""
    from msmatool.formats.config import tune_settings

    section = {k: v for k, v in settings.tune_section.items() if k != "scenarios"}
    search = resolve(lambda values: tune_settings({"tune": values}), section,
                     {"budget": budget, "seed": seed, "jobs": executor.jobs}, config_path,
                     "tune")
    if executor.kind == "local":
        executor = replace(executor, jobs=search.jobs)
    names = (scenario,) if scenario is not None else tuple(settings.tune_section["scenarios"])
    scenarios = tuple(scenario_named(config_path, name) for name in names)
    return TuneRequest(model, settings, search, scenarios, names, output_path, executor)


@dataclass(frozen=True, eq=False)
class TuneOutcome:
    result: object  # TuneResult
    request: TuneRequest
    notes: tuple = ()
    warnings: tuple = ()  # the -c gains were tuned for another model or plant
    text: str = ""  # the gains file's TOML (what -o - prints)

    def to_dict(self) -> dict:
        return self.result.to_dict()

    def summary(self) -> str:
        request, result = self.request, self.result
        lines = [f"tuned over {', '.join(request.scenario_names)} with {request.tune.budget} "
                 f"candidates: cost {result.cost:.4g} (default gains {result.default_cost:.4g})"]
        lines += [f"  {name} = {value:.4g}" for name, value in self.to_dict()["gains"].items()]
        return "\n".join(lines)


def run_tune(request: TuneRequest, progress=None) -> TuneOutcome:
    """Search the gains and write them as a ``[controller]`` TOML section."""
    from msmatool.control.gain_search import tune
    from msmatool.formats.config import gains_toml

    check_output(request.output_path, request.model, request.settings.plant_spec.source,
                 *request.settings.config_paths)
    document = load_model(request.model)
    sha256 = model_sha256(request.model)
    resolved = resolve_plant(request.settings, document, model_name(request.model), sha256)
    with open_executor(request.executor) as executor:
        result = tune(document.model, resolved.gains, list(request.scenarios), resolved.plant,
                      request.tune, progress, executor=executor,
                      temperature_noise_rms_c=request.settings.temperature_noise_rms_c)
    plant = resolved.plant
    notes = (plant.describe(),) + resolved.notes
    if is_family(document):
        notes += (family_controller_note(
            document.model, model_name(request.model),
            request.settings.temperature_noise_rms_c,
            np.concatenate([scenario.temperature(np.linspace(0.0, scenario.duration_s, 401))
                            for scenario in request.scenarios])),)
    plant_sha256 = plant_file_sha256(request.settings, plant, sha256) or "-"
    text = gains_toml(result.gains, {
        "cost": result.cost, "default_cost": result.default_cost,
        "scenarios": list(request.scenario_names), "model": model_name(request.model),
        "plant": plant.name, "plant_sha256": plant_sha256,
        "budget": request.tune.budget, "seed": request.tune.seed}, tuned={
        "model": model_name(request.model), "model_sha256": sha256, "plant": plant.name,
        "plant_sha256": plant_sha256,
        "input_unit": document.units["input"],
        "output_unit": document.units["output"]})
    write_output(request.output_path, text)
    return TuneOutcome(result, request, notes, resolved.warnings, text)
