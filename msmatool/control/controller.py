"""The paper's adaptive controller: its gains and its compiled step (docs/design.md §5, (10)–(27)).

Per sample k, with the measured position x_k and the reference r_k:

    e_M = x - x_D - z,  e_F = e_M + k int(e_M)                                  (filtered error)
    eta = -b_L if e_F < 0 else b_U                                              (switching term)
    u   = (alpha r + lam x - k e_M - alpha x - alpha k int(e_M) - eta) / lam    (14)
    u_1 = sat(u) in [u_L, u_U], the image of the current limits through Gamma_hat + sigma_hat
    i   = Gamma_hat^{-1}[u_1 - sigma_hat]   (the inverse built from the current estimates)

then the linear filters x_D (reference filter), z (support variable) and int(e_M) advance by
their exact zero-order-hold discretization over dt, and the estimates by one Euler step of the
adaptation laws (21)–(26), each followed by a projection:

    w_hat   += dt beta_w  S(p_hat^T H[i]) e_F          (S: the vector of dead-zone outputs)
    p_hat   += dt beta_p  S_p^T w_hat e_F              (27): S_p^T w = slope(v) H[i]
    sig_hat += dt beta    e_F
    lam     -= dt gamma (x - u_1) e_F,     lam >= lambda_min
    b_L     -= dt gamma_b e_F (e_F < -b0), b_U += dt gamma_b e_F (e_F > b0),  b >= 0
                                           (b0: the dead-zone modification, see the gains)
    every partial sum of p_hat and slope of w_hat clipped to >= its floor independently, and
    the weights rebuilt from them (projection onto the invertibility set in slope coordinates).

The paper's single adaptation constant beta (= gamma lambda*) is used for the offset; for the
weights it is normalized by the squared scale of their regressors (beta_w = beta / R_x^2,
beta_p = beta / R_i^2 with R_x, R_i the half-ranges of the model's output and input), so that
every estimate moves the model's output at a comparable rate whatever the units.

The inverse uses the forward play states h (driven by the currents actually sent): the inverse
play states are h'_i = P_i h_i + sum_{j>i} p_j h_j (docs/design.md §3), so the compensator is exact for
the current estimates at every step, however they change.

**With a temperature family** (:class:`~msmatool.hysteresis.family.MPIMFamily`) the
controller's model is the family at the *measured* temperature T plus adaptive corrections:

    p_hat = p(T) + Delta_p,   w_hat = w(T) + Delta_w,   sig_hat = sigma(T) + Delta_sigma

with p(T), w(T), sigma(T) the family's linear interpolation between its knots (held at the
nearest knot outside them) and the corrections zero at the start. The limits u_L, u_U, the
inverse and the adaptation laws above use these estimates exactly as for a single model; the
laws increment the corrections as they increment the estimates, and the projection is applied
to the estimates, the corrections then re-derived (Delta = projected - family(T)). So when the
temperature moves, the estimates move with the family, and adaptation learns only what the
family does not know. When a step's temperature moves the family, the estimates it forms are
projected before use too: a correction learnt at one temperature may not keep the weights
admissible at another.

The compiled step (:func:`_controller_step_at`) holds the estimates rather than the
corrections, with the family's values at the last measured temperature beside them (the
*anchor*), and moves the estimates by the family's change since then: estimate + (family(T) -
anchor) is family(T) + Delta with Delta = estimate - anchor, the same numbers in exact
arithmetic. It keeps them exact where nothing moves: a single model has nothing to
interpolate and runs :func:`_controller_step` on today's numbers, bit for bit; a constant
measured temperature leaves the estimates as the adaptation left them; and a family whose knots
are all one model runs that model's single-model run exactly (the interpolation
a + theta (b - a) gives a exactly when b = a).
:func:`~msmatool.control.controller_twin.reference_step` holds the corrections literally, so
the tests compare the two ways of writing it. The floors of the projection are taken over
every knot (epsilon times the largest partial sum or slope of any knot, capped at the
smallest of any), so every interpolated model lies inside the projection's set; the
adaptation rates' output half-range R_x is the largest of the knots'.

The step exists twice: :func:`_controller_step` (numba, used by the simulation loops) and
:func:`~msmatool.control.controller_twin.reference_step` (plain Python, for the tests). Both read
their flat arrays by name (:mod:`msmatool.control.controller_layout`); ``msmatool.codegen.c``
generates the C constants and the C struct's scalar members from the same declarations.
:func:`~msmatool.control.controller_arrays.controller_setup` builds those arrays from a model and
the gains; the compensator inside the step is :mod:`msmatool.control.inverse_compensator`, the
projection :mod:`msmatool.control.projection`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from msmatool.control.controller_layout import (
    ADAPT, ALPHA, B_LOWER, B_UPPER, BETA_P, BETA_SIGMA, BETA_W, BOUND_DEADZONE, DEADZONE_FLOOR,
    DT, FILTER_DECAY, GAMMA, GAMMA_B, INPUT_MAX, INPUT_MIN, INPUT_OFFSET, INTEGRAL, K,
    LAMBDA, LAMBDA_MIN, OUT_CURRENT, OUT_E_F, OUT_U, OUT_U_1, OUT_U_LOWER, OUT_U_UPPER,
    PLAY_FLOOR, SIGMA, XD, Z,
)
from msmatool.control.inverse_compensator import (
    _clamp, _pim_inverse, _pim_output, _superposition_inverse,
)
from msmatool.control.projection import _project
from msmatool.errors import ConfigError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.operators import play_update, superposition_at


@dataclass(frozen=True)
class ControllerGains:
    """Gains and limits of the adaptive controller (units in the names).

    Attributes
    ----------
    alpha_per_s : float
        alpha > 0: reference-filter bandwidth and error decay rate, 1/s.
    k_per_s : float
        k > 0: integral action of the filtered error, 1/s.
    beta_per_s : float
        beta >= 0: adaptation rate of the offset (and, normalized, of the weights), 1/s.
    weights_rate : float
        Multiplier >= 0 of the normalized weight adaptation (0 adapts only sigma, lambda, b).
    gamma : float
        gamma >= 0: adaptation rate of lambda_hat, 1/(s^2 um^2).
    gamma_b : float
        gamma_b >= 0: adaptation rate of the bound estimates, 1/s^2 (b_L, b_U are in um/s).
    bound_deadzone_um : float
        >= 0: the bound estimates adapt only while |e_F| exceeds this (the dead-zone
        modification: sensor noise alone would otherwise make b_L, b_U grow without end), um.
    lambda_min_per_s : float
        Floor of lambda_hat, > 0, 1/s.
    lambda_initial_per_s : float
        lambda_hat(0), 1/s (the workflows set it from the plant's given lambda* or the model
        file's dynamics block unless a configuration pins it).
    epsilon : float
        Floor of the partial sums of p_hat and of the slopes of w_hat: epsilon times the
        largest identified one, capped at the smallest identified one (0 < epsilon < 1).
    input_min, input_max : float
        Limits of the input the controller commands, in the model's input unit (A for the
        MSMA actuator, V for a piezo stage); the saturation u_L, u_U is their image.
    dt_s : float
        Sampling period, s.
    """

    alpha_per_s: float = 150.0
    k_per_s: float = 30.0
    beta_per_s: float = 2.0
    weights_rate: float = 20.0
    gamma: float = 1e-4
    gamma_b: float = 0.5
    bound_deadzone_um: float = 1.0
    lambda_min_per_s: float = 10.0
    lambda_initial_per_s: float = 200.0
    epsilon: float = 0.05
    input_min: float = -2.0
    input_max: float = 2.0
    dt_s: float = 5e-4

    def __post_init__(self):
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"controller {name} must be a finite number, got {value!r}")
        for name in ("alpha_per_s", "k_per_s", "lambda_min_per_s", "lambda_initial_per_s", "dt_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"controller {name} must be > 0, got {getattr(self, name)}")
        for name in ("beta_per_s", "weights_rate", "gamma", "gamma_b", "bound_deadzone_um"):
            if getattr(self, name) < 0:
                raise ConfigError(f"controller {name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.epsilon < 1:
            raise ConfigError(f"controller epsilon must be in (0, 1), got {self.epsilon}")
        if not self.input_min < self.input_max:
            raise ConfigError(
                f"controller input_min ({self.input_min}) must be below input_max "
                f"({self.input_max})"
            )
        if self.lambda_initial_per_s < self.lambda_min_per_s:
            raise ConfigError(
                f"controller lambda_initial_per_s ({self.lambda_initial_per_s}) is below "
                f"lambda_min_per_s ({self.lambda_min_per_s})"
            )
        if self.dt_s * self.alpha_per_s > 0.1:
            raise ConfigError(
                f"controller dt_s = {self.dt_s:g} s is not small against 1/alpha = "
                f"{1 / self.alpha_per_s:g} s (need dt alpha <= 0.1)"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def family_table(family: MPIMFamily):
    """A family's knots as flat arrays for the compiled kernels.

    Returns
    -------
    knot_temperatures : (K,) array, °C
    knot_table : (K, (N+1) + (2L+1) + 1) array
        Row k: knot k's play weights, dead-zone weights and offset.
    """
    table = np.column_stack([family.play_weights, family.deadzone_weights, family.offsets])
    # a copy: the family's own array is read-only, a single model's empty one is not, and the
    # kernels would compile once for each
    return (np.array(family.temperatures_c, dtype=np.float64),
            np.ascontiguousarray(table, dtype=np.float64))


@kernel()
def _knot_interval(knot_temperatures, temperature):
    """(a, theta) of :func:`family_values_into`: the knot below and the clipped fraction."""
    last = knot_temperatures.shape[0] - 1
    a = 0
    while a < last - 1 and temperature >= knot_temperatures[a + 1]:
        a += 1
    theta = (temperature - knot_temperatures[a]) / (knot_temperatures[a + 1]
                                                    - knot_temperatures[a])
    if theta < 0.0:
        theta = 0.0
    elif theta > 1.0:
        theta = 1.0
    return a, theta


@kernel()
def family_values_into(knot_temperatures, knot_table, temperature, out):
    """A family's row at ``temperature`` (°C) into ``out``: linear between the two knots
    around it, held at the nearest knot outside [T_1, T_K].

    Written a + theta (b - a), so that equal knots give their value exactly. ``knot_table``
    is laid out as :func:`family_table`'s; ``out`` has its row length. NaN for a NaN
    temperature.
    """
    a, theta = _knot_interval(knot_temperatures, temperature)
    for m in range(out.shape[0]):
        low = knot_table[a, m]
        out[m] = low + theta * (knot_table[a + 1, m] - low)


@kernel()
def _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                     deadzone_thresholds, constants, reference, measured, out):
    """One sample of the controller; updates the state in place.

    ``constants`` and ``scalars`` are laid out as
    :data:`~msmatool.control.controller_layout.CONTROLLER_CONSTANTS` and
    :data:`~msmatool.control.controller_layout.SCALAR_STATE`; ``out`` receives the sample's
    :data:`~msmatool.control.controller_layout.STEP_OUTPUTS` (current, u, u_1, e_F, u_L, u_U).
    """
    alpha = constants[ALPHA]
    k = constants[K]
    input_min = constants[INPUT_MIN]
    input_max = constants[INPUT_MAX]
    input_offset = constants[INPUT_OFFSET]
    dt = constants[DT]
    decay = constants[FILTER_DECAY]
    sigma = scalars[SIGMA]
    lam = scalars[LAMBDA]

    e_m = measured - scalars[XD] - scalars[Z]
    e_f = e_m + k * scalars[INTEGRAL]
    eta = -scalars[B_LOWER] if e_f < 0.0 else scalars[B_UPPER]
    u = (alpha * reference + lam * measured - k * e_m - alpha * measured
         - alpha * k * scalars[INTEGRAL] - eta) / lam
    u_upper = sigma + superposition_at(
        _pim_output(play_state, play_thresholds, play_weights, input_max - input_offset),
        deadzone_thresholds, deadzone_weights)
    u_lower = sigma + superposition_at(
        _pim_output(play_state, play_thresholds, play_weights, input_min - input_offset),
        deadzone_thresholds, deadzone_weights)
    u_1 = _clamp(u, u_lower, u_upper)
    v_target = _superposition_inverse(u_1 - sigma, deadzone_thresholds, deadzone_weights)
    current = _pim_inverse(v_target, play_state, play_thresholds, play_weights) + input_offset
    current = _clamp(current, input_min, input_max)  # round-off at the limits only

    centred = current - input_offset
    v = 0.0
    for j in range(play_thresholds.shape[0]):
        play_state[j] = play_update(play_state[j], centred, play_thresholds[j])
        v += play_weights[j] * play_state[j]

    # the linear filters: exact zero-order-hold discretization
    scalars[XD] = decay * scalars[XD] + (1.0 - decay) * reference
    scalars[Z] = decay * scalars[Z] + (1.0 - decay) * lam * (u_1 - u) / alpha
    scalars[INTEGRAL] += e_m * dt

    if constants[ADAPT] != 0.0:
        beta_sigma = constants[BETA_SIGMA]
        beta_w = constants[BETA_W]
        beta_p = constants[BETA_P]
        slope = 0.0
        for l in range(deadzone_thresholds.shape[0]):
            d = deadzone_thresholds[l]
            if d > 0.0:
                active = v > d
            elif d < 0.0:
                active = v < d
            else:
                active = True
            if active:
                slope += deadzone_weights[l]
                deadzone_weights[l] += dt * beta_w * (v - d) * e_f
        for j in range(play_thresholds.shape[0]):
            play_weights[j] += dt * beta_p * slope * play_state[j] * e_f
        scalars[SIGMA] = sigma + dt * beta_sigma * e_f
        lam_new = lam - dt * constants[GAMMA] * (measured - u_1) * e_f
        scalars[LAMBDA] = lam_new if lam_new > constants[LAMBDA_MIN] else constants[LAMBDA_MIN]
        if e_f < -constants[BOUND_DEADZONE]:
            scalars[B_LOWER] -= dt * constants[GAMMA_B] * e_f
        elif e_f > constants[BOUND_DEADZONE]:
            scalars[B_UPPER] += dt * constants[GAMMA_B] * e_f
        _project(play_weights, deadzone_weights, constants[PLAY_FLOOR], constants[DEADZONE_FLOOR])

    out[OUT_CURRENT] = current
    out[OUT_U] = u
    out[OUT_U_1] = u_1
    out[OUT_E_F] = e_f
    out[OUT_U_LOWER] = u_lower
    out[OUT_U_UPPER] = u_upper


@kernel()
def _follow_family(scalars, play_weights, deadzone_weights, anchor, knot_temperatures,
                   knot_table, constants, temperature):
    """Move the estimates with the family from the anchor's temperature to ``temperature``:
    each estimate by the change of its family value (see the module docstring), the weights
    projected when they moved; the anchor then holds the family's values there (as
    :func:`family_values_into` gives them)."""
    a, theta = _knot_interval(knot_temperatures, temperature)
    plays = play_weights.shape[0]
    deadzones = deadzone_weights.shape[0]
    moved = False
    for m in range(plays + deadzones + 1):
        low = knot_table[a, m]
        value = low + theta * (knot_table[a + 1, m] - low)
        shift = value - anchor[m]
        if shift != 0.0:
            anchor[m] = value
            if m < plays:
                play_weights[m] += shift
                moved = True
            elif m < plays + deadzones:
                deadzone_weights[m - plays] += shift
                moved = True
            else:
                scalars[SIGMA] += shift
    if moved:
        _project(play_weights, deadzone_weights, constants[PLAY_FLOOR],
                 constants[DEADZONE_FLOOR])


@kernel()
def _controller_step_at(scalars, play_weights, deadzone_weights, play_state, anchor,
                        knot_temperatures, knot_table, play_thresholds, deadzone_thresholds,
                        constants, reference, measured, temperature, out):
    """One sample of the controller at the measured ``temperature`` (°C).

    A family (``knot_temperatures`` not empty, :func:`family_table`) first moves the
    estimates with it (:func:`_follow_family`; ``anchor`` is its state); then, and for a
    single model only, this is :func:`_controller_step`.
    """
    if knot_temperatures.shape[0] > 0:
        _follow_family(scalars, play_weights, deadzone_weights, anchor, knot_temperatures,
                       knot_table, constants, temperature)
    _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                     deadzone_thresholds, constants, reference, measured, out)
