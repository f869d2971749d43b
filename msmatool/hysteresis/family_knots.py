"""The family refinement's problem: the knots' parameters, the rows, the normal equations.

Every sample k has a temperature T_k, hence a knot a_k below it and a fraction θ_k towards the
next (held at the ends), and the family's prediction there is the model with the interpolated
parameters,

    x̂_k = D_{w(T_k)}(p(T_k)ᵀ h_k) + σ(T_k),   q(T_k) = (1 - θ_k) q_{a_k} + θ_k q_{a_k + 1},

for the knot parameters q_j = [P_0..P_N, W+_1..W+_L, W-_1..W-_L, σ] (play partial sums,
forward dead-zone slopes with W±_0 = 1, offset) in the identification's normalized units
(:class:`FamilyLayout`). The forward dead-zone breakpoints d are shared by every knot, so the
interpolation of the weights is the interpolation of the slopes. The residuals and each row's
gradient come from one compiled pass; the normal equations are summed from the gradients a
group of rows at a time (:class:`KnotRows`): a row touches at most two knots' blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.output_error import Loss


@kernel(nogil=True)
def _family_residual_kernel(plays, target, lower, fraction, theta, n_play, order, upper_d,
                            lower_d, want_gradients, gradients, residuals):
    """Residuals target - x̂ of the family at every row and, if asked, each row's d x̂ / d q at
    its interpolated parameters q(T_k) (theta: the K knots' parameter vectors one after the
    other, see the module docstring; the row's Jacobian is (1 - θ_k) and θ_k times it at its
    two knots)."""
    n = plays.shape[0]
    size = n_play + 2 * order + 1
    effective = np.empty(size)
    blended_a, blended_t = -1, 0.0
    for k in range(n):
        a = lower[k]
        t = fraction[k]
        if a != blended_a or t != blended_t:  # rows at one temperature share q(T)
            for i in range(size):
                effective[i] = (1.0 - t) * theta[a * size + i] + t * theta[(a + 1) * size + i]
            blended_a, blended_t = a, t
        v = 0.0
        previous = 0.0
        for j in range(n_play):
            v += (effective[j] - previous) * plays[k, j]
            previous = effective[j]
        if want_gradients:
            for i in range(size):
                gradients[k, i] = 0.0
        if v >= 0.0:
            breaks = upper_d
            column0 = n_play
        else:
            breaks = lower_d
            column0 = n_play + order
        # the piece v lies on: the last breakpoint passed outwards from 0
        segment = 0
        if v >= 0.0:
            while segment < order and breaks[segment + 1] <= v:
                segment += 1
        else:
            while segment < order and breaks[segment + 1] > v:
                segment += 1
        value = 0.0
        for m in range(segment):
            slope_m = 1.0 if m == 0 else effective[column0 + m - 1]
            value += slope_m * (breaks[m + 1] - breaks[m])
            if m > 0 and want_gradients:
                gradients[k, column0 + m - 1] = breaks[m + 1] - breaks[m]
        slope = 1.0 if segment == 0 else effective[column0 + segment - 1]
        value += slope * (v - breaks[segment])
        residuals[k] = target[k] - (value + effective[size - 1])
        if not want_gradients:
            continue
        if segment > 0:
            gradients[k, column0 + segment - 1] = v - breaks[segment]
        for j in range(n_play):
            following = plays[k, j + 1] if j + 1 < n_play else 0.0
            gradients[k, j] = slope * (plays[k, j] - following)
        gradients[k, size - 1] = 1.0


@dataclass(frozen=True, eq=False)
class FamilyLayout:
    """The family refinement's parameters: K knot vectors of [P_0..P_N, W+_1..W+_L,
    W-_1..W-_L, σ] (normalized units), the forward dead-zone breakpoints shared.

    Attributes
    ----------
    play_order, deadzone_order : int
    deadzone_thresholds : (2L+1,) array
        Forward breakpoints d in the (normalized) play-output domain, ascending, d_0 = 0.
    knots_c : (K,) array
        Knot temperatures, °C.
    """

    play_order: int
    deadzone_order: int
    deadzone_thresholds: np.ndarray
    knots_c: np.ndarray
    upper_breaks: np.ndarray = field(init=False)
    lower_breaks: np.ndarray = field(init=False)

    def __post_init__(self):
        d = np.asarray(self.deadzone_thresholds, dtype=np.float64)
        L = self.deadzone_order
        object.__setattr__(self, "upper_breaks", np.ascontiguousarray(d[L:]))
        object.__setattr__(self, "lower_breaks", np.ascontiguousarray(d[: L + 1][::-1]))

    @property
    def names(self) -> list:
        """Names of theta's entries, knot by knot: P_i partial sums, W±_i forward dead-zone
        slopes and the offset σ, each with its knot's temperature."""
        own = ([f"P_{j}" for j in range(self.play_order + 1)]
               + [f"W+_{i}" for i in range(1, self.deadzone_order + 1)]
               + [f"W-_{i}" for i in range(1, self.deadzone_order + 1)] + ["sigma"])
        return [f"{name} at {knot:g} °C" for knot in self.knots_c for name in own]

    @property
    def knot_size(self) -> int:
        return self.play_order + 1 + 2 * self.deadzone_order + 1

    @property
    def size(self) -> int:
        return self.knot_size * self.knots_c.size

    def bounds(self, epsilon: float):
        """Every slope of every knot within [epsilon, 1/epsilon]; the offsets free."""
        lower = np.full(self.knot_size, epsilon)
        upper = np.full(self.knot_size, 1.0 / epsilon)
        lower[-1], upper[-1] = -np.inf, np.inf
        return np.tile(lower, self.knots_c.size), np.tile(upper, self.knots_c.size)

    def residuals(self, rows: "KnotRows", theta, want_gradients=True):
        """Residuals target - x̂ on ``rows`` and, if asked, each row's (knot size,) gradient
        d x̂ / d q at its interpolated parameters (see :class:`KnotRows`)."""
        n = rows.target.size
        gradients = np.empty((n if want_gradients else 1, self.knot_size))
        residuals = np.empty(n)
        _family_residual_kernel(rows.plays, rows.target, rows.lower, rows.fraction,
                                np.ascontiguousarray(theta), self.play_order + 1,
                                self.deadzone_order, self.upper_breaks, self.lower_breaks,
                                want_gradients, gradients, residuals)
        return residuals, (gradients if want_gradients else None)

    def smoothing_matrix(self) -> np.ndarray:
        """D with (D theta) the slopes' second divided differences at the interior knots over
        the normalized knot temperatures (no row for the offsets; empty for K = 2)."""
        knots, size = self.knots_c, self.knot_size
        steps = np.diff(knots) / (knots[-1] - knots[0])
        rows = []
        for j in range(1, knots.size - 1):
            for i in range(size - 1):
                row = np.zeros(self.size)
                row[(j + 1) * size + i] += 1.0 / steps[j]
                row[j * size + i] -= 1.0 / steps[j] + 1.0 / steps[j - 1]
                row[(j - 1) * size + i] += 1.0 / steps[j - 1]
                rows.append(row)
        return np.array(rows).reshape(len(rows), self.size)

    def start(self, play_weights, forward_weights, sigma) -> np.ndarray:
        """theta with every knot at one model (normalized play weights p, forward dead-zone
        weights w with w_0 = 1, offset)."""
        L = self.deadzone_order
        upper = np.cumsum(forward_weights[L:])[1:]
        lower = np.cumsum(forward_weights[: L + 1][::-1])[1:]
        knot = np.concatenate([np.cumsum(play_weights), upper, lower, [sigma]])
        return np.tile(knot, self.knots_c.size)

    def knot_weights(self, theta):
        """Per knot: (play weights p, forward dead-zone weights w ordered -L..L, sigma)."""
        n_play, L, size = self.play_order + 1, self.deadzone_order, self.knot_size
        out = []
        for j in range(self.knots_c.size):
            q = theta[j * size : (j + 1) * size]
            weights = np.empty(2 * L + 1)
            weights[L] = 1.0
            weights[L + 1 :] = np.diff(np.concatenate([[1.0], q[n_play : n_play + L]]))
            weights[:L][::-1] = np.diff(np.concatenate([[1.0], q[n_play + L : size - 1]]))
            out.append((np.diff(q[:n_play], prepend=0.0), weights, float(q[-1])))
        return out


@dataclass(frozen=True, eq=False)
class KnotRows:
    """The refinement's rows, grouped by the knots they weigh on.

    A row at θ_k = 0 or 1 lies on one knot j; its Jacobian is its gradient g_k at knot j and
    zero elsewhere, so it adds g_k g_kᵀ to one (knot size)² block of JᵀWJ. A row strictly
    between knots a and a + 1 adds (1 - θ)² g gᵀ, θ (1 - θ) g gᵀ and θ² g gᵀ to the blocks
    (a, a), (a, a + 1) and (a + 1, a + 1). The rows are sorted so that each group (every row
    on knot j; every row strictly inside interval a) is one contiguous slice, and the normal
    equations are summed a group at a time from the (n, knot size) gradients instead of the
    dense (n, K knot size) Jacobian. The order of the rows does not change the fit.

    Attributes
    ----------
    plays : (n, N+1) array
        The play outputs at the rows (normalized units).
    target : (n,) array
    lower : (n,) int array
        Each row's knot below (a <= K - 2).
    fraction : (n,) array
        θ in [0, 1].
    row_scale : (n,) array or None
        Each row's weight's square root (None: all 1).
    knots : int
        K.
    groups : tuple of (start, end, knot, between)
        The slices: ``between`` False for the rows on knot ``knot``, True for the rows
        strictly between knots ``knot`` and ``knot + 1``.
    """

    plays: np.ndarray
    target: np.ndarray
    lower: np.ndarray
    fraction: np.ndarray
    row_scale: Optional[np.ndarray]
    knots: int
    groups: tuple

    @classmethod
    def grouped(cls, plays, target, lower, fraction, row_scale, knots: int) -> "KnotRows":
        """The rows (each of the arrays in one row order) sorted into their groups."""
        on_knot = np.where(fraction == 0.0, lower, np.where(fraction == 1.0, lower + 1, -1))
        key = np.where(on_knot >= 0, on_knot, knots + lower)
        order = np.argsort(key, kind="stable")
        key = key[order]
        groups = []
        for value in np.unique(key):
            start, end = np.searchsorted(key, [value, value + 1])
            between = bool(value >= knots)
            groups.append((int(start), int(end), int(value - knots if between else value),
                           between))

        def sorted_rows(values):
            return None if values is None else np.ascontiguousarray(values[order])

        return cls(sorted_rows(plays), sorted_rows(target), sorted_rows(lower),
                   sorted_rows(fraction), sorted_rows(row_scale), knots, tuple(groups))

    def weighted(self, residuals) -> np.ndarray:
        """The residuals times each row's ``row_scale``."""
        return residuals if self.row_scale is None else residuals * self.row_scale

    def normal_equations(self, loss: Loss, residuals, gradients, knot_size: int):
        """(cost, JᵀWJ, JᵀWr) of the weighted residuals (each times ``row_scale``), W the
        loss's weights; the products None without ``gradients``."""
        scaled = self.weighted(residuals)
        cost = loss.cost(scaled)
        if gradients is None:
            return cost, None, None
        weights = loss.row_weights(scaled)
        if self.row_scale is not None:
            squared = self.row_scale**2
            weights = squared if weights is None else weights * squared
        size = knot_size * self.knots
        gram = np.zeros((size, size))
        gradient = np.zeros(size)
        for start, end, knot, between in self.groups:
            rows = gradients[start:end]
            rows_w = rows if weights is None else rows * weights[start:end, None]
            r = residuals[start:end]
            here = slice(knot * knot_size, (knot + 1) * knot_size)
            if not between:
                gram[here, here] += rows_w.T @ rows
                gradient[here] += rows_w.T @ r
                continue
            following = slice((knot + 1) * knot_size, (knot + 2) * knot_size)
            theta = self.fraction[start:end, None]
            near, far = rows * (1.0 - theta), rows * theta
            near_w, far_w = rows_w * (1.0 - theta), rows_w * theta
            gram[here, here] += near_w.T @ near
            cross = near_w.T @ far
            gram[here, following] += cross
            gram[following, here] += cross.T
            gram[following, following] += far_w.T @ far
            gradient[here] += near_w.T @ r
            gradient[following] += far_w.T @ r
        return cost, gram, gradient
