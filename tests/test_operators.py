import numpy as np
import pytest
from hypothesis import given, settings

from msmatool.hysteresis.operators import (
    deadzone_features,
    pim_then_superposition,
    play_bank,
    play_bank_reference,
    superposition,
    superposition_fast,
)

from .strategies import invertible_pim, invertible_superposition, trajectories


def test_play_follows_definition_by_hand():
    signal = np.array([0.0, 1.0, 2.0, 1.5, 0.5, -1.0, 0.0])
    out, final = play_bank(signal, np.array([0.0, 0.5]))
    np.testing.assert_array_equal(out[:, 0], signal)
    np.testing.assert_allclose(out[:, 1], [0.0, 0.5, 1.5, 1.5, 1.0, -0.5, -0.5])
    np.testing.assert_array_equal(final, out[-1])


def test_play_initial_state_and_continuation():
    rng = np.random.default_rng(0)
    signal = np.cumsum(rng.normal(size=300))
    r = np.array([0.0, 0.3, 1.0, 2.5])
    whole, _ = play_bank(signal, r)
    first, state = play_bank(signal[:100], r)
    second, _ = play_bank(signal[100:], r, state)
    np.testing.assert_array_equal(np.vstack([first, second]), whole)


@settings(max_examples=60, deadline=None)
@given(invertible_pim(), trajectories())
def test_numba_play_matches_numpy_reference(pim, signal):
    thresholds, _ = pim
    state = np.linspace(-1, 1, thresholds.size)
    fast, fast_state = play_bank(signal, thresholds, state)
    ref, ref_state = play_bank_reference(signal, thresholds, state)
    np.testing.assert_array_equal(fast, ref)
    np.testing.assert_array_equal(fast_state, ref_state)


def test_deadzone_definition():
    v = np.array([-3.0, -1.0, 0.0, 1.0, 3.0])
    features = deadzone_features(v, np.array([-2.0, 0.0, 2.0]))
    np.testing.assert_array_equal(features[:, 0], [-1.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(features[:, 1], v)
    np.testing.assert_array_equal(features[:, 2], [0.0, 0.0, 0.0, 0.0, 1.0])


@settings(max_examples=60, deadline=None)
@given(invertible_superposition(), trajectories())
def test_superposition_kernel_matches_numpy(so, signal):
    np.testing.assert_allclose(
        superposition_fast(signal, so.thresholds, so.weights),
        superposition(signal, so.thresholds, so.weights),
        rtol=1e-12, atol=1e-12,
    )


@settings(max_examples=40, deadline=None)
@given(invertible_pim(), invertible_superposition(), trajectories())
def test_fused_kernel_matches_composition(pim, so, signal):
    thresholds, weights = pim
    plays, _ = play_bank_reference(signal, thresholds)
    expected = superposition(plays @ weights, so.thresholds, so.weights)
    fused, _ = pim_then_superposition(signal, thresholds, weights, None, so.thresholds, so.weights)
    np.testing.assert_allclose(fused, expected, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize(
    "bad, message",
    [
        (dict(thresholds=np.array([-1.0])), "play thresholds must be >= 0"),
        (dict(initial_state=np.zeros(3)), "initial_state has shape"),
    ],
)
def test_play_bank_rejects_bad_arguments(bad, message):
    args = dict(thresholds=np.array([0.0, 1.0]), initial_state=None)
    args.update(bad)
    with pytest.raises(ValueError, match=message):
        play_bank(np.zeros(5), args["thresholds"], args["initial_state"])


@settings(max_examples=60, deadline=None)
@given(invertible_pim(), trajectories())
def test_forgetting_sample_is_where_extreme_initial_states_meet(pim, signal):
    from msmatool.hysteresis.operators import forgetting_sample

    thresholds, _ = pim
    low, _ = play_bank_reference(signal, thresholds, signal[0] - thresholds)
    high, _ = play_bank_reference(signal, thresholds, signal[0] + thresholds)
    met = np.all(low == high, axis=1)
    expected = int(np.argmax(met)) if met.any() else None
    assert forgetting_sample(signal, thresholds) == expected
    if expected is not None:
        # from there on, any initial state gives the same outputs
        middle, _ = play_bank_reference(signal, thresholds, signal[0] + 0.3 * thresholds)
        np.testing.assert_array_equal(middle[expected:], low[expected:])
