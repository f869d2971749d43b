"""Hypothesis strategies for invertible MPIM parameter sets and trajectories."""

import numpy as np
from hypothesis import strategies as st

from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import play_bank


def _increments(draw, count, low, high):
    return np.array(draw(st.lists(st.floats(low, high), min_size=count, max_size=count)))


@st.composite
def invertible_pim(draw, max_order=6):
    order = draw(st.integers(0, max_order))
    thresholds = np.concatenate([[0.0], np.cumsum(_increments(draw, order, 0.05, 1.0))])
    partial_sums = _increments(draw, order + 1, 0.05, 5.0)  # every P_i > 0
    weights = np.diff(partial_sums, prepend=0.0)
    return thresholds, weights


@st.composite
def invertible_superposition(draw, max_order=4):
    order = draw(st.integers(0, max_order))
    upper = np.cumsum(_increments(draw, order, 0.1, 3.0))
    lower = -np.cumsum(_increments(draw, order, 0.1, 3.0))
    thresholds = np.concatenate([lower[::-1], [0.0], upper])
    upper_slopes = _increments(draw, order + 1, 0.05, 4.0)
    lower_slopes = np.concatenate([upper_slopes[:1], _increments(draw, order, 0.05, 4.0)])
    weights = np.empty(2 * order + 1)
    weights[order:] = np.diff(upper_slopes, prepend=0.0)
    weights[:order][::-1] = np.diff(lower_slopes)
    return Superposition(thresholds, weights)


@st.composite
def invertible_mpim(draw):
    """A random invertible MPIM whose play states come from a random pre-history."""
    thresholds, weights = draw(invertible_pim())
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    history = np.cumsum(rng.normal(size=50))
    _, state = play_bank(history, thresholds)
    return MPIM(
        play=PrandtlIshlinskii(thresholds, weights, state),
        deadzone=draw(invertible_superposition()),
        offset=draw(st.floats(-100, 100)),
        input_offset=draw(st.floats(-2, 2)),
    )


@st.composite
def trajectories(draw, length=400, scale=5.0):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["walk", "sine", "steps"]))
    t = np.arange(length)
    if kind == "walk":
        return scale * np.cumsum(rng.normal(size=length)) / np.sqrt(length)
    if kind == "sine":
        return scale * np.sin(t / draw(st.floats(2.0, 50.0))) * np.exp(-t / length)
    return np.repeat(rng.uniform(-scale, scale, size=length // 20 + 1), 20)[:length]
