"""The family refinement's inner workings: the normal equations summed a group of rows at a time,
and the loss it refines under."""

from __future__ import annotations

import numpy as np
import pytest

from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.family_fit import FamilyLayout, KnotRows, identify_family
from msmatool.hysteresis.identify import IdentificationSettings
from msmatool.hysteresis.operators import play_bank_rows
from msmatool.hysteresis.output_error import Loss

PLAY_THRESHOLDS = np.array([0.0, 0.3, 0.6, 0.9])
KNOTS_C = np.array([20.0, 35.0, 50.0])


def _layout():
    return FamilyLayout(play_order=3, deadzone_order=1,
                        deadzone_thresholds=np.array([-0.8, 0.0, 0.9]), knots_c=KNOTS_C)


def _rows(seed=0, n=240):
    """Rows on each knot (θ = 0, and θ = 1 at the last) and strictly between knots, shuffled
    so that the groups are not in order."""
    rng = np.random.default_rng(seed)
    signal = np.cumsum(rng.normal(scale=0.1, size=n))
    plays = play_bank_rows(signal, PLAY_THRESHOLDS, slice(0, None))
    lower = rng.integers(0, 2, size=n)
    fraction = rng.uniform(0.05, 0.95, size=n)
    fraction[: n // 3] = 0.0
    fraction[n // 3 : n // 2] = 1.0
    order = rng.permutation(n)
    return plays[order], rng.normal(size=n), lower[order], fraction[order]


def _theta(layout, seed=1):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.5, 2.0, size=layout.size)
    theta[layout.knot_size - 1 :: layout.knot_size] = rng.normal(size=layout.knots_c.size)
    return theta


def _dense_jacobian(layout, rows, theta, step=1e-6):
    """d x̂ / d theta by central differences (x̂ = target - residual)."""
    columns = []
    for i in range(theta.size):
        shift = np.zeros(theta.size)
        shift[i] = step
        plus, _ = layout.residuals(rows, theta + shift, False)
        minus, _ = layout.residuals(rows, theta - shift, False)
        columns.append(-(plus - minus) / (2 * step))
    return np.column_stack(columns)


@pytest.mark.parametrize("loss", [Loss("l2"), Loss("huber", 0.4)])
@pytest.mark.parametrize("weighted", [False, True])
def test_the_grouped_normal_equations_are_the_dense_ones(loss, weighted):
    layout = _layout()
    plays, target, lower, fraction = _rows()
    row_scale = np.random.default_rng(2).uniform(0.5, 2.0, size=target.size) if weighted \
        else None
    rows = KnotRows.grouped(plays, target, lower, fraction, row_scale, KNOTS_C.size)
    # every kind of group is there: rows on each knot and rows between each pair
    assert {(knot, between) for _, _, knot, between in rows.groups} == {
        (0, False), (1, False), (2, False), (0, True), (1, True)}
    theta = _theta(layout)
    residuals, gradients = layout.residuals(rows, theta)
    cost, gram, gradient = rows.normal_equations(loss, residuals, gradients, layout.knot_size)

    jacobian = _dense_jacobian(layout, rows, theta)
    scale = np.ones(target.size) if row_scale is None else rows.row_scale
    dense_cost, dense_gram, dense_gradient = loss.normal_equations(
        residuals * scale, jacobian * scale[:, None])
    assert cost == pytest.approx(dense_cost, rel=1e-12)
    assert np.allclose(gram, dense_gram, rtol=1e-6, atol=1e-6 * np.abs(dense_gram).max())
    assert np.allclose(gradient, dense_gradient, rtol=1e-6,
                       atol=1e-6 * np.abs(dense_gradient).max())
    assert rows.normal_equations(loss, residuals, None, layout.knot_size) == (cost, None, None)


def test_grouping_the_rows_changes_no_residual():
    layout = _layout()
    plays, target, lower, fraction = _rows(seed=3)
    rows = KnotRows.grouped(plays, target, lower, fraction, None, KNOTS_C.size)
    theta = _theta(layout, seed=4)
    grouped, _ = layout.residuals(rows, theta, False)
    # the same rows in their own order, as one group each
    single = [layout.residuals(KnotRows(plays[k : k + 1], target[k : k + 1], lower[k : k + 1],
                                        fraction[k : k + 1], None, KNOTS_C.size, ()),
                               theta, False)[0][0] for k in range(target.size)]
    assert sorted(grouped.tolist()) == pytest.approx(sorted(single), rel=0, abs=0)


def _glitched_family_logs():
    """Logs at the three knots of a family whose loops move with temperature, one of them with
    glitches of 0.4 µm: larger than the sensor noise (0.005), far smaller than what one model
    of every temperature misses (the offsets alone move by 7)."""
    truth = MPIMFamily(
        temperatures_c=KNOTS_C, play_thresholds=PLAY_THRESHOLDS,
        play_weights=[[6.0, 2.0, 1.5, 1.0], [5.0, 2.2, 1.2, 0.8], [4.2, 2.5, 1.0, 0.6]],
        deadzone_thresholds=np.array([0.0]), deadzone_weights=[[1.0], [1.0], [1.0]],
        offsets=[10.0, 13.0, 17.0], input_offset=0.0)
    rng = np.random.default_rng(11)
    logs = []
    for index, temperature in enumerate(KNOTS_C):
        time = np.arange(3000) * 0.01
        current = (0.55 + 0.45 * np.cos(2 * np.pi * time / time[-1])) * np.sin(
            2 * np.pi * 0.7 * time + index)
        displacement = truth.predict(current, temperature) + rng.normal(scale=0.005,
                                                                        size=time.size)
        if index == 1:
            displacement[rng.choice(time.size, size=300, replace=False)] += 0.4
        logs.append((time, current, displacement))
    return truth, logs


def test_huber_refines_the_family_under_its_own_residuals_threshold():
    """The start's Huber threshold comes from one model of every temperature; refined under
    it, the glitches would count as squares. Re-estimated from the family's residuals, they
    are kept out of the 37 °C knot."""
    truth, logs = _glitched_family_logs()
    settings = dict(play_thresholds=tuple(PLAY_THRESHOLDS), deadzone_order=0,
                    input_offset=0.0, warmup_s=2.0)
    robust = identify_family(logs, list(KNOTS_C), KNOTS_C,
                             IdentificationSettings(loss="huber", **settings)).model
    squares = identify_family(logs, list(KNOTS_C), KNOTS_C,
                              IdentificationSettings(loss="l2", **settings)).model
    # the squares put a tenth of the glitches' 0.4 (300 of 3000 samples) into the offset
    assert abs(squares.offsets[1] - truth.offsets[1]) > 0.03
    assert abs(robust.offsets[1] - truth.offsets[1]) < 0.005
    assert np.allclose(robust.play_weights, truth.play_weights, rtol=0.01)
