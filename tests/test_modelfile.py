import json

import numpy as np
import pytest

from msmatool.errors import DataError, ModelError
from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import SCHEMA, ModelDocument, model_from_dict, read_model
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition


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
