"""Dependency-free C99 for the MPIM, its inverse and the adaptive controller step.

The generated ``msma_model.c`` mirrors :func:`msmatool.control.controller._controller_step`
operation for operation, so a firmware build returns the currents that ``msmatool replay``
computes (the tests compile it and compare). Templates live in ``templates/``.
"""

from __future__ import annotations

from importlib import resources
from string import Template

from msmatool import __version__
from msmatool.control.controller import CONSTANT_NAMES, ControllerGains, controller_setup
from msmatool.formats.modelfile import SCHEMA, ModelDocument

HEADER_NAME = "msma_model.h"
SOURCE_NAME = "msma_model.c"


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
    constants = dict(zip(CONSTANT_NAMES, setup.constants))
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
        "alpha": _literal(constants["alpha"]),
        "k": _literal(constants["k"]),
        "beta_sigma": _literal(constants["beta_sigma"]),
        "beta_w": _literal(constants["beta_w"]),
        "beta_p": _literal(constants["beta_p"]),
        "gamma": _literal(constants["gamma"]),
        "gamma_b": _literal(constants["gamma_b"]),
        "lambda_min": _literal(constants["lambda_min"]),
        "lambda_initial": _literal(setup.scalars0[4]),
        "play_floor": _literal(constants["play_floor"]),
        "deadzone_floor": _literal(constants["deadzone_floor"]),
        "current_min": _literal(constants["current_min"]),
        "current_max": _literal(constants["current_max"]),
        "dt": _literal(constants["dt"]),
        "filter_decay": _literal(constants["filter_decay"]),
        "bound_deadzone": _literal(constants["bound_deadzone"]),
        "adapt": 1 if adapt else 0,
    }
    templates = resources.files("msmatool.codegen").joinpath("templates")
    return {
        name: Template(templates.joinpath(name + ".in").read_text("utf-8")).substitute(values)
        for name in (HEADER_NAME, SOURCE_NAME)
    }
