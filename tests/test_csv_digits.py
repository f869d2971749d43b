"""The CSV formatter's one-product rounding (msmatool.formats.tables._decide) gives Python's
``%g`` digits, above all next to a half, where it must leave the value to the double-double
product or to Python."""

import numpy as np
import pytest

from msmatool.formats.tables import format_block


def _near_halves(digits: int, rng) -> np.ndarray:
    """Values whose ``digits``-th digit is followed by a 5 and then by zeros or nines: the
    decimal just above, at and below a tie, at many magnitudes."""
    mantissas = rng.integers(10 ** (digits - 1), 10 ** digits, 4000)
    exponents = rng.integers(-30, 30, mantissas.size)
    values = []
    for mantissa, exponent in zip(mantissas, exponents):
        for tail in ("5", "50000001", "49999999", "5000000000001", "4999999999999"):
            values.append(float(f"{mantissa}{tail}e{exponent}"))
    values = np.array(values)
    return np.concatenate([values, np.nextafter(values, np.inf), np.nextafter(values, -np.inf)])


@pytest.mark.parametrize("digits", [1, 6, 12, 15, 16, 17])
def test_every_value_has_pythons_digits(digits):
    rng = np.random.default_rng(digits)
    values = np.concatenate([
        _near_halves(digits, rng), rng.normal(size=20000) * 10.0 ** rng.integers(-6, 6, 20000),
        np.arange(20000) * 1e-3, np.round(rng.normal(size=20000), 4), [0.0, -0.0, 5e-324]])
    rows = format_block(values.reshape(-1, 1), digits).decode("ascii").split("\n")[:-1]
    assert rows == [f"%.{digits}g" % value for value in values]


def test_the_rows_of_a_block_are_its_columns_in_order():
    matrix = np.array([[1.5, -2.25, 1e-5], [np.nan, np.inf, -np.inf], [1e300, 0.1, 123456.0]])
    assert format_block(matrix, 12) == (b"1.5,-2.25,1e-05\nnan,inf,-inf\n"
                                        b"1e+300,0.1,123456\n")
