"""The model's parameters in a model file: the ``input_offset``, ``play``, ``deadzone``,
``offset`` and ``inverse`` keys of a single model or of a temperature family, written from the
model and read back into one, checked (layout in :mod:`msmatool.formats.modelfile`).

Reading checks the shapes and finiteness of every list, the model's invertibility, that its
outputs stay within double precision, and that the stored inverse matches the analytic inverse
of the forward parameters (a hand-edited forward model with a stale inverse is refused).
"""

from __future__ import annotations

from math import isfinite

import numpy as np

from msmatool.errors import ModelError
from msmatool.formats.modelfile.value_checks import is_number, shown
from msmatool.hysteresis.family import MIN_KNOTS, MPIMFamily
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

#: the unit of a family's knot temperatures (``family.temperature_unit``)
TEMPERATURE_UNIT = "C"
_INVERSE_TOLERANCE = 1e-9


# --------------------------------------------------------------------------- written


def _inverse_block(model: MPIM) -> dict:
    """A single model's ``inverse`` block: its analytic inverse (3.2)–(3.4)."""
    inverse = model.inverse()
    return {
        "deadzone": {
            "thresholds": inverse.deadzone.thresholds.tolist(),
            "weights": inverse.deadzone.weights.tolist(),
        },
        "play": {
            "thresholds": inverse.play.thresholds.tolist(),
            "weights": inverse.play.weights.tolist(),
            "initial_state": inverse.play.initial_state.tolist(),
        },
    }


def single_parameters(model: MPIM) -> dict:
    """The parameter keys of a single model's file, in file order."""
    return {
        "input_offset": model.input_offset,
        "play": {
            "thresholds": model.play.thresholds.tolist(),
            "weights": model.play.weights.tolist(),
            "initial_state": model.play.initial_state.tolist(),
        },
        "deadzone": {
            "thresholds": model.deadzone.thresholds.tolist(),
            "weights": model.deadzone.weights.tolist(),
        },
        "offset": model.offset,
        "inverse": _inverse_block(model),
    }


def family_parameters(family: MPIMFamily) -> dict:
    """The ``family`` block and the parameter keys of a family's file, in file order."""
    knots = [family.knot(k) for k in range(family.knots)]
    return {
        "family": {"temperatures_c": family.temperatures_c.tolist(),
                   "temperature_unit": TEMPERATURE_UNIT},
        "input_offset": family.input_offset,
        "play": {
            "thresholds": family.play_thresholds.tolist(),
            "weights": family.play_weights.tolist(),
            "initial_state": family.initial_state.tolist(),
        },
        "deadzone": {
            "thresholds": family.deadzone_thresholds.tolist(),
            "weights": family.deadzone_weights.tolist(),
        },
        "offset": family.offsets.tolist(),
        "inverse": {"knots": [{"temperature_c": float(temperature), **_inverse_block(model)}
                              for temperature, model in zip(family.temperatures_c, knots)]},
    }


# --------------------------------------------------------------------------- read


def single_model(document: dict) -> MPIM:
    """The single model of a parsed model file (either schema), checked."""
    play_block, deadzone_block = document["play"], document["deadzone"]
    model = MPIM(
        play=PrandtlIshlinskii(
            _numbers(play_block, "thresholds", "play"),
            _numbers(play_block, "weights", "play"),
            _numbers(play_block, "initial_state", "play"),
        ),
        deadzone=Superposition(
            _numbers(deadzone_block, "thresholds", "deadzone"),
            _numbers(deadzone_block, "weights", "deadzone"),
        ),
        offset=_number(document, "offset"),
        input_offset=_number(document, "input_offset"),
    )
    if not model.is_invertible():
        raise ModelError("the model is not invertible")
    _check_representable(model)
    if "inverse" in document:
        _check_inverse(model, document["inverse"])
    return model


def _knot_temperatures(block) -> np.ndarray:
    """``family.temperatures_c``, checked: K >= 2 finite knots, strictly increasing, in °C."""
    if not isinstance(block, dict):
        raise ModelError(f"'family' must be an object, got {shown(block)}")
    if "temperature_unit" not in block:
        raise ModelError("the model file has no 'family.temperature_unit'")
    if block["temperature_unit"] != TEMPERATURE_UNIT:
        raise ModelError(f"'family.temperature_unit' must be \"{TEMPERATURE_UNIT}\" (knot "
                         f"temperatures in °C), got {shown(block['temperature_unit'])}")
    temperatures = _finite_numbers(block, "temperatures_c", "family")
    if temperatures.size < MIN_KNOTS:
        raise ModelError(f"'family.temperatures_c' needs at least {MIN_KNOTS} knot "
                         f"temperatures (one knot is a single model), got {temperatures.size}")
    if np.any(np.diff(temperatures) <= 0):
        raise ModelError("'family.temperatures_c' must be strictly increasing, got "
                         f"{shown(temperatures.tolist())}")
    return temperatures


def _finite_numbers(block: dict, key: str, where: str) -> np.ndarray:
    """:func:`_numbers`, with a message for NaN and infinity (a document built in Python may
    hold them; JSON cannot)."""
    if isinstance(block, dict) and isinstance(block.get(key), list) and any(
            isinstance(value, float) and not isfinite(value) for value in block[key]):
        raise ModelError(f"'{where}.{key}' holds a value that is not finite "
                         f"({shown(block[key])})")
    return _numbers(block, key, where)


def _all_finite_doubles(values: list) -> bool:
    """Whether every number of ``values`` is a finite double (not NaN, not infinite, not an
    integer beyond double precision)."""
    try:
        return bool(np.all(np.isfinite(np.array(values, dtype=np.float64))))
    except OverflowError:  # an integer beyond double precision
        return False


def _per_knot_rows(block: dict, key: str, where: str, knots: int, size: int,
                   each: str) -> np.ndarray:
    """A (knots, size) array from ``block[key]``: one list of ``size`` numbers per knot."""
    if key not in block:
        raise ModelError(f"the model file has no '{where}.{key}'")
    rows = block[key]
    if not isinstance(rows, list) or len(rows) != knots or not all(
            isinstance(row, list) for row in rows):
        raise ModelError(f"'{where}.{key}' of a family must be {knots} lists (one per knot "
                         f"temperature), got {shown(rows)}")
    for index, row in enumerate(rows):
        if len(row) != size or not all(is_number(value) for value in row):
            raise ModelError(f"'{where}.{key}[{index}]' must be a list of {size} numbers (one "
                             f"per {each}), got {shown(row)}")
        if not _all_finite_doubles(row):
            raise ModelError(f"'{where}.{key}[{index}]' holds a value that is not finite in "
                             f"double precision ({shown(row)})")
    return np.array(rows, dtype=np.float64)


def _knot_offsets(document: dict, knots: int) -> np.ndarray:
    if "offset" not in document:
        raise ModelError("the model file has no 'offset'")
    offsets = document["offset"]
    if (not isinstance(offsets, list) or len(offsets) != knots
            or not all(is_number(value) for value in offsets)):
        raise ModelError(f"'offset' of a family must be a list of {knots} numbers (one per knot "
                         f"temperature), got {shown(offsets)}")
    if not _all_finite_doubles(offsets):
        raise ModelError(f"'offset' holds a value that is not finite in double precision "
                         f"({shown(offsets)})")
    return np.array(offsets, dtype=np.float64)


def family_model(document: dict) -> MPIMFamily:
    """The family of a version 2 file (layout in :mod:`msmatool.formats.modelfile`), checked."""
    temperatures = _knot_temperatures(document["family"])
    knots = temperatures.size
    play_block, deadzone_block = document["play"], document["deadzone"]
    for name, block in (("play", play_block), ("deadzone", deadzone_block)):
        if not isinstance(block, dict):
            raise ModelError(f"'{name}' must be an object")
    play_thresholds = _finite_numbers(play_block, "thresholds", "play")
    deadzone_thresholds = _finite_numbers(deadzone_block, "thresholds", "deadzone")
    family = MPIMFamily(
        temperatures_c=temperatures,
        play_thresholds=play_thresholds,
        play_weights=_per_knot_rows(play_block, "weights", "play", knots, play_thresholds.size,
                                    "play threshold"),
        deadzone_thresholds=deadzone_thresholds,
        deadzone_weights=_per_knot_rows(deadzone_block, "weights", "deadzone", knots,
                                        deadzone_thresholds.size, "dead-zone threshold"),
        offsets=_knot_offsets(document, knots),
        input_offset=_number(document, "input_offset"),
        initial_state=_finite_numbers(play_block, "initial_state", "play"),
    )
    for k in range(knots):
        _check_representable(family.knot(k), f" at {temperatures[k]:g} °C")
    if "inverse" in document:
        _check_family_inverse(family, document["inverse"])
    return family


def _check_family_inverse(family: MPIMFamily, block: dict) -> None:
    """``inverse.knots``: the analytic inverse at every knot, each checked as
    :func:`_check_inverse` checks a single model's."""
    if "knots" not in block:
        raise ModelError("the model file has no 'inverse.knots' (a family's inverse holds one "
                         "inverse model per knot)")
    entries = block["knots"]
    if not isinstance(entries, list) or len(entries) != family.knots:
        raise ModelError(f"'inverse.knots' must be a list of {family.knots} inverse models (one "
                         f"per knot temperature), got {shown(entries)}")
    for k, entry in enumerate(entries):
        where = f"inverse.knots[{k}]"
        if not isinstance(entry, dict):
            raise ModelError(f"'{where}' must be an object, got {shown(entry)}")
        temperature = float(family.temperatures_c[k])
        if "temperature_c" not in entry:
            raise ModelError(f"the model file has no '{where}.temperature_c'")
        stored = entry["temperature_c"]
        if not is_number(stored) or stored != temperature:
            raise ModelError(f"'{where}.temperature_c' must be the knot temperature "
                             f"{temperature:g}, got {shown(stored)}")
        _check_inverse(family.knot(k), entry, where, f" at {temperature:g} °C")


def _check_representable(model: MPIM, where: str = "") -> None:
    """Refuse parameters whose outputs overflow double precision (e.g. an offset of 1e308);
    ``where`` completes the messages (a family's knot: `` at 37 °C``)."""
    # in Python floats, which overflow to inf without a warning: checked before use
    widest = float(np.max(np.abs(model.play.thresholds)))
    reach = 2.0 * widest + 1.0
    offset = model.input_offset
    probe = np.array([offset, offset + reach, offset - reach, offset + reach])
    if not np.all(np.isfinite(probe)):
        raise ModelError(f"the play thresholds (largest {widest:.3g}) and the input offset "
                         f"({offset:.3g}) reach beyond double precision: no current in double "
                         "precision runs the model over its widest play")
    # the forward output may overflow, and x - sigma in the inverse: both checked below
    with np.errstate(over="ignore", invalid="ignore"):
        forward = model.predict(probe)
        inverse = model.inverse().compensate(forward) if np.all(np.isfinite(forward)) else forward
    # the metrics square the outputs: beyond 1e150 they overflow
    if not (np.all(np.isfinite(forward)) and np.all(np.isfinite(inverse))
            and np.max(np.abs(forward)) < 1e150):
        raise ModelError(f"the model's output{where} is not finite (or beyond 1e150) over its "
                         "input range: its parameters cannot be represented in double precision")


def _check_inverse(model: MPIM, block: dict, where: str = "inverse", at: str = ""):
    """The stored inverse ``block`` (at ``where`` in the file) against the analytic inverse of
    ``model``; ``at`` completes the message (a family's knot: `` at 37 °C``)."""
    inverse = model.inverse()
    expected = {
        "deadzone.thresholds": inverse.deadzone.thresholds,
        "deadzone.weights": inverse.deadzone.weights,
        "play.thresholds": inverse.play.thresholds,
        "play.weights": inverse.play.weights,
        "play.initial_state": inverse.play.initial_state,
    }
    for name, values in expected.items():
        part, key = name.split(".")
        stored = _numbers(block.get(part, {}), key, f"{where}.{part}")
        scale = max(1.0, float(np.max(np.abs(values))) if values.size else 1.0)
        with np.errstate(over="ignore"):  # a difference beyond double precision is inf: refused
            mismatch = (stored.shape != values.shape
                        or np.max(np.abs(stored - values)) > _INVERSE_TOLERANCE * scale)
        if mismatch:
            raise ModelError(
                f"'{where}.{name}' does not match the analytic inverse of the forward "
                f"parameters{at} (was the file edited by hand?)"
            )


def _numbers(block, key: str, where: str):
    if not isinstance(block, dict):
        raise ModelError(f"'{where}' must be an object")
    if key not in block:
        raise ModelError(f"the model file has no '{where}.{key}'")
    values = block[key]
    if not isinstance(values, list) or not all(is_number(v) for v in values):
        raise ModelError(f"'{where}.{key}' must be a list of numbers")
    try:
        array = np.array(values, dtype=np.float64)
    except OverflowError:  # an integer beyond double precision
        raise ModelError(f"'{where}.{key}' holds a number too large for double precision") \
            from None
    if not np.all(np.isfinite(array)):
        raise ModelError(f"'{where}.{key}' holds a number too large for double precision")
    return array


def _number(document: dict, key: str) -> float:
    if key not in document:
        raise ModelError(f"the model file has no '{key}'")
    if not is_number(document[key]):
        raise ModelError(f"'{key}' must be a number, got {shown(document[key])}")
    try:
        value = float(document[key])
    except OverflowError:  # an integer beyond double precision
        raise ModelError(f"'{key}' is too large for double precision") from None
    return value
