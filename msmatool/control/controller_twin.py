"""The controller's step in plain Python, from the equations: the compiled step's twin for tests.

:func:`reference_step` holds a family's corrections Delta literally (the estimates formed from
them at every step), where the compiled step (:mod:`msmatool.control.controller`) moves the
estimates with the family; the tests compare the two ways of writing it.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from msmatool.control.controller_arrays import ControllerSetup
from msmatool.control.controller_layout import (
    B_LOWER, B_UPPER, INTEGRAL, LAMBDA, SIGMA, XD, Z, unpack_constants,
)
from msmatool.errors import ModelError


def reference_state(setup: ControllerSetup, initial_position_um: float,
                    temperature_c: Optional[float] = None) -> dict:
    """The state :func:`reference_step` updates, at the start of a run.

    Keys ``scalars``, ``p``, ``w``, ``h`` (the estimates and the play states, as
    :meth:`ControllerSetup.initial_state_at` gives them) and, for a family, ``corrections``
    (Delta_p, Delta_w, Delta_sigma laid out as a
    :func:`~msmatool.control.controller.family_table` row: zero) and ``family`` (the family's
    row at the last temperature).
    """
    if setup.is_family:
        if temperature_c is None:
            raise ModelError("a temperature family's controller starts at a temperature")
        values = _reference_family_values(setup, temperature_c)
        plays = setup.play_thresholds.size
        scalars = setup.scalars0.copy()
        scalars[XD] = initial_position_um
        scalars[SIGMA] = values[-1]
        return {"scalars": scalars, "p": values[:plays].copy(), "w": values[plays:-1].copy(),
                "h": setup.play_state0.copy(), "corrections": np.zeros(values.size),
                "family": values}
    scalars, p, w, h = setup.initial_state(initial_position_um)
    return {"scalars": scalars, "p": p, "w": w, "h": h}


def _reference_family_values(setup: ControllerSetup, temperature_c: float) -> np.ndarray:
    """The family's row at a temperature: (1 - theta) a + theta b, held outside the knots."""
    knots, table = setup.knot_temperatures, setup.knot_table
    lower = int(np.clip(np.searchsorted(knots, temperature_c, side="right") - 1, 0,
                        knots.size - 2))
    theta = float(np.clip((temperature_c - knots[lower]) / (knots[lower + 1] - knots[lower]),
                          0.0, 1.0))
    return (1.0 - theta) * table[lower] + theta * table[lower + 1]


def reference_step(state, setup: ControllerSetup, reference: float, measured: float,
                   temperature: Optional[float] = None) -> dict:
    """Plain-Python twin of :func:`~msmatool.control.controller._controller_step_at`, written
    from the equations for the tests.

    ``state`` is a dict with ``scalars``, ``p``, ``w``, ``h`` (numpy arrays, updated in place;
    :func:`reference_state` makes one), for a family also ``corrections`` and ``family``:
    this twin holds the corrections Delta themselves (the module docstring), the estimates
    being formed from them at every step. Reads the constants by their
    :data:`~msmatool.control.controller_layout.CONTROLLER_CONSTANTS` names and the scalars by their
    :data:`~msmatool.control.controller_layout.SCALAR_STATE` indices. Returns the sample's
    :data:`~msmatool.control.controller_layout.STEP_OUTPUTS` (current, u, u_1, e_F, u_L, u_U) by
    name.

    Parameters
    ----------
    temperature : float, optional
        The measured temperature, °C: required for a family, refused for a single model.
    """
    c = unpack_constants(setup.constants)
    s = state["scalars"]
    p, w, h = state["p"], state["w"], state["h"]
    r_play, d = setup.play_thresholds, setup.deadzone_thresholds
    order = d.size // 2

    def project():
        """Every partial sum of p and slope of w raised to its floor, weights rebuilt."""
        partial = np.maximum(np.cumsum(p), c["play_floor"])
        p[:] = np.diff(partial, prepend=0.0)
        upper = np.maximum(np.cumsum(w[order:]), c["deadzone_floor"])
        lower = np.maximum(np.cumsum(w[order::-1]), c["deadzone_floor"])
        w[order] = upper[0]
        w[order + 1:] = np.diff(upper)
        w[:order][::-1] = np.diff(lower)

    if setup.is_family:
        if temperature is None:
            raise ModelError("a temperature family's controller step needs the temperature")
        values = _reference_family_values(setup, temperature)
        corrections = state["corrections"]
        plays = p.size
        p[:] = values[:plays] + corrections[:plays]
        w[:] = values[plays:-1] + corrections[plays:-1]
        s[SIGMA] = values[-1] + corrections[-1]
        if np.any(values[:-1] != state["family"][:-1]):
            project()
        state["family"] = values
    elif temperature is not None:
        raise ModelError("a single model's controller takes no temperature")

    def deadzone(v):
        return np.where(d > 0, np.maximum(v - d, 0.0), np.where(d < 0, np.minimum(v - d, 0.0), v))

    def plays_after(centred):
        return np.maximum(centred - r_play, np.minimum(centred + r_play, h))

    e_m = measured - s[XD] - s[Z]
    e_f = e_m + c["k"] * s[INTEGRAL]
    eta = -s[B_LOWER] if e_f < 0 else s[B_UPPER]
    lam, sigma = s[LAMBDA], s[SIGMA]
    u = (c["alpha"] * reference + lam * measured - c["k"] * e_m - c["alpha"] * measured
         - c["alpha"] * c["k"] * s[INTEGRAL] - eta) / lam
    u_upper = sigma + deadzone(p @ plays_after(c["input_max"] - c["input_offset"])) @ w
    u_lower = sigma + deadzone(p @ plays_after(c["input_min"] - c["input_offset"])) @ w
    u_1 = min(u_upper, max(u_lower, u))

    # inverse dead zones by the docs/design.md §3 formulas, then the inverse PIM from matching states
    upper = np.cumsum(w[order:])
    lower = np.cumsum(w[: order + 1][::-1])
    w_inv = np.empty_like(w)
    w_inv[order] = 1 / w[order]
    for i in range(1, order + 1):
        w_inv[order + i] = -(w[order + i] / upper[i]) / upper[i - 1]
        w_inv[order - i] = -(w[order - i] / lower[i]) / lower[i - 1]
    d_inv = np.array([deadzone(x) @ w for x in d])
    d_inv[order] = 0.0
    y = u_1 - sigma
    v_target = (np.where(d_inv > 0, np.maximum(y - d_inv, 0.0),
                         np.where(d_inv < 0, np.minimum(y - d_inv, 0.0), y))) @ w_inv
    partial = np.cumsum(p)
    p_inv = np.concatenate([[1 / p[0]], -(p[1:] / partial[1:]) / partial[:-1]])
    r_inv = np.array([np.sum(p[: i + 1] * (r_play[i] - r_play[: i + 1])) for i in range(p.size)])
    tail = np.concatenate([np.cumsum((p * h)[::-1])[::-1][1:], [0.0]])
    h_inv = partial * h + tail
    current = p_inv @ np.maximum(v_target - r_inv, np.minimum(v_target + r_inv, h_inv))
    current = min(c["input_max"], max(c["input_min"], current + c["input_offset"]))

    h[:] = plays_after(current - c["input_offset"])
    v = p @ h
    features = deadzone(v)
    active = np.where(d > 0, v > d, np.where(d < 0, v < d, True))
    slope = float(w[active].sum())

    s[XD] = c["filter_decay"] * s[XD] + (1 - c["filter_decay"]) * reference
    s[Z] = c["filter_decay"] * s[Z] + (1 - c["filter_decay"]) * lam * (u_1 - u) / c["alpha"]
    s[INTEGRAL] += e_m * c["dt"]
    if c["adapt"]:
        w += c["dt"] * c["beta_w"] * features * e_f
        p += c["dt"] * c["beta_p"] * slope * h * e_f
        s[SIGMA] = sigma + c["dt"] * c["beta_sigma"] * e_f
        s[LAMBDA] = max(c["lambda_min"], lam - c["dt"] * c["gamma"] * (measured - u_1) * e_f)
        if e_f < -c["bound_deadzone"]:
            s[B_LOWER] -= c["dt"] * c["gamma_b"] * e_f
        elif e_f > c["bound_deadzone"]:
            s[B_UPPER] += c["dt"] * c["gamma_b"] * e_f
        project()
    if setup.is_family:
        # the corrections re-derived from the (projected) estimates
        state["corrections"] = np.concatenate([p, w, [s[SIGMA]]]) - state["family"]
    return {"current": current, "u": u, "u_1": u_1, "e_F": e_f, "u_L": u_lower, "u_U": u_upper}
