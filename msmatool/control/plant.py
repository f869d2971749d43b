"""Either plant by one door: as_plant, and the face both plants show the loops.

:func:`as_plant` turns settings or a plant into the plant a loop runs.

The two plants, :class:`~msmatool.control.synthetic_plant.SimulatedActuator` (the demo's
synthetic actuator) and :class:`~msmatool.control.model_plant.ModelPlant` (a plant from a model
file), offer the loops the same face: ``name``, ``sha256``, ``units``, ``noise_rms``,
``input_limits``, ``output_range``, ``span``, ``reachable_range()``, ``initial_position()``,
``kernel()`` (open loop) and ``loop_kernel()`` (closed loop) as a
:class:`~msmatool.control.plant_kernel.PlantKernel`, ``to_dict()`` and ``describe()``.
"""

from __future__ import annotations

from msmatool.control.model_plant import ModelPlant
from msmatool.control.synthetic_plant import PlantSettings, SimulatedActuator


def as_plant(plant):
    """The plant object for settings or a plant: PlantSettings make the synthetic actuator."""
    if isinstance(plant, PlantSettings):
        return SimulatedActuator(plant)
    if isinstance(plant, (SimulatedActuator, ModelPlant)):
        return plant
    raise TypeError(f"a plant is PlantSettings, SimulatedActuator or ModelPlant, not "
                    f"{type(plant).__name__}")
