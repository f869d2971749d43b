"""Dependency-free C99 for the MPIM, its inverse and the adaptive controller step.

The generated ``msma_model.c`` mirrors :func:`msmatool.control.controller._controller_step`
operation for operation, so a firmware build returns the currents that ``msmatool replay``
computes (the tests compile it and compare). Templates live in ``templates/``.

A temperature family (:class:`~msmatool.hysteresis.family.MPIMFamily`) gets its own pair of
files (:func:`generate_family_c`, templates ``msma_family.*.in``, written under the same names):
the knot table and the ``_t`` functions (forward, inverse, controller), which take the sample's
temperature. A family has no temperature-free functions: one would have to pick a temperature
the caller never gave, so firmware written for a single model's API fails to build against a
family's header instead. A single model's header is unchanged by families. The controller's
step on its estimates (``controller_update``) is written once, in the single model's source
template between :data:`CONTROLLER_BEGIN` and :data:`CONTROLLER_END`, and a family's source
takes that section in (:func:`controller_functions`), so the two controllers cannot drift
apart.

The controller's layout comes from :mod:`msmatool.control.controller_layout`'s spec: one
``static const`` per entry of ``CONTROLLER_CONSTANTS`` (named ``ctl_<name>``), one struct member
and one ``SLOT_<MEMBER>`` index per entry of ``SCALAR_STATE``. :func:`check_template` fails
when the source template names a constant or slot the spec lacks, or leaves one unused.

**Units.** The spec writes the units of its constants and slots in the MSMA's units
(:data:`SPEC_UNITS`: ``A`` in, ``um`` out, e.g. ``1/(s A^2)``, ``um s``). Every unit the
generated comments give is the model file's instead (``document.units``; a family's ``units``):
:func:`model_unit` puts the model's input and output units in place of ``A`` and ``um``, so a
piezo model in V and nm gets ``1/(s V^2)``, ``nm s``, and the MSMA's own files read as the spec
does. :func:`_controller_layout` fails on a spec unit with a word it cannot derive (a unit
added to the spec that no model unit stands for), rather than writing a unit the model may
not be in.
"""

from __future__ import annotations

import re
from importlib import resources
from string import Template

from msmatool import __version__
from msmatool.control.controller import ControllerGains
from msmatool.control.controller_arrays import ControllerSetup, controller_setup
from msmatool.control.controller_layout import CONTROLLER_CONSTANTS, SCALAR_STATE, XD
from msmatool.errors import ModelError
from msmatool.formats.modelfile import SCHEMA, ModelDocument
from msmatool.hysteresis.family import MPIMFamily
from msmatool.units import input_quantity

HEADER_NAME = "msma_model.h"
SOURCE_NAME = "msma_model.c"
#: the templates of a family's two files (written as HEADER_NAME and SOURCE_NAME)
FAMILY_HEADER_TEMPLATE = "msma_family.h"
FAMILY_SOURCE_TEMPLATE = "msma_family.c"
#: the lines that open and close the controller's functions in the single model's source
#: template; a family's source takes that section in at ``$controller_functions``
CONTROLLER_BEGIN = ("/* ---- the controller's functions: a family's C takes them from here, up "
                    "to the end mark ---- */\n")
CONTROLLER_END = "/* ---- end of the controller's functions ---- */\n"
#: prefix of the C constant of each CONTROLLER_CONSTANTS entry, and of each scalar slot's index
CONSTANT_PREFIX = "ctl_"
SLOT_PREFIX = "SLOT_"
#: the units CONTROLLER_CONSTANTS and SCALAR_STATE write their units in: the spec's ``A`` is
#: the model's input unit, its ``um`` the model's output unit (:func:`model_unit`)
SPEC_UNITS = {"input": "A", "output": "um"}
#: what a spec unit may hold besides SPEC_UNITS' words: seconds, the dimensionless 1, the C
#: flag, and the units named by role (already the model's whatever it is in)
_UNIT_WORDS = {"s", "1", "flag"}
_ROLE_UNITS = {"input unit", "p_hat units", "w_hat units"}
#: what makes a unit compound (it takes parentheses inside a product, quotient or power)
_COMPOUND = re.compile(r"[\s/*^·()-]")


def _literal(value: float) -> str:
    """A C double literal that reads back to exactly this value."""
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise ValueError(f"cannot write {text} as a C constant")
    return text if ("." in text or "e" in text) else text + ".0"


def _comment_text(text) -> str:
    """Text safe inside a C block comment on one line: no line break, and neither ``*/`` (which
    would end it) nor ``/*`` (a comment within a comment, an error under ``-Werror``)."""
    text = re.sub(r"[\n\r\v\f]", " ", str(text))
    while "/*" in text or "*/" in text:  # "*/*" loses one pair and still holds the other
        text = text.replace("/*", "/ *").replace("*/", "* /")
    return text


def model_unit(spec_unit: str, units) -> str:
    """The spec's unit ``spec_unit`` (in :data:`SPEC_UNITS`) in the model's ``units``.

    Each ``A`` becomes ``units["input"]`` and each ``um`` ``units["output"]``, in parentheses
    when the model's unit is compound and the spec's unit has more than it (``1/(s A^2)`` in
    ``m/s`` is ``1/(s (m/s)^2)``). A blank model unit is written as its role ("input unit",
    "output unit"). Units named by role ("input unit", "p_hat units") stay as they are.

    Raises
    ------
    RuntimeError
        ``spec_unit`` holds a word that is neither a SPEC_UNITS unit nor one of ``s``, ``1``,
        ``flag`` (so it could not be written in the model's units).
    """
    if spec_unit in _ROLE_UNITS:
        return spec_unit
    words = set(re.findall(r"[^\s/*^()0-9.+-]+|1", spec_unit))
    unknown = words - _UNIT_WORDS - set(SPEC_UNITS.values())
    if unknown:
        raise RuntimeError(f"the controller's spec writes the unit {spec_unit!r} with "
                           f"{sorted(unknown)}, which the C export cannot put in the model's "
                           f"units (it knows {SPEC_UNITS['input']!r} and "
                           f"{SPEC_UNITS['output']!r})")
    replacements = {}
    for role, reference in SPEC_UNITS.items():
        unit = str(units.get(role) or "").strip() or f"{role} unit"
        if spec_unit.strip() != reference and _COMPOUND.search(unit):
            unit = f"({unit})"
        replacements[reference] = unit
    pattern = "|".join(re.escape(reference) for reference in SPEC_UNITS.values())
    return re.sub(rf"(?<![\w])(?:{pattern})(?![\w])",
                  lambda match: replacements[match.group(0)], spec_unit)


def _array(values) -> str:
    return ", ".join(_literal(v) for v in values)


def constant_identifier(name: str) -> str:
    """The C name of the controller constant ``name`` (an entry of CONTROLLER_CONSTANTS)."""
    return CONSTANT_PREFIX + name


def slot_identifier(c_field: str) -> str:
    """The C name of the index of the scalar slot held in struct member ``c_field``."""
    return SLOT_PREFIX + c_field.upper()


def read_template(name: str) -> str:
    """The text of template ``name + ".in"``."""
    templates = resources.files("msmatool.codegen").joinpath("templates")
    return templates.joinpath(name + ".in").read_text("utf-8")


def controller_functions() -> str:
    """The controller's functions (its step on the estimates, ``controller_update``), as the
    single model's source template holds them between :data:`CONTROLLER_BEGIN` and
    :data:`CONTROLLER_END` (placeholder-free C)."""
    template = read_template(SOURCE_NAME)
    begin, end = template.find(CONTROLLER_BEGIN), template.find(CONTROLLER_END)
    if begin < 0 or end < begin:
        raise RuntimeError(f"the C template {SOURCE_NAME}.in has lost the marks around the "
                           "controller's functions")
    section = template[begin:end + len(CONTROLLER_END)]
    if "$" in section:
        raise RuntimeError(f"the controller's functions in {SOURCE_NAME}.in use a template "
                           "placeholder, which a family's C does not fill")
    return section


def check_template(source_template: str, template_name: str = SOURCE_NAME + ".in") -> None:
    """Check the source template against the controller's spec.

    Parameters
    ----------
    source_template : str
        The source template's text (a family's: with :func:`controller_functions` added).
    template_name : str
        How the error names the template.

    Raises
    ------
    RuntimeError
        The template uses a ``ctl_`` constant or ``SLOT_`` index that the spec lacks, leaves
        a constant of CONTROLLER_CONSTANTS unused, or never touches (``c-><member>``) the
        struct member of a slot of SCALAR_STATE.
    """
    spec_constants = {constant_identifier(c.name) for c in CONTROLLER_CONSTANTS}
    used_constants = set(re.findall(r"\b" + CONSTANT_PREFIX + r"\w+", source_template))
    spec_slots = {slot_identifier(slot.c_field) for slot in SCALAR_STATE}
    used_slots = set(re.findall(r"\b" + SLOT_PREFIX + r"\w+", source_template))
    untouched = [slot.c_field for slot in SCALAR_STATE
                 if not re.search(r"c->" + slot.c_field + r"\b", source_template)]
    problems = []
    if used_constants - spec_constants:
        problems.append(f"constants not in CONTROLLER_CONSTANTS: "
                        f"{sorted(used_constants - spec_constants)}")
    if spec_constants - used_constants:
        problems.append(f"constants of CONTROLLER_CONSTANTS it never uses: "
                        f"{sorted(spec_constants - used_constants)}")
    if used_slots - spec_slots:
        problems.append(f"slots not in SCALAR_STATE: {sorted(used_slots - spec_slots)}")
    if untouched:
        problems.append(f"members of SCALAR_STATE it never reads or writes: {untouched}")
    if problems:
        raise RuntimeError(f"the C template {template_name} is out of step with the "
                           f"controller's spec: " + "; ".join(problems))


def _controller_layout(setup: ControllerSetup, units) -> dict:
    """The template values generated from the spec: constants, slots, struct members, init
    (their comments' units in the model's ``units``, :func:`model_unit`)."""
    if setup.constants.size != len(CONTROLLER_CONSTANTS):
        raise RuntimeError(f"{setup.constants.size} controller constants, the spec has "
                           f"{len(CONTROLLER_CONSTANTS)}")
    constants = []
    for constant, value in zip(CONTROLLER_CONSTANTS, setup.constants):
        if constant.is_flag:
            if value not in (0.0, 1.0):
                raise ValueError(f"the flag {constant.name} is {value!r}, not 0 or 1")
            declaration = f"static const int {constant_identifier(constant.name)} = {int(value)};"
        else:
            declaration = (f"static const msma_real {constant_identifier(constant.name)} = "
                           f"{_literal(value)};")
        unit = _comment_text(model_unit(constant.unit, units))
        constants.append(f"/* {constant.name}: {_comment_text(constant.meaning)} "
                         f"[{unit}] */\n{declaration}")
    slots = ",\n".join(f"    {slot_identifier(slot.c_field)} = {index}"
                       for index, slot in enumerate(SCALAR_STATE))
    width = max(len(slot.c_field) for slot in SCALAR_STATE) + 1
    members = [f"    msma_real {(slot.c_field + ';').ljust(width)} /* "
               f"{_comment_text(slot.meaning)}, {_comment_text(model_unit(slot.unit, units))} "
               "*/" for slot in SCALAR_STATE]
    init = [f"    c->{slot.c_field} = "
            + ("(msma_real)initial_position;" if index == XD
               else f"{_literal(setup.scalars0[index])};")
            for index, slot in enumerate(SCALAR_STATE)]
    return {
        "controller_constants": "\n".join(constants),
        "scalar_slots": "enum {\n" + slots + "\n};",
        "scalar_count": len(SCALAR_STATE),
        "controller_scalars": "\n".join(members),
        "controller_scalars_init": "\n".join(init),
    }


def _lag_note(bandwidth_per_s) -> str:
    """The header's lines for a model identified through a first-order lag ("" without)."""
    if bandwidth_per_s is None:
        return ""
    return (f"\n * Identified through a first-order lag, lambda* = {bandwidth_per_s:.6g} 1/s: the "
            "forward\n * functions give the quasi-static characteristic u2, and the "
            "displacement is its output\n * through that lag (the controller's lambda_hat "
            "starts there). The inverse functions\n * invert u2 only: to follow a desired "
            "displacement xd without the controller, give\n * them u2[k] = (xd[k+1] - d xd[k]) "
            "/ (1 - d), d = exp(-lambda* dt), as msmatool\n * compensate does.")


def _input_words(unit) -> str:
    """The header's words for the input: ``current`` for a current, else what it is and that
    the functions' ``current`` arguments carry it (a piezo stage's voltage)."""
    quantity = input_quantity(unit)
    return quantity if quantity == "current" else f"{quantity} (the functions' `current`)"


def generate_c(document: ModelDocument, gains: ControllerGains, model_sha256: str,
               adapt: bool = True, lambda_initial_per_s=None,
               quasi_static_per_s=None) -> dict:
    """The two files' texts, ``{"msma_model.h": ..., "msma_model.c": ...}``.

    Parameters
    ----------
    document : ModelDocument
        The identified model (its parameters become ``static const`` arrays).
    gains : ControllerGains
        The controller's gains, limits and dt, compiled in.
    model_sha256 : str
        SHA-256 of the model file, written into both files.
    adapt : bool
        False generates the fixed-compensator controller.
    lambda_initial_per_s : float, optional
        lambda_hat(0) from the model file's dynamics block (else the gains').
    quasi_static_per_s : float, optional
        lambda* of the lag the model was identified through (the header says so).
    """
    model = document.model
    if isinstance(model, MPIMFamily):
        raise ModelError("the single-model C needs one MPIM, got a temperature family of "
                         f"{model.knots} knots (its C comes from generate_family_c)")
    inverse = model.inverse()
    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    source_template = read_template(SOURCE_NAME)
    check_template(source_template)
    values = {
        "version": __version__,
        "schema": SCHEMA,
        "model_sha256": model_sha256,
        "input_unit": _comment_text(document.units.get("input")),
        "input_words": _input_words(document.units.get("input")),
        "lag_note": _lag_note(quasi_static_per_s),
        "output_unit": _comment_text(document.units.get("output")),
        "dt_s": f"{gains.dt_s:g}",
        "dt_literal": _literal(gains.dt_s),
        "play_count": model.play.thresholds.size,
        "deadzone_count": model.deadzone.thresholds.size,
        "play_thresholds": _array(model.play.thresholds),
        "play_weights": _array(model.play.weights),
        "play_state": _array(model.play.initial_state),
        "deadzone_thresholds": _array(model.deadzone.thresholds),
        "deadzone_weights": _array(model.deadzone.weights),
        "offset": _literal(model.offset),
        "input_offset": _literal(model.input_offset),
        "inverse_deadzone_thresholds": _array(inverse.deadzone.thresholds),
        "inverse_deadzone_weights": _array(inverse.deadzone.weights),
        "inverse_play_thresholds": _array(inverse.play.thresholds),
        "inverse_play_weights": _array(inverse.play.weights),
        "inverse_play_state": _array(inverse.play.initial_state),
        **_controller_layout(setup, document.units),
    }
    return {
        HEADER_NAME: Template(read_template(HEADER_NAME)).substitute(values),
        SOURCE_NAME: Template(source_template).substitute(values),
    }


def _knot_rows(values, temperatures_c) -> str:
    """One ``{...},`` initializer row per knot, each marked with its temperature."""
    return "\n".join(f"    {{{_array(row)}}}, /* {temperature:g} degC */"
                      for row, temperature in zip(values, temperatures_c))


def generate_family_c(family: MPIMFamily, units, gains: ControllerGains, model_sha256: str,
                      adapt: bool = True, lambda_initial_per_s=None,
                      quasi_static_per_s=None) -> dict:
    """The two files' texts for a temperature family: ``{"msma_model.h": ..., "msma_model.c":
    ...}``.

    The header declares the knot table ``msma_knot_temperatures_c``, ``msma_model_init``,
    ``msma_forward_step_t(state, current, temperature_c)``,
    ``msma_inverse_step_t(state, displacement, temperature_c)``,
    ``msma_outside_knots(temperature_c)``, ``msma_controller_init_t(c, initial_position,
    temperature_c)`` and ``msma_controller_step_t(c, reference, measured_position,
    temperature_c)``, and no function without a temperature. The source mirrors
    :meth:`MPIMFamily.run` and :meth:`MPIMFamily.compensate` sample by sample, and the
    family's controller step (``_controller_step_at`` of :mod:`msmatool.control.controller`:
    the estimates follow the family's values at the measured temperature, then today's step),
    with the knots as ``static const`` tables.

    Parameters
    ----------
    family : MPIMFamily
        K knots; its weights (K, N+1) and (K, 2L+1) and offsets (K,) become tables.
    units : mapping with "input" and "output"
        The units of current and displacement (the model file's): the header's comment and
        every unit of the controller's comments are written in them (:func:`model_unit`).
    gains : ControllerGains
        The controller's gains, limits and dt, compiled in.
    model_sha256 : str
        SHA-256 of the model file, written into both files (with the schema msmatool writes).
    adapt : bool
        False generates the fixed-compensator controller (its estimates still follow the
        family).
    lambda_initial_per_s : float, optional
        lambda_hat(0) from the model file's dynamics block (else the gains').
    quasi_static_per_s : float, optional
        lambda* of the lag the family was identified through (the header says so).

    Raises
    ------
    ModelError
        ``family`` is not an :class:`MPIMFamily`.
    """
    if not isinstance(family, MPIMFamily):
        raise ModelError(f"the family C needs a temperature family, got {type(family).__name__}")
    setup = controller_setup(family, gains, adapt, lambda_initial_per_s)
    shared = controller_functions()
    source_template = read_template(FAMILY_SOURCE_TEMPLATE)
    check_template(source_template + shared, FAMILY_SOURCE_TEMPLATE + ".in")
    temperatures = family.temperatures_c
    values = {
        "version": __version__,
        "schema": SCHEMA,
        "model_sha256": model_sha256,
        "input_unit": _comment_text(units.get("input")),
        "input_words": _input_words(units.get("input")),
        "lag_note": _lag_note(quasi_static_per_s),
        "output_unit": _comment_text(units.get("output")),
        "dt_s": f"{gains.dt_s:g}",
        "dt_literal": _literal(gains.dt_s),
        "knot_count": family.knots,
        "play_count": family.play_thresholds.size,
        "deadzone_count": family.deadzone_thresholds.size,
        "knot_temperatures": _array(temperatures),
        "play_thresholds": _array(family.play_thresholds),
        "play_state": _array(family.initial_state),
        "deadzone_thresholds": _array(family.deadzone_thresholds),
        "input_offset": _literal(family.input_offset),
        "knot_play_weights": _knot_rows(family.play_weights, temperatures),
        "knot_deadzone_weights": _knot_rows(family.deadzone_weights, temperatures),
        "knot_offsets": _array(family.offsets),
        "controller_functions": shared,
        **_controller_layout(setup, units),
    }
    return {
        HEADER_NAME: Template(read_template(FAMILY_HEADER_TEMPLATE)).substitute(values),
        SOURCE_NAME: Template(source_template).substitute(values),
    }
