import numpy as np
import pytest
from hypothesis import given, settings

from msmatool.errors import ModelError
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition

from .strategies import invertible_mpim, invertible_superposition, trajectories


@settings(max_examples=150, deadline=None)
@given(invertible_mpim(), trajectories(scale=60.0))
def test_forward_of_inverse_is_identity_to_round_off(model, desired):
    current = model.inverse().compensate(desired)
    achieved = model.predict(current)
    spread = max(float(np.ptp(desired)), 1.0)
    assert np.max(np.abs(achieved - desired)) <= 1e-9 * spread


@settings(max_examples=150, deadline=None)
@given(invertible_mpim(), trajectories(scale=3.0))
def test_inverse_of_forward_is_identity(model, current):
    recovered = model.inverse().compensate(model.predict(current))
    assert np.max(np.abs(recovered - current)) <= 1e-9 * max(float(np.ptp(current)), 1.0)


@settings(max_examples=150, deadline=None)
@given(invertible_mpim())
def test_inverse_parameters_are_invertible_and_consistent(model):
    inverse = model.inverse()
    assert inverse.play.is_invertible()
    assert inverse.deadzone.is_invertible()
    # docs/design.md §3 checks: sum_{j<=i} p'_j = 1/P_i and r' strictly increasing
    np.testing.assert_allclose(inverse.play.partial_sums, 1.0 / model.play.partial_sums, rtol=1e-12)
    assert np.all(np.diff(inverse.play.thresholds) > 0)
    # inverse slopes are the reciprocals of the forward slopes
    np.testing.assert_allclose(inverse.deadzone.upper_slopes, 1.0 / model.deadzone.upper_slopes,
                               rtol=1e-12)
    np.testing.assert_allclose(inverse.deadzone.lower_slopes, 1.0 / model.deadzone.lower_slopes,
                               rtol=1e-12)


@settings(max_examples=100, deadline=None)
@given(invertible_mpim())
def test_inverse_is_an_involution(model):
    twice = model.play.inverse().inverse()
    np.testing.assert_allclose(twice.weights, model.play.weights, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(twice.thresholds, model.play.thresholds, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(twice.initial_state, model.play.initial_state, rtol=1e-9, atol=1e-9)
    so = model.deadzone.inverse().inverse()
    np.testing.assert_allclose(so.weights, model.deadzone.weights, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(so.thresholds, model.deadzone.thresholds, rtol=1e-9, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(invertible_superposition(), trajectories(scale=10.0))
def test_superposition_is_strictly_increasing(so, signal):
    ordered = np.sort(signal)
    out = so.apply(ordered)
    assert np.all(np.diff(out)[np.diff(ordered) > 0] > 0)


def test_known_inverse_values():
    # p = (2, -1): P = (2, 1); p'_0 = 1/2, p'_1 = 1/(1*2) = 0.5; r'_1 = 2*(1-0) + (-1)*0 = 2
    pim = PrandtlIshlinskii([0.0, 1.0], [2.0, -1.0])
    inverse = pim.inverse()
    np.testing.assert_allclose(inverse.weights, [0.5, 0.5])
    np.testing.assert_allclose(inverse.thresholds, [0.0, 2.0])
    # dead zones w = (0.5, 1, 1) at d = (-1, 0, 1): W+ = (1, 2), W- = (1, 1.5)
    so = Superposition([-1.0, 0.0, 1.0], [0.5, 1.0, 1.0])
    inverse_so = so.inverse()
    np.testing.assert_allclose(inverse_so.weights, [-0.5 / 1.5, 1.0, -0.5])
    np.testing.assert_allclose(inverse_so.thresholds, [-1.0, 0.0, 1.0])


def test_non_invertible_models_are_refused():
    with pytest.raises(ModelError, match="not invertible"):
        PrandtlIshlinskii([0.0, 1.0], [1.0, -1.5]).inverse()
    with pytest.raises(ModelError, match="not invertible"):
        Superposition([-1.0, 0.0, 1.0], [0.0, 1.0, -1.0]).inverse()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(thresholds=[0.5, 1.0], weights=[1.0, 1.0]), "first play threshold must be 0"),
        (dict(thresholds=[0.0, 1.0, 1.0], weights=[1.0, 1.0, 1.0]), "strictly increasing"),
        (dict(thresholds=[0.0, 1.0], weights=[1.0]), "same length"),
        (dict(thresholds=[0.0, np.nan], weights=[1.0, 1.0]), "non-finite"),
    ],
)
def test_play_parameters_are_validated(kwargs, message):
    with pytest.raises(ModelError, match=message):
        PrandtlIshlinskii(**kwargs)


def test_superposition_parameters_are_validated():
    with pytest.raises(ModelError, match="middle dead-zone threshold must be 0"):
        Superposition([-1.0, 0.5, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(ModelError, match="2L\\+1"):
        Superposition([0.0, 1.0], [1.0, 1.0])


def test_model_arrays_are_read_only():
    model = MPIM(PrandtlIshlinskii([0.0, 1.0], [1.0, 0.5]), Superposition.identity())
    with pytest.raises(ValueError):
        model.play.weights[0] = 3.0


def test_unreachable_initial_play_state_is_refused():
    with pytest.raises(ModelError, match="not one any input history can leave"):
        PrandtlIshlinskii([0.0, 0.3, 0.6, 0.9], [1.0, 0.5, -0.3, 0.4], [0.0, 0.3, -0.6, 0.9])


def test_non_finite_signals_are_refused():
    from msmatool.errors import DataError

    model = MPIM(PrandtlIshlinskii([0.0, 1.0], [1.0, 0.5]), Superposition.identity())
    with pytest.raises(DataError, match="the current signal is not finite at sample 2"):
        model.predict([0.0, 1.0, np.nan, 1.0])
    with pytest.raises(DataError, match="the displacement signal is not finite at sample 0"):
        model.inverse().compensate([np.inf, 1.0])
