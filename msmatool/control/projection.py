"""The projection of the controller's weights onto the invertibility set, in slope coordinates.

Every partial sum of p_hat and every slope of w_hat stays at or above its floor
(:func:`slope_floor`: epsilon times the largest identified one, capped at the smallest), so the
estimates always have an inverse; :func:`_project` clips them after each adaptation step.
"""

from __future__ import annotations

import numpy as np

from msmatool.hysteresis._jit import kernel


def slope_floor(epsilon: float, slopes) -> float:
    """epsilon times the largest identified slope, but never above the smallest one, so the
    identified model is always admissible and no slope can fall far below what it was."""
    return float(min(epsilon * np.max(slopes), np.min(slopes)))



@kernel()
def _project(play_weights, deadzone_weights, play_floor, deadzone_floor):
    """Clip onto the invertibility set, in slope coordinates: every partial sum of p_hat and
    every slope of w_hat is raised to its floor independently, then the weights are rebuilt."""
    partial = 0.0
    previous = 0.0
    for j in range(play_weights.shape[0]):
        partial += play_weights[j]  # the unclipped partial sum P_j
        clipped = partial if partial > play_floor else play_floor
        play_weights[j] = clipped - previous
        previous = clipped
    order = deadzone_weights.shape[0] // 2
    centre = deadzone_weights[order]
    centre_clipped = centre if centre > deadzone_floor else deadzone_floor
    for direction in (1, -1):
        slope = centre
        previous = centre_clipped
        for i in range(1, order + 1):
            index = order + direction * i
            slope += deadzone_weights[index]  # the unclipped slope W±_i
            clipped = slope if slope > deadzone_floor else deadzone_floor
            deadzone_weights[index] = clipped - previous
            previous = clipped
    deadzone_weights[order] = centre_clipped
