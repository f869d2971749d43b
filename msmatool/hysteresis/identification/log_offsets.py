"""Per-log offsets (``offsets = per-log``): each log's offset fitted after the refinement.

A block coordinate descent of the joint problem: each log's offset (the location of its
residuals under the loss) and the slopes (Levenberg–Marquardt from the last) in turn, each
block lowering the cost, until the offsets settle.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from msmatool.hysteresis.output_error import Loss, bounded_levenberg_marquardt

#: reweighting steps of a log's Huber location (its offset under --loss huber)
_HUBER_LOCATION_STEPS = 100
#: most rounds of the per-log offsets' block coordinate descent after the refinement, and
#: the change of every offset (normalized) below which it stops
_OFFSET_ROUNDS = 50
_OFFSET_TOLERANCE = 1e-9


def log_locations(problem, residuals, loss: Loss):
    """Each log's offset of its fine rows' residuals (of a prepared problem) that minimizes
    the loss: the mean under least squares; under Huber's loss its location, by iteratively
    reweighted means (each step lowers the loss). A log's rows share their row scale, so it
    enters only through Huber's threshold."""
    logs = problem.log_of_fine_row
    scale = (np.ones(residuals.size) if problem.fine_row_scale is None
             else problem.fine_row_scale)
    counts = np.bincount(logs, minlength=len(problem.logs))
    location = np.bincount(logs, weights=residuals, minlength=len(problem.logs)) / counts
    if loss.kind == "l2" or not np.isfinite(loss.threshold):
        return location
    for _ in range(_HUBER_LOCATION_STEPS):
        distance = np.abs(scale * (residuals - location[logs]))
        weights = np.minimum(1.0, loss.threshold / np.maximum(distance, 1e-300))
        moved = (np.bincount(logs, weights=weights * residuals, minlength=len(problem.logs))
                 / np.bincount(logs, weights=weights, minlength=len(problem.logs)))
        converged = np.max(np.abs(moved - location)) < _OFFSET_TOLERANCE
        location = moved
        if converged:
            break
    return location


def polish_offsets(problem, fitted):
    """The fitted candidate
    (:class:`~msmatool.hysteresis.identification.refinement.FittedCandidate`) with its per-log
    offsets fitted, under ``offsets = per-log`` (else as it is): alternate each log's offset
    (the location of its residuals under the loss: their mean for least squares) and the
    slopes (Levenberg–Marquardt from the last) until the offsets settle; a block coordinate
    descent of the joint problem, each block lowering the cost."""
    if not problem.per_log_offsets or not problem.settings.refine:
        return fitted
    settings, slopes, theta = problem.settings, fitted.slopes, fitted.theta.copy()
    lower, upper = slopes.bounds(settings.epsilon)
    shifts = fitted.offset_shifts.copy()
    plays = fitted.fine.plays
    for _ in range(_OFFSET_ROUNDS):
        rows = problem.rows(plays, shifts=shifts)
        residuals, _ = slopes.residuals(plays, rows.target, theta, want_jacobian=False)
        means = log_locations(problem, residuals, fitted.loss)
        if np.max(np.abs(means - means.mean())) < _OFFSET_TOLERANCE:
            break
        shifts = shifts + means - means.mean()
        theta[-1] += means.mean()
        theta, _, _ = bounded_levenberg_marquardt(
            problem.rows(plays, shifts=shifts).objective(slopes, fitted.loss), theta,
            lower, upper, settings.max_iterations)
    return replace(fitted, theta=theta, offset_shifts=shifts,
                   fine=problem.rows(plays, shifts=shifts))
