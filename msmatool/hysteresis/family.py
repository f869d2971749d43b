"""Temperature-indexed MPIM families: one model whose weights and offset move with temperature.

A family holds K >= 2 knot temperatures T_1 < ... < T_K and, at each knot, the weights of the
plays and dead zones and the offset of an MPIM; the thresholds (plays and dead zones), the input
offset and the initial play state are shared by every knot. At a temperature T between two
knots the model is the linear interpolation of theirs,

    p(T) = (1 - θ) p_a + θ p_b,   w(T) = (1 - θ) w_a + θ w_b,   σ(T) = (1 - θ) σ_a + θ σ_b,

with θ = (T - T_a) / (T_b - T_a), and outside [T_1, T_K] it is held at the nearest knot's.

**Every interpolated model is invertible.** The invertibility conditions of an MPIM
(docs/design.md §2: p_0 > ε, every partial sum P_i = p_0 + ... + p_i > ε, every dead-zone
slope W±_i > ε) are strict linear inequalities in the weights. Each knot satisfies them, and
the interpolated weights are a convex combination (0 <= θ <= 1) of two knots' weights; a
convex combination of two points satisfying a strict linear inequality a·x > ε satisfies it:
a·((1-θ) x_a + θ x_b) = (1-θ) a·x_a + θ a·x_b > (1-θ) ε + θ ε = ε. So the family is invertible
at every temperature as soon as it is at its knots, which the constructor checks.

**A temperature that changes along a signal.** The plays act on the input only, so their
states do not depend on temperature; at each sample the model's output is the interpolated
weights applied to the current play states. Its inverse at each sample is the exact inverse of
that sample's forward map: given the forward play states left by the previous sample, the
output as a function of the new input is continuous, piecewise linear and strictly increasing
(its slope on each piece is a partial sum P_i times a dead-zone slope W±_l), so the input
that reaches a desired output is found on its piece and solved for exactly. At a constant
temperature this is the analytic inverse of :meth:`MPIMFamily.at` (the tests check both to
1e-9), and it round-trips with :meth:`MPIMFamily.run` to round-off at any temperature signal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from msmatool.errors import ModelError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import play_update, superposition_at

#: the fewest knots a family has (one knot is a single model)
MIN_KNOTS = 2


def _matrix(values, rows: int, name: str) -> np.ndarray:
    array = np.array(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] != rows:
        raise ModelError(f"the family's {name} must be one row per knot ({rows}), got shape "
                         f"{array.shape}")
    if not np.all(np.isfinite(array)):
        raise ModelError(f"the family's {name} must be finite")
    array.setflags(write=False)
    return array


def knots_problem(knots_c) -> Optional[str]:
    """What is wrong with these knot temperatures (fewer than two, not finite, not strictly
    increasing), or None; the callers raise it as their error."""
    knots = np.asarray(knots_c, dtype=np.float64)
    if knots.ndim != 1 or knots.size < MIN_KNOTS:
        return f"a family needs at least {MIN_KNOTS} knot temperatures, got {knots.size}"
    if not np.all(np.isfinite(knots)):
        return "the knot temperatures must be finite"
    if np.any(np.diff(knots) <= 0):
        return ("the knot temperatures must be strictly increasing without repeats, got "
                + ", ".join(f"{value:g}" for value in knots))
    return None


def knot_interpolation(knots_c, temperature_c):
    """The knot below each temperature and the fraction towards the next.

    Parameters
    ----------
    knots_c : (K,) array, °C, strictly increasing, K >= 2
    temperature_c : (n,) array, °C, finite

    Returns
    -------
    lower : (n,) int64 array
        Index a of the knot below (a <= K - 2).
    fraction : (n,) float array
        θ in [0, 1], clipped outside the knots (held at the nearest one).
    """
    knots = np.asarray(knots_c, dtype=np.float64)
    temperature = np.atleast_1d(np.asarray(temperature_c, dtype=np.float64))
    lower = np.clip(np.searchsorted(knots, temperature, side="right") - 1, 0, knots.size - 2)
    span = knots[lower + 1] - knots[lower]
    fraction = np.clip((temperature - knots[lower]) / span, 0.0, 1.0)
    return lower.astype(np.int64), fraction


@dataclass(frozen=True, eq=False)
class MPIMFamily:
    """An MPIM at K knot temperatures, interpolated linearly between them (module docstring).

    Parameters
    ----------
    temperatures_c : (K,) array
        Knot temperatures, °C, strictly increasing, K >= 2.
    play_thresholds : (N+1,) array
        Shared play thresholds r_0 = 0 < ... < r_N, input units.
    play_weights : (K, N+1) array
        The play weights at each knot.
    deadzone_thresholds : (2L+1,) array
        Shared dead-zone thresholds, in the PIM-output domain.
    deadzone_weights : (K, 2L+1) array
        The dead-zone weights at each knot.
    offsets : (K,) array
        σ at each knot, output units.
    input_offset : float
        i_0, input units (shared).
    initial_state : (N+1,) array, optional
        Play states before the first sample (shared; zero by default).

    Raises
    ------
    ModelError
        Fewer than two knots, knots not strictly increasing, shapes that disagree, or a knot
        whose model is not invertible.
    """

    temperatures_c: np.ndarray
    play_thresholds: np.ndarray
    play_weights: np.ndarray
    deadzone_thresholds: np.ndarray
    deadzone_weights: np.ndarray
    offsets: np.ndarray
    input_offset: float = 0.0
    initial_state: np.ndarray = field(default=None)

    def __post_init__(self):
        temperatures = np.array(self.temperatures_c, dtype=np.float64)
        problem = knots_problem(temperatures)
        if problem is not None:
            raise ModelError(problem)
        temperatures.setflags(write=False)
        knots = temperatures.size
        offsets = np.array(self.offsets, dtype=np.float64)
        if offsets.shape != (knots,) or not np.all(np.isfinite(offsets)):
            raise ModelError(f"the family needs one finite offset per knot ({knots})")
        offsets.setflags(write=False)
        object.__setattr__(self, "temperatures_c", temperatures)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "play_weights",
                           _matrix(self.play_weights, knots, "play weights"))
        object.__setattr__(self, "deadzone_weights",
                           _matrix(self.deadzone_weights, knots, "dead-zone weights"))
        object.__setattr__(self, "input_offset", float(self.input_offset))
        # the knots' models check the thresholds, the state and invertibility
        models = [self.knot(k) for k in range(knots)]
        for k, model in enumerate(models):
            if not model.is_invertible():
                raise ModelError(f"the family's model at {temperatures[k]:g} °C is not "
                                 "invertible (its play partial sums and dead-zone slopes must "
                                 "all be > 0)")
        object.__setattr__(self, "play_thresholds", models[0].play.thresholds)
        object.__setattr__(self, "deadzone_thresholds", models[0].deadzone.thresholds)
        object.__setattr__(self, "initial_state", models[0].play.initial_state)

    @classmethod
    def from_models(cls, temperatures_c, models) -> "MPIMFamily":
        """A family from K models (one per knot) that share thresholds, input offset and
        initial play state."""
        models = list(models)
        if len(models) != len(temperatures_c):
            raise ModelError(f"{len(temperatures_c)} knot temperatures but {len(models)} "
                             "models")
        first = models[0]
        for model in models[1:]:
            if not (np.array_equal(model.play.thresholds, first.play.thresholds)
                    and np.array_equal(model.deadzone.thresholds, first.deadzone.thresholds)):
                raise ModelError("a family's models must share their play and dead-zone "
                                 "thresholds")
            if (model.input_offset != first.input_offset
                    or not np.array_equal(model.play.initial_state, first.play.initial_state)):
                raise ModelError("a family's models must share their input offset and "
                                 "initial play state")
        return cls(temperatures_c, first.play.thresholds,
                   [model.play.weights for model in models], first.deadzone.thresholds,
                   [model.deadzone.weights for model in models],
                   [model.offset for model in models], first.input_offset,
                   first.play.initial_state)

    @property
    def knots(self) -> int:
        """K, the number of knot temperatures."""
        return self.temperatures_c.size

    def knot(self, k: int) -> MPIM:
        """The model at knot ``k`` (0-based)."""
        return self._model(self.play_weights[k], self.deadzone_weights[k], self.offsets[k])

    def _model(self, play_weights, deadzone_weights, offset) -> MPIM:
        return MPIM(PrandtlIshlinskii(self.play_thresholds, play_weights, self.initial_state),
                    Superposition(self.deadzone_thresholds, deadzone_weights), float(offset),
                    self.input_offset)

    def outside(self, temperature_c) -> np.ndarray:
        """Where ``temperature_c`` lies outside [T_1, T_K] (the model is held there)."""
        temperature = np.asarray(temperature_c, dtype=np.float64)
        return (temperature < self.temperatures_c[0]) | (temperature > self.temperatures_c[-1])

    def interpolation(self, temperature_c):
        """The knot below and the fraction towards the next, for each temperature.

        Parameters
        ----------
        temperature_c : float or (n,) array, °C

        Returns
        -------
        lower : (n,) int array
            Index a of the knot below (a <= K - 2).
        fraction : (n,) float array
            θ in [0, 1] (clipped outside the knots: the model is held there).

        Raises
        ------
        ModelError
            A temperature that is NaN or infinite.
        """
        temperature = np.atleast_1d(np.asarray(temperature_c, dtype=np.float64))
        if not np.all(np.isfinite(temperature)):
            raise ModelError("a temperature must be finite to evaluate a family")
        return knot_interpolation(self.temperatures_c, temperature)

    def at(self, temperature_c: float) -> MPIM:
        """The interpolated model at one temperature (°C)."""
        lower, fraction = self.interpolation(float(temperature_c))
        a, theta = int(lower[0]), float(fraction[0])

        def blend(values):
            return (1.0 - theta) * values[a] + theta * values[a + 1]

        return self._model(blend(self.play_weights), blend(self.deadzone_weights),
                           blend(self.offsets))

    def is_invertible(self, epsilon: float = 0.0) -> bool:
        """Whether every knot (hence every interpolated model) satisfies the conditions with
        margin ``epsilon``."""
        return all(self.knot(k).is_invertible(epsilon) for k in range(self.knots))

    def _per_sample(self, signal, temperature_c, name: str):
        signal = np.ascontiguousarray(signal, dtype=np.float64)
        if signal.ndim != 1:
            raise ModelError(f"the {name} must be a 1-D signal")
        if not np.all(np.isfinite(signal)):
            raise ModelError(f"the {name} must be finite")
        temperature = np.asarray(temperature_c, dtype=np.float64)
        if temperature.ndim > 0 and temperature.shape != signal.shape:
            raise ModelError(f"the temperature has {temperature.size} samples but the {name} "
                             f"{signal.size}: give one temperature, or one per sample")
        if temperature.ndim == 0:  # one interpolation for the whole signal
            lower, fraction = self.interpolation(temperature)
            return (signal, np.full(signal.size, lower[0], dtype=np.int64),
                    np.full(signal.size, fraction[0]))
        lower, fraction = self.interpolation(temperature)
        return signal, np.ascontiguousarray(lower, dtype=np.int64), np.ascontiguousarray(
            fraction)

    def _state(self, play_state) -> np.ndarray:
        """A play state to start from, checked (the kernels index it by play): one any input
        history can leave, as PrandtlIshlinskii checks it."""
        if play_state is None:
            return np.array(self.initial_state, dtype=np.float64)
        state = np.array(play_state, dtype=np.float64)
        if state.shape != self.play_thresholds.shape:
            raise ModelError(f"a play state needs {self.play_thresholds.size} values (one per "
                             f"play), got shape {state.shape}")
        PrandtlIshlinskii(self.play_thresholds, self.play_weights[0], state)  # raises if not
        return state

    def run(self, current, temperature_c, play_state=None):
        """The displacement for a current and a temperature along it.

        Parameters
        ----------
        current : (n,) array, input units
        temperature_c : float or (n,) array, °C
        play_state : (N+1,) array, optional
            Play states to start from (default: the family's initial state).

        Returns
        -------
        displacement : (n,) array, output units
        final_state : (N+1,) array
        """
        current, lower, fraction = self._per_sample(current, temperature_c, "current")
        state = self._state(play_state)
        out = np.empty(current.size)
        _family_forward_kernel(current, lower, fraction, self.play_thresholds,
                               self.play_weights, self.deadzone_thresholds,
                               self.deadzone_weights, self.offsets, self.input_offset, state,
                               out)
        return out, state

    def predict(self, current, temperature_c) -> np.ndarray:
        """Displacement for ``current`` at ``temperature_c`` from the initial state."""
        return self.run(current, temperature_c)[0]

    def compensate(self, displacement, temperature_c, play_state=None):
        """The current that makes the family produce ``displacement`` at ``temperature_c``
        (the exact inverse, sample by sample; see the module docstring).

        Parameters
        ----------
        displacement : (n,) array, output units
        temperature_c : float or (n,) array, °C
        play_state : (N+1,) array, optional
            The *forward* play states to start from (default: the initial state).

        Returns
        -------
        current : (n,) array, input units
        final_state : (N+1,) array
            The forward play states after the last sample.
        """
        desired, lower, fraction = self._per_sample(displacement, temperature_c,
                                                    "displacement")
        state = self._state(play_state)
        if state.size > 1:
            # the identity play's state is overwritten by the first sample, so it is free: put
            # it where the other states are consistent with it as the "last input" the
            # inverse's search starts from (the plays' bands nest, so [h_1 - r_1, h_1 + r_1]
            # lies in all of them)
            state[0] = min(max(state[0], state[1] - self.play_thresholds[1]),
                           state[1] + self.play_thresholds[1])
        out = np.empty(desired.size)
        _family_inverse_kernel(desired, lower, fraction, self.play_thresholds,
                               self.play_weights, self.deadzone_thresholds,
                               self.deadzone_weights, self.offsets, self.input_offset, state,
                               out)
        return out, state


@kernel(inline="always")
def _blend_into(weights, a, theta, out):
    for j in range(out.shape[0]):
        out[j] = (1.0 - theta) * weights[a, j] + theta * weights[a + 1, j]


@kernel(nogil=True)
def _family_forward_kernel(current, lower, fraction, play_thresholds, play_weights,
                           dz_thresholds, dz_weights, offsets, input_offset, state, out):
    p = np.empty(play_thresholds.shape[0])
    w = np.empty(dz_thresholds.shape[0])
    blended_a, blended_theta, offset = -1, 0.0, 0.0
    for k in range(current.shape[0]):
        a, theta = lower[k], fraction[k]
        if a != blended_a or theta != blended_theta:  # samples at one temperature share it
            _blend_into(play_weights, a, theta, p)
            _blend_into(dz_weights, a, theta, w)
            offset = (1.0 - theta) * offsets[a] + theta * offsets[a + 1]
            blended_a, blended_theta = a, theta
        x = current[k] - input_offset
        v = 0.0
        for j in range(play_thresholds.shape[0]):
            state[j] = play_update(state[j], x, play_thresholds[j])
            v += p[j] * state[j]
        out[k] = superposition_at(v, dz_thresholds, w) + offset


@kernel(inline="always")
def _superposition_inverse_at(target, thresholds, weights):
    """The v with S(v) = target for a strictly increasing superposition S: found on the piece
    between two breakpoints (or beyond the outermost, where the slope is the outer one)."""
    order = thresholds.shape[0] // 2
    if target >= 0.0:  # S(0) = 0, and S increases
        previous_d, previous_s = 0.0, 0.0
        slope = 0.0
        for i in range(order + 1):
            slope += weights[order + i]
            upper_d = thresholds[order + i + 1] if i < order else np.inf
            upper_s = previous_s + slope * (upper_d - previous_d) if i < order else np.inf
            if target <= upper_s:
                return previous_d + (target - previous_s) / slope
            previous_d, previous_s = upper_d, upper_s
    else:
        previous_d, previous_s = 0.0, 0.0
        slope = 0.0
        for i in range(order + 1):
            slope += weights[order - i]
            lower_d = thresholds[order - i - 1] if i < order else -np.inf
            lower_s = previous_s + slope * (lower_d - previous_d) if i < order else -np.inf
            if target >= lower_s:
                return previous_d + (target - previous_s) / slope
            previous_d, previous_s = lower_d, lower_s
    return np.nan  # not reached for an invertible superposition


@kernel(inline="always")
def _pim_inverse_step(target, state, thresholds, weights):
    """The input u whose play update from ``state`` gives sum_j p_j h_j = target.

    From the states of any input history the breakpoints going up, h_j + r_j, increase with
    j, and going down, h_j - r_j, decrease with j (|h_j - h_{j-1}| <= r_j - r_{j-1}); between
    the (i)-th and (i+1)-th the plays 0..i move and the slope is the partial sum P_i."""
    plays = thresholds.shape[0]
    present = 0.0
    for j in range(plays):
        present += weights[j] * state[j]
    u = state[0]  # the identity play holds the last input
    value = present
    slope = 0.0
    if target >= present:
        for i in range(plays):
            slope += weights[i]
            nxt = state[i + 1] + thresholds[i + 1] if i + 1 < plays else np.inf
            reach = value + slope * (nxt - u) if i + 1 < plays else np.inf
            if target <= reach:
                return u + (target - value) / slope
            u, value = nxt, reach
    else:
        for i in range(plays):
            slope += weights[i]
            nxt = state[i + 1] - thresholds[i + 1] if i + 1 < plays else -np.inf
            reach = value + slope * (nxt - u) if i + 1 < plays else -np.inf
            if target >= reach:
                return u + (target - value) / slope
            u, value = nxt, reach
    return np.nan  # not reached for an invertible operator


@kernel(nogil=True)
def _family_inverse_kernel(desired, lower, fraction, play_thresholds, play_weights,
                           dz_thresholds, dz_weights, offsets, input_offset, state, out):
    p = np.empty(play_thresholds.shape[0])
    w = np.empty(dz_thresholds.shape[0])
    blended_a, blended_theta, offset = -1, 0.0, 0.0
    for k in range(desired.shape[0]):
        a, theta = lower[k], fraction[k]
        if a != blended_a or theta != blended_theta:  # samples at one temperature share it
            _blend_into(play_weights, a, theta, p)
            _blend_into(dz_weights, a, theta, w)
            offset = (1.0 - theta) * offsets[a] + theta * offsets[a + 1]
            blended_a, blended_theta = a, theta
        v = _superposition_inverse_at(desired[k] - offset, dz_thresholds, w)
        u = _pim_inverse_step(v, state, play_thresholds, p)
        for j in range(play_thresholds.shape[0]):
            state[j] = play_update(state[j], u, play_thresholds[j])
        out[k] = u + input_offset
