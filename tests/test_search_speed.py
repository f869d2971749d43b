"""The fast paths of the threshold and order searches (issue 14) give what the slow ones give:
the exact box QP of the search against Clarabel, the warm starts from a neighbouring order, the
early rejection of ``--orders auto`` candidates, the picklable candidate task, and the cached
plays of the joint refinement. No timings here (benchmarks/bench_identify.py has them).
"""

import pickle
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import msmatool.hysteresis.validation as validation
from msmatool.hysteresis.identification import IdentificationSettings, identify
from msmatool.hysteresis.identification.qp_base import slope_rows
from msmatool.hysteresis.identification.qp_clarabel import ClarabelQP
from msmatool.hysteresis.identification.qp_slope_box import SlopeBoxQP
from msmatool.hysteresis.output_error import JointLayout, box_qp
from msmatool.hysteresis.thresholds import adapted_thresholds
from msmatool.hysteresis.validation import (
    OPTIMIZE_LAG, SCREEN_IMPROVEMENT_BOUND, OrderJob, OrderTask, SplitValidation,
    evaluate_order_candidate, order_score, select_orders,
)
from tests.test_thresholds_validation import non_uniform_truth, small_mpim_log, smooth_signal


def qp_vector(solution):
    play_weights, inverse_weights, constant, _ = solution
    return np.concatenate([play_weights, inverse_weights, [constant]])


def least_squares_gram(rng, rows, columns, zero_columns=()):
    """G = R^T R / n of a random regressor matrix, some of its columns zero (a dead zone no
    sample reaches: a singular Gram matrix)."""
    regressors = rng.normal(size=(rows, columns))
    regressors[:, -1] = -1.0  # the constant
    for column in zero_columns:
        regressors[:, column] = 0.0
    return regressors.T @ regressors / rows


# --------------------------------------------------------------------------- the box QP

@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 6), st.integers(0, 3), st.booleans())
def test_the_box_qp_is_feasible_and_no_worse_than_clarabel(seed, N, L, singular):
    rng = np.random.default_rng(seed)
    size = N + 1 + 2 * L + 2
    zero = (N + 1 + 2 * L,) if singular and L > 0 else ()  # the outermost upper dead zone
    gram = least_squares_gram(rng, 200, size, zero)
    box = SlopeBoxQP(N, L, 1e-3).solve(gram)
    clarabel = ClarabelQP(N, L, 1e-3).solve(gram)
    assert box is not None and box[3] == "optimal"
    theta = qp_vector(box)
    assert theta[N + 1 + L] == 1.0  # w'_0
    slopes = slope_rows(N, L) @ theta
    assert np.all(slopes >= 1e-3 * (1 - 1e-12)) and np.all(slopes <= 1e3 * (1 + 1e-12))
    reference = qp_vector(clarabel)
    objective, clarabel_objective = theta @ gram @ theta, reference @ gram @ reference
    assert objective <= clarabel_objective * (1 + 1e-9) + 1e-15
    assert objective >= clarabel_objective * (1 - 1e-5)  # Clarabel is optimal to its tolerance
    if not singular:
        # strictly convex: one minimizer. theta optimal on the feasible set gives
        # f(ref) >= f(theta) + d'Gd (d = ref - theta) for a feasible ref, so Clarabel's point is
        # as near as its objective's excess allows, in the Gram matrix's metric (a
        # coordinate-wise tolerance fails on ill-conditioned Gram matrices, where Clarabel's
        # point lies 1e-5 off along a flat direction at the same objective)
        d = reference - theta
        assert d @ gram @ d <= (clarabel_objective - objective) + 1e-9 * clarabel_objective \
            + 1e-15


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 12))
def test_the_box_qp_meets_the_kkt_conditions(seed, n):
    """Random convex QPs whose unconstrained minimum lies outside the box: the solution is
    feasible, the free variables' gradient vanishes and the held ones' multipliers have the
    right sign."""
    rng = np.random.default_rng(seed)
    factor = rng.normal(size=(n + 3, n))
    hessian = factor.T @ factor
    linear = factor.T @ rng.normal(scale=5.0, size=n + 3)
    lower = rng.uniform(-1.0, 0.0, n)
    upper = lower + rng.uniform(0.1, 1.0, n)
    lower[0], upper[0] = -np.inf, np.inf  # a free variable, as the QP's constant
    z = box_qp(hessian, linear, lower, upper, np.clip(np.zeros(n), lower, upper), 10 * n + 10)
    assert z is not None
    assert np.all(z >= lower) and np.all(z <= upper)
    gradient = hessian @ z + linear
    tolerance = 1e-8 * (np.abs(hessian).max() * np.abs(z).max() + np.abs(linear).max())
    at_lower, at_upper = z == lower, z == upper
    free = ~(at_lower | at_upper)
    assert np.all(np.abs(gradient[free]) <= tolerance)
    assert np.all(gradient[at_lower] >= -tolerance)
    assert np.all(gradient[at_upper] <= tolerance)


def test_the_box_qp_gives_up_when_its_iterations_run_out():
    hessian = np.eye(3)
    linear = np.array([5.0, -5.0, 5.0])  # every bound is met on the way
    lower, upper = np.zeros(3), np.ones(3)
    assert box_qp(hessian, linear, lower, upper, np.full(3, 0.5), 1) is None
    np.testing.assert_array_equal(box_qp(hessian, linear, lower, upper, np.full(3, 0.5), 20),
                                  [0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- warm starts

def test_adapted_thresholds_split_the_widest_gap_and_drop_the_most_crowded():
    play, deadzone = adapted_thresholds([0.0, 0.2, 0.5], [-0.5, 0.0, 0.4], 3, 2)
    np.testing.assert_allclose(play, [0.0, 0.2, 0.35, 0.5])  # the widest play is kept
    np.testing.assert_allclose(deadzone, [-0.5, -0.25, 0.0, 0.4, 0.7])  # out to the edge 1
    play, deadzone = adapted_thresholds([0.0, 0.2, 0.5, 0.55], [-0.5, -0.3, 0.0, 0.4], 2, 1)
    np.testing.assert_allclose(play, [0.0, 0.2, 0.5])
    np.testing.assert_allclose(deadzone, [-0.3, 0.0, 0.4])
    np.testing.assert_allclose(adapted_thresholds([0.0, 0.3], [0.0], 1, 1)[1], [-0.5, 0.0, 0.5])
    assert adapted_thresholds([0.0], [0.0], 1, 0) is None  # one play: no gap to split
    same = adapted_thresholds([0.0, 0.1, 0.6], [-0.2, 0.0, 0.3], 2, 1)
    np.testing.assert_array_equal(same[0], [0.0, 0.1, 0.6])
    np.testing.assert_array_equal(same[1], [-0.2, 0.0, 0.3])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 0.95), min_size=0, max_size=8, unique=True),
       st.lists(st.floats(0.01, 1.5), min_size=0, max_size=5, unique=True),
       st.integers(1, 10), st.integers(0, 6))
def test_adapted_thresholds_are_ordered_and_of_the_orders_asked(plays, sides, N, L):
    play = np.concatenate([[0.0], np.sort(plays)])
    upper = np.sort(sides)
    deadzone = np.concatenate([-upper[::-1] * 0.7, [0.0], upper])
    adapted = adapted_thresholds(play, deadzone, N, L)
    if play.size == 1:
        assert adapted is None
        return
    new_play, new_deadzone = adapted
    assert new_play.size == N + 1 and new_deadzone.size == 2 * L + 1
    assert new_play[0] == 0.0 and np.all(np.diff(new_play) > 0)
    assert new_deadzone[L] == 0.0 and np.all(np.diff(new_deadzone) > 0)
    if N + 1 >= play.size:  # plays added inside: the widest play stays, it forgets as soon
        assert new_play[-1] == play[-1]
    assert set(play) <= set(new_play) or N + 1 < play.size


def piezo_like_log(n=4000, seed=3):
    t = np.arange(n) * 5e-3
    current = 1.8 * smooth_signal(n, seed)
    displacement = non_uniform_truth().predict(current)
    displacement = displacement + np.random.default_rng(seed).normal(
        scale=0.002 * np.ptp(displacement), size=n)
    return t, current, displacement


def test_a_warm_start_is_a_start_of_the_search_and_never_worsens_it():
    t, current, displacement = piezo_like_log()
    common = IdentificationSettings(play_order=3, deadzone_order=2, warmup_s=0.5,
                                    threshold_method="optimize", threshold_evaluations=40,
                                    refine_starts=1, max_iterations=30)
    cold = identify(t, current, displacement, common)
    neighbour = identify(t, current, displacement, replace(common, deadzone_order=1))
    inverse = neighbour.model.deadzone.inverse()
    warm = identify(t, current, displacement, common,
                    warm_starts=((neighbour.model.play.thresholds, inverse.thresholds),))
    # one more start evaluated, the best of all three kept
    assert warm.threshold_search.start_rms <= cold.threshold_search.start_rms
    assert warm.threshold_search.evaluations == cold.threshold_search.evaluations
    # a warm start from this very model's thresholds starts the search where the cold one
    # ended (its QP cost at those thresholds, no worse than the best the search found)
    again = identify(t, current, displacement, common, warm_starts=(
        (cold.model.play.thresholds, cold.model.deadzone.inverse().thresholds),))
    assert again.threshold_search.start_rms <= cold.threshold_search.start_rms
    # the other methods ignore warm starts
    uniform = replace(common, threshold_method="uniform")
    plain = identify(t, current, displacement, uniform)
    ignored = identify(t, current, displacement, uniform,
                       warm_starts=((neighbour.model.play.thresholds, inverse.thresholds),))
    np.testing.assert_array_equal(plain.model.play.weights, ignored.model.play.weights)


# --------------------------------------------------------------------------- early rejection

def staged_selection(workers, bound=None, monkeypatch=None):
    t, current, displacement, cut = small_mpim_log()
    if bound is not None:
        monkeypatch.setattr(validation, "SCREEN_IMPROVEMENT_BOUND", bound)
    base = IdentificationSettings(input_offset=0.0, warmup_s=0.5, refine_starts=1,
                                  max_iterations=40, threshold_method="optimize",
                                  threshold_evaluations=30)
    stages = []
    selection = select_orders(
        (t[:cut], current[:cut], displacement[:cut]),
        SplitValidation(t, current, displacement, cut, "log", 0.7), base, range(1, 5),
        range(3), penalty=0.01, workers=workers,
        progress=lambda stage, done, total: stages.append((stage, done, total)))
    return selection, base, stages


def test_early_rejection_screens_only_candidates_whose_bound_cannot_win():
    selection, base, stages = staged_selection(workers=1)
    chosen = selection.candidates[selection.chosen]
    assert (chosen.play_order, chosen.deadzone_order) == (2, 1)
    assert not chosen.screened
    screened = [c for c in selection.candidates if c.screened]
    optimized = [c for c in selection.candidates if not c.screened]
    assert screened and len(optimized) >= OPTIMIZE_LAG + 1  # decided on no result: all run
    assert chosen.score == min(c.score for c in optimized)
    for candidate in screened:  # the rule: the bound of every screened one is no better
        parameters = replace(base, play_order=candidate.play_order,
                             deadzone_order=candidate.deadzone_order).parameter_count
        bound = order_score(SCREEN_IMPROVEMENT_BOUND * candidate.validation_nrmse_percent,
                            parameters, 0.01)
        assert bound >= chosen.score
        # its row is its uniform-threshold fit, with that fit's parameter count
        assert candidate.parameters == parameters - candidate.play_order - \
            2 * candidate.deadzone_order
        assert candidate.to_dict()["screened"] is True
    assert "screened" not in chosen.to_dict()
    assert selection.table().count("(screened") == len(screened)
    assert stages[0] == ("screening orders", 0, 12) and stages[-1] == ("orders", 12, 12)


def test_without_early_rejection_the_same_orders_are_chosen(monkeypatch):
    staged, _, _ = staged_selection(workers=1)
    # a bound of 0 optimizes every candidate
    exhaustive, _, _ = staged_selection(workers=1, bound=0.0, monkeypatch=monkeypatch)
    assert not any(c.screened for c in exhaustive.candidates)
    def pick(selection):
        chosen = selection.candidates[selection.chosen]
        return chosen.play_order, chosen.deadzone_order

    assert pick(staged) == pick(exhaustive) == (2, 1)
    assert staged.candidates[staged.chosen].score <= \
        1.01 * exhaustive.candidates[exhaustive.chosen].score


def test_the_staged_search_gives_the_same_table_on_any_number_of_workers():
    serial, _, _ = staged_selection(workers=1)
    parallel, _, _ = staged_selection(workers=3)
    assert serial.to_dict() == parallel.to_dict()
    np.testing.assert_array_equal(serial.result.model.play.thresholds,
                                  parallel.result.model.play.thresholds)
    np.testing.assert_array_equal(serial.validation.predicted, parallel.validation.predicted)


# --------------------------------------------------------------------------- the task

def test_a_candidate_task_pickles_and_gives_the_registered_jobs_outcome():
    t, current, displacement, cut = small_mpim_log()
    settings_ = IdentificationSettings(input_offset=0.0, warmup_s=0.5, refine_starts=1,
                                       max_iterations=40)
    job = OrderJob((t[:cut], current[:cut], displacement[:cut]),
                   SplitValidation(t, current, displacement, cut, "log", 0.7), settings_)
    task = pickle.loads(pickle.dumps(OrderTask(job, 2, 1, "uniform")))
    outcome = evaluate_order_candidate(task)
    key = -12345
    validation._JOBS[key] = job
    try:
        registered = evaluate_order_candidate(OrderTask(key, 2, 1, "uniform"))
    finally:
        del validation._JOBS[key]
    assert outcome.parameters == registered.parameters == 6
    np.testing.assert_array_equal(outcome.result.model.play.weights,
                                  registered.result.model.play.weights)
    assert outcome.validation.fit == registered.validation.fit
    short = replace(job, fit_log=(t[:200], current[:200], displacement[:200]))  # 75 fitted
    too_many = evaluate_order_candidate(OrderTask(short, 80, 3, "uniform"))
    assert too_many.result is None and "samples" in too_many.reason


# --------------------------------------------------------------------------- joint refinement

def test_the_joint_residuals_with_cached_plays_are_the_same_numbers():
    signal = smooth_signal(2000, seed=4)
    joint = JointLayout(3, 2, signal, slice(100, None, 3))
    theta = np.array([1.0, 0.8, 0.6, 0.5, 1.2, 0.9, 1.1, 0.7, 0.05])
    vector = joint.pack(theta, np.array([0.0, 0.15, 0.4, 0.7]),
                        np.array([-0.6, -0.2, 0.0, 0.3, 0.8]))
    target = np.sin(np.arange(joint.rows.indices(2000)[0], 2000, 3) / 50.0)
    cache = {}
    first, _ = joint.residuals(target, vector, want_jacobian=False, cache=cache)
    cached, cached_jacobian = joint.residuals(target, vector, want_jacobian=True, cache=cache)
    plain, plain_jacobian = joint.residuals(target, vector, want_jacobian=True)
    np.testing.assert_array_equal(first, plain)
    np.testing.assert_array_equal(cached, plain)
    np.testing.assert_array_equal(cached_jacobian, plain_jacobian)
    moved = vector.copy()
    moved[joint.slope_size] *= 1.1  # another r_1: the cache must not answer
    np.testing.assert_array_equal(joint.residuals(target, moved, True, cache=cache)[1],
                                  joint.residuals(target, moved, True)[1])


@pytest.mark.parametrize("sign_block", [0, 1, 2])
def test_the_increment_jacobian_is_the_reversed_cumulative_sum(sign_block):
    """d/d(increments) = reversed cumulative sums of d/d(thresholds) per block (upper side
    positive, lower side negative), computed column by column: the same bits as numpy's
    reversed cumsum."""
    signal = smooth_signal(1500, seed=sign_block)
    joint = JointLayout(4, 3, signal, slice(50, None, 2))
    theta = np.concatenate([np.linspace(1.0, 0.4, 5), np.full(6, 0.9), [0.0]])
    play = np.array([0.0, 0.1, 0.25, 0.45, 0.7])
    deadzone = np.array([-0.7, -0.4, -0.15, 0.0, 0.2, 0.5, 0.8])
    target = signal[50::2] * 0.9
    residuals, jacobian = joint.residuals(target, joint.pack(theta, play, deadzone))
    from msmatool.hysteresis.operators import play_bank_sensitivity_sampled
    from msmatool.hysteresis.output_error import SlopeLayout

    plays, derivatives = play_bank_sensitivity_sampled(joint.sampled, play)
    _, raw = SlopeLayout(4, 3, deadzone).residuals(plays, target, theta, True, derivatives)
    start = joint.slope_size
    blocks = ((start, 4, 1.0), (start + 4, 3, 1.0), (start + 7, 3, -1.0))
    first, count, sign = blocks[sign_block]
    expected = sign * np.cumsum(raw[:, first : first + count][:, ::-1], axis=1)[:, ::-1]
    np.testing.assert_array_equal(jacobian[:, first : first + count], expected)
