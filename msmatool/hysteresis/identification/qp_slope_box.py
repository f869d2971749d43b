"""(4.7) in the slopes' coordinates (4.9), where its constraints are a box: the search's QP.

Solved exactly by a primal active-set method
(:func:`~msmatool.hysteresis.output_error.box_qp`), a few tens of microseconds a solve where
Clarabel's interior-point method takes half a millisecond.
"""

from __future__ import annotations

import numpy as np

from msmatool.hysteresis.identification.qp_base import LinearInParametersQP
from msmatool.hysteresis.output_error import box_qp

#: active-set iterations of :class:`SlopeBoxQP` per variable before it gives up (Clarabel
#: then solves the QP)
_BOX_QP_ITERATIONS_PER_VARIABLE = 6


class SlopeBoxQP(LinearInParametersQP):
    """(4.7) in the refinement's coordinates, solved exactly by a primal active-set method:
    the threshold search's QP (hundreds of solves per candidate, a few tens of microseconds
    each here against half a millisecond in Clarabel's interior-point method).

    With z = (P_0..P_N, W'+_1..W'+_L, W'-_1..W'-_L, q) the partial sums (the layout of
    :class:`~msmatool.hysteresis.output_error.SlopeLayout`, the constant q last), theta =
    (p, w', q) = M z + e is affine (p_j = P_j - P_{j-1}, w'_{±i} = W'±_i - W'±_{i-1} with
    W'±_0 = w'_0 = 1), so theta^T G theta = z^T M^T G M z + 2 e^T G M z + const and the
    constraints eps <= S theta <= 1/eps with w'_0 = 1 become the box eps <= z_i <= 1/eps on
    every slope (q free): a box-constrained convex QP of N + 2L + 2 variables, solved by
    :func:`~msmatool.hysteresis.output_error.box_qp` (no step along a direction the data
    leave undetermined, as a dead zone no sample reaches). Its objective is never above
    Clarabel's (which stops at its interior-point tolerance), and where the QP is strictly
    convex its weights are Clarabel's to 1e-5 of the largest (tested); along undetermined
    directions any value is optimal and the two may differ. :meth:`solve` returns None when
    the iteration does not finish within ``_BOX_QP_ITERATIONS_PER_VARIABLE`` x variables
    steps, and the search then asks Clarabel.
    """

    def __init__(self, play_order, deadzone_order, epsilon):
        super().__init__(play_order, deadzone_order)
        n_play, L, size = self.n_play, self.order, self.size  # theta = (p, w'_{-L..L}, q)
        variables = n_play + 2 * L + 1
        centre = n_play + L
        M = np.zeros((size, variables))
        e = np.zeros(size)
        for j in range(n_play):  # p_j = P_j - P_{j-1}
            M[j, j] = 1.0
            if j > 0:
                M[j, j - 1] = -1.0
        e[centre] = 1.0  # w'_0 = 1
        for side in (1, -1):
            first = n_play + (0 if side == 1 else L)  # z's W'+_1 or W'-_1
            for i in range(1, L + 1):  # w'_{side i} = W'_i - W'_{i-1}
                row = centre + side * i
                M[row, first + i - 1] = 1.0
                if i > 1:
                    M[row, first + i - 2] = -1.0
                else:
                    e[row] = -1.0
        M[size - 1, variables - 1] = 1.0  # q
        self._M, self._e = M, e
        self._lower = np.full(variables, epsilon)
        self._upper = np.full(variables, 1.0 / epsilon)
        self._lower[-1], self._upper[-1] = -np.inf, np.inf
        self._start = np.clip(np.ones(variables), self._lower, self._upper)
        self._start[-1] = 0.0

    def solve(self, gram):
        """(play weights, inverse weights, constant, "optimal") as
        :meth:`~msmatool.hysteresis.identification.qp_clarabel.ClarabelQP.solve`, or None if
        the active-set iteration did not finish."""
        gram = np.asarray(gram, dtype=np.float64)
        gram = 0.5 * (gram + gram.T)
        M, e = self._M, self._e
        hessian = M.T @ gram @ M
        linear = M.T @ (gram @ e)
        z = box_qp(hessian, linear, self._lower, self._upper, self._start,
                   _BOX_QP_ITERATIONS_PER_VARIABLE * linear.size)
        if z is None:
            return None
        return self._weights(M @ z + e, "optimal")
