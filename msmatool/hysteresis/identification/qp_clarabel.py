"""(4.7) posed for Clarabel directly, in its standard form, with its compressed-column matrices.

The fitted model's QP (``qp_modeler = "clarabel"``, the default), and the threshold search's
when its exact solver (:mod:`~msmatool.hysteresis.identification.qp_slope_box`) does not
finish.
"""

from __future__ import annotations

import threading

import numpy as np

from msmatool.errors import SolverError
from msmatool.hysteresis.identification.qp_base import LinearInParametersQP, slope_rows

#: Clarabel's statuses, as cvxpy names them (the names the fit block and the errors use)
_CLARABEL_STATUS = {
    "Solved": "optimal", "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded", "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "user_limit", "MaxTime": "user_limit",
}


class ClarabelQP(LinearInParametersQP):
    """(4.7) posed for Clarabel directly, in its standard form

        minimize 1/2 theta^T P theta + c^T theta   subject to   A theta + s = b,  s in K,

    with theta = (p, w', q), P = 2G (the objective theta^T G theta; the cvxpy statement writes
    it as ||R theta||^2 with R^T R = G, an eigendecomposition that Clarabel does not need and
    that costs more than the solve on the larger orders, where OpenBLAS threads it), c = 0; K
    is the zero cone of w'_0 = 1, then the nonnegative cone of eps <= S theta <= 1/eps (S from
    :func:`~msmatool.hysteresis.identification.qp_base.slope_rows`), as -S theta + s = -eps
    and S theta + s = 1/eps. A, b and the cones are built once; every solve is a new solver
    object, so callers on different threads need no lock (Clarabel releases the GIL while it
    solves).
    """

    def __init__(self, play_order, deadzone_order, epsilon):
        import clarabel

        self._clarabel = clarabel
        super().__init__(play_order, deadzone_order)
        n_play, L, size = self.n_play, self.order, self.size
        slopes = slope_rows(play_order, deadzone_order)
        normalization = np.zeros((1, size))
        normalization[0, n_play + L] = 1.0
        self._A = CscMatrix.from_dense(np.vstack([normalization, -slopes, slopes]))
        self._b = np.concatenate([[1.0], np.full(len(slopes), -epsilon),
                                  np.full(len(slopes), 1.0 / epsilon)])
        self._cones = [clarabel.ZeroConeT(1), clarabel.NonnegativeConeT(2 * len(slopes))]
        self._c = np.zeros(size)
        # P's pattern: the whole upper triangle, column by column (CSC); every thread fills
        # its own copy's values (Clarabel copies P when a solver is made)
        rows, columns = np.triu_indices(size)
        order = np.lexsort((rows, columns))
        self._upper = (rows[order], columns[order])
        self._indptr = np.concatenate([[0], np.cumsum(np.arange(1, size + 1))])
        self._local = threading.local()

    def _hessian(self, gram):
        """P = G + G^T (= 2G) as a CSC matrix of this thread."""
        P = getattr(self._local, "hessian", None)
        if P is None:
            P = self._local.hessian = CscMatrix(
                np.zeros(self._upper[0].size), self._upper[0], self._indptr,
                (self.size, self.size))
        gram = np.asarray(gram, dtype=np.float64)
        P.data[:] = (gram + gram.T)[self._upper]
        return P

    def solve(self, gram):
        clarabel = self._clarabel
        P = self._hessian(gram)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        try:
            solution = clarabel.DefaultSolver(P, self._c, self._A, self._b, self._cones,
                                              settings).solve()
        except Exception as exc:  # noqa: BLE001 - Clarabel raises plain exceptions on bad data
            raise SolverError(f"the identification QP failed in Clarabel: {exc}") from None
        name = str(solution.status)
        status = _CLARABEL_STATUS.get(name)
        value = None if solution.x is None else np.array(solution.x, dtype=np.float64)
        if status not in ("optimal", "optimal_inaccurate") or value is None or \
                value.shape != (self.size,) or not np.all(np.isfinite(value)):
            if status is None:  # NumericalError, InsufficientProgress, Unsolved, ...
                raise SolverError(f"the identification QP failed in Clarabel: status {name}")
            raise SolverError(
                f"the identification QP was not solved (Clarabel status: {status})")
        return self._weights(value, status)


class CscMatrix:
    """A compressed-sparse-column matrix as Clarabel reads one: its ``data``, ``indices``
    (row of each entry), ``indptr`` (where each column starts) and ``shape``, rows sorted and
    unique within each column. The two small matrices of :class:`ClarabelQP` need no more,
    and scipy.sparse's import (60-130 ms) stays off a fresh identify's path."""

    has_canonical_format = True

    def __init__(self, data, indices, indptr, shape):
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.shape = (int(shape[0]), int(shape[1]))
        if self.indptr.shape != (self.shape[1] + 1,) or self.indptr[-1] != self.data.size \
                or self.indices.shape != self.data.shape:
            raise ValueError("inconsistent compressed-sparse-column arrays")

    @property
    def nnz(self) -> int:
        return int(self.data.size)

    @classmethod
    def from_dense(cls, dense) -> "CscMatrix":
        """The nonzero entries of a dense (rows, columns) array, column by column."""
        dense = np.asarray(dense, dtype=np.float64)
        columns, rows = np.nonzero(dense.T)  # column-major order, rows ascending
        indptr = np.concatenate([[0], np.cumsum(np.bincount(columns,
                                                            minlength=dense.shape[1]))])
        return cls(dense[rows, columns], rows, indptr, dense.shape)
