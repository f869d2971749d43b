"""Temperature-indexed MPIM families (msmatool/hysteresis/family.py): interpolation,
invertibility at every temperature, and the exact inverse along a temperature signal."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.errors import ModelError
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

PLAY_THRESHOLDS = np.array([0.0, 0.3, 0.7, 1.2])
DZ_THRESHOLDS = np.array([-2.0, -0.8, 0.0, 0.9, 2.2])


def knot_model(seed: int, offset: float) -> MPIM:
    """An invertible model whose weights (some negative) depend on ``seed``."""
    rng = np.random.default_rng(seed)
    play = np.array([1.0, 0.4, -0.2, 0.3]) * rng.uniform(0.7, 1.3, 4)
    deadzone = np.array([0.15, -0.1, 1.0, 0.25, -0.1]) * rng.uniform(0.8, 1.2, 5)
    return MPIM(PrandtlIshlinskii(PLAY_THRESHOLDS, play), Superposition(DZ_THRESHOLDS, deadzone),
                offset, 0.5)


def family(temperatures=(20.0, 35.0, 50.0)) -> MPIMFamily:
    return MPIMFamily.from_models(temperatures, [knot_model(k, 10.0 + 2.0 * k)
                                                 for k in range(len(temperatures))])


def excitation(n: int = 3000) -> np.ndarray:
    time = np.linspace(0.0, 10.0, n)
    return 0.5 + 2.2 * np.exp(-0.15 * time) * np.sin(2 * np.pi * 0.7 * time) \
        + 0.3 * np.sin(2 * np.pi * 2.9 * time)


def test_the_knots_are_the_models_and_between_them_the_weights_are_interpolated():
    models = [knot_model(k, 10.0 + k) for k in range(3)]
    fam = MPIMFamily.from_models([20.0, 35.0, 50.0], models)
    for k, temperature in enumerate((20.0, 35.0, 50.0)):
        at = fam.at(temperature)
        np.testing.assert_array_equal(at.play.weights, models[k].play.weights)
        np.testing.assert_array_equal(at.deadzone.weights, models[k].deadzone.weights)
        assert at.offset == models[k].offset
    middle = fam.at(27.5)  # halfway between the first two knots
    np.testing.assert_allclose(middle.play.weights,
                               (models[0].play.weights + models[1].play.weights) / 2, rtol=1e-15)
    assert middle.offset == pytest.approx((models[0].offset + models[1].offset) / 2)
    # held outside the knots, and said so
    np.testing.assert_array_equal(fam.at(-5.0).play.weights, models[0].play.weights)
    np.testing.assert_array_equal(fam.at(90.0).deadzone.weights, models[2].deadzone.weights)
    assert fam.outside([19.9, 20.0, 50.0, 50.1]).tolist() == [True, False, False, True]


def test_every_interpolated_model_is_invertible_at_1000_random_temperatures():
    fam = family()
    rng = np.random.default_rng(7)
    for temperature in rng.uniform(10.0, 60.0, 1000):
        model = fam.at(temperature)
        assert model.is_invertible()
        model.inverse()  # raises where it has none


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.2, 3.0), st.floats(-0.5, 0.5), st.floats(0.2, 2.0)),
                min_size=2, max_size=4),
       st.floats(0.0, 1.0))
def test_invertibility_of_the_knots_carries_to_every_temperature(knots, where):
    """Knots drawn at random among invertible models (p_0 > 0, p_0 + p_1 > 0, w_0 > 0):
    the model at any temperature between them is invertible."""
    models = []
    for p0, p1, w0 in knots:
        p1 = max(p1, -0.9 * p0)  # keeps p_0 + p_1 > 0
        models.append(MPIM(PrandtlIshlinskii([0.0, 0.5], [p0, p1]),
                           Superposition([-1.0, 0.0, 1.0], [0.1, w0, 0.1]), 0.0, 0.0))
    temperatures = np.arange(len(models)) * 10.0
    fam = MPIMFamily.from_models(temperatures, models)
    model = fam.at(where * temperatures[-1])
    assert model.is_invertible()


def test_a_constant_temperature_gives_the_interpolated_model_and_its_analytic_inverse():
    fam = family()
    current = excitation()
    for temperature in (20.0, 31.7, 44.2, 50.0):
        model = fam.at(temperature)
        np.testing.assert_allclose(fam.predict(current, temperature), model.predict(current),
                                   rtol=0, atol=1e-12)
        desired = model.predict(current)
        np.testing.assert_allclose(fam.compensate(desired, temperature)[0],
                                   model.inverse().compensate(desired), rtol=0, atol=1e-9)


def test_forward_after_inverse_round_trips_along_a_moving_temperature():
    fam = family()
    n = 4000
    time = np.linspace(0.0, 20.0, n)
    temperature = 22.0 + 26.0 * np.sin(np.pi * time / 20.0) ** 2  # 22 -> 48 -> 22 °C
    desired = 11.0 + 1.8 * np.sin(2 * np.pi * 0.4 * time) + 0.6 * np.sin(2 * np.pi * 1.3 * time)
    current, _ = fam.compensate(desired, temperature)
    np.testing.assert_allclose(fam.predict(current, temperature), desired, rtol=0, atol=1e-9)
    # and the other way: the inverse of what the forward model made is the current
    achieved = fam.predict(excitation(n), temperature)
    np.testing.assert_allclose(fam.compensate(achieved, temperature)[0], excitation(n),
                               rtol=0, atol=1e-9)


def test_a_nonzero_initial_state_round_trips_too():
    models = [knot_model(k, 5.0) for k in range(2)]
    state = np.array([3.0, 0.2, -0.1, 0.4])  # h_0 is free; the others are a reachable state
    models = [MPIM(PrandtlIshlinskii(PLAY_THRESHOLDS, m.play.weights, state), m.deadzone,
                   m.offset, m.input_offset) for m in models]
    fam = MPIMFamily.from_models([0.0, 40.0], models)
    desired = 5.0 + np.sin(np.linspace(0, 12, 1500))
    current, _ = fam.compensate(desired, 17.0)
    np.testing.assert_allclose(fam.predict(current, 17.0), desired, rtol=0, atol=1e-9)


@pytest.mark.parametrize("build, message", [
    (lambda: family((20.0,)), "at least 2 knot temperatures"),
    (lambda: family((20.0, 20.0)), "strictly increasing"),
    (lambda: family((35.0, 20.0)), "strictly increasing"),
    (lambda: family((20.0, float("nan"))), "must be finite"),
    (lambda: MPIMFamily.from_models([0.0, 1.0], [
        knot_model(0, 0.0), MPIM(PrandtlIshlinskii([0.0, 0.5], [1.0, 0.1]),
                                 Superposition(DZ_THRESHOLDS, np.ones(5)), 0.0, 0.5)]),
     "share their play and dead-zone thresholds"),
    (lambda: MPIMFamily([0.0, 1.0], PLAY_THRESHOLDS, [[1.0, 0.1, 0.1, 0.1],
                                                      [1.0, -1.5, 0.1, 0.1]],
                        DZ_THRESHOLDS, np.ones((2, 5)), [0.0, 0.0]),
     "at 1 °C is not invertible"),
    (lambda: MPIMFamily([0.0, 1.0], PLAY_THRESHOLDS, np.ones((3, 4)), DZ_THRESHOLDS,
                        np.ones((2, 5)), [0.0, 0.0]), "one row per knot"),
])
def test_bad_families_are_refused(build, message):
    with pytest.raises(ModelError, match=message):
        build()


def test_a_temperature_that_is_not_finite_is_refused():
    with pytest.raises(ModelError, match="temperature must be finite"):
        family().predict(excitation(10), np.full(10, np.nan))


def test_a_play_state_or_temperature_of_the_wrong_shape_is_refused():
    fam = family()
    with pytest.raises(ModelError, match="a play state needs 4 values"):
        fam.run(excitation(10), 30.0, play_state=np.zeros(2))
    with pytest.raises(ModelError, match="not one any input history can leave"):
        fam.compensate(np.ones(10), 30.0, play_state=np.array([0.0, 0.0, 5.0, 0.0]))
    with pytest.raises(ModelError, match="the temperature has 3 samples but the current 10"):
        fam.predict(excitation(10), np.array([20.0, 30.0, 40.0]))
