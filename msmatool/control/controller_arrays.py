"""A model and the gains as the flat arrays the controller's step reads (ControllerSetup).

:func:`controller_setup` builds them once per run: the model's thresholds and initial weights,
the constants of :data:`~msmatool.control.controller_layout.CONTROLLER_CONSTANTS` (the
adaptation rates normalized by the model's ranges, the projection's floors) and, for a
temperature family, its knots as one table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from msmatool.control.controller import ControllerGains, family_table, family_values_into
from msmatool.control.controller_layout import LAMBDA, N_SCALARS, SIGMA, XD, pack_constants
from msmatool.control.projection import slope_floor
from msmatool.errors import ConfigError, ModelError
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM


@dataclass(frozen=True, eq=False)
class ControllerSetup:
    """Everything the step needs, as flat arrays: built once from a model and the gains.

    Attributes
    ----------
    play_thresholds : (N+1,) array, A (the model's, fixed)
    deadzone_thresholds : (2L+1,) array, PIM-output units (the model's, fixed)
    constants : (N_CONSTANTS,) array
        See :data:`~msmatool.control.controller_layout.CONTROLLER_CONSTANTS`.
    scalars0 : (N_SCALARS,) array
        See :data:`~msmatool.control.controller_layout.SCALAR_STATE`.
    play_weights0, deadzone_weights0, play_state0 : initial state (a family: its first knot's
        weights; :meth:`initial_state_at` starts it at a temperature)
    knot_temperatures : (K,) array, °C
        A family's knot temperatures; empty for a single model.
    knot_table : (K, (N+1) + (2L+1) + 1) array
        A family's knots, one row each: the play weights, the dead-zone weights, the offset
        (:func:`family_table`); no rows for a single model.
    """

    play_thresholds: np.ndarray
    deadzone_thresholds: np.ndarray
    constants: np.ndarray
    scalars0: np.ndarray
    play_weights0: np.ndarray
    deadzone_weights0: np.ndarray
    play_state0: np.ndarray
    knot_temperatures: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knot_table: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def is_family(self) -> bool:
        """Whether the model is a temperature family (the step then needs the temperature)."""
        return self.knot_temperatures.size > 0

    @property
    def anchor_size(self) -> int:
        """Length of the anchor vector: (N+1) + (2L+1) + 1."""
        return self.play_thresholds.size + self.deadzone_thresholds.size + 1

    def initial_state(self, initial_position_um: float):
        """Fresh copies of (scalars, p_hat, w_hat, play states) with x_D(0) = the position.

        Raises
        ------
        ModelError
            For a family, whose estimates start at a temperature (:meth:`initial_state_at`).
        """
        if self.is_family:
            raise ModelError("a temperature family's controller starts at a temperature: the "
                             "estimates are the family's there")
        scalars = self.scalars0.copy()
        scalars[XD] = initial_position_um
        return (scalars, self.play_weights0.copy(), self.deadzone_weights0.copy(),
                self.play_state0.copy())

    def initial_state_at(self, initial_position_um: float, temperature_c: float):
        """Fresh (scalars, p_hat, w_hat, play states, anchor) for
        :func:`~msmatool.control.controller._controller_step_at`.

        A family's estimates start at the family's model at ``temperature_c`` (the corrections
        are zero) and the anchor holds those values; a single model's start is
        :meth:`initial_state`'s, its anchor is unused (zeros) and ``temperature_c`` ignored.

        Parameters
        ----------
        initial_position_um : float
            x_D(0), output units.
        temperature_c : float
            The first measured temperature, °C (finite for a family).

        Returns
        -------
        scalars : (N_SCALARS,) array
        p_hat : (N+1,) array
        w_hat : (2L+1,) array
        play_state : (N+1,) array
        anchor : ((N+1) + (2L+1) + 1,) array
        """
        anchor = np.zeros(self.anchor_size)
        if not self.is_family:
            return (*self.initial_state(initial_position_um), anchor)
        if not math.isfinite(temperature_c):
            raise ModelError(f"the controller's first temperature must be finite, got "
                             f"{temperature_c!r}")
        family_values_into(self.knot_temperatures, self.knot_table, float(temperature_c),
                           anchor)
        plays = self.play_thresholds.size
        scalars = self.scalars0.copy()
        scalars[XD] = initial_position_um
        scalars[SIGMA] = anchor[-1]
        return (scalars, anchor[:plays].copy(), anchor[plays:-1].copy(),
                self.play_state0.copy(), anchor)


#: the half-ranges of the current limits and of the model's output over them that the
#: adaptation rates' normalization can square (beta / R^2) in double precision
_SCALE_RANGE = (1e-150, 1e150)


def controller_setup(model, gains: ControllerGains, adapt: bool = True,
                     lambda_initial_per_s: Optional[float] = None) -> ControllerSetup:
    """Flat arrays for the compiled step from an identified model (or family) and the gains.

    Parameters
    ----------
    model : MPIM or MPIMFamily
        A family makes the temperature-indexed controller of the module docstring: the floors
        and R_x are taken over its knots, and :meth:`ControllerSetup.initial_state_at` starts
        the estimates at the first measured temperature.
    gains : ControllerGains
    adapt : bool
        False freezes the adaptation (a family's estimates still follow the temperature).
    lambda_initial_per_s : float, optional
        From the model file's dynamics block; overrides the gains'.
    """
    if isinstance(model, MPIMFamily):
        knots = [model.knot(k) for k in range(model.knots)]
        knot_temperatures, knot_table = family_table(model)
    elif isinstance(model, MPIM):
        knots = [model]
        knot_temperatures, knot_table = np.zeros(0), np.zeros((0, 0))
    else:
        raise TypeError(f"the controller's model is an MPIM or an MPIMFamily, not "
                        f"{type(model).__name__}")
    first = knots[0]
    lam0 = gains.lambda_initial_per_s if lambda_initial_per_s is None else lambda_initial_per_s
    if not lam0 >= gains.lambda_min_per_s:
        raise ConfigError(
            f"the initial lambda {lam0:g} 1/s is below lambda_min_per_s {gains.lambda_min_per_s:g}"
        )
    low, high = gains.input_min, gains.input_max
    # the model's reach: major-loop tips at the current limits (from the demagnetized state);
    # a family's largest over its knots
    output_scale = 0.0
    for knot in knots:
        tips = knot.predict(np.array([0.0, high, low, high]))
        output_scale = max(output_scale, 0.5 * abs(float(tips[3]) - float(tips[2])))
    input_scale = 0.5 * (high - low)
    if output_scale == 0:
        raise ConfigError("the model's output does not change over the current limits")
    # the weights' adaptation rates divide by the squares of both half-ranges
    low_scale, high_scale = _SCALE_RANGE
    for what, scale in (("the current limits' half-range", input_scale),
                        ("the model's output over the current limits (half-range)",
                         output_scale)):
        if not low_scale < scale < high_scale:
            raise ConfigError(
                f"{what} is {scale:.3g}, outside {low_scale:g}..{high_scale:g}: the "
                f"controller divides by its square, which double precision cannot hold "
                f"(current limits {low:g} .. {high:g}; check their unit and the model's)")
    beta = gains.beta_per_s
    play_slopes = np.concatenate([knot.play.partial_sums for knot in knots])
    deadzone_slopes = np.concatenate([np.concatenate([knot.deadzone.upper_slopes,
                                                      knot.deadzone.lower_slopes])
                                      for knot in knots])
    constants = pack_constants({
        "alpha": gains.alpha_per_s,
        "k": gains.k_per_s,
        "beta_sigma": beta,
        "beta_w": gains.weights_rate * beta / output_scale**2,
        "beta_p": gains.weights_rate * beta / input_scale**2,
        "gamma": gains.gamma,
        "gamma_b": gains.gamma_b,
        "lambda_min": gains.lambda_min_per_s,
        "play_floor": slope_floor(gains.epsilon, play_slopes),
        "deadzone_floor": slope_floor(gains.epsilon, deadzone_slopes),
        "input_min": low,
        "input_max": high,
        "input_offset": first.input_offset,
        "dt": gains.dt_s,
        "filter_decay": math.exp(-gains.alpha_per_s * gains.dt_s),
        "adapt": 1.0 if adapt else 0.0,
        "bound_deadzone": gains.bound_deadzone_um,
    })
    scalars = np.zeros(N_SCALARS)
    scalars[SIGMA] = first.offset
    scalars[LAMBDA] = lam0
    return ControllerSetup(
        play_thresholds=first.play.thresholds.copy(),
        deadzone_thresholds=first.deadzone.thresholds.copy(),
        constants=constants,
        scalars0=scalars,
        play_weights0=first.play.weights.copy(),
        deadzone_weights0=first.deadzone.weights.copy(),
        play_state0=first.play.initial_state.copy(),
        knot_temperatures=knot_temperatures,
        knot_table=knot_table,
    )
