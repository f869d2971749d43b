"""``export-c``: the model, its inverse and the controller step as dependency-free C99.

A temperature family gets the ``_t`` C API instead (every function takes the sample's
temperature; :func:`msmatool.codegen.c.generate_family_c`), under the same two file names."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from msmatool.errors import DataError, UsageError
from msmatool.workflows.control import controller_gains_for
from msmatool.workflows.inputs import load_model, model_name, model_sha256


@dataclass(frozen=True)
class ExportCRequest:
    """Write ``msma_model.h`` and ``msma_model.c`` into ``output_dir`` (created).

    Attributes
    ----------
    model : str or ModelDocument
        The model file (its path), or the document already read: a single model, or a
        temperature family.
    settings : ControlSettings
        Its gains are baked into the C as constants (dt fixed); without input limits of their
        own, the controller takes the input range of the model's identification log.
    adapt : bool
        False generates the fixed compensator (no adaptation).
    output_dir : str
    """

    model: object  # a model file's path, or a ModelDocument
    settings: object
    adapt: bool
    output_dir: str


@dataclass(frozen=True)
class ExportCOutcome:
    """What was written.

    Attributes
    ----------
    files : tuple of str
        The paths written (header, then source).
    model_sha256 : str
    dt_s : float
        The controller's time step compiled in, s.
    knots : str or None
        A family's knots for a message (``4 knots at 15, 30, 45, 60 °C``); None for a
        single model.
    warnings : tuple of str
        The ``-c`` gains file was tuned for another model.
    """

    files: tuple
    model_sha256: str
    dt_s: float
    knots: Optional[str]
    warnings: tuple = ()  # the -c gains were tuned for another model


def run_export_c(request: ExportCRequest) -> ExportCOutcome:
    """Render both files, then write them (atomically, neither before both are rendered)."""
    from msmatool.codegen.c import generate_c, generate_family_c
    from msmatool.formats.atomic import check_writable, write_atomic
    from msmatool.formats.modelfile import knots_text, quasi_static_lambda
    from msmatool.hysteresis.family import MPIMFamily

    if request.output_dir == "-":
        raise UsageError("export-c writes two files into a folder: - (stdout) cannot hold them",
                         setting="output")
    folder = Path(request.output_dir)
    if folder.exists() and not folder.is_dir():
        raise DataError(f"{request.output_dir}: exists and is not a folder")
    document = load_model(request.model)
    sha256 = model_sha256(request.model)
    warnings = request.settings.tuned_warnings(document, model_name(request.model), sha256)
    gains = controller_gains_for(request.settings, document)
    if isinstance(document.model, MPIMFamily):
        files = generate_family_c(document.model, document.units, gains, sha256,
                                  adapt=request.adapt,
                                  quasi_static_per_s=quasi_static_lambda(document))
        knots = knots_text(document.model)
    else:
        files = generate_c(document, gains, sha256, adapt=request.adapt,
                           quasi_static_per_s=quasi_static_lambda(document))
        knots = None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{request.output_dir}: cannot create the folder ({exc.strerror})") from None
    for name in files:  # both targets checked before either is written
        check_writable(folder / name)
    for name, text in files.items():
        write_atomic(folder / name, text)
    return ExportCOutcome(tuple(str(folder / name) for name in files), sha256, gains.dt_s,
                          knots, warnings)
