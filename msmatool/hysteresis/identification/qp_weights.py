"""Stage 2 at given thresholds: the weights by the QP (4.7), and the threshold search's cost.

The QPs themselves are the ``qp_*`` modules'; here they are chosen (the fitted model's by
``qp_modeler``, the search's the exact box solver), built once per process for their orders,
and run on the Gram matrix of a
:class:`~msmatool.hysteresis.identification.prepared_problem.PreparedProblem`'s coarse rows,
sigma re-centred from the constant term.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from msmatool.errors import SolverError
from msmatool.hysteresis.identification.qp_clarabel import ClarabelQP
from msmatool.hysteresis.identification.qp_cvxpy import CvxpyQP
from msmatool.hysteresis.identification.qp_slope_box import SlopeBoxQP
from msmatool.hysteresis.operators import play_bank_sampled, qp_regressors
from msmatool.hysteresis.output_error import SlopeLayout

#: QP passes, sigma re-centred from the constant term after each (one when a refinement
#: fits sigma again)
QP_RECENTRING_PASSES = 2


@functools.lru_cache(maxsize=32)
def model_qp(play_order, deadzone_order, epsilon, modeler="clarabel"):
    """The fitted model's QP for these orders, by the modeler chosen, built once per process
    (its data enter only through the Gram matrix of each solve)."""
    if modeler == "cvxpy":
        return CvxpyQP(play_order, deadzone_order, epsilon)
    return ClarabelQP(play_order, deadzone_order, epsilon)


@functools.lru_cache(maxsize=32)
def threshold_search_qp(play_order, deadzone_order, epsilon):
    """The threshold search's QP for these orders (:class:`SlopeBoxQP`), built once per
    process."""
    return SlopeBoxQP(play_order, deadzone_order, epsilon)


def weights_by_qp(problem, play_thresholds, deadzone_thresholds, passes, stage_report=None,
                  fine=True):
    """Stage 2 at these thresholds on a prepared problem: the linear-in-the-parameters QP,
    sigma re-centred from its constant term. Returns (layout, theta, status, plays on the
    fine rows, plays on the coarse rows); with ``fine=False`` (the threshold search) only the
    coarse rows' plays are computed, and None stands for the fine ones."""
    settings, target = problem.settings, problem.coarse_target
    report = stage_report or (lambda stage, done, total: None)
    if fine:
        plays = play_bank_sampled(problem.fine_input, play_thresholds)
        coarse_plays = np.ascontiguousarray(plays[problem.coarse_in_fine])
    else:
        plays = None
        coarse_plays = play_bank_sampled(problem.coarse_input, play_thresholds)
    regressors = np.empty((target.size,
                           coarse_plays.shape[1] + deadzone_thresholds.size + 1))
    sigma = 0.0
    for recentring in range(passes):
        report("QP", recentring, passes)
        # the plays' and the constant's columns stay from the first pass (unless scaled)
        qp_regressors(coarse_plays, target, sigma, deadzone_thresholds, out=regressors,
                      plays_written=recentring > 0 and problem.coarse_row_scale is None)
        if problem.coarse_row_scale is not None:
            regressors *= problem.coarse_row_scale[:, None]
        gram = regressors.T @ regressors / target.size
        # the search's hundreds of solves go to the exact active-set solver (Clarabel if
        # it does not finish); the fitted model's QP to the chosen modeler
        solution = None if fine else problem.search_qp.solve(gram)
        if solution is None:
            solution = problem.qp.solve(gram)
        play_weights, inverse_weights, constant, status = solution
        sigma -= constant
    report("QP", passes, passes)
    layout = SlopeLayout(settings.play_order, settings.deadzone_order, deadzone_thresholds)
    theta = layout.from_lip(play_weights, inverse_weights, sigma).clip(*problem.slope_bounds)
    return layout, theta, status, plays, coarse_plays


def qp_rms(problem, play_thresholds, deadzone_thresholds) -> float:
    """The threshold search's cost on a prepared problem: the QP model's output-error rms on
    the coarse rows (infinite for an inadmissible candidate or a QP not solved to optimality)."""
    if not problem.admissible(play_thresholds):
        return np.inf
    try:
        layout, theta, status, _, coarse_plays = weights_by_qp(
            problem, play_thresholds, deadzone_thresholds, QP_RECENTRING_PASSES, fine=False)
    except SolverError:
        return np.inf  # this candidate is rejected; the search goes on
    if status != "optimal":
        return np.inf  # nor is a candidate whose QP was solved only inaccurately
    residuals, _ = layout.residuals(coarse_plays, problem.coarse_target, theta,
                                    want_jacobian=False)
    if problem.coarse_row_scale is not None:
        residuals = residuals * problem.coarse_row_scale
    # np.mean's sum and division without its dispatch (this runs at every evaluation)
    return math.sqrt(float(np.add.reduce(residuals**2)) / residuals.size)
