"""Where the MPIM's thresholds go: the a-priori rule of docs/design.md §4, a placement from the log's
distributions, and the outer search of the thresholds themselves (variable projection).

All thresholds here are normalized like the rest of the identification: play thresholds divide
max|i - i_0| (so r < 1), inverse dead-zone breakpoints divide the output's half range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.operators import reversal_amplitudes

#: the ways the thresholds are placed (``identify --thresholds``)
THRESHOLD_METHODS = ("uniform", "quantile", "optimize")
#: reversals smaller than this fraction of the input's range are noise, not half-cycles
_REVERSAL_TOLERANCE = 0.01
#: thresholds closer than this (normalized) are merged away by the placement
MINIMUM_GAP = 1e-3


def uniform_play_thresholds(order: int, max_abs_centred_input: float) -> np.ndarray:
    """r_j = j/(N+1) max|i - i_0|, j = 0..N (docs/design.md §4)."""
    return np.arange(order + 1) / (order + 1) * max_abs_centred_input


def uniform_deadzone_thresholds(order: int, max_abs_output: float) -> np.ndarray:
    """d'_{±l} = ±l/(L+1) max|x - sigma|, l = 0..L, ascending."""
    positive = np.arange(1, order + 1) / (order + 1) * max_abs_output
    return np.concatenate([-positive[::-1], [0.0], positive])


def quantile_play_thresholds(order: int, normalized_input) -> np.ndarray:
    """Play thresholds from the distribution of the input's reversal amplitudes.

    A play of threshold r moves in a half-cycle of amplitude a only when a > 2r, and by
    a - 2r. The thresholds are the quantiles at j/(N+1) of that movement, summed over the
    half-cycles: the density of r is proportional to sum_k a_k [a_k / 2 > r], so each play
    gets an equal share of the input's travel, and small (noise) reversals weigh little. A log
    of equal half-cycles gets the uniform thresholds.

    Parameters
    ----------
    order : int
        N.
    normalized_input : (n_samples,) array
        (i - i_0) / max|i - i_0|.

    Returns
    -------
    (N+1,) array, r_0 = 0, strictly increasing, normalized.
    """
    signal = np.asarray(normalized_input, dtype=np.float64)
    amplitudes = reversal_amplitudes(signal, _REVERSAL_TOLERANCE * np.ptp(signal))
    half = 0.5 * amplitudes[amplitudes > 0]
    if order == 0:
        return np.zeros(1)
    if half.size == 0:
        return uniform_play_thresholds(order, 1.0)
    # the density sum_k a_k [a_k/2 > r] as a mixture of uniform densities on [0, a_k/2]
    grid = np.linspace(0.0, half.max(), 512)
    density = (amplitudes[amplitudes > 0][None, :] * (half[None, :] > grid[:, None])).sum(axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]))])
    levels = np.arange(1, order + 1) / (order + 1) * cumulative[-1]
    thresholds = np.concatenate([[0.0], np.interp(levels, cumulative, grid)])
    return _spread(thresholds, upper=half.max())


def quantile_deadzone_thresholds(order: int, normalized_output) -> np.ndarray:
    """Inverse dead-zone breakpoints from the output's distribution: on each side of 0, the
    quantiles at l/(L+1), l = 1..L, of the (normalized) output samples on that side.

    Returns
    -------
    (2L+1,) array, ascending, d'_0 = 0, normalized.
    """
    output = np.asarray(normalized_output, dtype=np.float64)
    if order == 0:
        return np.zeros(1)
    levels = np.arange(1, order + 1) / (order + 1)
    sides = []
    for side in (output[output > 0], -output[output < 0]):
        if side.size == 0:
            sides.append(levels.copy())
            continue
        sides.append(_spread(np.concatenate([[0.0], np.quantile(side, levels)]),
                             upper=max(float(side.max()), 1.0))[1:])
    upper, lower = sides
    return np.concatenate([-lower[::-1], [0.0], upper])


def _spread(thresholds, upper):
    """Make 0 = t_0 < t_1 < ... strictly increasing with gaps >= MINIMUM_GAP (quantiles of a
    discrete distribution can coincide), keeping them below ``upper`` where there is room."""
    out = np.array(thresholds, dtype=np.float64)
    for j in range(1, out.size):
        out[j] = max(out[j], out[j - 1] + MINIMUM_GAP)
    excess = out[-1] - upper
    if excess > 0 and out.size * MINIMUM_GAP < upper:
        for j in range(out.size - 1, 0, -1):
            out[j] = min(out[j], upper - (out.size - 1 - j) * MINIMUM_GAP)
    return out


def threshold_increments(play_thresholds, deadzone_thresholds, deadzone_order):
    """The positive increments of ordered thresholds (r_0 = 0, d'_0 = 0): r_j - r_{j-1}, then
    d'_l - d'_{l-1} outwards on the upper side, then d'_{-l+1} - d'_{-l} outwards on the
    lower side. A box on them keeps both orderings."""
    L = deadzone_order
    d = np.asarray(deadzone_thresholds, dtype=np.float64)
    return np.concatenate([np.diff(play_thresholds), np.diff(d[L:]), -np.diff(d[: L + 1][::-1])])


def thresholds_from_increments(increments, play_order, deadzone_order):
    """(play thresholds, dead-zone thresholds) from :func:`threshold_increments`."""
    N, L = play_order, deadzone_order
    increments = np.ascontiguousarray(increments, dtype=np.float64)
    if increments.shape != (N + 2 * L,):
        raise ValueError(f"{N + 2 * L} threshold increments expected for N = {N}, L = {L}, "
                         f"got {increments.size}")
    play = np.empty(N + 1)
    deadzone = np.empty(2 * L + 1)
    _thresholds_from_increments_kernel(increments, N, L, play, deadzone)
    return play, deadzone


@kernel(nogil=True)
def _thresholds_from_increments_kernel(increments, play_order, deadzone_order, play, deadzone):
    """:func:`thresholds_from_increments` into ``play`` and ``deadzone``: the additions of
    its cumulative sums (from the first term on), in their order (it runs at every cost
    evaluation of the search)."""
    N, L = play_order, deadzone_order
    play[0] = 0.0
    total = 0.0
    for j in range(N):
        total = increments[j] if j == 0 else total + increments[j]
        play[j + 1] = total
    deadzone[L] = 0.0
    upper = 0.0
    lower = 0.0
    for i in range(L):
        upper = increments[N + i] if i == 0 else upper + increments[N + i]
        lower = increments[N + L + i] if i == 0 else lower + increments[N + L + i]
        deadzone[L + 1 + i] = upper
        deadzone[L - 1 - i] = -lower


def log_increments(play_thresholds, deadzone_thresholds, deadzone_order):
    """The outer search's coordinates: logs of the :func:`threshold_increments`."""
    return np.log(threshold_increments(play_thresholds, deadzone_thresholds, deadzone_order))


def from_log_increments(z, play_order, deadzone_order):
    """(play thresholds, dead-zone thresholds) from :func:`log_increments` coordinates."""
    return thresholds_from_increments(np.exp(np.clip(z, -30.0, 3.0)), play_order,
                                      deadzone_order)


@dataclass(frozen=True)
class SearchOutcome:
    """What :func:`search_thresholds` found (normalized thresholds).

    Attributes
    ----------
    play_thresholds, deadzone_thresholds : arrays
        The best candidate.
    cost : float
        Its cost.
    start_cost : float
        The cost of the best start.
    evaluations : int
        Cost evaluations used.
    candidates : tuple of (play_thresholds, deadzone_thresholds, cost)
        The best candidate of every restart, best first.
    """

    play_thresholds: np.ndarray
    deadzone_thresholds: np.ndarray
    cost: float
    start_cost: float
    evaluations: int
    candidates: tuple


def search_thresholds(cost: Callable, starts, play_order, deadzone_order, evaluations, seed,
                      progress=None, restarts: int = 1, run_map=map) -> SearchOutcome:
    """The outer minimization of ``cost(play_thresholds, deadzone_thresholds)`` over the
    thresholds (the weights are solved inside ``cost``: variable projection).

    Nelder–Mead in the logs of the threshold increments (so every candidate is ordered), from
    the best of ``starts``, ``restarts`` times with seeded random initial simplices; the
    budget left after the starts is split between the runs before they begin, so the runs are
    independent and may run side by side (``run_map``) with the same result. Deterministic for
    a given seed. Within a run a point is never evaluated twice (every simplex's first vertex
    is the best start, whose cost is known).

    Parameters
    ----------
    cost : callable
        cost(play_thresholds, deadzone_thresholds) -> float, normalized thresholds. Called
        from several threads at once when ``run_map`` runs the restarts on threads.
    starts : list of (play_thresholds, deadzone_thresholds)
    evaluations : int
        Budget of cost evaluations (the starts included).
    seed : int
    progress : callable, optional
        progress(evaluations done, budget).
    restarts : int
        Independent Nelder–Mead runs; their best points are the outcome's candidates (a few
        short runs explore more than one long one, and the refinement that follows can
        reorder them).
    run_map : callable, optional
        ``run_map(function, runs)``: the results of ``function`` over the run numbers, in
        order (``map``, or a thread pool's ``map``).

    Returns
    -------
    SearchOutcome
    """
    import threading

    N, L = play_order, deadzone_order
    report = progress or (lambda done, total: None)
    lock = threading.Lock()
    used = 0  # every run's evaluations together (for the progress and the outcome)

    stopped = threading.Event()  # a run failed (or Ctrl-C): the others stop at once

    def counted() -> None:
        nonlocal used
        with lock:  # the report too, so that the counts it sees never go back
            used += 1
            report(used, evaluations)

    def evaluate(z) -> float:
        value = cost(*from_log_increments(z, N, L))
        return value if np.isfinite(value) else np.inf

    points = [log_increments(play, deadzone, L) for play, deadzone in starts]
    points = points[: max(1, evaluations)]
    known = {}
    values = []
    for z in points:
        key = np.asarray(z, dtype=np.float64).tobytes()
        if key not in known:
            known[key] = evaluate(z)
            counted()
        values.append(known[key])
    start = points[int(np.argmin(values))]
    start_cost = float(np.min(values))
    found = [(start_cost, start)]
    dimension = start.size
    runs = max(1, restarts)
    if dimension > 0 and np.isfinite(start_cost):
        rng = np.random.default_rng(seed)
        # simplices of random directions of 0.3 in log-increment (about +-35 % each), drawn in
        # run order; budgets split as evenly as the runs' count allows, the later ones larger
        simplices, budgets = [], []
        left = evaluations - used
        for run in range(runs):
            simplices.append(np.vstack([start, start + 0.3 * rng.standard_normal(
                (dimension, dimension))]))
            budgets.append((left - sum(budgets)) // (runs - run))

        def nelder_mead(run: int):
            seen = dict(known)  # the starts' costs: the first vertex costs nothing
            spent = 0

            def objective(z):
                nonlocal spent
                key = np.asarray(z, dtype=np.float64).tobytes()
                if key in seen:
                    return seen[key]
                if spent >= budgets[run] or stopped.is_set():
                    return np.inf  # this run's budget is spent: Nelder-Mead sees a wall
                spent += 1
                value = evaluate(z)
                seen[key] = value
                counted()
                return value

            if budgets[run] <= 0:
                return start_cost, start
            from scipy.optimize import minimize  # only the search needs it

            result = minimize(objective, start, method="Nelder-Mead", options={
                "initial_simplex": simplices[run],
                "maxfev": budgets[run] + 1,  # +1: the start, known, costs nothing
                "xatol": 1e-4, "fatol": 1e-10 * start_cost, "adaptive": dimension > 4,
            })
            vertices = [(objective(z), z) for z in result.final_simplex[0]]
            return min(vertices, key=lambda entry: entry[0])

        try:
            found = list(run_map(nelder_mead, range(runs)))
        except BaseException:
            stopped.set()
            raise
    report(evaluations, evaluations)
    found = [entry for entry in found if np.isfinite(entry[0])]
    if not found:  # no candidate could be evaluated
        play, deadzone = starts[0]
        return SearchOutcome(play, deadzone, np.inf, np.inf, used, ())
    found.sort(key=lambda entry: entry[0])
    candidates = tuple((*from_log_increments(z, N, L), float(value)) for value, z in found)
    play, deadzone, best = candidates[0]
    return SearchOutcome(play, deadzone, best, start_cost, used, candidates)


def _resized_side(points, count, outer):
    """Ascending positive thresholds of one side (0 excluded) made ``count`` long: the widest
    gap is split at its middle while there are too few (the gaps from 0, between the points,
    and out to ``outer`` when that lies beyond the last one; None: no outer gap), the point
    whose neighbours are closest together is dropped while there are too many (the first of
    equals, so the result is deterministic). None if there is no gap to split."""
    values = [float(v) for v in points]
    while len(values) > count:
        edges = [0.0] + values
        spans = [(edges[j + 2] if j + 2 < len(edges) else edges[j + 1]) - edges[j]
                 for j in range(len(values))]
        del values[int(np.argmin(spans))]
    while len(values) < count:
        edges = [0.0] + values
        if outer is not None and outer > edges[-1]:
            edges.append(float(outer))
        gaps = np.diff(edges)
        if gaps.size == 0 or gaps.max() <= 0:
            return None
        widest = int(np.argmax(gaps))
        values.insert(widest, 0.5 * (edges[widest] + edges[widest + 1]))
    return values


def adapted_thresholds(play_thresholds, deadzone_thresholds, play_order, deadzone_order):
    """A neighbouring order's thresholds made a start for (N, L) (normalized units): plays
    split at the middle of their widest gap, or the most crowded one dropped, until there are
    N + 1 (the widest play is kept where a play is added, so it forgets as soon); dead-zone
    breakpoints likewise on each side, the gap out to the normalized output's edge 1 counting
    too. The warm starts of ``--orders auto`` (:func:`msmatool.hysteresis.validation.
    select_orders`).

    Parameters
    ----------
    play_thresholds : (N'+1,) array, r_0 = 0 ascending
    deadzone_thresholds : (2L'+1,) array, ascending, the middle one 0
    play_order, deadzone_order : int
        N and L wanted.

    Returns
    -------
    (play thresholds (N+1,), dead-zone thresholds (2L+1,)), or None when a play must be added
    to a single one (no gap to split).
    """
    play = np.asarray(play_thresholds, dtype=np.float64)
    deadzone = np.asarray(deadzone_thresholds, dtype=np.float64)
    middle = deadzone.size // 2
    plays = _resized_side(play[1:], play_order, None)
    upper = _resized_side(deadzone[middle + 1 :], deadzone_order, 1.0)
    lower = _resized_side(-deadzone[:middle][::-1], deadzone_order, 1.0)
    if plays is None or upper is None or lower is None:
        return None
    return (np.concatenate([[0.0], plays]),
            np.concatenate([-np.array(lower[::-1]), [0.0], np.array(upper)]))
