"""The model document: what a model file holds (:class:`ModelDocument`: the model, its units,
fit, provenance and further blocks) and how it is written (``to_dict``, ``to_json``), with the
schema it is written in.

A new top-level block is written from ``extra`` as it is; one the reader should check gets a
key of its own here and in :mod:`~msmatool.formats.modelfile.reader`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from msmatool.errors import ModelError
from msmatool.formats.modelfile.fit_block import FitBlock
from msmatool.formats.modelfile.model_parameters import family_parameters, single_parameters
from msmatool.formats.modelfile.value_checks import json_ready
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM

#: the schema files are written with
SCHEMA = "msmatool.mpim/2"
#: the first schema, single models only: still read
SCHEMA_V1 = "msmatool.mpim/1"
#: every schema this version reads
READABLE_SCHEMAS = (SCHEMA_V1, SCHEMA)


@dataclass(frozen=True, eq=False)
class ModelDocument:
    """A model with everything its file says about it.

    Attributes
    ----------
    model : MPIM or MPIMFamily
        A single model, or a temperature family (``family`` block of a version 2 file).
    units : dict with "input" and "output"
    fit : FitBlock
        The identification metrics (may hold a ``validation`` block). A mapping given here
        (e.g. a plain dict) is read with :meth:`FitBlock.from_dict`.
    provenance : dict
        msmatool version, input SHA-256 (a list of them, one per knot, for a family identified
        from several logs), resolved configuration, creation time.
    extra : dict
        Further top-level blocks (e.g. ``dynamics``), kept so that rewriting a file loses nothing.
    """

    model: MPIM | MPIMFamily
    units: dict
    fit: FitBlock = field(default_factory=FitBlock)
    provenance: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.model, (MPIM, MPIMFamily)):
            raise ModelError(f"a model document holds an MPIM or an MPIMFamily, got "
                             f"{type(self.model).__name__}")
        if not isinstance(self.fit, FitBlock):
            object.__setattr__(self, "fit", FitBlock.from_dict(self.fit))

    @property
    def is_family(self) -> bool:
        """True when the document holds a temperature family."""
        return isinstance(self.model, MPIMFamily)

    def to_dict(self) -> dict:
        """The model file as JSON-ready data (schema :data:`SCHEMA`; layout in
        :mod:`msmatool.formats.modelfile`)."""
        parameters = (family_parameters(self.model) if self.is_family
                      else single_parameters(self.model))
        document = {
            "schema": SCHEMA,
            **({"family": parameters.pop("family")} if self.is_family else {}),
            "units": dict(self.units),
            **parameters,
            "fit": self.fit.to_dict(),
            "provenance": json_ready(self.provenance),
        }
        for key, value in self.extra.items():
            document.setdefault(key, json_ready(value))
        return document

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def knots_text(family: MPIMFamily) -> str:
    """The knots of a family for a message, e.g. ``3 knots at 22, 37, 52 °C``."""
    temperatures = ", ".join(f"{value:g}" for value in family.temperatures_c)
    return f"{family.knots} knots at {temperatures} °C"


def require_single(document: ModelDocument, command: str, source: str,
                   remedy: str = "a model file identified from one log") -> MPIM:
    """The document's single model, or a ModelError when it holds a temperature family.

    Parameters
    ----------
    document : ModelDocument
    command : str
        What needs the single model, for the message (e.g. ``"export-c"``).
    source : str
        How the message names the model file (its path).
    remedy : str
        What to give instead, completing "(give ...)".

    Returns
    -------
    MPIM

    Raises
    ------
    ModelError
        ``{source}: is a temperature family (3 knots at 22, 37, 52 °C); {command} needs a
        single model (give {remedy})``.
    """
    if isinstance(document.model, MPIMFamily):
        raise ModelError(f"{source}: is a temperature family ({knots_text(document.model)}); "
                         f"{command} needs a single model (give {remedy})")
    return document.model
