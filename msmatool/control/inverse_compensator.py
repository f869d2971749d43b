"""The compensator inside the controller's step, compiled: the inverse of the current estimates.

i = Gamma_hat^{-1}[u_1 - sigma_hat]: the dead zone's inverse by walking its segments, then the
PIM's analytic inverse started from the inverse play states that match the forward ones
(docs/design.md §3), so it is exact for the estimates of every step however they change; and
the forward PIM's output one play update ahead, which maps the current limits to u_L, u_U.
"""

from __future__ import annotations

import numpy as np

from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.operators import play_update


@kernel()
def _clamp(value, low, high):
    if value < low:
        return low
    if value > high:
        return high
    return value


@kernel()
def _pim_output(state, thresholds, weights, centred_current):
    """Sum_j p_j H_{r_j} after one play update with this current (states not changed)."""
    v = 0.0
    for j in range(thresholds.shape[0]):
        v += weights[j] * play_update(state[j], centred_current, thresholds[j])
    return v


@kernel()
def _segment_inverse(knot_v, rise, slope):
    """knot_v + rise / slope, (3.6); NaN where the slope is not positive.

    The projection keeps every slope at or above its floor, but the weights are rebuilt from
    the floored slopes as differences: once the estimates have grown some 1e16 times beyond
    the floor, re-summing them loses it to round-off and a slope comes out zero or negative.
    There is no inverse then (the loop has diverged); NaN lets the loop's divergence check
    report it with the state, where a division by zero would stop the compiled loop.
    """
    if not slope > 0.0:
        return np.nan
    return knot_v + rise / slope


@kernel()
def _superposition_inverse(y, thresholds, weights):
    """v with S(v) = y for an increasing superposition S (walks the segments outwards)."""
    order = thresholds.shape[0] // 2
    if y >= 0.0:
        slope = weights[order]
        knot_v = 0.0
        knot_y = 0.0
        for i in range(1, order + 1):
            next_y = knot_y + slope * (thresholds[order + i] - knot_v)
            if y < next_y:
                break
            knot_y = next_y
            knot_v = thresholds[order + i]
            slope += weights[order + i]
        return _segment_inverse(knot_v, y - knot_y, slope)
    slope = weights[order]
    knot_v = 0.0
    knot_y = 0.0
    for i in range(1, order + 1):
        next_y = knot_y + slope * (thresholds[order - i] - knot_v)
        if y > next_y:
            break
        knot_y = next_y
        knot_v = thresholds[order - i]
        slope += weights[order - i]
    return _segment_inverse(knot_v, y - knot_y, slope)


@kernel()
def _pim_inverse(v_target, state, thresholds, weights):
    """Centred current c with sum_j p_j clamp(h_j, c - r_j, c + r_j) = v_target.

    Analytic inverse (docs/design.md §3) started from the inverse play states that correspond to the
    forward states h: h'_i = P_i h_i + sum_{j>i} p_j h_j, r'_i = P_i r_i - sum_{j<=i} p_j r_j.
    p'_i = -p_i / (P_i P_{i-1}) is divided in two steps: the product of two small partial
    sums (1e-160 each) underflows to zero where the quotients do not. NaN when a partial sum
    re-summed from the weights is not positive (see :func:`_segment_inverse`).
    """
    n = thresholds.shape[0]
    tail = 0.0
    for j in range(n):
        tail += weights[j] * state[j]
    partial = 0.0
    moment = 0.0
    previous_partial = 0.0
    current = 0.0
    for i in range(n):
        partial += weights[i]
        if not partial > 0.0:
            return np.nan
        moment += weights[i] * thresholds[i]
        tail -= weights[i] * state[i]
        inverse_state = partial * state[i] + tail
        inverse_threshold = partial * thresholds[i] - moment
        if i == 0:
            inverse_weight = 1.0 / weights[0]
        else:
            inverse_weight = -(weights[i] / partial) / previous_partial
        current += inverse_weight * _clamp(inverse_state, v_target - inverse_threshold,
                                           v_target + inverse_threshold)
        previous_partial = partial
    return current
