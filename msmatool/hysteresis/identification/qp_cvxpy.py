"""(4.7) stated in cvxpy, the readable form of the QP (``qp_modeler = "cvxpy"``).

Clarabel solves it as it solves :mod:`~msmatool.hysteresis.identification.qp_clarabel`'s
statement: the same weights to round-off, at the cost of importing cvxpy (about 1 s).
"""

from __future__ import annotations

import threading
from warnings import catch_warnings, simplefilter

import numpy as np

from msmatool.errors import SolverError
from msmatool.hysteresis.identification.qp_base import LinearInParametersQP
from msmatool.hysteresis.output_error import gram_factor


class CvxpyQP(LinearInParametersQP):
    """Kuhnen's error model as a cvxpy problem built once and re-solved with new Gram factors:
    the readable statement of (4.7), ``qp_modeler = "cvxpy"``
    (:class:`~msmatool.hysteresis.identification.qp_clarabel.ClarabelQP` poses the same
    problem for Clarabel directly)."""

    def __init__(self, play_order, deadzone_order, epsilon):
        import cvxpy as cp

        self.cp = cp
        self._lock = threading.Lock()
        super().__init__(play_order, deadzone_order)
        n_play, L, size = self.n_play, self.order, self.size
        self.theta = cp.Variable(size)
        self.factor = cp.Parameter((size, size))
        p = self.theta[:n_play]
        w = self.theta[n_play : n_play + 2 * L + 1]
        lower_triangle = np.tril(np.ones((n_play, n_play)))
        slopes_up = np.tril(np.ones((L + 1, L + 1)))
        constraints = [
            lower_triangle @ p >= epsilon,
            lower_triangle @ p <= 1.0 / epsilon,
            w[L] == 1.0,
        ]
        if L > 0:
            upper = slopes_up @ w[L:]
            lower = slopes_up @ w[L::-1]
            constraints += [upper >= epsilon, upper <= 1 / epsilon]
            constraints += [lower >= epsilon, lower <= 1 / epsilon]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.factor @ self.theta)), constraints)

    def solve(self, gram):
        cp = self.cp
        with self._lock:  # one problem object is shared by every caller in the process
            self.factor.value = gram_factor(gram)
            try:
                with catch_warnings():
                    # cvxpy warns of an inaccurate solution; its status says so, and is checked
                    simplefilter("ignore", UserWarning)
                    self.problem.solve(solver=cp.CLARABEL)
            except cp.error.SolverError as exc:
                raise SolverError(f"the identification QP failed in Clarabel: {exc}") from None
            status = self.problem.status
            value = self.theta.value
            if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or value is None:
                raise SolverError(
                    f"the identification QP was not solved (Clarabel status: {status})"
                )
            value = np.array(value)
        return self._weights(value, status)
