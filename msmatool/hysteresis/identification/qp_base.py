"""The identification QP (4.7) on the Gram matrix of its regressors: the base of its solvers.

Kuhnen's linear-in-the-parameters error (4.6), e_k = p^T H[i]_k - w'^T S'(x_k - sigma) - q,
squared and averaged over the rows, is theta^T G theta in theta = (p, w', q) (the play
weights, the inverse dead-zone weights, the constant), G the Gram matrix of the regressors;
with w'_0 = 1 and the invertibility constraints eps <= S theta <= 1/eps (:func:`slope_rows`)
it is the convex QP (4.7). Three formulations solve the same problem, one module each:

- :mod:`~msmatool.hysteresis.identification.qp_clarabel` poses it for Clarabel directly (the
  fitted model's QP by default);
- :mod:`~msmatool.hysteresis.identification.qp_cvxpy` states it in cvxpy
  (``qp_modeler = "cvxpy"``);
- :mod:`~msmatool.hysteresis.identification.qp_slope_box` solves it exactly as a
  box-constrained QP in the slopes' coordinates (the threshold search's hundreds of solves).
"""

from __future__ import annotations

import numpy as np


def slope_rows(play_order, deadzone_order):
    """The rows S of the invertibility constraints eps <= S theta <= 1/eps on
    theta = (p, w', q): the partial sums P_i = p_0 + ... + p_i, then the slopes of the inverse
    dead zones outwards from d'_0, W'+_i = w'_0 + ... + w'_i and W'-_i = w'_0 + ... + w'_-i
    (i = 0..L; the rows i = 0 are w'_0, fixed at 1, as in the cvxpy statement)."""
    n_play, L = play_order + 1, deadzone_order
    size = n_play + 2 * L + 2
    rows = [np.concatenate([np.ones(i + 1), np.zeros(size - i - 1)]) for i in range(n_play)]
    if L > 0:
        for i in range(L + 1):
            row = np.zeros(size)
            row[n_play + L : n_play + L + i + 1] = 1.0  # w'_0 .. w'_i
            rows.append(row)
        for i in range(L + 1):
            row = np.zeros(size)
            row[n_play + L - i : n_play + L + 1] = 1.0  # w'_-i .. w'_0
            rows.append(row)
    return np.array(rows)


class LinearInParametersQP:
    """(4.7) for given orders: theta's layout and the solution's weights. Subclasses solve it.

    Attributes
    ----------
    n_play : int
        N + 1 play weights p, first in theta.
    order : int
        L: theta's 2L + 1 inverse dead-zone weights w'_{-L..L} follow the play weights.
    size : int
        N + 2L + 3 entries of theta, the constant q last.
    """

    def __init__(self, play_order, deadzone_order):
        self.n_play, self.order = play_order + 1, deadzone_order
        self.size = self.n_play + 2 * self.order + 2

    def solve(self, gram):
        """(play weights, inverse dead-zone weights with w'_0 = 1, constant, status) of the QP
        on the (size, size) Gram matrix ``gram``."""
        raise NotImplementedError

    def _weights(self, theta, status):
        """theta split as :meth:`solve` returns it."""
        play_weights = theta[: self.n_play]
        inverse_weights = theta[self.n_play : self.n_play + 2 * self.order + 1].copy()
        inverse_weights[self.order] = 1.0
        return play_weights, inverse_weights, float(theta[-1]), status
