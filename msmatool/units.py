"""What an actuator's units say about its signals (for words in messages, captions and
comments: a piezo stage is driven by a voltage, not a current)."""

from __future__ import annotations

from typing import Optional

#: SI prefixes an input unit may carry (mA, kV, uA: micro as written by :func:`canonical_unit`)
_PREFIXES = ("", "m", "u", "n", "k")
#: the words for a unit that mean its symbol (after the micro sign became ``u``)
_WORDS = {"micron": "um", "microns": "um", "micrometre": "um", "micrometer": "um",
          "micrometres": "um", "micrometers": "um", "volt": "V", "volts": "V", "amp": "A",
          "amps": "A", "ampere": "A", "amperes": "A"}


#: what a unit's text may not hold, as messages say it (:func:`is_unit_text`)
UNIT_TEXT_REFUSES = ("bracket, parenthesis, comma, semicolon, quote, '#', '/*', '*/' or control "
                     "character")


def is_unit_text(unit) -> bool:
    """Whether ``unit`` is text a unit may be, wherever it comes from (a log's header, an
    option, a model file): a CSV header's ``name [unit]`` reads it back as itself (no bracket,
    parenthesis, comma, semicolon (a run CSV's preamble separates its fields with it), quote,
    ``#`` or control character, no space at its ends), and a C comment can hold it (no
    ``/*`` or ``*/``)."""
    return (isinstance(unit, str) and bool(unit) and unit == unit.strip()
            and not any(character in '[](),;"#' or not character.isprintable()
                        for character in unit)
            and "/*" not in unit and "*/" not in unit)


def canonical_unit(unit: Optional[str]) -> Optional[str]:
    """One spelling of a unit, for comparing two: the micro sign (µ, or the Greek μ) as ``u``
    and a unit's name as its symbol (``micron`` as ``um``, ``volts`` as ``V``); otherwise the
    unit as written (``V`` and ``mV`` differ, as do ``um`` and ``UM``)."""
    if unit is None:
        return None
    spelled = unit.strip().replace("\u00b5", "u").replace("\u03bc", "u")
    return _WORDS.get(spelled.lower(), spelled)


def same_unit(first: Optional[str], second: Optional[str]) -> bool:
    """Whether two units name the same one (:func:`canonical_unit`)."""
    return canonical_unit(first) == canonical_unit(second)


def input_quantity(unit: Optional[str]) -> str:
    """What the actuator's input is, by its unit: ``current`` (A, mA, µA, amperes, ...),
    ``voltage`` (V, mV, kV, volts, ...), else ``input`` (a drive in %, counts, ...)."""
    unit = canonical_unit(unit)
    for base, quantity in (("A", "current"), ("V", "voltage")):
        if unit and unit.endswith(base) and unit[: -len(base)] in _PREFIXES:
            return quantity
    return "input"
