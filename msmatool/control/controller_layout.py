"""The controller's flat arrays by name: its constants, its scalar state and what a step returns.

:data:`CONTROLLER_CONSTANTS` declares the constants (``ControllerSetup.constants``, built by name
with :func:`pack_constants`, read with the module-level indices ``ALPHA``, ``K``, ... or
:func:`unpack_constants`), :data:`SCALAR_STATE` the scalar state (indices ``XD`` ...
``B_UPPER``) and :data:`STEP_OUTPUTS` what a step returns (indices ``OUT_CURRENT`` ...). The
compiled step (:mod:`msmatool.control.controller`), its Python twin
(:mod:`msmatool.control.controller_twin`) and the generated C (``msmatool.codegen.c``) are all
built from these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    ControllerConstant("gamma_b", "1/s^2", "adaptation rate of b_L and b_U"),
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
    StateSlot("b_lower", "bound_lower", "um/s", "b_L: the lower-bound estimate"),
    StateSlot("b_upper", "bound_upper", "um/s", "b_U: the upper-bound estimate"),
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

#: What one step returns in its ``out`` vector (and
#: :func:`~msmatool.control.controller_twin.reference_step` in its dict).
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
