import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from msmatool.errors import DataError, ModelError
from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import (
    SCHEMA, FitBlock, GlitchesBlock, ModelDocument, OrdersBlock, ValidationBlock,
    identified_document, model_from_dict, read_model,
)
from msmatool.hysteresis.identification import IdentificationSettings, identify
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.validation import (
    OrderCandidate, OrderSelection, split_sample, validate_split,
)

DATA = Path(__file__).resolve().parents[1] / "data"


def document():
    model = MPIM(
        PrandtlIshlinskii([0.0, 0.5, 1.0], [40.0, 10.0, -5.0], [0.1, 0.2, 0.3]),
        Superposition([-30.0, 0.0, 25.0], [0.4, 1.0, -0.3]),
        offset=250.0,
        input_offset=0.1,
    )
    return ModelDocument(model, {"input": "A", "output": "um"}, fit={"nrmse_percent": 1.0},
                         provenance={"msmatool": "x"}, extra={"dynamics": {"lambda": 250.0}})


def test_round_trip_is_exact(tmp_path):
    path = tmp_path / "model.json"
    write_atomic(path, document().to_json())
    loaded = read_model(str(path))
    current = np.sin(np.linspace(0, 30, 500)) * 1.5
    np.testing.assert_array_equal(loaded.model.predict(current), document().model.predict(current))
    assert loaded.extra == {"dynamics": {"lambda": 250.0}}
    assert json.loads(path.read_text())["schema"] == SCHEMA


def test_wrong_schema_is_refused():
    data = document().to_dict()
    data["schema"] = "msmatool.mpim/99"
    with pytest.raises(ModelError, match="unsupported schema 'msmatool.mpim/99'"):
        model_from_dict(data, "m.json")
    with pytest.raises(ModelError, match="not an msmatool model file"):
        model_from_dict({"play": {}}, "m.json")


def test_stale_inverse_is_refused():
    data = document().to_dict()
    data["play"]["weights"][1] = 12.0
    with pytest.raises(ModelError, match="'inverse.play.thresholds' does not match the analytic inverse"):
        model_from_dict(data, "m.json")


def test_non_invertible_model_is_refused():
    data = document().to_dict()
    data["play"]["weights"] = [1.0, -2.0, 0.0]
    del data["inverse"]
    with pytest.raises(ModelError, match="not invertible"):
        model_from_dict(data, "m.json")


def test_malformed_parameters_are_refused():
    data = document().to_dict()
    data["deadzone"]["weights"] = ["a", 1.0, 2.0]
    with pytest.raises(ModelError, match="'deadzone.weights' must be a list of numbers"):
        model_from_dict(data, "m.json")
    data = document().to_dict()
    del data["play"]
    with pytest.raises(ModelError, match="has no 'play' block"):
        model_from_dict(data, "m.json")


def test_read_model_errors(tmp_path):
    with pytest.raises(DataError, match="no such model file"):
        read_model(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ModelError, match="not a JSON model file"):
        read_model(str(bad))


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old")

    class Boom(str):
        def encode(self, *args):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        write_atomic(path, Boom("new"))
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


# --------------------------------------------------------------------------- the typed fit block


@pytest.fixture(scope="module")
def identified():
    """A real identification (thresholds optimized, refined, a split validation, three
    glitches) of the first 4000 samples of the shipped open-loop log, and an orders block with
    a skipped candidate: what ``identify`` writes into a model file."""
    frame = pd.read_csv(DATA / "msma_openloop.csv").iloc[:4000]
    time, current, displacement = (frame.iloc[:, column].to_numpy() for column in range(3))
    displacement = displacement.copy()
    displacement[2000:2003] += 80.0
    cut = split_sample(time, 0.7)
    settings = IdentificationSettings(play_order=3, deadzone_order=1,
                                      threshold_method="optimize")
    result = identify(time[:cut], current[:cut], displacement[:cut], settings)
    validation = validate_split(result.model, time, current, displacement, cut, "short.csv", 0.7)
    orders = OrderSelection(
        candidates=(OrderCandidate(3, 1, 7, 1.25, 1.5, 1.6),
                    OrderCandidate(2, 1, 6, 1.5, 1.75, 1.86)),
        chosen=0, penalty=0.01, result=result, validation=validation,
        skipped=((12, 6, "fewer samples than parameters"),))
    log = SimpleNamespace(values={"input": current, "output": displacement}, sha256="0" * 64)
    return result, validation, orders, log, cut


def _documents(identified):
    result, validation, orders, log, cut = identified
    units = {"input": "A", "output": "um"}
    rows = slice(0, cut)
    return {
        "plain": identified_document(result, log, units, {"k": 1}, fitted_rows=rows),
        "validated": identified_document(result, log, units, {"k": 1}, validation=validation,
                                         fitted_rows=rows),
        "orders": identified_document(result, log, units, {"k": 1}, validation=validation,
                                      orders=orders, fitted_rows=rows),
    }


def test_the_fit_block_writes_the_json_it_always_wrote(identified):
    """The typed block writes what the plain dict of fit_dict() and the blocks it is built from
    wrote, key for key and byte for byte."""
    result, validation, orders, log, cut = identified
    expected = result.fit_dict()
    for role in ("input", "output"):
        values = log.values[role][:cut]
        expected[f"{role}_range"] = [float(values.min()), float(values.max())]
    expected["validation"] = validation.to_dict()
    expected["orders"] = orders.to_dict()
    document = _documents(identified)["orders"]
    assert json.dumps(document.to_dict()["fit"], indent=2) == json.dumps(expected, indent=2)
    fit = document.fit
    assert {"refinement", "threshold_search", "glitches", "validation", "orders"} <= set(fit)
    assert fit.glitches.count == 3 and len(fit.glitches.samples) == 3
    assert fit.glitches.samples[0].sample == 2000
    assert fit.orders.skipped[0].reason == "fewer samples than parameters"


@pytest.mark.parametrize("name", ["plain", "validated", "orders"])
def test_real_model_files_round_trip_byte_identically(identified, tmp_path, name):
    document = _documents(identified)[name]
    text = document.to_json()
    path = tmp_path / "model.json"
    write_atomic(path, text)
    loaded = read_model(str(path))
    assert isinstance(loaded.fit, FitBlock)
    assert loaded.to_json() == text
    assert loaded.fit == document.fit == json.loads(text)["fit"]


def test_typed_attributes(identified):
    result, validation, _, log, cut = identified
    fit = _documents(identified)["orders"].fit
    assert fit.samples == result.fit.samples and fit.warmup_s == result.warmup_s
    assert fit.nrmse_percent == result.fit.nrmse_percent
    assert fit.thresholds == "optimize" and fit.loss == "l2" and fit.solver == "CLARABEL"
    assert fit.output_range == (float(log.values["output"][:cut].min()),
                                float(log.values["output"][:cut].max()))
    assert isinstance(fit.validation, ValidationBlock) and fit.validation.kind == "split"
    assert fit.validation.split == 0.7 and fit.validation.samples == validation.fit.samples
    assert isinstance(fit.orders, OrdersBlock)
    assert (fit.orders.chosen.play_order, fit.orders.chosen.deadzone_order) == (3, 1)
    assert [c.score for c in fit.orders.candidates] == [1.6, 1.86]
    assert fit.refinement.converged in (True, False)
    assert fit.threshold_search.evaluations > 0
    assert isinstance(fit.glitches, GlitchesBlock)


def _with(fit: dict, path: tuple, value) -> dict:
    block = json.loads(json.dumps(fit))
    node = block
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return block


@pytest.mark.parametrize("path, value, message", [
    (("samples",), "9000", "'fit.samples' must be an integer, got '9000'"),
    (("samples",), True, "'fit.samples' must be an integer"),
    (("nrmse_percent",), "1.2", "'fit.nrmse_percent' must be a finite number"),
    (("warmup_s",), -1.0, "'fit.warmup_s' must be a finite number of seconds >= 0"),
    (("solver",), 3, "'fit.solver' must be a string"),
    (("loss",), None, "'fit.loss' must be a string, got None"),
    (("output_range",), [400.0, 100.0], "'fit.output_range' must be two finite numbers"),
    (("input_range",), [1.0], "'fit.input_range' must be two finite numbers"),
    (("validation",), "split", "'fit.validation' must be an object"),
    (("validation", "samples"), 12.5, "'fit.validation.samples' must be an integer"),
    (("refinement", "converged"), "yes", "'fit.refinement.converged' must be true or false"),
    (("orders", "candidates", 1, "score"), "low", r"'fit.orders.candidates\[1\].score' must be"),
    (("orders", "chosen"), [3, 1], "'fit.orders.chosen' must be an object"),
    (("orders", "skipped"), {}, "'fit.orders.skipped' must be a list"),
    (("glitches", "samples", 0, "sample"), 2000.0,
     r"'fit.glitches.samples\[0\].sample' must be an integer"),
    (("threshold_search", "evaluations"), None, "'fit.threshold_search.evaluations' must be"),
])
def test_a_value_of_the_wrong_type_fails_naming_its_key(identified, path, value, message):
    data = _documents(identified)["orders"].to_dict()
    data["fit"] = _with(data["fit"], path, value)
    with pytest.raises(ModelError, match=f"^m.json: {message}"):
        model_from_dict(data, "m.json")


def test_unknown_keys_are_kept(identified):
    data = _documents(identified)["orders"].to_dict()
    data["fit"]["calibration"] = {"by": "hand", "values": [1, 2]}
    data["fit"]["validation"]["operator"] = "me"
    text = json.dumps(data, indent=2) + "\n"
    loaded = model_from_dict(json.loads(text))
    assert loaded.fit.extra == {"calibration": {"by": "hand", "values": [1, 2]}}
    assert loaded.fit.validation.extra == {"operator": "me"}
    assert loaded.to_json() == text


def test_a_file_without_a_fit_block_or_with_an_empty_one_reads():
    data = document().to_dict()
    data["fit"] = {}
    assert model_from_dict(data).fit == FitBlock() == {}
    del data["fit"]
    loaded = model_from_dict(data)
    assert loaded.fit.samples is None and loaded.fit.validation is None and len(loaded.fit) == 0
    assert loaded.to_dict()["fit"] == {}
    with pytest.raises(ModelError, match="'fit' must be an object"):
        model_from_dict({**data, "fit": [1, 2]}, "m.json")


def test_the_block_reads_as_its_json_object(identified):
    """Mapping access over the JSON form, for code that still reads keys; a plain dict given
    as the fit becomes a FitBlock."""
    original = _documents(identified)["orders"]
    fit = original.fit
    assert fit["validation"]["kind"] == "split" and fit["warmup_s"] == fit.warmup_s
    assert fit["output_range"] == list(fit.output_range)
    assert fit.get("nope") is None and "orders" in fit and "nope" not in fit
    plain = dict(fit)
    assert list(plain) == list(fit.to_dict())
    plain["validation"] = {"samples": 10000, "nrmse_percent": 1.05, "rms_error": 2.7}
    replaced = dataclasses.replace(original, fit=plain)
    assert isinstance(replaced.fit, FitBlock) and isinstance(replaced.fit.validation,
                                                              ValidationBlock)
    assert replaced.fit.validation.nrmse_percent == 1.05
    assert replaced.fit.validation.kind is None and replaced.fit.validation.fit_percent is None
    # what the mapping hands out is a copy: the block does not change
    fit["validation"]["kind"] = "log"
    assert fit.validation.kind == "split" and fit["validation"]["kind"] == "split"
    with pytest.raises(TypeError):
        fit["samples"] = 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        fit.samples = 3


def test_a_block_built_directly_is_checked():
    block = FitBlock(samples=10, input_range=[0.0, 1.0], validation={"kind": "log"})
    assert block.input_range == (0.0, 1.0) and block.validation == ValidationBlock(kind="log")
    assert block.to_dict() == {"samples": 10, "input_range": [0.0, 1.0],
                               "validation": {"kind": "log"}}
    with pytest.raises(ModelError, match="'fit.samples' must be an integer"):
        FitBlock(samples="10")
    with pytest.raises(ModelError, match="extra repeats the typed key"):
        FitBlock(extra={"samples": 3})
    with pytest.raises(ModelError, match="'fit.validation' must be an object"):
        ModelDocument(document().model, {"input": "A", "output": "um"},
                      fit={"validation": 3})
