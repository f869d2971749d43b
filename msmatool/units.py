"""What an actuator's units say about its signals (for words in messages, captions and
comments: a piezo stage is driven by a voltage, not a current)."""

from __future__ import annotations

from typing import Optional

#: SI prefixes an input unit may carry (mA, kV, µA)
_PREFIXES = ("", "m", "u", "µ", "n", "k")


def input_quantity(unit: Optional[str]) -> str:
    """What the actuator's input is, by its unit: ``current`` (A, mA, ...), ``voltage`` (V,
    mV, kV, ...), else ``input`` (a drive in %, counts, ...)."""
    for base, quantity in (("A", "current"), ("V", "voltage")):
        if unit and unit.endswith(base) and unit[: -len(base)] in _PREFIXES:
            return quantity
    return "input"
