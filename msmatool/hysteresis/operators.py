"""Play (backlash) and one-sided dead-zone operators, docs/design.md §2.

Array convention: a signal is a 1-D float64 array with time along axis 0; the outputs of a bank
of ``m`` play operators are an ``(n_samples, m)`` array, one column per threshold.

Each sequential kernel exists twice: a numba kernel (``cache=True``) that the package uses, and a
plain-numpy reference (``*_reference``) that the tests compare it against.
"""

from __future__ import annotations

import numpy as np
from msmatool.hysteresis._jit import kernel, readonly


# scalar helpers, compiled, shared by the kernels here and by the controller's step

@kernel(inline="always")
def play_update(state, x, threshold):
    """One play update: max(x - r, min(x + r, y))."""
    if state < x - threshold:
        return x - threshold
    if state > x + threshold:
        return x + threshold
    return state


@kernel(inline="always")
def superposition_at(v, thresholds, weights):
    """sum_l w_l S_{d_l}(v) for one value v."""
    acc = 0.0
    for l in range(thresholds.shape[0]):
        d = thresholds[l]
        if d > 0.0:
            if v > d:
                acc += weights[l] * (v - d)
        elif d < 0.0:
            if v < d:
                acc += weights[l] * (v - d)
        else:
            acc += weights[l] * v
    return acc


@kernel(nogil=True)
def _play_bank_kernel(signal, thresholds, initial_state, start, stride, out):
    """Run the plays over every sample; keep their outputs at samples start, start + stride,
    ... (row by row in ``out``); return the final state."""
    state = initial_state.copy()
    row = 0
    next_kept = start
    for k in range(signal.shape[0]):
        for j in range(thresholds.shape[0]):
            state[j] = play_update(state[j], signal[k], thresholds[j])
        if k == next_kept:
            for j in range(thresholds.shape[0]):
                out[row, j] = state[j]
            row += 1
            next_kept += stride
    return state


def _check_bank_args(signal, thresholds, initial_state):
    signal = np.ascontiguousarray(signal, dtype=np.float64)
    thresholds = np.ascontiguousarray(thresholds, dtype=np.float64)
    if signal.ndim != 1:
        raise ValueError(f"signal must be 1-D, got shape {signal.shape}")
    if thresholds.ndim != 1 or thresholds.size == 0:
        raise ValueError("thresholds must be a non-empty 1-D array")
    if np.any(thresholds < 0):
        raise ValueError("play thresholds must be >= 0")
    if initial_state is None:
        initial_state = np.zeros(thresholds.size)
    initial_state = np.ascontiguousarray(initial_state, dtype=np.float64)
    if initial_state.shape != thresholds.shape:
        raise ValueError(
            f"initial_state has shape {initial_state.shape}, thresholds {thresholds.shape}"
        )
    return readonly(signal), readonly(thresholds), readonly(initial_state)


def play_bank(signal, thresholds, initial_state=None):
    """Outputs of a bank of play operators driven by one signal.

    y_k = max(x_k - r, min(x_k + r, y_{k-1})) for every threshold r (docs/design.md §2).

    Parameters
    ----------
    signal : (n_samples,) array
        Input signal x, in input units.
    thresholds : (n_plays,) array
        Play thresholds r >= 0, input units.
    initial_state : (n_plays,) array, optional
        Play states y_{-1}; zero (demagnetized) when omitted.

    Returns
    -------
    outputs : (n_samples, n_plays) array
        Play outputs, input units.
    final_state : (n_plays,) array
        States after the last sample, to continue the operators on a later signal.
    """
    signal, thresholds, initial_state = _check_bank_args(signal, thresholds, initial_state)
    out = np.empty((signal.size, thresholds.size))
    final_state = _play_bank_kernel(signal, thresholds, initial_state, 0, 1, out)
    return out, final_state


def _row_range(rows, n):
    start, stop, stride = (rows or slice(None)).indices(n)
    if stop != n or stride < 1:
        raise ValueError(f"rows must run to the end of the signal with a positive step, got {rows}")
    return start, stride, len(range(start, stop, stride))


def play_bank_rows(signal, thresholds, rows: slice):
    """:func:`play_bank` from the zero state, kept only at ``rows`` (every sample is still run:
    a play's state depends on the whole history). Saves the (n_samples, n_plays) array when a
    long log is fitted on a subsample.

    Parameters
    ----------
    signal : (n_samples,) array
    thresholds : (n_plays,) array
    rows : slice with start >= 0 and step >= 1 (no stop, or stop >= n_samples)

    Returns
    -------
    (len(range(n_samples)[rows]), n_plays) array
    """
    signal, thresholds, zero = _check_bank_args(signal, thresholds, None)
    start, stride, count = _row_range(rows, signal.size)
    out = np.empty((count, thresholds.size))
    _play_bank_kernel(signal, thresholds, zero, start, stride, out)
    return out


def play_bank_reference(signal, thresholds, initial_state=None):
    """Plain-numpy reference of :func:`play_bank` (one vectorized update per sample)."""
    signal, thresholds, initial_state = _check_bank_args(signal, thresholds, initial_state)
    out = np.empty((signal.size, thresholds.size))
    state = initial_state.copy()
    for k, x in enumerate(signal):
        state = np.maximum(x - thresholds, np.minimum(x + thresholds, state))
        out[k] = state
    return out, state


@kernel(nogil=True)
def _play_sensitivity_kernel(signal, thresholds, start, stride, out, derivative):
    n_plays = thresholds.shape[0]
    state = np.zeros(n_plays)
    slope = np.zeros(n_plays)
    row = 0
    next_kept = start
    for k in range(signal.shape[0]):
        x = signal[k]
        for j in range(n_plays):
            if state[j] < x - thresholds[j]:
                state[j] = x - thresholds[j]
                slope[j] = -1.0
            elif state[j] > x + thresholds[j]:
                state[j] = x + thresholds[j]
                slope[j] = 1.0
        if k == next_kept:
            for j in range(n_plays):
                out[row, j] = state[j]
                derivative[row, j] = slope[j]
            row += 1
            next_kept += stride


def play_bank_sensitivity(signal, thresholds, rows: slice = None):
    """Play outputs from the zero state and their derivatives with respect to the thresholds.

    Where a play is pushed by its input, y_k = x_k -/+ r and dy_k/dr = -/+1; where it holds,
    y_k = y_{k-1} keeps the derivative of the sample that last moved it (0 before any move,
    because the initial state 0 does not depend on r).

    Parameters
    ----------
    signal : (n_samples,) array
    thresholds : (n_plays,) array, >= 0
    rows : slice, optional
        Keep only these samples (as :func:`play_bank_rows`); default all.

    Returns
    -------
    outputs, derivatives : (n_rows, n_plays) arrays
        y_j and dy_j/dr_j (each play depends on its own threshold only).
    """
    signal, thresholds, _ = _check_bank_args(signal, thresholds, None)
    start, stride, count = _row_range(rows, signal.size)
    out = np.empty((count, thresholds.size))
    derivative = np.empty((count, thresholds.size))
    _play_sensitivity_kernel(signal, thresholds, start, stride, out, derivative)
    return out, derivative


@kernel(nogil=True)
def _knots_kernel(signal, start, stride, keep):
    """Mark the samples a play bank must still see to give its outputs at the rows start,
    start + stride, ...: the first and last sample, the last sample of every monotone run
    (where the signal turns), and the rows themselves."""
    n = signal.shape[0]
    keep[0] = True
    keep[n - 1] = True
    direction = 0
    for k in range(1, n):
        if signal[k] > signal[k - 1]:
            if direction < 0:
                keep[k - 1] = True
            direction = 1
        elif signal[k] < signal[k - 1]:
            if direction > 0:
                keep[k - 1] = True
            direction = -1
    for k in range(start, n, stride):
        keep[k] = True


class SampledSignal:
    """A signal reduced to the samples that a bank of plays (from the zero state) needs in
    order to give its outputs at some rows: the rows, the turning points, the first and the
    last sample.

    Between two consecutive kept samples the signal is monotone, and a play driven by a
    monotone run moves exactly as if it saw only the run's last sample: rising, every update
    is max(y, x_k - r) with x_k - r non-decreasing (rounding is monotone), so the run gives
    max(y, x_b - r), which is the one update from x_b (and the same for falling runs). The
    outputs, and the threshold sensitivities of :func:`play_bank_sensitivity`, at the kept
    rows are therefore the same to the bit as on the whole signal, at a fraction of the work
    when the rows are a subsample of a smooth signal (a 1,000,000-sample log fitted on 15,000
    rows with 3,000 turning points: 18,000 updates instead of 1,000,000). A noisy signal turns
    at almost every sample and gains nothing, but loses nothing either.

    Attributes
    ----------
    signal : (n_kept,) array
        The kept samples.
    positions : (n_rows,) int64 array
        Where the rows lie in ``signal``.
    samples : int
        Length of the original signal.
    """

    def __init__(self, signal, rows: slice = None):
        signal = np.ascontiguousarray(signal, dtype=np.float64)
        if signal.ndim != 1 or signal.size == 0:
            raise ValueError("signal must be a non-empty 1-D array")
        start, stride, _ = _row_range(rows, signal.size)
        keep = np.zeros(signal.size, dtype=np.bool_)
        _knots_kernel(signal, start, stride, keep)
        self.samples = signal.size
        self.signal = np.ascontiguousarray(signal[keep])
        # each row is kept: its position is the number of kept samples before it (found by
        # search: numpy's cumsum of a boolean array costs ten times as much)
        self.positions = np.searchsorted(np.flatnonzero(keep),
                                         np.arange(start, signal.size, stride)).astype(np.int64)
        self.resets = np.zeros(1, dtype=np.int64)

    @property
    def rows(self) -> int:
        return int(self.positions.size)

    @classmethod
    def concatenate(cls, parts) -> "SampledSignal":
        """Several signals one after the other, each with its own rows, the plays starting
        from the zero state at the start of each (they never run across the gap between two
        logs): the rows of the result are the parts' rows in order.

        Parameters
        ----------
        parts : sequence of SampledSignal
        """
        parts = list(parts)
        if not parts:
            raise ValueError("nothing to concatenate")
        joined = cls.__new__(cls)
        lengths = np.array([part.signal.size for part in parts], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        joined.samples = int(sum(part.samples for part in parts))
        joined.signal = np.ascontiguousarray(np.concatenate([part.signal for part in parts]))
        joined.positions = np.ascontiguousarray(np.concatenate(
            [part.positions + start for part, start in zip(parts, starts)]).astype(np.int64))
        joined.resets = np.ascontiguousarray(np.concatenate(
            [part.resets + start for part, start in zip(parts, starts)]).astype(np.int64))
        return joined


@kernel(nogil=True)
def _play_bank_at_kernel(signal, thresholds, positions, resets, out):
    """Run the plays from the zero state over every sample (and back to it at each of the
    increasing ``resets``); keep their outputs at the (increasing) ``positions``, row by row
    in ``out``."""
    state = np.zeros(thresholds.shape[0])
    row = 0
    next_kept = positions[0] if positions.shape[0] > 0 else -1
    reset = 0
    for k in range(signal.shape[0]):
        if reset < resets.shape[0] and k == resets[reset]:
            state[:] = 0.0
            reset += 1
        for j in range(thresholds.shape[0]):
            state[j] = play_update(state[j], signal[k], thresholds[j])
        if k == next_kept:
            for j in range(thresholds.shape[0]):
                out[row, j] = state[j]
            row += 1
            next_kept = positions[row] if row < positions.shape[0] else -1


@kernel(nogil=True)
def _play_sensitivity_at_kernel(signal, thresholds, positions, resets, out, derivative):
    """:func:`_play_sensitivity_kernel` keeping the rows at ``positions``, the states back to
    zero at each of ``resets``."""
    n_plays = thresholds.shape[0]
    state = np.zeros(n_plays)
    slope = np.zeros(n_plays)
    row = 0
    next_kept = positions[0] if positions.shape[0] > 0 else -1
    reset = 0
    for k in range(signal.shape[0]):
        if reset < resets.shape[0] and k == resets[reset]:
            state[:] = 0.0
            slope[:] = 0.0
            reset += 1
        x = signal[k]
        for j in range(n_plays):
            if state[j] < x - thresholds[j]:
                state[j] = x - thresholds[j]
                slope[j] = -1.0
            elif state[j] > x + thresholds[j]:
                state[j] = x + thresholds[j]
                slope[j] = 1.0
        if k == next_kept:
            for j in range(n_plays):
                out[row, j] = state[j]
                derivative[row, j] = slope[j]
            row += 1
            next_kept = positions[row] if row < positions.shape[0] else -1


def _check_thresholds(thresholds):
    thresholds = np.ascontiguousarray(thresholds, dtype=np.float64)
    if thresholds.ndim != 1 or thresholds.size == 0:
        raise ValueError("thresholds must be a non-empty 1-D array")
    if (thresholds < 0).any():
        raise ValueError("play thresholds must be >= 0")
    return thresholds


def play_bank_sampled(sampled: SampledSignal, thresholds):
    """:func:`play_bank_rows` on a :class:`SampledSignal`: the same outputs at its rows."""
    thresholds = _check_thresholds(thresholds)
    out = np.empty((sampled.rows, thresholds.size))
    _play_bank_at_kernel(sampled.signal, thresholds, sampled.positions, sampled.resets, out)
    return out


def play_bank_sensitivity_sampled(sampled: SampledSignal, thresholds):
    """:func:`play_bank_sensitivity` on a :class:`SampledSignal`: the same outputs and
    derivatives at its rows."""
    thresholds = _check_thresholds(thresholds)
    out = np.empty((sampled.rows, thresholds.size))
    derivative = np.empty((sampled.rows, thresholds.size))
    _play_sensitivity_at_kernel(sampled.signal, thresholds, sampled.positions, sampled.resets, out,
                                derivative)
    return out, derivative


@kernel(nogil=True)
def _reversal_kernel(signal, tolerance, amplitudes):
    count = 0
    anchor = signal[0]  # the last reversal (or the start)
    extreme = signal[0]  # the running extreme since it
    direction = 0  # +1 rising, -1 falling, 0 not yet known
    for k in range(1, signal.shape[0]):
        x = signal[k]
        if direction == 0:
            if abs(x - anchor) > tolerance:
                direction = 1 if x > anchor else -1
                extreme = x
        elif (x - extreme) * direction > 0:
            extreme = x
        elif abs(x - extreme) > tolerance:
            amplitudes[count] = abs(extreme - anchor)
            count += 1
            anchor = extreme
            extreme = x
            direction = -direction
    if direction != 0:
        amplitudes[count] = abs(extreme - anchor)
        count += 1
    return count


def reversal_amplitudes(signal, tolerance):
    """Amplitudes of the half-cycles between the signal's reversals (turning points).

    A turning point counts only once the signal has retreated from it by more than
    ``tolerance``, so noise on a ramp does not make reversals. The last, unfinished half-cycle
    is included.

    Parameters
    ----------
    signal : (n_samples,) array
    tolerance : float, >= 0, the signal's units

    Returns
    -------
    (n_half_cycles,) array, >= 0, the signal's units
    """
    signal = np.ascontiguousarray(signal, dtype=np.float64)
    if signal.ndim != 1 or signal.size == 0:
        raise ValueError("signal must be a non-empty 1-D array")
    amplitudes = np.empty(signal.size)
    count = _reversal_kernel(signal, float(tolerance), amplitudes)
    return amplitudes[:count].copy()


@kernel(nogil=True)
def _forgetting_kernel(signal, thresholds):
    n_plays = thresholds.shape[0]
    low = signal[0] - thresholds
    high = signal[0] + thresholds
    for k in range(signal.shape[0]):
        x = signal[k]
        met = True
        for j in range(n_plays):
            lo = min(max(low[j], x - thresholds[j]), x + thresholds[j])
            hi = min(max(high[j], x - thresholds[j]), x + thresholds[j])
            low[j] = lo
            high[j] = hi
            if lo != hi:
                met = False
        if met:
            return k
    return -1


def forgetting_sample(signal, thresholds):
    """First sample from which a play bank's outputs no longer depend on its initial state.

    The play is monotone in its state, and after the first sample every state lies in
    [x_0 - r, x_0 + r]; the bank is run from both ends of that interval until they meet.

    Returns
    -------
    int or None
        The sample index, or None when the outputs never meet.
    """
    signal, thresholds, _ = _check_bank_args(signal, thresholds, None)
    sample = _forgetting_kernel(signal, thresholds)
    return None if sample < 0 else int(sample)


def deadzone_features(signal, thresholds):
    """One-sided dead-zone operators S_d applied to a signal, one column per threshold.

    S_d(v) = max(v - d, 0) for d > 0, v for d = 0, min(v - d, 0) for d < 0 (docs/design.md §2).

    Parameters
    ----------
    signal : (n_samples,) array
    thresholds : (n_deadzones,) array

    Returns
    -------
    (n_samples, n_deadzones) array
    """
    signal = np.asarray(signal, dtype=np.float64)
    thresholds = np.asarray(thresholds, dtype=np.float64)
    shifted = signal[:, None] - thresholds[None, :]
    return np.where(
        thresholds > 0,
        np.maximum(shifted, 0.0),
        np.where(thresholds < 0, np.minimum(shifted, 0.0), shifted),
    )


@kernel(nogil=True)
def _regressors_kernel(plays, target, sigma, thresholds, out, plays_written):
    """out = [plays, -S_d(target - sigma) for every d, -1], row by row: the same values as
    ``np.hstack([plays, -deadzone_features(target - sigma, thresholds), -1])``; with
    ``plays_written`` only the dead-zone columns (the others hold their values already)."""
    n_plays = plays.shape[1]
    n_dz = thresholds.shape[0]
    for k in range(target.shape[0]):
        v = target[k] - sigma
        if not plays_written:
            for j in range(n_plays):
                out[k, j] = plays[k, j]
            out[k, n_plays + n_dz] = -1.0
        for l in range(n_dz):
            d = thresholds[l]
            shifted = v - d
            if d > 0.0:
                feature = shifted if shifted > 0.0 else 0.0
            elif d < 0.0:
                feature = shifted if shifted < 0.0 else 0.0
            else:
                feature = shifted
            out[k, n_plays + l] = -feature


def qp_regressors(plays, target, sigma, thresholds, out=None, plays_written=False):
    """Kuhnen's regressors A_k = [H[i]_k, -S'_vec(x_k - sigma), -1] of (4.6)-(4.7), in one
    compiled pass (no (n, 2L+1) temporaries).

    Parameters
    ----------
    plays : (n, N+1) C-contiguous array
    target : (n,) array
    sigma : float
    thresholds : (2L+1,) array
    out : (n, N+1 + 2L+1 + 1) array, optional
    plays_written : bool
        ``out`` holds these plays' columns and the constant's already (an earlier call with
        the same plays and ``out``, another sigma): only the dead zones' are written.

    Returns
    -------
    (n, N+1 + 2L+1 + 1) array
    """
    plays = np.ascontiguousarray(plays, dtype=np.float64)
    target = np.ascontiguousarray(target, dtype=np.float64)
    thresholds = np.ascontiguousarray(thresholds, dtype=np.float64)
    if out is None:
        if plays_written:
            raise ValueError("plays_written needs the out array they were written to")
        out = np.empty((target.size, plays.shape[1] + thresholds.size + 1))
    _regressors_kernel(plays, target, float(sigma), thresholds, out, bool(plays_written))
    return out


def superposition(signal, thresholds, weights):
    """Superposition operator S(v) = sum_l w_l S_{d_l}(v) (memoryless, docs/design.md §2).

    Parameters
    ----------
    signal : (n_samples,) array
    thresholds, weights : (2L+1,) arrays, thresholds ascending with the middle one 0

    Returns
    -------
    (n_samples,) array
    """
    return deadzone_features(signal, thresholds) @ np.asarray(weights, dtype=np.float64)


@kernel(nogil=True)
def _superposition_kernel(signal, thresholds, weights, out):
    for k in range(signal.shape[0]):
        out[k] = superposition_at(signal[k], thresholds, weights)


@kernel(nogil=True)
def _pim_so_kernel(signal, play_thresholds, play_weights, initial_state, dz_thresholds,
                   dz_weights, input_offset, output_offset, out):
    state = initial_state.copy()
    for k in range(signal.shape[0]):
        x = signal[k] - input_offset
        v = 0.0
        for j in range(play_thresholds.shape[0]):
            state[j] = play_update(state[j], x, play_thresholds[j])
            v += play_weights[j] * state[j]
        out[k] = superposition_at(v, dz_thresholds, dz_weights) + output_offset
    return state


def pim_then_superposition(signal, play_thresholds, play_weights, initial_state,
                           dz_thresholds, dz_weights, input_offset=0.0, output_offset=0.0):
    """S(PIM[x - input_offset]) + output_offset: a Prandtl–Ishlinskii operator followed by a
    superposition operator.

    The fused kernel behind both the MPIM and its inverse (which has the same structure with
    the operators in the other order, so callers compose it as needed). The offsets are
    applied inside the kernel, each as the one subtraction or addition per sample that an
    array operation would do, so the result is the same to the bit without two temporaries.

    Returns
    -------
    output : (n_samples,) array
    final_state : (n_plays,) array
    """
    signal, play_thresholds, initial_state = _check_bank_args(
        signal, play_thresholds, initial_state
    )
    out = np.empty(signal.size)
    final_state = _pim_so_kernel(
        signal,
        play_thresholds,
        readonly(play_weights),
        initial_state,
        readonly(dz_thresholds),
        readonly(dz_weights),
        float(input_offset),
        float(output_offset),
        out,
    )
    return out, final_state


def superposition_fast(signal, thresholds, weights):
    """Numba version of :func:`superposition` for long signals (no (n, 2L+1) temporary)."""
    signal = readonly(signal)
    out = np.empty(signal.size)
    _superposition_kernel(signal, readonly(thresholds), readonly(weights), out)
    return out
