"""Threshold placement and search, the output-error layouts and losses, the glitch report, and
validation / order selection (msmatool.hysteresis.{operators,thresholds,output_error,identify,
validation}).

Conventions checked here (see each module's docstring): play thresholds are normalized by
max|i - i_0|, inverse dead-zone breakpoints d' by the output's half range; the Jacobians are
d x_hat / d theta, so the residuals (target - x_hat) move by -J.
"""

from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from msmatool.errors import ConfigError, DataError
from msmatool.formats.logs import extract_signals, read_table
from msmatool.hysteresis.evaluate import evaluate_model
from msmatool.hysteresis.identification import IdentificationSettings, identify
from msmatool.hysteresis.metrics import fit_metrics
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import (
    play_bank,
    play_bank_sensitivity,
    reversal_amplitudes,
)
from msmatool.hysteresis.output_error import (
    HUBER_CONSTANT,
    JointLayout,
    Loss,
    bounded_levenberg_marquardt,
    huber_loss,
    robust_scale,
)
from msmatool.hysteresis.thresholds import (
    MINIMUM_GAP,
    from_log_increments,
    log_increments,
    quantile_deadzone_thresholds,
    quantile_play_thresholds,
    search_thresholds,
    uniform_deadzone_thresholds,
    uniform_play_thresholds,
)
from msmatool.hysteresis.validation import (
    order_score,
    select_orders,
    split_sample,
    validate_log,
    validate_split,
)
from tests.test_identify import excitation, reference_model

# --------------------------------------------------------------------------- helpers

def smooth_signal(n=3000, seed=0):
    """A smooth, amplitude-modulated, normalized-ish signal with reversals of many sizes."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    phases = rng.uniform(0, 2 * np.pi, 3)
    return (0.8 * np.sin(2 * np.pi * 3 * t + phases[0]) * (0.6 + 0.4 * np.cos(2 * np.pi * t))
            + 0.25 * np.sin(2 * np.pi * 11 * t + phases[1])
            + 0.08 * np.sin(2 * np.pi * 29 * t + phases[2]))


def non_uniform_truth():
    """An invertible MPIM (N = 5, L = 3) whose play thresholds are far from j/(N+1) max|i|:
    crowded near 0."""
    return MPIM(
        play=PrandtlIshlinskii([0.0, 0.08, 0.2, 0.45, 0.9, 1.5],
                               [20.0, 12.0, 8.0, -4.0, 6.0, 3.0]),
        deadzone=Superposition([-25.0, -10.0, -2.0, 0.0, 3.0, 15.0, 30.0],
                               [0.4, -0.3, 0.5, 1.0, -0.4, 0.5, -0.3]),
        offset=-4.0,
        input_offset=0.0,
    )


def non_uniform_excitation(n=4000, dt=2e-3):
    t = np.arange(n) * dt
    current = (2.0 * np.sin(2 * np.pi * 0.7 * t) * np.exp(-t / 6)
               + 0.4 * np.sin(2 * np.pi * 2.9 * t) + 0.15 * np.sin(2 * np.pi * 7.3 * t))
    return t, current


def assert_mostly_close(actual, expected, atol, fraction=0.995):
    """Equal within atol on at least ``fraction`` of the entries (finite differences straddle a
    kink of a piecewise-linear map on a negligible share of samples)."""
    close = np.abs(np.asarray(actual) - np.asarray(expected)) <= atol
    assert close.mean() >= fraction, (
        f"only {close.mean():.4f} of the entries agree; worst at {np.argmin(close)}: "
        f"{np.ravel(actual)[np.argmin(close)]} vs {np.ravel(expected)[np.argmin(close)]}")


# --------------------------------------------------------------------------- 1. play sensitivity

def test_play_sensitivity_outputs_equal_play_bank_and_derivatives_match_finite_differences():
    signal = smooth_signal()
    thresholds = np.array([0.0, 0.15, 0.4, 0.7, 1.1])
    outputs, derivatives = play_bank_sensitivity(signal, thresholds)
    reference, _ = play_bank(signal, thresholds)
    np.testing.assert_array_equal(outputs, reference)
    assert set(np.unique(derivatives)) <= {-1.0, 0.0, 1.0}

    h = 1e-7
    for j in range(1, thresholds.size):
        step = np.zeros_like(thresholds)
        step[j] = h
        plus, _ = play_bank(signal, thresholds + step)
        minus, _ = play_bank(signal, thresholds - step)
        central = (plus[:, j] - minus[:, j]) / (2 * h)
        assert_mostly_close(derivatives[:, j], central, atol=1e-6, fraction=0.999)
        # each play depends on its own threshold only
        others = np.delete(np.arange(thresholds.size), j)
        np.testing.assert_array_equal(plus[:, others], minus[:, others])
    # r_0 = 0 sits on the boundary r >= 0: a one-sided difference
    step = np.zeros_like(thresholds)
    step[0] = h
    plus, _ = play_bank(signal, thresholds + step)
    forward = (plus[:, 0] - reference[:, 0]) / h
    assert_mostly_close(derivatives[:, 0], forward, atol=1e-6, fraction=0.999)
    # the widest play (1.1) holds at 0 until the signal first leaves [-1.1, 1.1]... if ever:
    # every derivative is 0 before a play's first move, since the zero state ignores r
    for j in range(thresholds.size):
        moved = np.nonzero(reference[:, j] != 0.0)[0]
        first = moved[0] if moved.size else signal.size
        assert np.all(derivatives[:first, j] == 0.0)


def test_play_sensitivity_signs_on_a_ramp_up_and_down():
    """Pushed up, y = x - r (dy/dr = -1); pushed down, y = x + r (+1); holding keeps it."""
    signal = np.concatenate([np.linspace(0, 2, 201), np.linspace(2, -2, 401)[1:]])
    outputs, derivatives = play_bank_sensitivity(signal, np.array([0.5]))
    up = (signal > 0.5) & (np.arange(signal.size) <= 200)
    np.testing.assert_array_equal(derivatives[up, 0], -1.0)
    np.testing.assert_allclose(outputs[up, 0], signal[up] - 0.5)
    falling = np.arange(signal.size) > 200
    held = falling & (signal > 1.0)  # within 2r of the top: holding at 1.5
    np.testing.assert_array_equal(derivatives[held, 0], -1.0)
    np.testing.assert_allclose(outputs[held, 0], 1.5)
    pushed_down = falling & (signal < 1.0 - 1e-12)
    np.testing.assert_array_equal(derivatives[pushed_down, 0], 1.0)
    np.testing.assert_allclose(outputs[pushed_down, 0], signal[pushed_down] + 0.5)
    rising = derivatives[:201, 0]
    assert np.all(rising[signal[:201] <= 0.5] == 0.0)  # not moved yet


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1),
       st.lists(st.floats(0.02, 0.8), min_size=1, max_size=4))
def test_play_sensitivity_matches_finite_differences_on_random_walks(seed, increments):
    rng = np.random.default_rng(seed)
    signal = np.cumsum(rng.normal(scale=0.05, size=600))
    thresholds = np.concatenate([[0.0], np.cumsum(increments)])
    outputs, derivatives = play_bank_sensitivity(signal, thresholds)
    np.testing.assert_array_equal(outputs, play_bank(signal, thresholds)[0])
    h = 1e-8
    for j in range(1, thresholds.size):
        step = np.zeros_like(thresholds)
        step[j] = h
        central = (play_bank(signal, thresholds + step)[0][:, j]
                   - play_bank(signal, thresholds - step)[0][:, j]) / (2 * h)
        assert_mostly_close(derivatives[:, j], central, atol=1e-5, fraction=0.99)


# --------------------------------------------------------------------------- 2. reversals

def piecewise_linear(turning_points, samples_per_unit=200):
    pieces = [np.array([turning_points[0]])]
    for a, b in pairwise(turning_points):
        count = max(2, int(abs(b - a) * samples_per_unit))
        pieces.append(np.linspace(a, b, count + 1)[1:])
    return np.concatenate(pieces)


def test_reversal_amplitudes_of_a_triangle_wave_are_its_half_cycles():
    turning = [0.0, 1.0, -0.5, 0.8, -1.2, 0.3]
    signal = piecewise_linear(turning)
    amplitudes = reversal_amplitudes(signal, tolerance=0.01)
    # the last, unfinished half-cycle (-1.2 -> 0.3) is included
    np.testing.assert_allclose(amplitudes, np.abs(np.diff(turning)), rtol=0, atol=1e-12)
    # starting at a maximum: the first half-cycle falls
    falling_first = piecewise_linear([2.0, -1.0, 0.5])
    np.testing.assert_allclose(reversal_amplitudes(falling_first, 0.01), [3.0, 1.5], atol=1e-12)


def test_noise_below_the_tolerance_makes_no_reversal():
    rng = np.random.default_rng(1)
    ramp = np.linspace(0.0, 10.0, 5000)
    noisy = ramp + rng.uniform(-0.004, 0.004, ramp.size)  # retreats of at most 0.008 < 0.01
    amplitudes = reversal_amplitudes(noisy, tolerance=0.01)
    assert amplitudes.size == 1
    assert amplitudes[0] == pytest.approx(10.0, abs=0.01)
    # the same noise with no tolerance is full of reversals: the tolerance is what removes them
    assert reversal_amplitudes(noisy, tolerance=0.0).size > 100
    # a noisy ramp up and down is two half-cycles
    up_down = np.concatenate([ramp, ramp[::-1]]) + rng.uniform(-0.004, 0.004, 2 * ramp.size)
    amplitudes = reversal_amplitudes(up_down, tolerance=0.01)
    np.testing.assert_allclose(amplitudes, [10.0, 10.0], atol=0.01)
    assert reversal_amplitudes(np.ones(50), 0.01).size == 0


# --------------------------------------------------------------------------- 3. placements

@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 7), st.integers(0, 4),
       st.sampled_from(["walk", "sine", "steps", "constant"]))
def test_quantile_placements_are_ordered_and_anchored_at_zero(seed, N, L, kind):
    rng = np.random.default_rng(seed)
    if kind == "walk":
        signal = np.cumsum(rng.normal(size=500))
    elif kind == "sine":
        signal = np.sin(np.linspace(0, rng.uniform(1, 60), 500))
    elif kind == "steps":  # a discrete distribution: quantiles coincide
        signal = np.repeat(rng.integers(-2, 3, size=25), 20).astype(float)
    else:
        signal = np.full(500, 0.3)
    scale = np.max(np.abs(signal - 0.5 * (signal.max() + signal.min())))
    normalized = (signal - 0.5 * (signal.max() + signal.min())) / (scale if scale > 0 else 1.0)
    play = quantile_play_thresholds(N, normalized)
    assert play.shape == (N + 1,)
    assert play[0] == 0.0
    assert np.all(np.diff(play) >= MINIMUM_GAP * (1 - 1e-9))
    deadzone = quantile_deadzone_thresholds(L, normalized)
    assert deadzone.shape == (2 * L + 1,)
    assert deadzone[L] == 0.0
    assert np.all(np.diff(deadzone) >= MINIMUM_GAP * (1 - 1e-9))


def test_equal_amplitude_sine_gets_the_uniform_play_thresholds():
    signal = np.sin(np.linspace(0, 40 * 2 * np.pi, 20000))
    np.testing.assert_allclose(quantile_play_thresholds(5, signal),
                               uniform_play_thresholds(5, 1.0), atol=0.01)
    np.testing.assert_allclose(uniform_play_thresholds(5, 1.8), np.arange(6) / 6 * 1.8)


def test_many_small_reversals_move_the_play_thresholds_down():
    signal = np.concatenate([np.sin(np.linspace(0, 4 * np.pi, 400)),
                             0.15 * np.sin(np.linspace(0, 60 * np.pi, 6000))])
    quantile = quantile_play_thresholds(5, signal)
    uniform = uniform_play_thresholds(5, 1.0)
    assert np.all(quantile[1:] < uniform[1:] - 0.02)
    # the few large half-cycles still get the widest play
    assert quantile[-1] > 0.5


def test_skewed_output_moves_the_deadzone_breakpoints():
    rng = np.random.default_rng(2)
    # positive side crowded near 0 (a Beta(1, 4)), negative side uniform on [-1, 0]
    upper = rng.beta(1.0, 4.0, 20000)
    lower = -rng.uniform(0.0, 1.0, 20000)
    output = rng.permutation(np.concatenate([upper, lower]))
    placed = quantile_deadzone_thresholds(3, output)
    uniform = uniform_deadzone_thresholds(3, 1.0)
    np.testing.assert_allclose(uniform, [-0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75])
    assert placed[3] == 0.0
    np.testing.assert_allclose(placed[4:], np.quantile(upper, [0.25, 0.5, 0.75]), rtol=1e-12)
    assert np.all(placed[4:] < uniform[4:] - 0.05)
    np.testing.assert_allclose(placed[:3], uniform[:3], atol=0.02)


def test_log_increments_round_trip():
    play = np.array([0.0, 0.1, 0.25, 0.6])
    deadzone = np.array([-0.7, -0.2, 0.0, 0.15, 0.5])
    z = log_increments(play, deadzone, 2)
    np.testing.assert_allclose(np.exp(z), [0.1, 0.15, 0.35, 0.15, 0.35, 0.2, 0.5])
    back_play, back_deadzone = from_log_increments(z, 3, 2)
    np.testing.assert_allclose(back_play, play, atol=1e-15)
    np.testing.assert_allclose(back_deadzone, deadzone, atol=1e-15)


def test_search_thresholds_finds_a_known_minimum_within_its_budget_deterministically():
    truth_play = np.array([0.0, 0.1, 0.25, 0.6])
    truth_deadzone = np.array([-0.7, -0.2, 0.0, 0.15, 0.5])
    seen = []

    def cost(play, deadzone):
        seen.append((play.copy(), deadzone.copy()))
        return float(np.sum((play - truth_play) ** 2) + np.sum((deadzone - truth_deadzone) ** 2))

    starts = [(uniform_play_thresholds(3, 1.0), uniform_deadzone_thresholds(2, 1.0))]
    start_cost = cost(*starts[0])
    seen.clear()
    progress = []
    outcome = search_thresholds(
        cost, starts, 3, 2, 1000, seed=0, progress=lambda done, total: progress.append(done))
    play, deadzone, best, used = (outcome.play_thresholds, outcome.deadzone_thresholds,
                                  outcome.cost, outcome.evaluations)
    assert outcome.start_cost == start_cost
    assert used == len(seen) <= 1000
    assert progress[-1] == 1000
    assert best < 1e-8 * start_cost
    assert best == pytest.approx(cost(play, deadzone))
    np.testing.assert_allclose(play, truth_play, atol=1e-4)
    np.testing.assert_allclose(deadzone, truth_deadzone, atol=1e-4)
    # every candidate the cost saw was ordered with r_0 = d'_0 = 0
    for candidate_play, candidate_deadzone in seen:
        assert candidate_play[0] == 0.0 and candidate_deadzone[2] == 0.0
        assert np.all(np.diff(candidate_play) > 0) and np.all(np.diff(candidate_deadzone) > 0)
    again = search_thresholds(cost, starts, 3, 2, 1000, seed=0)
    np.testing.assert_array_equal(again.play_thresholds, play)
    np.testing.assert_array_equal(again.deadzone_thresholds, deadzone)
    # a small budget is respected
    seen.clear()
    assert search_thresholds(cost, starts, 3, 2, 12, seed=0).evaluations == len(seen) == 12


def test_search_restarts_on_threads_give_the_sequential_outcome():
    """The restarts split the budget before they begin: on a thread pool they give exactly
    the outcome of one after another, and their evaluations add up to the budget."""
    from concurrent.futures import ThreadPoolExecutor

    truth_play = np.array([0.0, 0.12, 0.3, 0.55])
    truth_deadzone = np.array([-0.6, -0.25, 0.0, 0.2, 0.45])

    def cost(play, deadzone):
        return float(np.sum(np.abs(play - truth_play)) + np.sum((deadzone - truth_deadzone)**2))

    starts = [(uniform_play_thresholds(3, 1.0), uniform_deadzone_thresholds(2, 1.0))]
    sequential = search_thresholds(cost, starts, 3, 2, 301, seed=4, restarts=3)
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = search_thresholds(cost, starts, 3, 2, 301, seed=4, restarts=3,
                                     run_map=pool.map)
    assert len(sequential.candidates) == 3
    assert threaded.evaluations == sequential.evaluations <= 301
    for ours, theirs in zip(threaded.candidates, sequential.candidates):
        np.testing.assert_array_equal(ours[0], theirs[0])
        np.testing.assert_array_equal(ours[1], theirs[1])
        assert ours[2] == theirs[2]


def test_search_thresholds_budget_includes_the_starts():
    calls = []

    def cost(play, deadzone):
        calls.append(1)
        return float(np.sum(play) + np.sum(np.abs(deadzone)))

    starts = [(uniform_play_thresholds(3, 1.0), uniform_deadzone_thresholds(2, 1.0)),
              (np.array([0.0, 0.1, 0.2, 0.3]), np.array([-0.2, -0.1, 0.0, 0.1, 0.2]))]
    used = search_thresholds(cost, starts, 3, 2, 1, seed=0).evaluations
    assert used == len(calls) <= 1


def test_identify_places_quantile_thresholds_from_the_log():
    truth = non_uniform_truth()
    t, current = non_uniform_excitation(2500)
    displacement = truth.predict(current)
    result = identify(t, current, displacement,
                      IdentificationSettings(threshold_method="quantile", input_offset=0.0,
                                             refine_starts=1))
    scale = np.max(np.abs(current))
    np.testing.assert_allclose(result.model.play.thresholds,
                               quantile_play_thresholds(5, current / scale) * scale, rtol=1e-12)
    measured = displacement[result.warmup_samples:]
    centre, half = 0.5 * (measured.max() + measured.min()), 0.5 * np.ptp(measured)
    np.testing.assert_allclose(
        result.model.deadzone.inverse().thresholds,
        quantile_deadzone_thresholds(3, (measured - centre) / half) * half,
        rtol=1e-9, atol=1e-9 * half)
    assert result.fit_dict()["thresholds"] == "quantile"
    assert result.threshold_search is None


# --------------------------------------------------------------------------- 4. joint Jacobian

def joint_problem():
    signal = smooth_signal(2500, seed=3)
    normalized = signal / np.max(np.abs(signal))
    N, L = 3, 2
    rows = slice(150, None, 2)
    layout = JointLayout(N, L, normalized, rows)
    rng = np.random.default_rng(4)
    theta = np.concatenate([rng.uniform(0.6, 1.4, N + 1), rng.uniform(0.5, 1.8, 2 * L),
                            [0.05]])
    play = np.array([0.0, 0.2, 0.45, 0.7])
    deadzone = np.array([-0.6, -0.25, 0.0, 0.3, 0.65])
    target = np.ascontiguousarray(rng.normal(scale=0.3, size=len(range(2500)[rows])))
    return layout, theta, play, deadzone, target


def test_joint_pack_unpack_round_trip_and_bounds():
    layout, theta, play, deadzone, _ = joint_problem()
    joint = layout.pack(theta, play, deadzone)
    assert joint.size == layout.size == theta.size + 3 + 2 * 2
    np.testing.assert_allclose(joint[theta.size:], [0.2, 0.25, 0.25, 0.3, 0.35, 0.25, 0.35])
    back_theta, back_play, back_deadzone = layout.unpack(joint)
    np.testing.assert_array_equal(back_theta, theta)
    np.testing.assert_allclose(back_play, play, atol=1e-15)
    np.testing.assert_allclose(back_deadzone, deadzone, atol=1e-15)
    lower, upper = layout.bounds(1e-3, MINIMUM_GAP)
    np.testing.assert_array_equal(lower[: theta.size - 1], 1e-3)
    np.testing.assert_array_equal(upper[: theta.size - 1], 1e3)
    assert lower[theta.size - 1] == -np.inf and upper[theta.size - 1] == np.inf  # sigma free
    np.testing.assert_array_equal(lower[theta.size:], MINIMUM_GAP)
    np.testing.assert_array_equal(upper[theta.size:], 2.0)


def test_joint_residual_jacobian_matches_central_differences_for_every_column():
    layout, theta, play, deadzone, target = joint_problem()
    joint = layout.pack(theta, play, deadzone)
    residuals, jacobian = layout.residuals(target, joint)
    assert jacobian.shape == (target.size, layout.size)
    residuals_only, none = layout.residuals(target, joint, want_jacobian=False)
    assert none is None
    np.testing.assert_array_equal(residuals_only, residuals)
    names = ([f"P_{j}" for j in range(4)] + ["W'+_1", "W'+_2", "W'-_1", "W'-_2", "sigma"]
             + ["dr_1", "dr_2", "dr_3", "dd+_1", "dd+_2", "dd-_1", "dd-_2"])
    h = 1e-7
    for column, name in enumerate(names):
        # every column is exercised by the data (segments reached, plays moving)
        assert np.linalg.norm(jacobian[:, column]) > 1e-3 * np.sqrt(target.size), name
        step = np.zeros_like(joint)
        step[column] = h
        plus, _ = layout.residuals(target, joint + step, want_jacobian=False)
        minus, _ = layout.residuals(target, joint - step, want_jacobian=False)
        # residual = target - x_hat: it moves by -J
        central = -(plus - minus) / (2 * h)
        assert_mostly_close(jacobian[:, column], central, atol=2e-5, fraction=0.995)
    np.testing.assert_array_equal(jacobian[:, 8], 1.0)


# --------------------------------------------------------------------------- 5. losses

def test_huber_cost_equals_l2_inside_and_is_linear_outside():
    rng = np.random.default_rng(5)
    small = rng.uniform(-1.0, 1.0, 200)
    assert Loss("huber", 1.0).cost(small) == pytest.approx(Loss("l2").cost(small), rel=1e-14)
    assert Loss("l2").cost(small) == pytest.approx(small @ small, rel=1e-14)
    big = np.array([3.0, -5.0, 0.5])
    assert Loss("huber", 1.0).cost(big) == pytest.approx((2 * 3 - 1) + (2 * 5 - 1) + 0.25)
    # continuous at the threshold
    t = 0.7
    assert Loss("huber", t).cost(np.array([t * (1 + 1e-9)])) == pytest.approx(t * t, rel=1e-8)
    assert Loss("huber", np.inf).cost(big) == pytest.approx(big @ big)
    with pytest.raises(ValueError, match="loss must be l2 or huber"):
        Loss("l1")


def test_normal_equations_use_the_huber_weights_and_give_half_the_descent_direction():
    rng = np.random.default_rng(6)
    jacobian = rng.normal(size=(300, 4))
    target = jacobian @ np.array([1.0, -2.0, 0.5, 3.0]) + rng.normal(scale=0.2, size=300)
    target[:10] += 25.0  # outliers
    theta = np.array([0.8, -1.5, 0.7, 2.5])
    residuals = target - jacobian @ theta
    loss = Loss("huber", 0.5)
    cost, gram, gradient = loss.normal_equations(residuals, jacobian)
    weights = np.where(np.abs(residuals) <= 0.5, 1.0, 0.5 / np.abs(residuals))
    assert np.any(weights < 1) and np.any(weights == 1)
    assert cost == pytest.approx(loss.cost(residuals))
    np.testing.assert_allclose(gram, (jacobian * weights[:, None]).T @ jacobian, rtol=1e-12)
    np.testing.assert_allclose(gradient, (jacobian * weights[:, None]).T @ residuals,
                               rtol=1e-12)
    # J^T W r is minus half the gradient of the Huber cost (residuals = target - J theta)
    h = 1e-6
    numeric = np.array([
        (loss.cost(target - jacobian @ (theta + h * e)) - loss.cost(target - jacobian @ (theta - h * e)))
        / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(gradient, -0.5 * numeric, rtol=1e-5)
    # l2: plain Gauss-Newton
    cost, gram, gradient = Loss("l2").normal_equations(residuals, jacobian)
    np.testing.assert_allclose(gram, jacobian.T @ jacobian, rtol=1e-12)
    np.testing.assert_allclose(gradient, jacobian.T @ residuals, rtol=1e-12)
    assert Loss("l2").normal_equations(residuals, None)[1:] == (None, None)


def test_robust_scale_is_sigma_for_gaussians_and_ignores_a_few_huge_outliers():
    rng = np.random.default_rng(7)
    residuals = rng.normal(loc=4.0, scale=2.5, size=40000)
    assert robust_scale(residuals) == pytest.approx(2.5, rel=0.03)
    spoiled = residuals.copy()
    spoiled[::100] = 1e6  # 1 % of the samples
    assert np.std(spoiled) > 1e4
    assert robust_scale(spoiled) == pytest.approx(2.5, rel=0.05)
    loss = huber_loss(spoiled)
    assert loss.kind == "huber"
    assert loss.threshold == pytest.approx(HUBER_CONSTANT * robust_scale(spoiled))
    # residuals with no spread: the Huber threshold is infinite (least squares)
    assert huber_loss(np.zeros(10)).threshold == np.inf


def test_bounded_levenberg_marquardt_solves_a_box_constrained_least_squares_problem():
    rng = np.random.default_rng(8)
    matrix = rng.normal(size=(200, 4))
    target = matrix @ np.array([1.0, -2.0, 0.5, 3.0]) + rng.normal(scale=0.1, size=200)
    lower = np.array([-np.inf, -1.0, 0.0, 0.0])
    upper = np.array([np.inf, 1.0, 0.4, 10.0])  # bounds active on two coordinates
    visited = []

    def evaluate(theta, want_gram):
        visited.append(theta.copy())
        residuals = target - matrix @ theta
        return Loss("l2").normal_equations(residuals, matrix if want_gram else None)

    theta, iterations, converged = bounded_levenberg_marquardt(
        evaluate, np.array([5.0, 5.0, 5.0, 5.0]), lower, upper, 100)
    assert converged and iterations < 100
    expected = lsq_linear(matrix, target, bounds=(lower, upper)).x
    np.testing.assert_allclose(theta, expected, atol=1e-6)
    assert theta[1] == pytest.approx(-1.0) and theta[2] == pytest.approx(0.4)
    for point in visited:  # no evaluation outside the box
        assert np.all(point >= lower) and np.all(point <= upper)


# --------------------------------------------------------------------------- 6. optimize

@pytest.fixture(scope="module")
def optimized_pair():
    truth = non_uniform_truth()
    t, current = non_uniform_excitation()
    displacement = truth.predict(current)
    common = {"input_offset": 0.0, "refine_starts": 2}
    uniform = identify(t, current, displacement, IdentificationSettings(**common))
    optimize = IdentificationSettings(threshold_method="optimize", threshold_evaluations=80,
                                      seed=3, **common)
    first = identify(t, current, displacement, optimize)
    second = identify(t, current, displacement, optimize)
    return t, current, displacement, uniform, first, second


def test_optimized_thresholds_fit_a_non_uniform_mpim_much_better_than_uniform(optimized_pair):
    _, current, displacement, uniform, optimized, _ = optimized_pair
    assert uniform.threshold_search is None
    assert optimized.fit.nrmse_percent < 0.5 * uniform.fit.nrmse_percent
    assert optimized.fit.max_error_percent_of_range < uniform.fit.max_error_percent_of_range
    search = optimized.threshold_search
    assert search.evaluations <= 80
    assert search.best_rms <= search.start_rms
    assert optimized.fit_dict()["thresholds"] == "optimize"
    assert optimized.fit_dict()["threshold_search"]["evaluations"] == search.evaluations
    # the thresholds moved away from the uniform ones
    scale = np.max(np.abs(current))
    assert not np.allclose(optimized.model.play.thresholds, uniform_play_thresholds(5, scale),
                           atol=0.02 * scale)
    thresholds = optimized.model.play.thresholds
    assert thresholds[0] == 0.0 and np.all(np.diff(thresholds) > 0)
    model = optimized.model
    assert model.is_invertible()
    span = np.ptp(displacement)
    probe = np.concatenate([displacement, np.linspace(displacement.min(), displacement.max(), 300)])
    np.testing.assert_allclose(model.predict(model.inverse().compensate(probe)), probe,
                               rtol=0, atol=1e-9 * span)


def test_optimize_is_deterministic_for_a_seed(optimized_pair):
    *_, first, second = optimized_pair
    for a, b in ((first.model.play.thresholds, second.model.play.thresholds),
                 (first.model.play.weights, second.model.play.weights),
                 (first.model.deadzone.thresholds, second.model.deadzone.thresholds),
                 (first.model.deadzone.weights, second.model.deadzone.weights),
                 (first.predicted, second.predicted)):
        np.testing.assert_array_equal(a, b)
    assert first.model.offset == second.model.offset
    assert first.threshold_search == second.threshold_search


def test_optimize_settings_count_the_thresholds_as_parameters():
    assert IdentificationSettings(play_order=5, deadzone_order=3).parameter_count == 13
    assert IdentificationSettings(play_order=5, deadzone_order=3,
                                  threshold_method="optimize").parameter_count == 13 + 11
    with pytest.raises(ConfigError, match="threshold_method must be one of uniform, quantile, "
                                          "optimize, got 'best'"):
        IdentificationSettings(threshold_method="best")
    with pytest.raises(ConfigError, match="loss must be l2 or huber, got 'l1'"):
        IdentificationSettings(loss="l1")
    with pytest.raises(ConfigError, match="threshold_evaluations must be an integer >= 1"):
        IdentificationSettings(threshold_evaluations=0)


# --------------------------------------------------------------------------- 7. Huber, glitches

@pytest.fixture(scope="module")
def outlier_log():
    truth = non_uniform_truth()
    t, current = non_uniform_excitation()
    clean = truth.predict(current) + np.random.default_rng(9).normal(scale=0.2, size=t.size)
    spoiled = clean.copy()
    burst = np.arange(2000, 2040)
    spoiled[burst] += 60.0
    given = {"input_offset": 0.0, "play_thresholds": tuple(truth.play.thresholds),
             "deadzone_thresholds": tuple(truth.deadzone.inverse().thresholds),
             "refine_starts": 2}
    return t, current, clean, spoiled, burst, given


def test_huber_loss_resists_a_burst_of_outliers_and_the_glitches_name_it(outlier_log):
    t, current, _, spoiled, burst, given = outlier_log
    l2 = identify(t, current, spoiled, IdentificationSettings(loss="l2", **given))
    huber = identify(t, current, spoiled, IdentificationSettings(loss="huber", **given))
    assert l2.warmup_samples == huber.warmup_samples < burst[0]
    keep = np.ones(t.size, dtype=bool)
    keep[: huber.warmup_samples] = False
    keep[burst] = False
    on_clean = {name: fit_metrics(spoiled[keep], result.predicted[keep])
                for name, result in (("l2", l2), ("huber", huber))}
    assert on_clean["huber"].rms_error < 0.5 * on_clean["l2"].rms_error
    assert on_clean["huber"].max_error_percent_of_range < on_clean["l2"].max_error_percent_of_range
    assert huber.fit_dict()["loss"] == "huber"

    glitches = huber.glitches
    assert glitches.count == burst.size
    listed = [sample for sample, _, _, _ in glitches.samples]
    assert listed == list(burst[:20])  # at most 20 listed, by their index in the whole log
    for sample, time_s, measured, residual in glitches.samples:
        assert time_s == t[sample]
        assert measured == spoiled[sample]
        assert residual == pytest.approx(spoiled[sample] - huber.predicted[sample])
        assert residual > glitches.threshold
    assert glitches.threshold == pytest.approx(8.0 * glitches.robust_scale)
    block = huber.fit_dict()["glitches"]
    assert block["count"] == 40 and block["samples"][0]["sample"] == 2000
    assert block["samples"][0]["time_s"] == pytest.approx(t[2000])
    message = glitches.message("um")
    assert message.startswith("40 sample(s) lie beyond 8 robust scales")
    assert f"t = {t[2000]:g} s" in message and "and 35 more" in message


@pytest.mark.parametrize("loss", ["l2", "huber"])
def test_clean_data_has_no_glitches(outlier_log, loss):
    t, current, clean, _, _, given = outlier_log
    result = identify(t, current, clean, IdentificationSettings(loss=loss, **given))
    assert result.glitches.count == 0
    assert result.glitches.samples == ()
    assert result.glitches.message() is None
    assert result.glitches.robust_scale == pytest.approx(0.2, rel=0.1)  # the sensor noise


# --------------------------------------------------------------------------- 8. validation

@pytest.mark.parametrize("fraction", [0, 0.0, 1, 1.0, 1.5, -0.2, True])
def test_split_fraction_outside_the_open_interval_is_refused(fraction):
    with pytest.raises(ConfigError, match=r"the split must be a fraction in \(0, 1\), got "
                                          + repr(fraction).replace(".", r"\.")):
        split_sample(np.arange(100) * 0.1, fraction)


def test_split_sample_cuts_by_time():
    time = np.arange(100) * 0.1
    assert split_sample(time, 0.7) == 70  # time 6.93 s from the start: sample 70 (7.0 s)
    assert split_sample(time + 50.0, 0.7) == 70
    # a log with a gap splits by time, not by sample count
    gapped = np.concatenate([np.arange(50) * 0.1, 100 + np.arange(50) * 0.1])
    assert split_sample(gapped, 0.5) == 50
    with pytest.raises(DataError, match="leaves no sample on one side of the cut"):
        split_sample(np.array([0.0]), 0.5)


@pytest.fixture(scope="module")
def fitted_reference():
    truth = reference_model()
    t, current = excitation(6000)
    displacement = truth.predict(current) + np.random.default_rng(10).normal(scale=0.3,
                                                                               size=t.size)
    cut = split_sample(t, 0.7)
    result = identify(t[:cut], current[:cut], displacement[:cut],
                      IdentificationSettings(refine_starts=1))
    return t, current, displacement, cut, result.model


def test_validate_split_carries_the_play_state_across_the_cut(fitted_reference):
    t, current, displacement, cut, model = fitted_reference
    validation = validate_split(model, t, current, displacement, cut, "log.csv", 0.7)
    expected = fit_metrics(displacement[cut:], model.predict(current)[cut:])
    assert validation.fit == expected
    assert validation.fit.samples == t.size - cut
    assert validation.kind == "split" and validation.split == 0.7
    assert validation.start_s == pytest.approx(t[cut] - t[0])
    np.testing.assert_array_equal(validation.predicted, model.predict(current))
    # restarting the model from the zero state at the cut would score differently
    restarted = fit_metrics(displacement[cut:], model.predict(current[cut:]))
    assert restarted.rms_error != pytest.approx(expected.rms_error, rel=1e-3)
    block = validation.to_dict()
    assert block["split"] == 0.7 and block["samples"] == t.size - cut
    assert block["nrmse_percent"] == expected.nrmse_percent
    with pytest.raises(DataError, match="constant after the cut"):
        validate_split(model, t, current, np.where(np.arange(t.size) < cut, displacement, 1.0),
                       cut, "log.csv", 0.7)


@pytest.mark.parametrize("warmup_s", [None, 0.5])
def test_validate_log_equals_evaluate_model(fitted_reference, warmup_s):
    t, _, _, _, model = fitted_reference
    _, other = excitation(4000, input_offset=-0.1)
    measured = reference_model().predict(other)
    other_t = t[:4000]
    validation = validate_log(model, other_t, other, measured, "other.csv", warmup_s)
    evaluation = evaluate_model(model, other_t, other, measured, warmup_s=warmup_s)
    assert validation.fit == evaluation.fit
    assert validation.start_s == evaluation.warmup_s
    assert validation.kind == "log" and validation.source == "other.csv"
    np.testing.assert_array_equal(validation.predicted, evaluation.predicted)
    if warmup_s is not None:
        assert validation.fit.samples == 4000 - 500


def test_order_score_penalizes_parameters():
    assert order_score(2.0, 10, 0.01) == pytest.approx(2.2)
    assert order_score(2.0, 10, 0.0) == 2.0
    assert order_score(1.0, 6, 0.05) < order_score(0.9, 12, 0.05)


def small_mpim_log():
    """Data from an N = 2, L = 1 MPIM whose thresholds are exactly the uniform placement on the
    fitted part (so identify with N = 2, L = 1 can represent it, and no other candidate can)."""
    t = np.arange(3000) * 4e-3
    current = (1.5 * np.sin(2 * np.pi * 0.8 * t) * (0.6 + 0.4 * np.cos(2 * np.pi * 0.13 * t))
               + 0.3 * np.sin(2 * np.pi * 3.3 * t))
    cut = split_sample(t, 0.7)
    warmup = int(np.searchsorted(t, 0.5))
    play = PrandtlIshlinskii(np.array([0.0, 1 / 3, 2 / 3]) * np.max(np.abs(current[:cut])),
                             [10.0, 5.0, 3.0])
    half_range = 20.0
    for _ in range(100):  # d' = +-half_range/2 about the offset, half_range of the fitted output
        model = MPIM(play=play, deadzone=Superposition([-half_range / 2, 0.0, half_range / 2],
                                                       [0.5, 1.0, 0.7]),
                     offset=2.0, input_offset=0.0)
        clean = model.predict(current)
        new = 0.5 * np.ptp(clean[warmup:cut])
        if abs(new - half_range) < 1e-12:
            break
        half_range = new
    np.testing.assert_allclose(model.deadzone.inverse().thresholds[[0, 2]],
                               [-half_range / 2, half_range / 2])
    displacement = clean + np.random.default_rng(11).normal(scale=0.02, size=t.size)
    return t, current, displacement, cut


def test_select_orders_finds_the_true_orders_and_marks_them_in_the_table():
    t, current, displacement, cut = small_mpim_log()
    base = IdentificationSettings(input_offset=0.0, warmup_s=0.5, refine_starts=1,
                                  max_iterations=50, play_thresholds=(0.0, 1.0))
    stages = []
    selection = select_orders(
        (t[:cut], current[:cut], displacement[:cut]),
        lambda model: validate_split(model, t, current, displacement, cut, "log", 0.7),
        base, range(5), range(3), penalty=0.01,
        progress=lambda stage, done, total: stages.append((stage, done, total)))
    assert stages[0] == ("orders", 0, 15) and stages[-1] == ("orders", 15, 15)
    assert len(selection.candidates) == 15
    chosen = selection.candidates[selection.chosen]
    assert (chosen.play_order, chosen.deadzone_order) == (2, 1)
    assert chosen.parameters == 3 + 2 + 1
    assert chosen.score == min(c.score for c in selection.candidates)
    assert chosen.score == pytest.approx(order_score(chosen.validation_nrmse_percent, 6, 0.01))
    # the given play thresholds were dropped: the orders are the candidates'
    assert selection.result.model.play.order == 2 and selection.result.model.deadzone.order == 1
    assert chosen.validation_nrmse_percent == selection.validation.fit.nrmse_percent
    assert chosen.validation_nrmse_percent < 0.2 < min(
        c.validation_nrmse_percent for c in selection.candidates if c is not chosen)

    lines = selection.table().splitlines()
    assert lines[0].split() == ["N", "L", "params", "fit", "nrmse", "%", "validation", "nrmse",
                                "%", "score"]
    assert len(lines) == 16
    marked = [line for line in lines if line.endswith("<- chosen")]
    assert len(marked) == 1
    assert marked[0] == lines[1 + selection.chosen]
    assert marked[0].split()[:3] == ["2", "1", "6"]
    document = selection.to_dict()
    assert document["chosen"] == {"play_order": 2, "deadzone_order": 1}
    assert document["penalty_per_parameter"] == 0.01
    assert len(document["candidates"]) == 15


def test_select_orders_refuses_empty_bounds_and_negative_penalties():
    t, current = excitation(500)
    log = (t, current, reference_model().predict(current))
    never = lambda model: pytest.fail("nothing should be validated")
    with pytest.raises(ConfigError, match=r"the order bounds leave no candidate \(N, L\) to try"):
        select_orders(log, never, IdentificationSettings(), [], range(3), 0.01)
    with pytest.raises(ConfigError, match="the order bounds leave no candidate"):
        select_orders(log, never, IdentificationSettings(), range(1, 3), range(3, 1), 0.01)
    with pytest.raises(ConfigError, match="the order penalty must be >= 0, got -0.1"):
        select_orders(log, never, IdentificationSettings(), [1], [1], -0.1)


# --------------------------------------------------------------------------- 9. real data

def test_optimized_thresholds_on_the_piezo_log(piezo_dir):
    """Aye & Ang's measured log, N = 5, L = 3, after the first second: optimizing the
    thresholds lowers the nrmse by at least 20 % against the uniform placement (26 % here;
    its 0.427 % is under 0.43 % too, by too thin a margin to assert: the next test does, with
    the orders of msmatool's choice)."""
    table = read_table(str(piezo_dir / "Model_Vi_Do.dat"))
    log = extract_signals(table, {"input": "0", "output": "4"}, rate_hz=200.0)
    current, displacement = log.values["input"], log.values["output"]
    common = {"play_order": 5, "deadzone_order": 3, "warmup_s": 1.0}
    uniform = identify(log.time, current, displacement, IdentificationSettings(**common))
    optimized = identify(log.time, current, displacement,
                         IdentificationSettings(threshold_method="optimize", **common))
    assert uniform.fit.samples == optimized.fit.samples == 8027 - 200
    assert optimized.fit.nrmse_percent <= 0.8 * uniform.fit.nrmse_percent
    model = optimized.model
    assert model.is_invertible()
    np.testing.assert_allclose(model.predict(model.inverse().compensate(displacement)),
                               displacement, rtol=0, atol=1e-9 * np.ptp(displacement))


def test_best_settings_on_the_piezo_log_reach_the_preisach_figure_in_seconds(piezo_dir):
    """With orders of msmatool's choice (N = 8, L = 4) and optimized thresholds, the piezo log
    is fitted to below the 0.430 % of an 891-parameter differentiable Preisach model trained
    for 500 s, with 34 values."""
    table = read_table(str(piezo_dir / "Model_Vi_Do.dat"))
    log = extract_signals(table, {"input": "0", "output": "4"}, rate_hz=200.0)
    settings = IdentificationSettings(play_order=8, deadzone_order=4, warmup_s=1.0,
                                      threshold_method="optimize")
    result = identify(log.time, log.values["input"], log.values["output"], settings)
    assert settings.parameter_count == 34
    assert result.fit.nrmse_percent <= 0.42
    assert result.model.is_invertible()


# --------------------------------------------------------------------------- 9. speed paths
# (issue 14: the plays on the turning points and the kept rows only, the regressors in one
# compiled pass, BVLS without scipy.optimize) give the same numbers to the bit

def speed_test_signal(kind, n, rng):
    t = np.arange(n)
    if kind == "smooth":
        return np.sin(t / rng.uniform(5, 100)) * rng.uniform(0.5, 1.0)
    if kind == "noise":
        return rng.normal(size=n)
    if kind == "plateaus":
        return np.round(np.sin(t / 30.0) * 8) / 8
    return np.repeat(rng.normal(size=n // 7 + 1), 7)[:n]  # steps


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["smooth", "noise", "plateaus", "steps"]),
       st.integers(1, 2500), st.integers(1, 40), st.integers(1, 6))
def test_sampled_signal_gives_the_plays_and_sensitivities_of_the_whole_signal(
        seed, kind, n, stride, plays):
    from msmatool.hysteresis.operators import (
        SampledSignal, play_bank_rows, play_bank_sampled, play_bank_sensitivity_sampled)

    rng = np.random.default_rng(seed)
    signal = speed_test_signal(kind, n, rng)
    thresholds = np.sort(rng.uniform(0.0, 1.0, plays))
    thresholds[0] = 0.0
    rows = slice(int(rng.integers(0, n)), None, stride)
    sampled = SampledSignal(signal, rows)
    assert sampled.samples == n and sampled.rows == len(range(n)[rows])
    assert sampled.signal.size <= n
    np.testing.assert_array_equal(play_bank_sampled(sampled, thresholds),
                                  play_bank_rows(signal, thresholds, rows))
    outputs, derivatives = play_bank_sensitivity(signal, thresholds, rows)
    sampled_outputs, sampled_derivatives = play_bank_sensitivity_sampled(sampled, thresholds)
    np.testing.assert_array_equal(sampled_outputs, outputs)
    np.testing.assert_array_equal(sampled_derivatives, derivatives)


def test_sampled_signal_keeps_only_turning_points_and_rows_of_a_smooth_signal():
    from msmatool.hysteresis.operators import SampledSignal

    t = np.arange(100_000)
    signal = np.sin(2 * np.pi * t / 10_000)  # ten periods: twenty turning points
    sampled = SampledSignal(signal, slice(500, None, 100))
    assert sampled.signal.size <= 995 + 20 + 2
    np.testing.assert_array_equal(sampled.signal[sampled.positions], signal[500::100])


def test_qp_regressors_equal_the_numpy_construction():
    from msmatool.hysteresis.operators import deadzone_features, qp_regressors

    rng = np.random.default_rng(5)
    for L in range(4):
        plays = rng.normal(size=(300, 4))
        target = rng.normal(size=300)
        breaks = np.sort(rng.uniform(0.05, 1.0, L))
        thresholds = np.concatenate([-breaks[::-1], [0.0], breaks])
        target[:L] = 0.3 + thresholds[L + 1:]  # some samples exactly on a breakpoint
        expected = np.hstack([plays, -deadzone_features(target - 0.3, thresholds),
                              -np.ones((300, 1))])
        np.testing.assert_array_equal(qp_regressors(plays, target, 0.3, thresholds), expected)


@pytest.mark.parametrize("method", ["uniform", "optimize"])
def test_select_orders_gives_the_same_table_on_any_number_of_workers(method):
    """The candidates run side by side (forked processes, or threads) and are ranked in
    candidate order: one worker or three, the same numbers to the bit."""
    t, current, displacement, cut = small_mpim_log()
    base = IdentificationSettings(input_offset=0.0, warmup_s=0.5, refine_starts=1,
                                  max_iterations=50, threshold_method=method,
                                  threshold_evaluations=30)

    def run(workers):
        return select_orders(
            (t[:cut], current[:cut], displacement[:cut]),
            lambda model: validate_split(model, t, current, displacement, cut, "log", 0.7),
            base, range(1, 4), range(2), penalty=0.01, workers=workers)

    serial, parallel = run(1), run(3)
    assert serial.to_dict() == parallel.to_dict()
    assert serial.chosen == parallel.chosen
    np.testing.assert_array_equal(serial.result.model.play.weights,
                                  parallel.result.model.play.weights)
    np.testing.assert_array_equal(serial.validation.predicted, parallel.validation.predicted)
    with pytest.raises(ConfigError, match="workers"):
        run(0)
