"""Bad inputs end with one `Error:` line on stderr: no raw numpy RuntimeWarning before it, and
the last line of defence names what happened (a division by zero is not an overflow)."""

import warnings

import pandas as pd
import pytest

from msmatool.workflows.demo import demo_data_path
from tests.cli_helpers import assert_data_error, invoke

OPENLOOP = demo_data_path("msma_openloop.csv")
MODEL = "tests/data/model_files/model.json"


def invoke_strict(*args):
    """``invoke`` with every warning an error: a RuntimeWarning escapes as an exception."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return invoke(*args)


def test_a_current_spanning_beyond_the_double_range_is_one_error_line(tmp_path):
    frame = pd.read_csv(OPENLOOP).iloc[:3000]
    frame.iloc[:, 1] = frame.iloc[:, 1] * 1e308  # ±1.69e308: max - min overflows
    path = tmp_path / "huge.csv"
    frame.to_csv(path, index=False, float_format="%.17g")
    result = invoke_strict("identify", path, "--play-order", 2, "--deadzone-order", 1, "-q")
    assert_data_error(result, f"{path}: the input spans inf (largest |value| 1.69e+308): values "
                      "this small or large cannot be normalized in double precision; rescale "
                      "the log (e.g. to um)")


def _raising(exception):
    def run(*args, **kwargs):
        raise exception
    return run


def test_a_division_by_zero_is_not_called_an_overflow(monkeypatch):
    import msmatool.workflows.predict as predict

    monkeypatch.setattr(predict, "run_predict", _raising(ZeroDivisionError("float division by "
                                                                           "zero")))
    assert_data_error(invoke("predict", MODEL, OPENLOOP),
                      "a division by zero (float division by zero): a fault of msmatool, not "
                      "of the inputs; please report it with the command that raised it")


@pytest.mark.parametrize("exception, what", [(OverflowError("math range error"),
                                              "double precision"),
                                             (MemoryError("x"), "memory")])
def test_an_overflow_keeps_its_message(monkeypatch, exception, what):
    import msmatool.workflows.predict as predict

    monkeypatch.setattr(predict, "run_predict", _raising(exception))
    assert_data_error(invoke("predict", MODEL, OPENLOOP),
                      f"the inputs hold values beyond {what} ({type(exception).__name__}: "
                      f"{exception}); check their ranges and units")


@pytest.mark.parametrize("bandwidth", [5e-324, 1e-320])
def test_a_lag_too_slow_for_double_precision_is_refused_by_name(bandwidth):
    """5e-324 1/s times the 2 ms step underflows: the lag's input divided by zero in the
    compiled kernel (reported as an overflow); 1e-320 gave inf, then numpy's warning and a
    failed QP."""
    result = invoke_strict("identify", OPENLOOP, "--bandwidth-per-s", bandwidth,
                           "--play-order", 2, "--deadzone-order", 1, "-q")
    assert_data_error(result, f"lambda* = {bandwidth:.4g} 1/s is too slow for the sampling: the "
                      "quasi-static output the model would be fitted to (the displacement "
                      "divided by 1 - exp(-lambda* dt)) is beyond double precision; no lag this "
                      "slow can be identified")
