"""The model file of an identification: the document of an identified model or family, its
fit block from the result, the logs' fitted ranges, the held-out checks, and its provenance.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Optional

from msmatool import __version__
from msmatool.errors import ModelError
from msmatool.formats.modelfile.document import ModelDocument
from msmatool.formats.modelfile.dynamics_block import identified_lag_block
from msmatool.formats.modelfile.fit_block import FitBlock
from msmatool.formats.modelfile.value_checks import json_ready


def identified_document(result, log, units: dict, config: dict, validation=None,
                        orders=None, fitted_rows=slice(None),
                        noise_rms: Optional[float] = None) -> ModelDocument:
    """The model file of an identification: a single model, or a temperature family.

    Parameters
    ----------
    result : IdentificationResult or FamilyResult
        Its ``model`` is an MPIM or an MPIMFamily; its ``fit_dict()`` gives the fit block.
    log : msmatool.formats.logs.Signals, or a sequence of them
        The log it was identified from (roles ``input`` and ``output``), or the logs (of a
        model or a family identified from several).
    units : dict with "input" and "output"
    config : dict
        The resolved configuration, stored in the provenance.
    validation : msmatool.hysteresis.validation.Validation, optional
        Becomes the fit block's ``validation`` block.
    orders : msmatool.hysteresis.validation.OrderSelection, optional
        Becomes the fit block's ``orders`` block (every candidate tried).
    fitted_rows : slice, or a sequence of slices (one per log)
        The samples of each log the model was fitted on (the first part of a split): the
        ``input_range`` and ``output_range`` are theirs (over every log, for several).
    noise_rms : float, optional
        The sensor noise in the fit's residual (:func:`msmatool.hysteresis.noise.
        sensor_noise_rms`), output units.

    Returns
    -------
    ModelDocument
        Its provenance's ``input_sha256`` is the log's SHA-256, or the list of the logs', in
        their order.

    Raises
    ------
    ModelError
        No log, or a number of fitted-row slices that is not the number of logs.
    """
    several = isinstance(log, (list, tuple))
    logs = list(log) if several else [log]
    if not logs:
        raise ModelError("a model file needs the log (or logs) it was identified from")
    rows = (list(fitted_rows) if isinstance(fitted_rows, (list, tuple))
            else [fitted_rows] * len(logs))
    if len(rows) != len(logs):
        raise ModelError(f"{len(logs)} logs but {len(rows)} fitted-row slices")
    fit = result.fit_dict()
    for role in ("input", "output"):
        pieces = [signals.values[role][part] for signals, part in zip(logs, rows)]
        fit[f"{role}_range"] = [float(min(piece.min() for piece in pieces)),
                                float(max(piece.max() for piece in pieces))]
    if noise_rms is not None:
        fit["noise_rms"] = float(noise_rms)
    if validation is not None:
        fit["validation"] = validation.to_dict()
    if orders is not None:
        fit["orders"] = orders.to_dict()
    sha256 = [signals.sha256 for signals in logs] if several else log.sha256
    extra = {}
    bandwidth = result.settings.bandwidth_per_s
    if bandwidth is not None:
        extra["dynamics"] = identified_lag_block(bandwidth, result.bandwidth_search, sha256)
    return ModelDocument(model=result.model, units=units, fit=FitBlock.from_dict(fit),
                         provenance=provenance(sha256, config), extra=extra)


def provenance(input_sha256, config: dict) -> dict:
    """The provenance block: msmatool's version, the input's SHA-256 (str, a list of them, or
    None), the resolved configuration and the creation time (UTC)."""
    return {
        "msmatool": __version__,
        "input_sha256": input_sha256,
        "config": json_ready(config),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
