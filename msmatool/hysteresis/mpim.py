"""The modified Prandtl–Ishlinskii model (MPIM) and its analytic inverse, docs/design.md §2–§3.

    x = S(PIM[i - i_0]) + sigma                 (forward, current -> displacement)
    i = PIM'[S'(x - sigma)] + i_0               (inverse, displacement -> current)

Every class here is a frozen dataclass whose arrays are read-only copies, so a model can be
shared between a compensator and a controller without one changing the other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from msmatool.errors import DataError, ModelError
from msmatool.hysteresis.operators import (
    pim_then_superposition,
    superposition_fast,
)


def _finite_signal(values, name):
    signal = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(signal)):
        index = int(np.argmax(~np.isfinite(signal)))
        raise DataError(f"the {name} signal is not finite at sample {index} ({signal.flat[index]})")
    return signal


def _frozen_array(values, name):
    array = np.array(values, dtype=np.float64, copy=True)
    if array.ndim != 1:
        raise ModelError(f"{name} must be a 1-D list of numbers, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ModelError(f"{name} contains a non-finite value")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class PrandtlIshlinskii:
    """Prandtl–Ishlinskii operator v = sum_j p_j H_{r_j}[x] (docs/design.md §2).

    Parameters
    ----------
    thresholds : (N+1,) array
        Play thresholds r_0 = 0 < r_1 < ... < r_N, in input units.
    weights : (N+1,) array
        Play weights p_j, output units per input unit.
    initial_state : (N+1,) array, optional
        Play states before the first sample; zero (demagnetized) by default.
    """

    thresholds: np.ndarray
    weights: np.ndarray
    initial_state: np.ndarray = field(default=None)

    def __post_init__(self):
        thresholds = _frozen_array(self.thresholds, "play thresholds")
        weights = _frozen_array(self.weights, "play weights")
        state = np.zeros(thresholds.size) if self.initial_state is None else self.initial_state
        state = _frozen_array(state, "play initial state")
        if thresholds.size == 0:
            raise ModelError("a Prandtl–Ishlinskii operator needs at least one play")
        if not (weights.size == thresholds.size == state.size):
            raise ModelError(
                f"play thresholds ({thresholds.size}), weights ({weights.size}) and initial "
                f"state ({state.size}) must have the same length"
            )
        if thresholds[0] != 0.0:
            raise ModelError(f"the first play threshold must be 0, got {thresholds[0]}")
        if np.any(np.diff(thresholds) <= 0):
            raise ModelError("play thresholds must be strictly increasing")
        # states that some input history can leave: |h_j - h_{j-1}| <= r_j - r_{j-1} (the
        # identity play's state h_0 is overwritten by the first sample and is free); only such
        # states have an exact inverse state
        gaps = np.abs(np.diff(state[1:])) - np.diff(thresholds[1:])
        tolerance = 1e-9 * max(1.0, float(np.max(np.abs(state))), float(thresholds[-1]))
        if gaps.size and np.max(gaps) > tolerance:
            j = int(np.argmax(gaps)) + 2
            raise ModelError(
                f"play initial state is not one any input history can leave: |h_{j} - h_{j - 1}| "
                f"= {abs(state[j] - state[j - 1]):g} exceeds r_{j} - r_{j - 1} = "
                f"{thresholds[j] - thresholds[j - 1]:g}"
            )
        object.__setattr__(self, "thresholds", thresholds)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "initial_state", state)

    @property
    def order(self) -> int:
        """N, the number of plays besides the identity play r_0 = 0."""
        return self.thresholds.size - 1

    @property
    def partial_sums(self) -> np.ndarray:
        """P_i = p_0 + ... + p_i: the slopes of the operator's branches."""
        return np.cumsum(self.weights)

    def is_invertible(self, epsilon: float = 0.0) -> bool:
        """True when p_0 > epsilon and every partial sum P_i > epsilon."""
        return bool(self.weights[0] > epsilon and np.all(self.partial_sums > epsilon))

    def inverse(self) -> "PrandtlIshlinskii":
        """The analytic inverse operator (docs/design.md §3).

        p'_0 = 1/p_0, p'_i = -p_i / (P_i P_{i-1}), r'_i = sum_{j<=i} p_j (r_i - r_j); the
        inverse's play states are h'_i = P_i h_i + sum_{j>i} p_j h_j, so that a forward operator
        and its inverse started from corresponding states stay exact inverses.

        Raises
        ------
        ModelError
            The operator is not invertible (2.4), or its inverse's parameters exceed double
            precision (a partial sum so close to 0 that p'_i overflows: the message names it).
        """
        if not self.is_invertible():
            raise ModelError(
                "the Prandtl–Ishlinskii operator is not invertible (p_0 and every partial sum "
                f"of the play weights must be > 0; partial sums are {self.partial_sums.tolist()})"
            )
        p, r, h = self.weights, self.thresholds, self.initial_state
        partial = self.partial_sums
        inv_weights = np.empty_like(p)
        with np.errstate(over="ignore"):  # an overflow is refused by name below
            inv_weights[0] = 1.0 / p[0]
            # two divisions: the product of two small partial sums (1e-160 each) underflows
            # to zero where the quotients do not
            inv_weights[1:] = -(p[1:] / partial[1:]) / partial[:-1]
            inv_thresholds = np.array([np.sum(p[: i + 1] * (r[i] - r[: i + 1]))
                                       for i in range(r.size)])
            tail = np.concatenate([np.cumsum((p * h)[::-1])[::-1][1:], [0.0]])
            inv_state = partial * h + tail
        if not np.all(np.isfinite(inv_weights)):
            i = int(np.argmax(~np.isfinite(inv_weights)))
            formula = (f"1/p_0 with p_0 = {p[0]:.3g}" if i == 0 else
                       f"-p_{i}/(P_{i} P_{i - 1}) with p_{i} = {p[i]:.3g}, P_{i} = "
                       f"{partial[i]:.3g}, P_{i - 1} = {partial[i - 1]:.3g}")
            raise ModelError(
                f"the play weights have no inverse in double precision: the inverse's weight "
                f"p'_{i} = {formula} is beyond {np.finfo(np.float64).max:.3g} (a branch slope "
                "too close to 0)")
        for name, values in (("thresholds r'", inv_thresholds), ("initial state h'", inv_state)):
            if not np.all(np.isfinite(values)):
                raise ModelError(
                    f"the inverse's play {name} (docs/design.md (3.2), (3.3)) exceed double "
                    "precision: the play weights times the play thresholds and states are too "
                    "large")
        return PrandtlIshlinskii(inv_thresholds, inv_weights, inv_state)

    def apply(self, signal, initial_state=None):
        """Run the operator on a signal.

        Parameters
        ----------
        signal : (n_samples,) array
        initial_state : (N+1,) array, optional
            Overrides the operator's own initial state.

        Returns
        -------
        output : (n_samples,) array
        final_state : (N+1,) array
        """
        state = self.initial_state if initial_state is None else initial_state
        return pim_then_superposition(
            signal, self.thresholds, self.weights, state, _IDENTITY_DZ, _IDENTITY_W
        )


_IDENTITY_DZ = np.zeros(1)
_IDENTITY_W = np.ones(1)


@dataclass(frozen=True, eq=False)
class Superposition:
    """Superposition of one-sided dead zones S(v) = sum_{l=-L..L} w_l S_{d_l}(v) (docs/design.md §2).

    Parameters
    ----------
    thresholds : (2L+1,) array
        d_{-L} < ... < d_{-1} < d_0 = 0 < d_1 < ... < d_L, in the operator's input units.
    weights : (2L+1,) array
        w_{-L} .. w_L, in the same order.
    """

    thresholds: np.ndarray
    weights: np.ndarray

    def __post_init__(self):
        thresholds = _frozen_array(self.thresholds, "dead-zone thresholds")
        weights = _frozen_array(self.weights, "dead-zone weights")
        if thresholds.size % 2 != 1 or thresholds.size != weights.size:
            raise ModelError(
                "dead-zone thresholds and weights must both have 2L+1 entries "
                f"(got {thresholds.size} and {weights.size})"
            )
        order = thresholds.size // 2
        if thresholds[order] != 0.0:
            raise ModelError(
                f"the middle dead-zone threshold must be 0, got {thresholds[order]}"
            )
        if np.any(np.diff(thresholds) <= 0):
            raise ModelError("dead-zone thresholds must be strictly increasing")
        object.__setattr__(self, "thresholds", thresholds)
        object.__setattr__(self, "weights", weights)

    @classmethod
    def identity(cls) -> "Superposition":
        return cls(np.zeros(1), np.ones(1))

    @property
    def order(self) -> int:
        """L, the number of dead zones on each side."""
        return self.thresholds.size // 2

    @property
    def upper_slopes(self) -> np.ndarray:
        """W+_i = w_0 + ... + w_i for i = 0..L: slope on (d_i, d_{i+1})."""
        return np.cumsum(self.weights[self.order:])

    @property
    def lower_slopes(self) -> np.ndarray:
        """W-_i = w_{-i} + ... + w_0 for i = 0..L: slope on (d_{-i-1}, d_{-i})."""
        return np.cumsum(self.weights[: self.order + 1][::-1])

    def is_invertible(self, epsilon: float = 0.0) -> bool:
        """True when w_0 > epsilon and every slope W+_i, W-_i > epsilon."""
        return bool(np.all(self.upper_slopes > epsilon) and np.all(self.lower_slopes > epsilon))

    def inverse(self) -> "Superposition":
        """The analytic inverse (docs/design.md §3): w'_0 = 1/w_0,
        w'_{±i} = -w_{±i} / (W±_i W±_{i-1}), d'_{±i} = S(d_{±i}).

        Raises
        ------
        ModelError
            Not invertible, or the inverse's parameters exceed double precision (the message
            names the weight).
        """
        if not self.is_invertible():
            raise ModelError(
                "the dead-zone superposition is not invertible (every slope must be > 0; upper "
                f"slopes {self.upper_slopes.tolist()}, lower slopes {self.lower_slopes.tolist()})"
            )
        order = self.order
        w = self.weights
        upper, lower = self.upper_slopes, self.lower_slopes
        inv_weights = np.empty_like(w)
        with np.errstate(over="ignore"):  # an overflow is refused by name below
            inv_weights[order] = 1.0 / w[order]
            # two divisions, as in PrandtlIshlinskii.inverse (no underflow of the product)
            for i in range(1, order + 1):
                inv_weights[order + i] = -(w[order + i] / upper[i]) / upper[i - 1]
                inv_weights[order - i] = -(w[order - i] / lower[i]) / lower[i - 1]
        if not np.all(np.isfinite(inv_weights)):
            l = int(np.argmax(~np.isfinite(inv_weights))) - order
            i, side, slopes = abs(l), "+" if l > 0 else "-", upper if l > 0 else lower
            formula = (f"1/w_0 with w_0 = {w[order]:.3g}" if l == 0 else
                       f"-w_{l}/(W{side}_{i} W{side}_{i - 1}) with w_{l} = {w[order + l]:.3g}, "
                       f"W{side}_{i} = {slopes[i]:.3g}, W{side}_{i - 1} = {slopes[i - 1]:.3g}")
            raise ModelError(
                f"the dead-zone weights have no inverse in double precision: the inverse's "
                f"weight w'_{l} = {formula} is beyond {np.finfo(np.float64).max:.3g} (a slope "
                "too close to 0)")
        inv_thresholds = self.apply(self.thresholds)
        inv_thresholds[order] = 0.0
        if not np.all(np.isfinite(inv_thresholds)):
            raise ModelError("the dead-zone weights times their thresholds exceed double "
                             "precision: the inverse's thresholds d' = S(d) cannot be represented")
        return Superposition(inv_thresholds, inv_weights)

    def apply(self, signal) -> np.ndarray:
        """S(v) for every sample of ``signal`` ((n,) array -> (n,) array)."""
        return superposition_fast(np.atleast_1d(signal), self.thresholds, self.weights)


@dataclass(frozen=True, eq=False)
class MPIM:
    """Modified Prandtl–Ishlinskii model x = S(PIM[i - i_0]) + sigma (docs/design.md §2).

    Parameters
    ----------
    play : PrandtlIshlinskii
        Acts on the centred input i - i_0 (input units, e.g. A).
    deadzone : Superposition
        Acts on the PIM output (its thresholds are in that domain).
    offset : float
        sigma, output units (e.g. um).
    input_offset : float
        i_0, input units.
    """

    play: PrandtlIshlinskii
    deadzone: Superposition
    offset: float = 0.0
    input_offset: float = 0.0

    def __post_init__(self):
        for name in ("offset", "input_offset"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ModelError(f"the model's {name} must be finite, got {value}")
            object.__setattr__(self, name, value)

    def is_invertible(self, epsilon: float = 0.0) -> bool:
        return self.play.is_invertible(epsilon) and self.deadzone.is_invertible(epsilon)

    def run(self, current, play_state=None):
        """Displacement predicted for a current signal.

        Parameters
        ----------
        current : (n_samples,) array, input units
        play_state : (N+1,) array, optional
            Play states to start from instead of the model's ``play.initial_state``.

        Returns
        -------
        displacement : (n_samples,) array, output units
        final_state : (N+1,) array
        """
        state = self.play.initial_state if play_state is None else play_state
        return pim_then_superposition(
            _finite_signal(current, "current"),
            self.play.thresholds,
            self.play.weights,
            state,
            self.deadzone.thresholds,
            self.deadzone.weights,
            input_offset=self.input_offset,
            output_offset=self.offset,
        )

    def predict(self, current) -> np.ndarray:
        """Displacement predicted for ``current`` from the model's initial state."""
        return self.run(current)[0]

    def inverse(self) -> "InverseMPIM":
        """The analytic inverse i = PIM'[S'(x - sigma)] + i_0 (docs/design.md §3)."""
        return InverseMPIM(
            deadzone=self.deadzone.inverse(),
            play=self.play.inverse(),
            offset=self.offset,
            input_offset=self.input_offset,
        )


@dataclass(frozen=True, eq=False)
class InverseMPIM:
    """Inverse MPIM (the feedforward compensator), i = PIM'[S'(x - sigma)] + i_0.

    ``deadzone`` acts on x - sigma (output units); ``play`` maps its result to the centred
    current.
    """

    deadzone: Superposition
    play: PrandtlIshlinskii
    offset: float
    input_offset: float

    def run(self, displacement, play_state=None):
        """Current that produces ``displacement`` ((n,) array in output units).

        Returns
        -------
        current : (n_samples,) array, input units
        final_state : (N+1,) array, states of the inverse's plays
        """
        shaped = self.deadzone.apply(_finite_signal(displacement, "displacement") - self.offset)
        centred, final_state = self.play.apply(shaped, play_state)
        return centred + self.input_offset, final_state

    def compensate(self, displacement) -> np.ndarray:
        """Current commanded for a desired displacement trajectory."""
        return self.run(displacement)[0]
