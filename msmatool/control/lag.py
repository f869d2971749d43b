"""The actuator's first-order lag, sampled: x_k = d x_{k-1} + (1 - d) u_{k-1}, d = exp(-lambda* dt).

This is the exact discretization of P(s) = lambda*/(s + lambda*) for a zero-order-held input
(docs/design.md §5.3), the recursion the plant and the dynamics fit run over whole logs. It is
``scipy.signal.lfilter([0, 1 - d], [1, -d], u, zi=[x_0])`` computed with the same operations in
the same order, so it gives the same doubles (a test compares them); as a kernel it spares
``simulate``, ``replay``, ``tune`` and ``dynamics`` the import of scipy.signal, which pulls in
scipy.stats and took 1.4-1.8 s of a fresh process on a slow machine.
"""

from __future__ import annotations

import numpy as np

from msmatool.hysteresis._jit import kernel


def first_order_lag(driving, decay: float, start: float) -> np.ndarray:
    """The lag's output for ``x_0 = start`` driven by the zero-order-held ``driving``.

    Parameters
    ----------
    driving : (n,) array
        u_k, the lag's input (the static displacement), output units.
    decay : float
        d = exp(-lambda* dt), in [0, 1].
    start : float
        x_0, output units.

    Returns
    -------
    (n,) array
        x_k; NaN from a NaN input onwards, as lfilter gives.
    """
    driving = np.ascontiguousarray(driving, dtype=np.float64)
    out = np.empty(driving.size)
    _lag_into(driving, float(decay), float(start), out)
    return out


@kernel()
def _lag_into(driving, decay, start, out):
    # lfilter's transposed direct form II for b = (0, 1 - d), a = (1, -d): the output is the
    # state plus b_0 u_k, the next state is b_1 u_k - a_1 x_k
    gain = 1.0 - decay
    feedback = -decay
    state = start
    for k in range(driving.size):
        value = state + 0.0 * driving[k]
        out[k] = value
        state = driving[k] * gain - value * feedback
