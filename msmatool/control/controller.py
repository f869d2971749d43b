"""The adaptive, Lyapunov-designed tracking controller of the paper (docs/design.md §5, eqs. (10)–(27)).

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
a + theta (b - a) gives a exactly when b = a). :func:`reference_step` holds the corrections
literally, so the tests compare the two ways of writing it. The floors of the projection are taken over every knot
(epsilon times the largest partial sum or slope of any knot, capped at the smallest of any),
so every interpolated model lies inside the projection's set; the adaptation rates' output
half-range R_x is the largest of the knots'.

The step exists twice: :func:`_controller_step` (numba, used by the simulation loops) and
:func:`reference_step` (plain Python, for the tests). Both read their flat arrays by name:
:data:`CONTROLLER_CONSTANTS` declares the constants (``setup.constants``, built by name with
:func:`pack_constants`, read with the module-level indices ``ALPHA``, ``K``, ... or
:func:`unpack_constants`), :data:`SCALAR_STATE` the scalar state (indices ``XD`` ...
``B_UPPER``) and :data:`STEP_OUTPUTS` what a step returns; ``msmatool.codegen.c`` generates
the C constants and the C struct's scalar members from the same declarations.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

from msmatool.errors import ConfigError, ModelError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM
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
        gamma_b >= 0: adaptation rate of the bound estimates, 1/s.
    bound_deadzone_um : float
        >= 0: the bound estimates adapt only while |e_F| exceeds this (the dead-zone
        modification: sensor noise alone would otherwise make b_L, b_U grow without end), um.
    lambda_min_per_s : float
        Floor of lambda_hat, > 0, 1/s.
    lambda_initial_per_s : float
        lambda_hat(0) when the model file has no dynamics block, 1/s.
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


@dataclass(frozen=True)
class ControllerConstant:
    """One entry of :data:`CONTROLLER_CONSTANTS`: a named slot of ``ControllerSetup.constants``.

    Attributes
    ----------
    name : str
        The key (:func:`pack_constants`, :func:`unpack_constants`); ``name.upper()`` is the
        module-level index the compiled step reads it by, and ``ctl_<name>`` the generated C
        constant.
    unit : str
        Its unit ("1": dimensionless, "flag": 0 or 1, a C ``int``).
    meaning : str
        What it is, with the paper's equation where there is one.
    """

    name: str
    unit: str
    meaning: str

    @property
    def is_flag(self) -> bool:
        return self.unit == "flag"


@dataclass(frozen=True)
class StateSlot:
    """One entry of :data:`SCALAR_STATE`: a named slot of the controller's scalar state.

    Attributes
    ----------
    name : str
        ``name.upper()`` is the module-level index of the slot.
    c_field : str
        The member of the generated C ``msma_controller`` struct that holds it.
    unit : str
    meaning : str
    """

    name: str
    c_field: str
    unit: str
    meaning: str


#: The controller's constants, in the order of ``ControllerSetup.constants``: the one
#: declaration the compiled step, the Python twin and the generated C are built from.
CONTROLLER_CONSTANTS = (
    ControllerConstant("alpha", "1/s",
                       "reference-filter bandwidth and error decay rate, eq. (14)"),
    ControllerConstant("k", "1/s", "integral action of the filtered error e_F"),
    ControllerConstant("beta_sigma", "1/s", "adaptation rate of sigma_hat (the paper's beta)"),
    ControllerConstant("beta_w", "1/(s um^2)",
                       "adaptation rate of w_hat, weights_rate beta / R_x^2"),
    ControllerConstant("beta_p", "1/(s A^2)",
                       "adaptation rate of p_hat, weights_rate beta / R_i^2"),
    ControllerConstant("gamma", "1/(s^2 um^2)", "adaptation rate of lambda_hat"),
    ControllerConstant("gamma_b", "1/s", "adaptation rate of b_L and b_U"),
    ControllerConstant("lambda_min", "1/s", "floor of lambda_hat (its projection)"),
    ControllerConstant("play_floor", "p_hat units", "floor of every partial sum of p_hat"),
    ControllerConstant("deadzone_floor", "w_hat units", "floor of every slope of w_hat"),
    ControllerConstant("input_min", "input unit", "lower input limit"),
    ControllerConstant("input_max", "input unit", "upper input limit"),
    ControllerConstant("input_offset", "A", "the model's input offset (its plays see i minus it)"),
    ControllerConstant("dt", "s", "sampling period"),
    ControllerConstant("filter_decay", "1",
                       "exp(-alpha dt), the zero-order-hold decay of x_D and z"),
    ControllerConstant("adapt", "flag", "1 runs the adaptation laws (21)-(26), 0 freezes them"),
    ControllerConstant("bound_deadzone", "um", "b_L, b_U adapt only while |e_F| exceeds this"),
)
CONSTANT_NAMES = tuple(constant.name for constant in CONTROLLER_CONSTANTS)
N_CONSTANTS = len(CONTROLLER_CONSTANTS)

# index of each constant in ``ControllerSetup.constants`` (module-level ints: numba compiles
# ``constants[ALPHA]`` to a constant index)
ALPHA = CONSTANT_NAMES.index("alpha")
K = CONSTANT_NAMES.index("k")
BETA_SIGMA = CONSTANT_NAMES.index("beta_sigma")
BETA_W = CONSTANT_NAMES.index("beta_w")
BETA_P = CONSTANT_NAMES.index("beta_p")
GAMMA = CONSTANT_NAMES.index("gamma")
GAMMA_B = CONSTANT_NAMES.index("gamma_b")
LAMBDA_MIN = CONSTANT_NAMES.index("lambda_min")
PLAY_FLOOR = CONSTANT_NAMES.index("play_floor")
DEADZONE_FLOOR = CONSTANT_NAMES.index("deadzone_floor")
INPUT_MIN = CONSTANT_NAMES.index("input_min")
INPUT_MAX = CONSTANT_NAMES.index("input_max")
INPUT_OFFSET = CONSTANT_NAMES.index("input_offset")
DT = CONSTANT_NAMES.index("dt")
FILTER_DECAY = CONSTANT_NAMES.index("filter_decay")
ADAPT = CONSTANT_NAMES.index("adapt")
BOUND_DEADZONE = CONSTANT_NAMES.index("bound_deadzone")

#: The controller's scalar state, in the order of its state vector (``scalars``).
SCALAR_STATE = (
    StateSlot("xd", "desired", "um", "x_D: the reference filter's output (the desired position)"),
    StateSlot("z", "support", "um", "z: the support variable of the saturated input"),
    StateSlot("integral", "integral", "um s", "the integral of e_M"),
    StateSlot("sigma", "sigma", "um", "sigma_hat: the offset estimate"),
    StateSlot("lambda", "lambda", "1/s", "lambda_hat: the bandwidth estimate"),
    StateSlot("b_lower", "bound_lower", "um", "b_L: the lower-bound estimate"),
    StateSlot("b_upper", "bound_upper", "um", "b_U: the upper-bound estimate"),
)
SCALAR_NAMES = tuple(slot.name for slot in SCALAR_STATE)
N_SCALARS = len(SCALAR_STATE)

# index of each scalar in the controller's state vector
XD = SCALAR_NAMES.index("xd")
Z = SCALAR_NAMES.index("z")
INTEGRAL = SCALAR_NAMES.index("integral")
SIGMA = SCALAR_NAMES.index("sigma")
LAMBDA = SCALAR_NAMES.index("lambda")
B_LOWER = SCALAR_NAMES.index("b_lower")
B_UPPER = SCALAR_NAMES.index("b_upper")

#: What one step returns in its ``out`` vector (and :func:`reference_step` in its dict).
STEP_OUTPUTS = ("current", "u", "u_1", "e_F", "u_L", "u_U")
N_OUTPUTS = len(STEP_OUTPUTS)
OUT_CURRENT = STEP_OUTPUTS.index("current")
OUT_U = STEP_OUTPUTS.index("u")
OUT_U_1 = STEP_OUTPUTS.index("u_1")
OUT_E_F = STEP_OUTPUTS.index("e_F")
OUT_U_LOWER = STEP_OUTPUTS.index("u_L")
OUT_U_UPPER = STEP_OUTPUTS.index("u_U")


def _check_indices():
    """Every spec name has its module-level index, and every index its name (at import)."""
    layouts = {"constant": CONSTANT_NAMES, "scalar": SCALAR_NAMES}
    for kind, names in layouts.items():
        if len(set(names)) != len(names):
            raise RuntimeError(f"the controller's {kind} names repeat: {names}")
        for index, name in enumerate(names):
            if globals().get(name.upper()) != index:
                raise RuntimeError(f"the controller's {kind} {name!r} (slot {index}) has no "
                                   f"module-level index {name.upper()} = {index}")


_check_indices()


def pack_constants(values) -> np.ndarray:
    """The constants vector from a mapping name -> value, in :data:`CONTROLLER_CONSTANTS` order.

    Raises
    ------
    ValueError
        A name of the spec is missing or a name is not in it.
    """
    missing = [name for name in CONSTANT_NAMES if name not in values]
    extra = sorted(set(values) - set(CONSTANT_NAMES))
    if missing or extra:
        raise ValueError(f"controller constants do not match CONTROLLER_CONSTANTS: missing "
                         f"{missing}, unknown {extra}")
    return np.array([values[name] for name in CONSTANT_NAMES], dtype=np.float64)


def unpack_constants(constants) -> dict:
    """name -> value of a constants vector (the inverse of :func:`pack_constants`).

    Raises
    ------
    ValueError
        The vector's length is not the spec's.
    """
    if len(constants) != N_CONSTANTS:
        raise ValueError(f"a constants vector of {len(constants)} values, the spec has "
                         f"{N_CONSTANTS}")
    return dict(zip(CONSTANT_NAMES, constants))


@dataclass(frozen=True, eq=False)
class ControllerSetup:
    """Everything the step needs, as flat arrays: built once from a model and the gains.

    Attributes
    ----------
    play_thresholds : (N+1,) array, A (the model's, fixed)
    deadzone_thresholds : (2L+1,) array, PIM-output units (the model's, fixed)
    constants : (N_CONSTANTS,) array, see :data:`CONTROLLER_CONSTANTS`
    scalars0 : (N_SCALARS,) array, see :data:`SCALAR_STATE`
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
        """Fresh (scalars, p_hat, w_hat, play states, anchor) for :func:`_controller_step_at`.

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


def family_table(family: MPIMFamily):
    """A family's knots as flat arrays for the compiled kernels.

    Returns
    -------
    knot_temperatures : (K,) array, °C
    knot_table : (K, (N+1) + (2L+1) + 1) array
        Row k: knot k's play weights, dead-zone weights and offset.
    """
    table = np.column_stack([family.play_weights, family.deadzone_weights, family.offsets])
    return (np.ascontiguousarray(family.temperatures_c, dtype=np.float64),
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


def _floor(epsilon: float, slopes) -> float:
    """epsilon times the largest identified slope, but never above the smallest one, so the
    identified model is always admissible and no slope can fall far below what it was."""
    return float(min(epsilon * np.max(slopes), np.min(slopes)))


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
        "play_floor": _floor(gains.epsilon, play_slopes),
        "deadzone_floor": _floor(gains.epsilon, deadzone_slopes),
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


@kernel()
def _clamp(value, low, high):
    if value < low:
        return low
    if value > high:
        return high
    return value


@kernel()
def _pim_output(state, thresholds, weights, centred_current):
    """Sum_j p_j H_{r_j} after one play update with this current (states not changed)."""
    v = 0.0
    for j in range(thresholds.shape[0]):
        v += weights[j] * play_update(state[j], centred_current, thresholds[j])
    return v


@kernel()
def _segment_inverse(knot_v, rise, slope):
    """knot_v + rise / slope, (3.6); NaN where the slope is not positive.

    The projection keeps every slope at or above its floor, but the weights are rebuilt from
    the floored slopes as differences: once the estimates have grown some 1e16 times beyond
    the floor, re-summing them loses it to round-off and a slope comes out zero or negative.
    There is no inverse then (the loop has diverged); NaN lets the loop's divergence check
    report it with the state, where a division by zero would stop the compiled loop.
    """
    if not slope > 0.0:
        return np.nan
    return knot_v + rise / slope


@kernel()
def _superposition_inverse(y, thresholds, weights):
    """v with S(v) = y for an increasing superposition S (walks the segments outwards)."""
    order = thresholds.shape[0] // 2
    if y >= 0.0:
        slope = weights[order]
        knot_v = 0.0
        knot_y = 0.0
        for i in range(1, order + 1):
            next_y = knot_y + slope * (thresholds[order + i] - knot_v)
            if y < next_y:
                break
            knot_y = next_y
            knot_v = thresholds[order + i]
            slope += weights[order + i]
        return _segment_inverse(knot_v, y - knot_y, slope)
    slope = weights[order]
    knot_v = 0.0
    knot_y = 0.0
    for i in range(1, order + 1):
        next_y = knot_y + slope * (thresholds[order - i] - knot_v)
        if y > next_y:
            break
        knot_y = next_y
        knot_v = thresholds[order - i]
        slope += weights[order - i]
    return _segment_inverse(knot_v, y - knot_y, slope)


@kernel()
def _pim_inverse(v_target, state, thresholds, weights):
    """Centred current c with sum_j p_j clamp(h_j, c - r_j, c + r_j) = v_target.

    Analytic inverse (docs/design.md §3) started from the inverse play states that correspond to the
    forward states h: h'_i = P_i h_i + sum_{j>i} p_j h_j, r'_i = P_i r_i - sum_{j<=i} p_j r_j.
    p'_i = -p_i / (P_i P_{i-1}) is divided in two steps: the product of two small partial
    sums (1e-160 each) underflows to zero where the quotients do not. NaN when a partial sum
    re-summed from the weights is not positive (see :func:`_segment_inverse`).
    """
    n = thresholds.shape[0]
    tail = 0.0
    for j in range(n):
        tail += weights[j] * state[j]
    partial = 0.0
    moment = 0.0
    previous_partial = 0.0
    current = 0.0
    for i in range(n):
        partial += weights[i]
        if not partial > 0.0:
            return np.nan
        moment += weights[i] * thresholds[i]
        tail -= weights[i] * state[i]
        inverse_state = partial * state[i] + tail
        inverse_threshold = partial * thresholds[i] - moment
        if i == 0:
            inverse_weight = 1.0 / weights[0]
        else:
            inverse_weight = -(weights[i] / partial) / previous_partial
        current += inverse_weight * _clamp(inverse_state, v_target - inverse_threshold,
                                           v_target + inverse_threshold)
        previous_partial = partial
    return current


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


@kernel()
def _controller_step(scalars, play_weights, deadzone_weights, play_state, play_thresholds,
                     deadzone_thresholds, constants, reference, measured, out):
    """One sample of the controller; updates the state in place.

    ``constants`` and ``scalars`` are laid out as :data:`CONTROLLER_CONSTANTS` and
    :data:`SCALAR_STATE`; ``out`` receives the sample's :data:`STEP_OUTPUTS` (current, u, u_1,
    e_F, u_L, u_U).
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


def reference_state(setup: ControllerSetup, initial_position_um: float,
                    temperature_c: Optional[float] = None) -> dict:
    """The state :func:`reference_step` updates, at the start of a run.

    Keys ``scalars``, ``p``, ``w``, ``h`` (the estimates and the play states, as
    :meth:`ControllerSetup.initial_state_at` gives them) and, for a family, ``corrections``
    (Delta_p, Delta_w, Delta_sigma laid out as a :func:`family_table` row: zero) and
    ``family`` (the family's row at the last temperature).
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
    """Plain-Python twin of :func:`_controller_step_at`, written from the equations for the tests.

    ``state`` is a dict with ``scalars``, ``p``, ``w``, ``h`` (numpy arrays, updated in place;
    :func:`reference_state` makes one), for a family also ``corrections`` and ``family``:
    this twin holds the corrections Delta themselves (the module docstring), the estimates
    being formed from them at every step. Reads the constants by their
    :data:`CONTROLLER_CONSTANTS` names and the scalars by their :data:`SCALAR_STATE` indices.
    Returns the sample's :data:`STEP_OUTPUTS` (current, u, u_1, e_F, u_L, u_U) by name.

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
