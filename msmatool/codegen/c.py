"""Dependency-free C99 for the MPIM, its inverse and the adaptive controller step.

The generated ``msma_model.c`` mirrors :func:`msmatool.control.controller._controller_step`
operation for operation, so a firmware build returns the currents that ``msmatool replay``
computes (the tests compile it and compare). Templates live in ``templates/``.

The controller's layout comes from :mod:`msmatool.control.controller`'s spec: one
``static const`` per entry of ``CONTROLLER_CONSTANTS`` (named ``ctl_<name>``), one struct member
and one ``SLOT_<MEMBER>`` index per entry of ``SCALAR_STATE``. :func:`check_template` fails
when the source template names a constant or slot the spec lacks, or leaves one unused.
"""

from __future__ import annotations

import re
from importlib import resources
from string import Template

from msmatool import __version__
from msmatool.control.controller import (
    CONTROLLER_CONSTANTS, SCALAR_STATE, XD, ControllerGains, ControllerSetup, controller_setup,
)
from msmatool.formats.modelfile import SCHEMA, ModelDocument

HEADER_NAME = "msma_model.h"
SOURCE_NAME = "msma_model.c"
#: prefix of the C constant of each CONTROLLER_CONSTANTS entry, and of each scalar slot's index
CONSTANT_PREFIX = "ctl_"
SLOT_PREFIX = "SLOT_"


def _literal(value: float) -> str:
    """A C double literal that reads back to exactly this value."""
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise ValueError(f"cannot write {text} as a C constant")
    return text if ("." in text or "e" in text) else text + ".0"


def _comment_text(text) -> str:
    """Text safe inside a C block comment on one line."""
    return str(text).replace("*/", "* /").replace("\n", " ").replace("\r", " ")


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


def check_template(source_template: str) -> None:
    """Check the source template against the controller's spec.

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
        raise RuntimeError(f"the C template {SOURCE_NAME}.in is out of step with the "
                           f"controller's spec: " + "; ".join(problems))


def _controller_layout(setup: ControllerSetup) -> dict:
    """The template values generated from the spec: constants, slots, struct members, init."""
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
        constants.append(f"/* {constant.name}: {_comment_text(constant.meaning)} "
                         f"[{_comment_text(constant.unit)}] */\n{declaration}")
    slots = ",\n".join(f"    {slot_identifier(slot.c_field)} = {index}"
                       for index, slot in enumerate(SCALAR_STATE))
    width = max(len(slot.c_field) for slot in SCALAR_STATE) + 1
    members = [f"    msma_real {(slot.c_field + ';').ljust(width)} /* "
               f"{_comment_text(slot.meaning)}, {_comment_text(slot.unit)} */"
               for slot in SCALAR_STATE]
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


def generate_c(document: ModelDocument, gains: ControllerGains, model_sha256: str,
               adapt: bool = True, lambda_initial_per_s=None) -> dict:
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
    """
    model = document.model
    inverse = model.inverse()
    setup = controller_setup(model, gains, adapt, lambda_initial_per_s)
    source_template = read_template(SOURCE_NAME)
    check_template(source_template)
    values = {
        "version": __version__,
        "schema": SCHEMA,
        "model_sha256": model_sha256,
        "input_unit": _comment_text(document.units.get("input")),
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
        **_controller_layout(setup),
    }
    return {
        HEADER_NAME: Template(read_template(HEADER_NAME)).substitute(values),
        SOURCE_NAME: Template(source_template).substitute(values),
    }
