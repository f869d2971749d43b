"""Versioned JSON model files (``"schema": "msmatool.mpim/1"``), never pickle (DESIGN §6).

A model file carries the forward MPIM, its analytic inverse, the fit metrics, units and
provenance. Reading one checks the schema, rebuilds the model from the forward parameters and
checks that the stored inverse still matches the analytic one (a hand-edited forward model with
a stale inverse is refused rather than used).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Optional

import numpy as np

from msmatool import __version__
from msmatool.errors import DataError, ModelError
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

SCHEMA = "msmatool.mpim/1"
_INVERSE_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class ModelDocument:
    """A model with everything its file says about it.

    Attributes
    ----------
    model : MPIM
    units : dict with "input" and "output"
    fit : dict
        The identification metrics (may hold a ``validation`` block).
    provenance : dict
        msmatool version, input SHA-256, resolved configuration, creation time.
    extra : dict
        Further top-level blocks (e.g. ``dynamics``), kept so that rewriting a file loses nothing.
    """

    model: MPIM
    units: dict
    fit: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        model = self.model
        inverse = model.inverse()
        document = {
            "schema": SCHEMA,
            "units": dict(self.units),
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
            "inverse": {
                "deadzone": {
                    "thresholds": inverse.deadzone.thresholds.tolist(),
                    "weights": inverse.deadzone.weights.tolist(),
                },
                "play": {
                    "thresholds": inverse.play.thresholds.tolist(),
                    "weights": inverse.play.weights.tolist(),
                    "initial_state": inverse.play.initial_state.tolist(),
                },
            },
            "fit": _plain(self.fit),
            "provenance": _plain(self.provenance),
        }
        for key, value in self.extra.items():
            document.setdefault(key, _plain(value))
        return document

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays become Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def identified_document(result, log, units: dict, config: dict, validation=None,
                        orders=None, fitted_rows: slice = slice(None)) -> ModelDocument:
    """The model file of an identification.

    Parameters
    ----------
    result : msmatool.hysteresis.identify.IdentificationResult
    log : msmatool.formats.logs.Signals
        The log it was identified from (roles ``input`` and ``output``).
    units : dict with "input" and "output"
    config : dict
        The resolved configuration, stored in the provenance.
    validation : msmatool.hysteresis.validation.Validation, optional
        Becomes the fit block's ``validation`` block.
    orders : msmatool.hysteresis.validation.OrderSelection, optional
        Becomes the fit block's ``orders`` block (every candidate tried).
    fitted_rows : slice
        The samples of ``log`` the model was fitted on (the first part of a split): the
        ``input_range`` and ``output_range`` are theirs.
    """
    fit = result.fit_dict()
    for role in ("input", "output"):
        values = log.values[role][fitted_rows]
        fit[f"{role}_range"] = [float(values.min()), float(values.max())]
    if validation is not None:
        fit["validation"] = validation.to_dict()
    if orders is not None:
        fit["orders"] = orders.to_dict()
    return ModelDocument(model=result.model, units=units, fit=fit,
                         provenance=provenance(log.sha256, config))


def with_dynamics(document: ModelDocument, fit, source: str,
                  input_sha256: Optional[str]) -> ModelDocument:
    """The document with a ``dynamics`` block (added or replaced) from an identified lambda*.

    Parameters
    ----------
    fit : msmatool.control.dynamics.DynamicsFit
    source, input_sha256 : the step-response log it came from
    """
    block = {"lambda": fit.lambda_per_s, "unit": "1/s", "source": source,
             "input_sha256": input_sha256,
             "fit": {k: v for k, v in fit.to_dict().items() if k != "lambda_per_s"}}
    return replace(document, extra={**document.extra, "dynamics": block})


def provenance(input_sha256: Optional[str], config: dict) -> dict:
    return {
        "msmatool": __version__,
        "input_sha256": input_sha256,
        "config": _plain(config),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _numbers(block, key: str, where: str):
    if not isinstance(block, dict):
        raise ModelError(f"'{where}' must be an object")
    if key not in block:
        raise ModelError(f"the model file has no '{where}.{key}'")
    values = block[key]
    if not isinstance(values, list) or not all(_is_number(v) for v in values):
        raise ModelError(f"'{where}.{key}' must be a list of numbers")
    return np.array(values, dtype=np.float64)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(document: dict, key: str) -> float:
    if key not in document:
        raise ModelError(f"the model file has no '{key}'")
    if not _is_number(document[key]):
        raise ModelError(f"'{key}' must be a number, got {document[key]!r}")
    return float(document[key])


def model_from_dict(document: dict, source: str = "model") -> ModelDocument:
    """Rebuild a :class:`ModelDocument` from a parsed model file.

    Raises
    ------
    ModelError
        Wrong or missing schema, missing or malformed parameters, a non-invertible model, or an
        inverse block that does not match the analytic inverse of the forward parameters.
    """
    if not isinstance(document, dict) or "schema" not in document:
        raise ModelError(f"{source}: not an msmatool model file (no 'schema' key)")
    schema = document["schema"]
    if schema != SCHEMA:
        raise ModelError(
            f"{source}: unsupported schema '{schema}' (this msmatool {__version__} reads {SCHEMA})"
        )
    try:
        return _document(document)
    except ModelError as exc:
        raise ModelError(f"{source}: {exc}") from None


def _document(document: dict) -> ModelDocument:
    for key in ("play", "deadzone", "units"):
        if key not in document:
            raise ModelError(f"the model file has no '{key}' block")
    units = document["units"]
    if not isinstance(units, dict) or not all(
        isinstance(units.get(role), str) for role in ("input", "output")
    ):
        raise ModelError("'units' must be an object with string 'input' and 'output'")
    for key in ("fit", "provenance", "inverse"):
        if key in document and not isinstance(document[key], dict):
            raise ModelError(f"'{key}' must be an object")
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
    if "inverse" in document:
        _check_inverse(model, document["inverse"])
    known = {"schema", "units", "input_offset", "play", "deadzone", "offset", "inverse", "fit",
             "provenance"}
    return ModelDocument(
        model=model,
        units={"input": units["input"], "output": units["output"]},
        fit=document.get("fit", {}),
        provenance=document.get("provenance", {}),
        extra={k: v for k, v in document.items() if k not in known},
    )


def _check_inverse(model: MPIM, block: dict):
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
        stored = _numbers(block.get(part, {}), key, f"inverse.{part}")
        scale = max(1.0, float(np.max(np.abs(values))) if values.size else 1.0)
        if stored.shape != values.shape or np.max(np.abs(stored - values)) > _INVERSE_TOLERANCE * scale:
            raise ModelError(
                f"'inverse.{name}' does not match the analytic inverse of the forward "
                "parameters (was the file edited by hand?)"
            )


def read_model(path: str) -> ModelDocument:
    """Read and check a model file."""
    file = Path(path)
    if not file.exists():
        raise DataError(f"{path}: no such model file")
    try:
        document = json.loads(file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{path}: not a JSON model file ({exc})") from None
    return model_from_dict(document, path)
