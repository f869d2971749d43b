"""Stages 3 and 4: the output-error refinement of a candidate, and the ``optimize`` search's.

3. minimize the output error (4.8), sum_k rho(x_k - Gamma[i]_k - sigma) with rho the square or
   Huber's (4.10), over the slope coordinates (4.9): the play slopes P_i, the inverse
   dead-zone slopes W'±_i and sigma, the breakpoints d' where they were put. The minimizer is
   the bounded Levenberg–Marquardt of :mod:`msmatool.hysteresis.output_error`, whose every
   step (4.11) is a box-constrained least-squares problem on the Gram matrix, so the
   invertibility constraints hold at every iterate. Several seeded starts are screened on the
   coarse rows and the best is polished on the fit rows; under Huber's loss the threshold is
   then re-estimated from the refined residuals (:func:`rescale_huber`);
4. with ``optimize``, the threshold search first (variable projection: every candidate's
   weights by the QP, :func:`~msmatool.hysteresis.identification.qp_weights.qp_rms`), then
   stage 3 from each search run's best and the same refinement over slopes and thresholds
   together (the thresholds' ordering is a box on their increments).
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import SolverError
from msmatool.hysteresis.identification.log_offsets import polish_offsets
from msmatool.hysteresis.identification.qp_weights import qp_rms, weights_by_qp
from msmatool.hysteresis.identification.result_types import RefinementReport, ThresholdSearch
from msmatool.hysteresis.operators import play_bank_sampled
from msmatool.hysteresis.output_error import (
    JointLayout, Loss, SlopeLayout, bounded_levenberg_marquardt, huber_loss, joint_objective,
)
from msmatool.hysteresis.thresholds import MINIMUM_GAP, search_thresholds
from msmatool.hysteresis.threads import search_workers

#: iterations every start gets before only the best one goes on
_SCREEN_ITERATIONS = 3
#: Nelder-Mead runs of the optimize search sharing its budget; the best of each is refined
_OPTIMIZE_RESTARTS = 3


@dataclass(frozen=True, eq=False)
class FittedCandidate:
    """One candidate's outcome inside an identification (normalized units): its slopes and
    theta at its thresholds, the fit rows at them (``fine``), the QP's status, the
    refinement's report, the loss, the joint refinement's (iterations, converged) and each
    log's offset shift (per-log offsets; zeros otherwise)."""

    slopes: SlopeLayout
    theta: np.ndarray
    play_thresholds: np.ndarray
    deadzone_thresholds: np.ndarray
    fine: tuple
    status: str
    refinement: Optional[RefinementReport]
    loss: Loss
    joint_run: tuple
    offset_shifts: np.ndarray


def fit_candidate(problem, play_thresholds, deadzone_thresholds,
                  stage_report) -> FittedCandidate:
    """Stages 2-4 from these thresholds on a prepared problem: QP, refinement, and under
    optimize the joint refinement of thresholds and slopes; then the per-log offsets."""
    settings = problem.settings
    slopes, theta, status, fine_plays, coarse_plays = weights_by_qp(
        problem, play_thresholds, deadzone_thresholds, problem.qp_passes, stage_report)
    lower, upper = slopes.bounds(settings.epsilon)
    coarse = problem.rows(coarse_plays, coarse=True)
    fine = problem.rows(fine_plays)
    theta, _ = slopes.hold_unreached(coarse.plays, theta)
    if settings.loss == "huber":
        loss = huber_loss(coarse.weighted_residuals(slopes, theta))
    else:
        loss = Loss("l2")
    refinement, joint_run = None, (0, True)
    if settings.refine:
        theta, refinement = refine_slopes(slopes, coarse, fine, theta, lower, upper, settings,
                                          loss, stage_report, problem.polish)
        if settings.loss == "huber" and problem.polish:
            theta, loss, more, converged = rescale_huber(
                lambda values: fine.weighted_residuals(slopes, values),
                lambda rescaled: fine.objective(slopes, rescaled), theta, lower, upper, loss,
                settings.max_iterations)
            residuals = fine.weighted_residuals(slopes, theta)
            refinement = replace(
                refinement, final_rms=float(np.sqrt(np.mean(residuals**2))),
                iterations=refinement.iterations + more,
                converged=refinement.converged if converged is None else converged)
        if problem.method == "optimize":
            slopes, theta, play_thresholds, deadzone_thresholds, fine, joint_run = \
                _refine_jointly(problem, slopes, theta, play_thresholds, deadzone_thresholds,
                                fine, loss, stage_report)
    fitted = FittedCandidate(slopes=slopes, theta=theta, play_thresholds=play_thresholds,
                             deadzone_thresholds=deadzone_thresholds, fine=fine, status=status,
                             refinement=refinement, loss=loss, joint_run=joint_run,
                             offset_shifts=np.zeros(len(problem.logs)))
    return polish_offsets(problem, fitted)


def _refine_jointly(problem, slopes, theta, play_thresholds, deadzone_thresholds, fine, loss,
                    stage_report):
    """Stage 4: thresholds and slopes refined together from the slopes refined at these
    thresholds, kept where they fit no worse. Returns (slopes, theta, play thresholds,
    dead-zone thresholds, fit rows, (iterations, converged) of the joint run)."""
    settings = problem.settings
    joint_run = (0, True)
    stage_report("joint refinement", 0, 1)
    joint = JointLayout(settings.play_order, settings.deadzone_order,
                        problem.logs[0].fitted_input, problem.logs[0].fine_rows,
                        sampled=problem.fine_input)
    joint_lower, joint_upper = joint.bounds(settings.epsilon, MINIMUM_GAP)
    start = np.clip(joint.pack(theta, play_thresholds, deadzone_thresholds),
                    joint_lower, joint_upper)
    evaluate = joint_objective(joint, fine.target, loss, problem.admissible,
                               row_scale=fine.row_scale)
    joint_theta = None
    if problem.admissible(joint.unpack(start)[1]):  # clipping can push r_N out
        joint_theta, iterations, converged = bounded_levenberg_marquardt(
            evaluate, start, joint_lower, joint_upper, settings.max_iterations)
        joint_run = (iterations, converged)
    # against the slopes refined at the searched thresholds themselves (``start``
    # may have been clipped to the increment bounds)
    if joint_theta is not None and evaluate(joint_theta, False)[0] <= \
            fine.objective(slopes, loss)(theta, False)[0]:
        theta, play_thresholds, deadzone_thresholds = joint.unpack(joint_theta)
        slopes = SlopeLayout(settings.play_order, settings.deadzone_order,
                             deadzone_thresholds)
        fine = problem.rows(play_bank_sampled(problem.fine_input, play_thresholds))
    stage_report("joint refinement", 1, 1)
    return slopes, theta, play_thresholds, deadzone_thresholds, fine, joint_run


def search_and_refine(problem):
    """Stage 1 under optimize on a prepared problem: the threshold search (variable
    projection on the QP), then stages 2-4 from each run's best, the best refined one kept.
    Returns (fitted candidate, ThresholdSearch)."""
    settings, report = problem.settings, problem.report
    # the Nelder-Mead runs are independent: side by side on the cores (threads: the QP's and
    # the play bank's kernels release the GIL), collected in run order
    with ThreadPoolExecutor(max_workers=search_workers(_OPTIMIZE_RESTARTS)) as pool:
        outcome = search_thresholds(
            functools.partial(qp_rms, problem), problem.starts, settings.play_order,
            settings.deadzone_order, settings.threshold_evaluations, settings.seed,
            lambda done, total: report("threshold search", done, total),
            restarts=_OPTIMIZE_RESTARTS, run_map=pool.map,
        )
    if not np.isfinite(outcome.start_cost):
        raise SolverError("the identification QP failed at the start thresholds")
    # the search ranks by the QP's error; every run's best is refined (the refinement can
    # reorder them) and the best refined one is kept. The refinements are independent: they
    # run side by side on the cores and are collected in the runs' order
    refined = []
    total = len(outcome.candidates)
    report("refining the best thresholds", 0, total)

    def refine(candidate):
        play_start, deadzone_start, _ = candidate
        return fit_candidate(problem, play_start, deadzone_start,
                             lambda stage, done, total: None)

    with ThreadPoolExecutor(max_workers=search_workers(total)) as pool:
        for index, fitted in enumerate(pool.map(refine, outcome.candidates), start=1):
            refined.append(fitted)
            report("refining the best thresholds", index, total)
    # compared under one loss (each Huber threshold was re-estimated on its own residuals)
    common = refined[0].loss
    fitted = min(refined, key=lambda candidate: candidate.fine.objective(
        candidate.slopes, common)(candidate.theta, False)[0])
    search = ThresholdSearch(outcome.evaluations, outcome.start_cost, outcome.cost,
                             *fitted.joint_run, candidates=total)
    return fitted, search


#: rounds of re-estimating Huber's threshold from the refined residuals
_HUBER_ROUNDS = 3


def rescale_huber(weighted_residuals, objective, theta, lower, upper, loss: Loss,
                  max_iterations: int):
    """Re-estimate Huber's threshold from the refined model's residuals and refine again, while
    it shrinks by more than 10 %: the QP's residuals, which set the first threshold, are
    widened by the very glitches the loss is meant to ignore.

    ``weighted_residuals(theta)`` gives the rows' weighted residuals, ``objective(loss)`` the
    refinement's objective under a loss (one model's slopes on its fit rows, or a family's
    knots, :mod:`msmatool.hysteresis.family_fit`). Returns (theta, loss, iterations, converged): the
    iterations of the rounds refined again, and whether the last of them converged (None
    when none was)."""
    iterations, converged = 0, None
    for _ in range(_HUBER_ROUNDS):
        rescaled = huber_loss(weighted_residuals(theta))
        if not rescaled.threshold < 0.9 * loss.threshold:
            break
        loss = rescaled
        theta, more, converged = bounded_levenberg_marquardt(objective(loss), theta, lower,
                                                             upper, max_iterations)
        iterations += more
    return theta, loss, iterations, converged


def refine_slopes(slopes, coarse, fine, theta_qp, lower, upper, settings, loss, report,
                  polish_best: bool = True):
    """Multi-start output-error refinement at fixed thresholds; returns (theta,
    RefinementReport).

    ``coarse`` and ``fine`` are
    :class:`~msmatool.hysteresis.identification.prepared_problem.FitRows`: the starts run on
    the coarse rows, the best is polished on the fine rows (the same arrays when the log is
    short). Without ``polish_best`` the best screened start is kept as it is (a start for a
    refinement that follows).
    """
    rng = np.random.default_rng(settings.seed)
    starts = [theta_qp]
    linear = theta_qp.copy()
    linear[slopes.n_play : -1] = 1.0
    starts.append(linear)
    while len(starts) < settings.refine_starts:
        perturbed = theta_qp.copy()
        perturbed[:-1] *= np.exp(rng.normal(scale=0.5, size=theta_qp.size - 1))
        starts.append(perturbed)
    starts = starts[: settings.refine_starts]
    on_coarse = coarse.objective(slopes, loss)
    on_fine = fine.objective(slopes, loss)

    def rms(residuals):
        return float(np.sqrt(np.mean(residuals**2)))

    polish = polish_best and fine.target.size != coarse.target.size
    total = len(starts) + (1 if polish else 0)

    def screen(start):
        theta, iterations, converged = bounded_levenberg_marquardt(
            on_coarse, start, lower, upper, min(_SCREEN_ITERATIONS, settings.max_iterations))
        return on_coarse(theta, False)[0], theta, iterations, converged

    # every start is screened for a few iterations on the coarse rows (two at a time: their
    # kernels release the GIL), and only the best goes on to convergence: on the fit rows when
    # the log is long, else on the same rows. The best is chosen in start order, so the result
    # does not depend on which thread finishes first.
    report("refinement", 0, total)
    with ThreadPoolExecutor(max_workers=2) as pool:
        outcomes = []
        for index, outcome in enumerate(pool.map(screen, starts), start=1):
            outcomes.append(outcome)
            report("refinement", index, total)
    best = min(range(len(outcomes)), key=lambda index: outcomes[index][0])
    _, theta, iterations, converged = outcomes[best]
    if polish:
        report("refinement", len(starts), total)
        theta, more, converged = bounded_levenberg_marquardt(
            on_fine, theta, lower, upper, settings.max_iterations)
        iterations += more
    elif not converged and polish_best:
        theta, more, converged = bounded_levenberg_marquardt(
            on_coarse, theta, lower, upper, settings.max_iterations - iterations)
        iterations += more
    report("refinement", total, total)
    # the weighted residuals on the fine rows give both the loss (on_fine's) and the rms
    qp_residuals = fine.weighted_residuals(slopes, theta_qp)
    residuals = fine.weighted_residuals(slopes, theta)
    kept_qp = loss.cost(residuals) > loss.cost(qp_residuals)
    if kept_qp:
        theta, iterations, residuals = theta_qp, 0, qp_residuals
    return theta, RefinementReport(
        starts=len(starts),
        samples=int(fine.target.size),
        iterations=iterations,
        initial_rms=rms(qp_residuals),
        final_rms=rms(residuals),
        converged=converged,
        kept_qp_solution=kept_qp,
    )
