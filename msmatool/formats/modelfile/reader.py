"""Model files read: the file's JSON (refused with one line naming the file when it is not a
model file), its schema version (``msmatool.mpim/1`` single models are still read), the
top-level blocks, and the model rebuilt from its parameters and checked.
"""

from __future__ import annotations

import json
from pathlib import Path

from msmatool import __version__
from msmatool.errors import DataError, ModelError
from msmatool.formats.modelfile.document import (
    READABLE_SCHEMAS, SCHEMA, SCHEMA_V1, ModelDocument,
)
from msmatool.formats.modelfile.fit_block import FitBlock
from msmatool.formats.modelfile.model_parameters import family_model, single_model
from msmatool.units import UNIT_TEXT_REFUSES, is_unit_text


def read_model(path: str) -> ModelDocument:
    """Read and check a model file."""
    file = Path(path)
    if path == "-" and not file.exists():
        raise DataError("-: a model is read from its file, not from stdin (which a command's "
                        "log may take): write it with -o FILE and name the file")
    if not file.exists():
        raise DataError(f"{path}: no such model file")
    if file.is_dir():
        raise DataError(f"{path}: is a directory, not a model file")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ModelError(f"{path}: not a JSON model file ({exc})") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot read the model file ({exc.strerror})") from None

    def refuse(constant):
        raise ModelError(f"{path}: not a JSON model file ({constant} is not a JSON number)")

    try:
        document = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not a JSON model file ({exc})") from None
    except RecursionError:
        raise ModelError(f"{path}: not a model file (its JSON is nested too deeply)") from None
    try:
        return model_from_dict(document, path)
    except RecursionError:
        raise ModelError(f"{path}: not a model file (its JSON is nested too deeply)") from None


def model_from_dict(document: dict, source: str = "model") -> ModelDocument:
    """Rebuild a :class:`ModelDocument` from a parsed model file (either schema of
    :data:`READABLE_SCHEMAS`; a single model or, in version 2, a family).

    Raises
    ------
    ModelError
        Wrong or missing schema, missing or malformed parameters, a non-invertible model (or
        knot), an inverse block that does not match the analytic inverse of the forward
        parameters, a malformed family (fewer than two knots, knots not strictly increasing,
        per-knot parameters of the wrong shape, values that are not finite), or a fit block
        key of the wrong type (:meth:`FitBlock.from_dict`).
    """
    if not isinstance(document, dict) or "schema" not in document:
        raise ModelError(f"{source}: not an msmatool model file (no 'schema' key)")
    schema = document["schema"]
    if schema not in READABLE_SCHEMAS:
        raise ModelError(
            f"{source}: unsupported schema '{schema}' (this msmatool {__version__} reads "
            f"{' and '.join(READABLE_SCHEMAS)})"
        )
    try:
        if "family" in document and schema == SCHEMA_V1:
            raise ModelError(f"a 'family' block needs the schema {SCHEMA}, the file says "
                             f"{SCHEMA_V1}")
        return _document(document)
    except ModelError as exc:
        raise ModelError(f"{source}: {exc}") from None


_KNOWN_KEYS = {"schema", "units", "input_offset", "play", "deadzone", "offset", "inverse", "fit",
               "provenance"}


def _document(document: dict) -> ModelDocument:
    """The document of a parsed file whose schema this version reads: its top-level blocks
    checked, the model rebuilt, further blocks kept in ``extra``."""
    for key in ("play", "deadzone", "units"):
        if key not in document:
            raise ModelError(f"the model file has no '{key}' block")
    units = document["units"]
    if not isinstance(units, dict) or not all(
        isinstance(units.get(role), str) for role in ("input", "output")
    ):
        raise ModelError("'units' must be an object with string 'input' and 'output'")
    for role in ("input", "output"):
        if not is_unit_text(units[role]):
            # it would go into every CSV header and C comment written from the model
            raise ModelError(f"the {role} unit {units[role]!r} is not a unit's text (a unit has "
                             f"no {UNIT_TEXT_REFUSES}, and no space at its ends)")
    for key in ("fit", "provenance", "inverse"):
        if key in document and not isinstance(document[key], dict):
            raise ModelError(f"'{key}' must be an object")
    if "family" in document:
        model = family_model(document)
        known = _KNOWN_KEYS | {"family"}
    else:
        model = single_model(document)
        known = _KNOWN_KEYS
    return ModelDocument(
        model=model,
        units={"input": units["input"], "output": units["output"]},
        fit=FitBlock.from_dict(document.get("fit", {})),
        provenance=document.get("provenance", {}),
        extra={k: v for k, v in document.items() if k not in known},
    )
