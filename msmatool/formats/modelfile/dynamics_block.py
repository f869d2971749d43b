"""The ``dynamics`` block of a model file: the first-order lag (lambda*, 1/s) between the
model's output and the displacement, written by ``msmatool dynamics`` (a lag identified from a
step log) or by ``identify --bandwidth-per-s`` (a model identified through its lag), and read
back by the commands that run the model.

The block is a plain object in :attr:`ModelDocument.extra
<msmatool.formats.modelfile.document.ModelDocument.extra>` (written back as it is); its keys
are ``lambda``, ``unit``, ``source``, ``input_sha256``, ``fit`` and the flag
:data:`QUASI_STATIC_KEY`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Optional

from msmatool.errors import DataError, ModelError
from msmatool.formats.modelfile.document import ModelDocument
from msmatool.formats.modelfile.value_checks import shown

#: the dynamics block's flag of a model identified *through* its lag (``identify
#: --bandwidth-per-s``): the MPIM is the quasi-static characteristic, and the displacement it
#: predicts is its output through the lag. Without it (``msmatool dynamics`` on a model fitted
#: to the displacement itself) the MPIM predicts the displacement, and the lag is the plant's.
QUASI_STATIC_KEY = "quasi_static_model"


def identified_lag_block(bandwidth_per_s: float, search, input_sha256) -> dict:
    """The dynamics block of a model identified through its lag (``identify
    --bandwidth-per-s``): its lambda*, given or found by ``search`` (the lag search's report,
    or None for a given lambda*), and the SHA-256 of the log(s) it was identified from."""
    return {
        "lambda": float(bandwidth_per_s), "unit": "1/s", "source": "identify",
        "input_sha256": input_sha256, QUASI_STATIC_KEY: True,
        "fit": {"chosen_by": "given" if search is None else "search",
                **({} if search is None else {"search": search.to_dict()})}}


def with_dynamics(document: ModelDocument, fit, source: str,
                  input_sha256: Optional[str]) -> ModelDocument:
    """The document with a ``dynamics`` block (added or replaced) from an identified lambda*.

    A model identified through a lag stays quasi-static (the block keeps its flag): the new
    lambda* replaces the old one in its predictions.

    Parameters
    ----------
    fit : msmatool.control.step_response.DynamicsFit
    source, input_sha256 : the step-response log it came from
    """
    block = {"lambda": fit.lambda_per_s, "unit": "1/s", "source": source,
             "input_sha256": input_sha256,
             "fit": {k: v for k, v in fit.to_dict().items() if k != "lambda_per_s"}}
    if quasi_static_lambda(document) is not None:
        block[QUASI_STATIC_KEY] = True
    return replace(document, extra={**document.extra, "dynamics": block})


def quasi_static_lambda(document: ModelDocument) -> Optional[float]:
    """lambda* (1/s) of the lag a model was identified through, or None when its MPIM predicts
    the displacement itself (no dynamics block, or one without :data:`QUASI_STATIC_KEY`).

    Raises
    ------
    ModelError
        A dynamics block whose flag is not true or false.
    DataError
        Its lambda is not a finite number > 0 when the flag is set (:func:`dynamics_lambda`).
    """
    block = document.extra.get("dynamics")
    if not isinstance(block, Mapping) or QUASI_STATIC_KEY not in block:
        return None
    flag = block[QUASI_STATIC_KEY]
    if not isinstance(flag, bool):
        raise ModelError(f"'dynamics.{QUASI_STATIC_KEY}' must be true or false, got "
                         f"{shown(flag)}")
    return dynamics_lambda(document) if flag else None


def dynamics_lambda(document: ModelDocument) -> Optional[float]:
    """lambda* (1/s) from a model file's dynamics block, or None without one.

    Raises
    ------
    DataError
        A dynamics block whose lambda is not a finite number > 0.
    """
    dynamics = document.extra.get("dynamics")
    if dynamics is None:
        return None
    value = dynamics.get("lambda") if isinstance(dynamics, dict) else None
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0
            or not value < 1e300):  # a JSON integer may exceed double precision
        raise DataError(f"the model file's dynamics.lambda must be a finite number > 0, got "
                        f"{value!r}")
    return float(value)
