"""A plant as the compiled loops run it: its kind and its flat arrays (PlantKernel).

The kind (:data:`SYNTHETIC_PLANT`, :data:`MODEL_PLANT`, :data:`FAMILY_PLANT`) says which
per-sample step a loop calls.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: which plant a compiled loop runs (:attr:`PlantKernel.kind`)
SYNTHETIC_PLANT, MODEL_PLANT, FAMILY_PLANT = 0, 1, 2


@dataclass(frozen=True, eq=False)
class PlantKernel:
    """A plant as the compiled closed loop runs it.

    Attributes
    ----------
    kind : int
        :data:`SYNTHETIC_PLANT` (:func:`~msmatool.control.synthetic_plant.plant_step`),
        :data:`MODEL_PLANT` (:func:`~msmatool.control.model_plant.model_plant_step`) or
        :data:`FAMILY_PLANT` (:func:`~msmatool.control.model_plant.family_plant_step`).
    constants : (n,) array
        The kind's constants.
    play_thresholds, play_weights, play_state0 : (n_plays,) arrays
    deadzone_thresholds, deadzone_weights : (2L+1,) arrays (empty for the synthetic plant)
    knot_temperatures : (K,) array, °C
        A family plant's knots (empty for the others).
    knot_table : (K, (N+1) + (2L+1) + 1) array
        A family plant's weights and offsets per knot
        (:func:`msmatool.control.controller.family_table`; no rows for the others).
    """

    kind: int
    constants: np.ndarray
    play_thresholds: np.ndarray
    play_weights: np.ndarray
    play_state0: np.ndarray
    deadzone_thresholds: np.ndarray
    deadzone_weights: np.ndarray
    knot_temperatures: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knot_table: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def scratch_size(self) -> int:
        """Length of the work vector
        :func:`~msmatool.control.model_plant.family_plant_step` needs (1 for the others)."""
        return max(1, self.knot_table.shape[1])
