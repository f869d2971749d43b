"""Temperature families in model files (msmatool/formats/modelfile/, schema msmatool.mpim/2):
the layout, the round trip, version 1 files, every malformed family refused with its text, the
inverse checked at every knot, and the family read back invertible and exact at any
temperature (docs/design.md §3, §7)."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from msmatool.errors import ModelError
from msmatool.formats.atomic import write_atomic
from msmatool.formats.modelfile import (
    SCHEMA, SCHEMA_V1, ModelDocument, identified_document, knots_text, model_from_dict,
    read_model, require_single,
)
from msmatool.hysteresis.identification import IdentificationSettings
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

PLAY_THRESHOLDS = [0.0, 0.4, 0.9, 1.5]
DZ_THRESHOLDS = [-60.0, -25.0, 0.0, 30.0, 70.0]
KNOTS = (22.0, 37.0, 52.0)
UNITS = {"input": "A", "output": "um"}


def knot_model(k: int) -> MPIM:
    """The model at knot k: weights that shrink and an offset that rises with temperature,
    some play and dead-zone weights negative (every knot invertible)."""
    gain = 1.0 - 0.12 * k
    return MPIM(
        PrandtlIshlinskii(PLAY_THRESHOLDS, np.array([60.0, 25.0, -12.0, 9.0]) * gain,
                          [0.05, 0.1, -0.2, 0.3]),
        Superposition(DZ_THRESHOLDS, [0.2, -0.15, 1.0 - 0.05 * k, 0.3, -0.2]),
        offset=250.0 + 14.0 * k, input_offset=0.1)


def family() -> MPIMFamily:
    return MPIMFamily.from_models(KNOTS, [knot_model(k) for k in range(len(KNOTS))])


def family_document() -> ModelDocument:
    return ModelDocument(family(), UNITS, fit={"nrmse_percent": 2.5},
                         provenance={"msmatool": "x"}, extra={"dynamics": {"lambda": 250.0}})


def family_dict() -> dict:
    return family_document().to_dict()


def write(tmp_path, data, name="family.json"):
    path = tmp_path / name
    write_atomic(path, json.dumps(data))
    return str(path)


def sweep(n: int = 1500) -> np.ndarray:
    """A current over the range of the widest play with major and minor loops."""
    time = np.linspace(0.0, 1.0, n)
    return 0.1 + 2.4 * np.sin(2 * np.pi * 2.0 * time) * (1.0 - 0.6 * time)


# ----------------------------------------------------------------------------- layout, round trip
def test_a_family_is_written_with_schema_2_in_the_documented_layout():
    data = family_dict()
    assert data["schema"] == SCHEMA == "msmatool.mpim/2"
    assert list(data) == ["schema", "family", "units", "input_offset", "play", "deadzone",
                          "offset", "inverse", "fit", "provenance", "dynamics"]
    assert data["family"] == {"temperatures_c": [22.0, 37.0, 52.0], "temperature_unit": "C"}
    assert data["play"]["thresholds"] == PLAY_THRESHOLDS
    assert data["play"]["initial_state"] == [0.05, 0.1, -0.2, 0.3]
    assert data["deadzone"]["thresholds"] == DZ_THRESHOLDS
    assert np.array(data["play"]["weights"]).shape == (3, 4)
    assert np.array(data["deadzone"]["weights"]).shape == (3, 5)
    assert data["offset"] == [250.0, 264.0, 278.0]
    knots = data["inverse"]["knots"]
    assert [entry["temperature_c"] for entry in knots] == [22.0, 37.0, 52.0]
    for k, entry in enumerate(knots):
        inverse = knot_model(k).inverse()
        assert entry["play"]["weights"] == inverse.play.weights.tolist()
        assert entry["play"]["thresholds"] == inverse.play.thresholds.tolist()
        assert entry["deadzone"]["thresholds"] == inverse.deadzone.thresholds.tolist()


def test_family_round_trip_gives_equal_arrays(tmp_path):
    written = family()
    loaded = read_model(write(tmp_path, family_dict()))
    assert loaded.is_family
    model = loaded.model
    assert isinstance(model, MPIMFamily)
    for name in ("temperatures_c", "play_thresholds", "play_weights", "deadzone_thresholds",
                 "deadzone_weights", "offsets", "initial_state"):
        np.testing.assert_array_equal(getattr(model, name), getattr(written, name))
    assert model.input_offset == written.input_offset
    assert loaded.units == UNITS
    assert loaded.fit.nrmse_percent == 2.5
    assert loaded.extra == {"dynamics": {"lambda": 250.0}}
    temperature = np.linspace(10.0, 60.0, 1500)
    np.testing.assert_array_equal(model.predict(sweep(), temperature),
                                  written.predict(sweep(), temperature))
    # written again, the file is the same
    assert loaded.to_dict() == family_dict()


def test_a_single_model_in_schema_2_keeps_the_version_1_layout():
    single = ModelDocument(knot_model(0), UNITS).to_dict()
    assert single["schema"] == SCHEMA
    assert "family" not in single
    assert single["play"]["weights"] == knot_model(0).play.weights.tolist()
    assert single["offset"] == 250.0


def test_a_version_1_file_is_still_read(tmp_path):
    data = ModelDocument(knot_model(1), UNITS, fit={"nrmse_percent": 1.0}).to_dict()
    data["schema"] = SCHEMA_V1
    loaded = read_model(write(tmp_path, data, "v1.json"))
    assert not loaded.is_family
    np.testing.assert_array_equal(loaded.model.predict(sweep()), knot_model(1).predict(sweep()))
    # and rewritten as version 2
    assert loaded.to_dict()["schema"] == SCHEMA


#: a model file as msmatool 0.2 wrote it (schema 1), byte for byte
VERSION_1_FILE = (
    '{"schema": "msmatool.mpim/1", "units": {"input": "A", "output": "um"}, "input_offset": 0.1, '
    '"play": {"thresholds": [0.0, 0.5, 1.0], "weights": [40.0, 10.0, -5.0], "initial_state": '
    '[0.1, 0.2, 0.3]}, "deadzone": {"thresholds": [-30.0, 0.0, 25.0], "weights": [0.4, 1.0, '
    '-0.3]}, "offset": 250.0, "inverse": {"deadzone": {"thresholds": [-30.0, 0.0, 25.0], '
    '"weights": [-0.28571428571428575, 1.0, 0.4285714285714286]}, "play": {"thresholds": [0.0, '
    '20.0, 45.0], "weights": [0.025, -0.005, 0.0022222222222222222], "initial_state": [4.5, '
    '8.5, 13.5]}}, "fit": {"nrmse_percent": 1.5}, "provenance": {"msmatool": "0.2.0"}}')


def test_a_version_1_file_written_by_an_older_msmatool_is_read(tmp_path):
    path = tmp_path / "old.json"
    path.write_text(VERSION_1_FILE)
    loaded = read_model(str(path))
    expected = MPIM(PrandtlIshlinskii([0.0, 0.5, 1.0], [40.0, 10.0, -5.0], [0.1, 0.2, 0.3]),
                    Superposition([-30.0, 0.0, 25.0], [0.4, 1.0, -0.3]), offset=250.0,
                    input_offset=0.1)
    np.testing.assert_array_equal(loaded.model.predict(sweep()), expected.predict(sweep()))
    assert loaded.fit.nrmse_percent == 1.5
    rewritten = loaded.to_dict()
    old = json.loads(VERSION_1_FILE)
    assert rewritten == {**old, "schema": SCHEMA}


def test_a_version_1_file_cannot_hold_a_family():
    data = family_dict()
    data["schema"] = SCHEMA_V1
    with pytest.raises(ModelError) as error:
        model_from_dict(data, "m.json")
    assert str(error.value) == ("m.json: a 'family' block needs the schema msmatool.mpim/2, the "
                                "file says msmatool.mpim/1")


def test_an_unknown_schema_names_both_readable_ones():
    data = family_dict()
    data["schema"] = "msmatool.mpim/3"
    with pytest.raises(ModelError) as error:
        model_from_dict(data, "m.json")
    assert "reads msmatool.mpim/1 and msmatool.mpim/2)" in str(error.value)


# ----------------------------------------------------------------------------- malformed families
def _edit(path: str, value):
    """An edit of ``family_dict()``: ``path`` of keys and indices, set to ``value`` (or deleted
    for ``DELETE``)."""
    def apply(data):
        *parents, last = path
        block = data
        for key in parents:
            block = block[key]
        if value is DELETE:
            del block[last]
        else:
            block[last] = value
        return data
    return apply


DELETE = object()
_NOT_INVERTIBLE = [-5.0, 1.0, 1.0, 1.0]  # p_0 < 0

MALFORMED = [
    (_edit(("family", "temperatures_c"), [22.0]),
     "'family.temperatures_c' needs at least 2 knot temperatures (one knot is a single "
     "model), got 1"),
    (_edit(("family", "temperatures_c"), [22.0, 52.0, 37.0]),
     "'family.temperatures_c' must be strictly increasing, got [22.0, 52.0, 37.0]"),
    (_edit(("family", "temperatures_c"), [22.0, 22.0, 52.0]),
     "'family.temperatures_c' must be strictly increasing, got [22.0, 22.0, 52.0]"),
    (_edit(("family", "temperatures_c"), [22.0, math.nan, 52.0]),
     "'family.temperatures_c' holds a value that is not finite ([22.0, nan, 52.0])"),
    (_edit(("family", "temperatures_c"), "22,37,52"),
     "'family.temperatures_c' must be a list of numbers"),
    (_edit(("family", "temperature_unit"), "K"),
     "'family.temperature_unit' must be \"C\" (knot temperatures in °C), got 'K'"),
    (_edit(("family", "temperature_unit"), DELETE),
     "the model file has no 'family.temperature_unit'"),
    (_edit(("family",), [22.0, 37.0, 52.0]),
     "'family' must be an object, got [22.0, 37.0, 52.0]"),
    (_edit(("play", "weights"), [[60.0, 25.0, -12.0, 9.0]] * 2),
     "'play.weights' of a family must be 3 lists (one per knot temperature), got [[60.0, 25.0, "
     "-12.0, 9.0], [60.0, 25.0, -12.0, 9.0]]"),
    (_edit(("play", "weights"), [60.0, 25.0, -12.0, 9.0]),
     "'play.weights' of a family must be 3 lists (one per knot temperature), got [60.0, 25.0, "
     "-12.0, 9.0]"),
    (_edit(("play", "weights", 1), [60.0, 25.0, -12.0]),
     "'play.weights[1]' must be a list of 4 numbers (one per play threshold), got [60.0, 25.0, "
     "-12.0]"),
    (_edit(("play", "weights", 2), [50.0, math.nan, -9.0, 6.0]),
     "'play.weights[2]' holds a value that is not finite in double precision ([50.0, nan, "
     "-9.0, 6.0])"),
    (_edit(("play", "weights", 0), [10 ** 400, 25.0, -12.0, 9.0]),
     "'play.weights[0]' holds a value that is not finite in double precision ([1000000000..."
     "00000000000, 25.0, -12.0, 9.0])"),
    (_edit(("deadzone", "weights", 0), [0.2, -0.15, 1.0, 0.3]),
     "'deadzone.weights[0]' must be a list of 5 numbers (one per dead-zone threshold), got "
     "[0.2, -0.15, 1.0, 0.3]"),
    (_edit(("deadzone", "weights", 1, 2), "1.0"),
     "'deadzone.weights[1]' must be a list of 5 numbers (one per dead-zone threshold), got "
     "[0.2, -0.15, '1.0', 0.3, ...]"),
    (_edit(("offset",), 250.0),
     "'offset' of a family must be a list of 3 numbers (one per knot temperature), got 250.0"),
    (_edit(("offset",), [250.0, 264.0]),
     "'offset' of a family must be a list of 3 numbers (one per knot temperature), got "
     "[250.0, 264.0]"),
    (_edit(("offset", 1), math.inf),
     "'offset' holds a value that is not finite in double precision ([250.0, inf, 278.0])"),
    (_edit(("play", "thresholds"), [0.0, 0.9, 0.4, 1.5]),
     "play thresholds must be strictly increasing"),
    (_edit(("play", "weights", 1), _NOT_INVERTIBLE),
     "the family's model at 37 °C is not invertible (its play partial sums and dead-zone "
     "slopes must all be > 0)"),
    (_edit(("deadzone", "weights", 2), [0.2, -0.15, 1.0, -1.3, -0.2]),
     "the family's model at 52 °C is not invertible (its play partial sums and dead-zone "
     "slopes must all be > 0)"),
    (_edit(("offset", 2), 1e300),
     "the model's output at 52 °C is not finite (or beyond 1e150) over its input range: its "
     "parameters cannot be represented in double precision"),
    (_edit(("inverse",), [1, 2, 3]), "'inverse' must be an object"),
    (_edit(("inverse", "knots"), DELETE),
     "the model file has no 'inverse.knots' (a family's inverse holds one inverse model per "
     "knot)"),
    (_edit(("inverse", "knots", 2), DELETE),
     "'inverse.knots' must be a list of 3 inverse models (one per knot temperature), got "
     "[{'deadzone': {...}, 'play': {...}, 'temperature_c': 22.0}, {'deadzone': {...}, "
     "'play': {...}, 'temperature_c': 37.0}]"),
    (_edit(("inverse", "knots", 1, "temperature_c"), 36.0),
     "'inverse.knots[1].temperature_c' must be the knot temperature 37, got 36.0"),
    (_edit(("inverse", "knots", 0, "temperature_c"), DELETE),
     "the model file has no 'inverse.knots[0].temperature_c'"),
    (_edit(("inverse", "knots", 1), "inverse"),
     "'inverse.knots[1]' must be an object, got 'inverse'"),
]


@pytest.mark.parametrize("edit, message", MALFORMED,
                         ids=[f"{index}" for index in range(len(MALFORMED))])
def test_every_malformed_family_is_refused_with_its_text(edit, message):
    data = edit(family_dict())
    with pytest.raises(ModelError) as error:
        model_from_dict(data, "m.json")
    assert str(error.value) == f"m.json: {message}"


def test_not_a_number_in_a_file_is_refused_by_the_json_reader(tmp_path):
    text = json.dumps(family_dict()).replace('"offset": [250.0', '"offset": [NaN', 1)
    path = tmp_path / "nan.json"
    path.write_text(text)
    with pytest.raises(ModelError) as error:
        read_model(str(path))
    assert str(error.value) == f"{path}: not a JSON model file (NaN is not a JSON number)"


@pytest.mark.parametrize("knot", range(3))
@pytest.mark.parametrize("part, key", [("play", "weights"), ("play", "thresholds"),
                                       ("play", "initial_state"), ("deadzone", "thresholds"),
                                       ("deadzone", "weights")])
def test_the_inverse_is_checked_at_every_knot(knot, part, key):
    data = family_dict()
    data["inverse"]["knots"][knot][part][key][1] += 1e-6
    with pytest.raises(ModelError) as error:
        model_from_dict(data, "m.json")
    assert str(error.value) == (
        f"m.json: 'inverse.knots[{knot}].{part}.{key}' does not match the analytic inverse of "
        f"the forward parameters at {KNOTS[knot]:g} °C (was the file edited by hand?)")


def test_a_forward_knot_edited_by_hand_is_caught_by_its_stale_inverse():
    data = family_dict()
    data["play"]["weights"][2][1] += 1.0
    with pytest.raises(ModelError) as error:
        model_from_dict(data, "m.json")
    assert str(error.value) == (
        "m.json: 'inverse.knots[2].play.thresholds' does not match the analytic inverse of the "
        "forward parameters at 52 °C (was the file edited by hand?)")


def test_a_family_without_an_inverse_block_is_read():
    data = family_dict()
    del data["inverse"]
    assert model_from_dict(data, "m.json").is_family


# ----------------------------------------------------------------------------- read back: exact
def test_the_family_read_back_is_invertible_and_exact_at_1000_random_temperatures(tmp_path):
    model = read_model(write(tmp_path, family_dict())).model
    rng = np.random.default_rng(12)
    time = np.linspace(0.0, 1.0, 400)
    desired = 262.0 + 95.0 * np.sin(2 * np.pi * 1.5 * time) * (1.0 - 0.5 * time)
    span = np.ptp(desired)
    temperatures = rng.uniform(KNOTS[0], KNOTS[-1], 1000)
    assert np.count_nonzero(np.isin(temperatures, KNOTS)) == 0  # between the knots
    worst = 0.0
    for temperature in temperatures:
        at = model.at(temperature)
        assert at.is_invertible()
        current, _ = model.compensate(desired, temperature)
        worst = max(worst, float(np.max(np.abs(model.predict(current, temperature) - desired))))
    assert worst <= 1e-9 * span


def test_compensate_at_a_constant_temperature_is_the_analytic_inverse_of_at(tmp_path):
    model = read_model(write(tmp_path, family_dict())).model
    desired = 262.0 + 95.0 * np.sin(np.linspace(0.0, 12.0, 800))
    for temperature in (22.0, 29.5, 44.0, 52.0):
        current, _ = model.compensate(desired, temperature)
        analytic = model.at(temperature).inverse().compensate(desired)
        np.testing.assert_allclose(current, analytic, rtol=0, atol=1e-9 * np.ptp(analytic))


def test_the_family_read_back_round_trips_along_a_varying_temperature(tmp_path):
    model = read_model(write(tmp_path, family_dict())).model
    n = 6000
    time = np.linspace(0.0, 6.0, n)
    desired = 262.0 + 95.0 * np.sin(2 * np.pi * 1.1 * time) * np.exp(-0.2 * time) \
        + 8.0 * np.sin(2 * np.pi * 7.0 * time)
    # heating and cooling through all the knots, and beyond them at both ends
    temperature = 37.0 + 20.0 * np.sin(2 * np.pi * 0.3 * time) + 3.0 * np.sin(
        2 * np.pi * 4.0 * time)
    assert model.outside(temperature).any() and not model.outside(temperature).all()
    current, state = model.compensate(desired, temperature)
    assert np.all(np.isfinite(current))
    predicted, forward_state = model.run(current, temperature)
    assert np.max(np.abs(predicted - desired)) <= 1e-9 * np.ptp(desired)
    np.testing.assert_allclose(state, forward_state, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- helpers
def test_require_single_refuses_a_family_in_one_line():
    with pytest.raises(ModelError) as error:
        require_single(family_document(), "export-c", "fam.json")
    assert str(error.value) == ("fam.json: is a temperature family (3 knots at 22, 37, 52 °C); "
                                "export-c needs a single model (give a model file identified "
                                "from one log)")
    with pytest.raises(ModelError) as error:
        require_single(family_document(), "tune", "fam.json", remedy="one knot's model file")
    assert str(error.value).endswith("tune needs a single model (give one knot's model file)")
    single = ModelDocument(knot_model(0), UNITS)
    assert require_single(single, "export-c", "m.json") is single.model
    assert knots_text(family()) == "3 knots at 22, 37, 52 °C"


def test_a_document_holds_a_model_or_a_family():
    with pytest.raises(ModelError) as error:
        ModelDocument({"play": []}, UNITS)
    assert str(error.value) == "a model document holds an MPIM or an MPIMFamily, got dict"


def _signals(current, displacement, sha256):
    return SimpleNamespace(values={"input": np.asarray(current),
                                   "output": np.asarray(displacement)}, sha256=sha256)


def test_identified_document_of_a_family_from_several_logs(tmp_path):
    fam = family()
    result = SimpleNamespace(model=fam, settings=IdentificationSettings(), fit_dict=lambda: {
        "samples": 900, "nrmse_percent": 2.0, "family": {"smoothness": 0.1}})
    logs = [_signals([-1.0, 0.5], [200.0, 300.0], "a" * 64),
            _signals([-2.0, 1.0], [210.0, 320.0], "b" * 64),
            _signals([-1.5, 2.5], [150.0, 310.0], "c" * 64)]
    document = identified_document(result, logs, UNITS, {"identify": {}})
    assert document.is_family
    assert document.fit.input_range == (-2.0, 2.5)
    assert document.fit.output_range == (150.0, 320.0)
    assert document.fit.extra == {"family": {"smoothness": 0.1}}
    assert document.provenance["input_sha256"] == ["a" * 64, "b" * 64, "c" * 64]
    loaded = read_model(write(tmp_path, document.to_dict()))
    np.testing.assert_array_equal(loaded.model.play_weights, fam.play_weights)
    assert loaded.provenance["input_sha256"] == ["a" * 64, "b" * 64, "c" * 64]
    # the fitted rows of each log
    document = identified_document(result, logs, UNITS, {},
                                   fitted_rows=[slice(0, 1), slice(0, 1), slice(1, 2)])
    assert document.fit.input_range == (-2.0, 2.5)
    assert document.fit.output_range == (200.0, 310.0)
    with pytest.raises(ModelError) as error:
        identified_document(result, logs, UNITS, {}, fitted_rows=[slice(0, 1)])
    assert str(error.value) == "3 logs but 1 fitted-row slices"
    with pytest.raises(ModelError) as error:
        identified_document(result, [], UNITS, {})
    assert str(error.value) == "a model file needs the log (or logs) it was identified from"


def test_identified_document_of_a_single_model_from_one_log_is_unchanged():
    result = SimpleNamespace(model=knot_model(0), settings=IdentificationSettings(),
                             fit_dict=lambda: {"samples": 10})
    document = identified_document(result, _signals([-1.0, 1.0], [200.0, 300.0], "d" * 64),
                                   UNITS, {})
    assert not document.is_family
    assert document.provenance["input_sha256"] == "d" * 64
    assert document.fit.input_range == (-1.0, 1.0)
