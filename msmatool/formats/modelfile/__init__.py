"""Versioned JSON model files (``"schema": "msmatool.mpim/2"``), never pickle (docs/design.md §6).

A model file carries the forward MPIM, its analytic inverse, the fit metrics, units and
provenance. Reading one checks the schema, rebuilds the model from the forward parameters and
checks that the stored inverse still matches the analytic one (a hand-edited forward model with
a stale inverse is refused rather than used).

**Schemas.** Files are written as ``msmatool.mpim/2``; files of ``msmatool.mpim/1`` (which
hold a single model, in the same layout as a single model of version 2) are still read. A
version 2 file holds either a single model or a temperature family
(:class:`~msmatool.hysteresis.family.MPIMFamily`, docs/design.md §7).

**A single model** (both versions)::

    "units":        {"input": "A", "output": "um"}
    "input_offset": i_0                               (input units)
    "play":         {"thresholds": (N+1,), "weights": (N+1,), "initial_state": (N+1,)}
    "deadzone":     {"thresholds": (2L+1,), "weights": (2L+1,)}
    "offset":       sigma                             (output units)
    "inverse":      {"deadzone": {"thresholds", "weights"},
                     "play": {"thresholds", "weights", "initial_state"}}

**A family** of K >= 2 knots (version 2 only) is marked by a ``family`` block; what the knots
share keeps its single-model place and shape, what each knot has becomes one entry per knot, in
the order of ``family.temperatures_c``::

    "family":       {"temperatures_c": (K,) strictly increasing, "temperature_unit": "C"}
    "units", "input_offset"                           shared, as for a single model
    "play":         {"thresholds": (N+1,) shared, "initial_state": (N+1,) shared,
                     "weights": K lists of N+1}
    "deadzone":     {"thresholds": (2L+1,) shared, "weights": K lists of 2L+1}
    "offset":       K numbers
    "inverse":      {"knots": K objects {"temperature_c": T_k, "deadzone": {...},
                                         "play": {...}}}

each entry of ``inverse.knots`` being the analytic inverse of the model at that knot, in the
layout of a single model's ``inverse`` block (checked on reading like one). Between the knots
a reader interpolates the weights and the offset linearly, and holds the nearest knot's outside
them; every interpolated model is invertible when the knots are (docs/design.md §7).

Both layouts share the ``fit`` and ``provenance`` blocks and keep further top-level blocks
(e.g. ``dynamics``) when a file is rewritten. Commands that need a single model call
:func:`require_single`, which refuses a family with one line saying so.

The fit block is typed (:class:`FitBlock`, with its :class:`ValidationBlock`,
:class:`OrdersBlock`, :class:`RefinementBlock`, :class:`ThresholdSearchBlock` and
:class:`GlitchesBlock`): every key is checked when the file is read, so a hand-edited value of
the wrong type fails there, naming the key, and no consumer checks types again.

**Where things are** (add a key where its block is):

- :mod:`~msmatool.formats.modelfile.document`: :class:`ModelDocument`, what a file holds and
  how it is written; the schema names.
- :mod:`~msmatool.formats.modelfile.model_parameters`: the model's parameter keys (single model
  or family), written and read back, checked (the inverse against the analytic one).
- :mod:`~msmatool.formats.modelfile.fit_block`: the ``fit`` block and how the fit ran
  (refinement, threshold search, glitches); :mod:`~msmatool.formats.modelfile.validation_blocks`:
  its held-out checks (``validation``, ``orders``).
- :mod:`~msmatool.formats.modelfile.dynamics_block`: the ``dynamics`` block (the lag).
- :mod:`~msmatool.formats.modelfile.from_identification`: the document of an identification
  and its provenance.
- :mod:`~msmatool.formats.modelfile.reader`: reading a file, the schema versions, the
  top-level keys.
- :mod:`~msmatool.formats.modelfile.typed_block` and
  :mod:`~msmatool.formats.modelfile.value_checks`: the typed-block base and the value checks
  the blocks are declared with.
"""

from msmatool.formats.modelfile.document import (
    READABLE_SCHEMAS, SCHEMA, SCHEMA_V1, ModelDocument, knots_text, require_single,
)
from msmatool.formats.modelfile.dynamics_block import (
    QUASI_STATIC_KEY, dynamics_lambda, quasi_static_lambda, with_dynamics,
)
from msmatool.formats.modelfile.fit_block import (
    FitBlock, GlitchBlock, GlitchesBlock, RefinementBlock, ThresholdSearchBlock,
)
from msmatool.formats.modelfile.from_identification import identified_document, provenance
from msmatool.formats.modelfile.model_parameters import TEMPERATURE_UNIT
from msmatool.formats.modelfile.reader import model_from_dict, read_model
from msmatool.formats.modelfile.validation_blocks import (
    ChosenOrdersBlock, OrderCandidateBlock, OrdersBlock, SkippedOrderBlock, ValidationBlock,
)

__all__ = [
    "SCHEMA", "SCHEMA_V1", "READABLE_SCHEMAS", "TEMPERATURE_UNIT", "QUASI_STATIC_KEY",
    "ModelDocument", "FitBlock", "RefinementBlock", "ThresholdSearchBlock", "GlitchBlock",
    "GlitchesBlock", "ValidationBlock", "OrdersBlock", "ChosenOrdersBlock",
    "OrderCandidateBlock", "SkippedOrderBlock",
    "read_model", "model_from_dict", "identified_document", "provenance", "with_dynamics",
    "quasi_static_lambda", "dynamics_lambda", "knots_text", "require_single",
]
