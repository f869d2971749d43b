"""The family refinement's inner workings: the normal equations summed a group of rows at a time,
and the loss it refines under."""

from __future__ import annotations

import numpy as np
import pytest

from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.family_fit import identify_family
from msmatool.hysteresis.family_knots import FamilyLayout, KnotRows
from msmatool.hysteresis.identification import IdentificationSettings
from msmatool.hysteresis.operators import play_bank_rows
from msmatool.hysteresis.output_error import Loss
from msmatool.warning_texts import warned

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


# -- what the family reports ---------------------------------------------------------------

from tests.test_multilog import _excitation, _known_family  # noqa: E402

KNOWN = dict(play_thresholds=(0.0, 0.3, 0.6, 0.9), deadzone_order=0, input_offset=0.0,
             warmup_s=2.0)


def _known_logs(lengths=(1500, 1500, 1500)):
    truth = _known_family()
    logs = []
    for seed, temperature, n in zip((6, 7, 8), truth.temperatures_c, lengths):
        time, current = _excitation(n=n, seed=seed)
        logs.append((time, current, truth.predict(current, temperature)))
    return truth, logs


def test_a_clean_family_says_nothing_and_counts_each_knots_rows():
    truth, logs = _known_logs(lengths=(1500, 1200, 900))
    result = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                             IdentificationSettings(**KNOWN))
    # the start is screened, not polished: it says nothing of not having converged
    assert result.warnings == ()
    assert result.refinement.iterations <= 3 and result.converged
    # each log at one knot's temperature: each knot's share is its log's fitted rows
    warmup = int(round(2.0 / 0.01))
    assert result.knot_samples.tolist() == [1500 - warmup, 1200 - warmup, 900 - warmup]


@pytest.mark.parametrize("method, polished", [("uniform", False), ("optimize", True)])
def test_a_start_is_polished_only_where_candidates_are_ranked(method, polished):
    """Under optimize the search's candidates are ranked by their refined fit, so they are
    polished even for a start; otherwise the start is screened only."""
    from msmatool.hysteresis.identification import fit_with_problem

    _, logs = _known_logs()
    outcome = fit_with_problem(logs, IdentificationSettings(
        play_order=3, deadzone_order=0, input_offset=0.0, warmup_s=2.0,
        threshold_method=method, threshold_evaluations=30), None, polish=False)
    assert outcome.result is None and outcome.start is not None
    assert outcome.problem.polish is polished


def test_a_constant_log_outside_the_knots_is_counted_sample_by_sample():
    truth, logs = _known_logs()
    result = identify_family(logs, [20.0, 35.0, 55.0], truth.temperatures_c,
                             IdentificationSettings(**KNOWN))
    assert result.warnings == (warned("outside_knots", "1500 sample(s) lie outside the knots "
                                      "20 to 50 °C, where the family is held at the nearest "
                                      "knot"),)


def test_the_logs_and_the_lag_speak_for_the_family_the_start_for_itself():
    truth, logs = _known_logs()
    slow = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                           IdentificationSettings(bandwidth_per_s=0.3, **KNOWN))
    # the slow lag is the logs' and the family's, not the start's
    assert [warning for warning in slow.warnings if "is slow against the sampling" in warning]
    assert not [warning for warning in slow.warnings if "is slow" in warning
                and warning.startswith("the single model")]
    # slopes at their bound: the family's own knots, named with their temperatures
    steep = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                            IdentificationSettings(epsilon=0.45, **KNOWN))
    bounded = [warning for warning in steep.warnings if "sit at their bound" in warning]
    # (the plays' weights fall with temperature: the 50 °C knot's first one reaches ε)
    assert bounded == [warned("slopes_at_bound", "slope(s) P_0 at 50 °C sit at their bound "
                              "(epsilon = 0.45, normalized), where the characteristic is "
                              "nearly flat or steep and the compensator's gain reaches "
                              "1/epsilon of the nominal")]
    # a breakpoint no sample reaches is the start's, and the family shares it
    far = dict(KNOWN, deadzone_order=1, deadzone_thresholds=(-1000.0, 0.0, 1000.0))
    unreached = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                                IdentificationSettings(**far))
    assert [warning for warning in unreached.warnings if warning.startswith(
        "the single model fitted to all the logs first (the family's start): no sample "
        "reaches beyond the dead-zone breakpoint(s)")]


def test_a_huber_refinement_stopped_early_is_said():
    truth, logs = _glitched_family_logs()
    result = identify_family(logs, list(KNOTS_C), KNOTS_C, IdentificationSettings(
        loss="huber", max_iterations=4, play_thresholds=tuple(PLAY_THRESHOLDS),
        deadzone_order=0, input_offset=0.0, warmup_s=2.0))
    assert not result.converged and result.iterations > 4
    assert warned("refinement_stopped", "the family refinement stopped at max_iterations = 4 "
                  "before converging") in result.warnings


def test_a_single_huber_refinement_stopped_early_is_said(monkeypatch):
    """The rounds refined again under a re-estimated threshold count in the refinement's
    iterations, and the last one's convergence is the refinement's."""
    import msmatool.hysteresis.identification.refinement as refinement
    from msmatool.hysteresis.identification import identify

    _, logs = _glitched_family_logs()
    settings = IdentificationSettings(loss="huber", play_thresholds=tuple(PLAY_THRESHOLDS),
                                      deadzone_order=0, input_offset=0.0, warmup_s=2.0)
    plain = identify(*logs[1], settings)
    assert plain.refinement.converged and not plain.warnings
    real = refinement.rescale_huber

    def stopped(*arguments):
        theta, loss, iterations, _ = real(*arguments)
        return theta, loss, iterations + 5, False

    monkeypatch.setattr(refinement, "rescale_huber", stopped)
    result = identify(*logs[1], settings)
    assert result.refinement.iterations == plain.refinement.iterations + 5
    assert not result.refinement.converged
    assert result.warnings == (warned("refinement_stopped", "the refinement stopped at "
                                      "max_iterations = 200 before converging"),)


def test_the_searched_lag_is_the_families_own_with_its_smoothness_and_progress():
    from msmatool.hysteresis.lagged import through_lag

    truth, logs = _known_logs()
    lagged = [(time, current, through_lag(time, displacement, 40.0))
              for time, current, displacement in logs]
    stages = []
    settings = IdentificationSettings(bandwidth_per_s="auto", **KNOWN)
    result = identify_family(lagged, list(truth.temperatures_c), truth.temperatures_c,
                             settings, smoothness=0.5,
                             progress=lambda stage, done, total: stages.append(stage))
    assert result.settings.bandwidth_per_s == pytest.approx(40.0, rel=0.01)
    assert set(stages) == {"lag bandwidth"}
    again = identify_family(lagged, list(truth.temperatures_c), truth.temperatures_c,
                            IdentificationSettings(
                                bandwidth_per_s=result.settings.bandwidth_per_s, **KNOWN),
                            smoothness=0.5)
    assert np.array_equal(np.array(result.model.play_weights),
                          np.array(again.model.play_weights))
    # logs with no lag: the search says so, in the family's warnings
    static = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                             settings)
    assert [warning for warning in static.warnings
            if "fit better without a lag" in warning or "at the edge" in warning]


def test_empty_logs_are_a_data_error():
    from msmatool.errors import DataError

    empty = (np.array([]), np.array([]), np.array([]))
    with pytest.raises(DataError, match="no sample at all: the logs are empty"):
        identify_family([empty, empty], [20.0, 35.0], [20.0, 35.0],
                        IdentificationSettings(**KNOWN))


def test_what_the_start_says_of_its_samples_reaches_the_family():
    truth, logs = _known_logs(lengths=(210, 210, 210))
    result = identify_family(logs, list(truth.temperatures_c), truth.temperatures_c,
                             IdentificationSettings(**KNOWN))
    assert "the single model fitted to all the logs first (the family's start): " + warned(
        "few_samples", "only 30 samples remain after the warm-ups for 5 parameters, so the "
        "model may not generalize (fewer or narrower plays forget sooner)") in result.warnings


def test_the_demo_family_does_not_warn_of_its_unpolished_start():
    from pathlib import Path

    from msmatool.workflows.inputs import LogSpec

    data = Path(__file__).resolve().parent.parent / "data"
    logs = []
    for temperature in (22, 37, 52):
        signals = LogSpec(str(data / f"msma_{temperature}c.csv"),
                          {"input": "current", "output": "displacement"}).read()
        logs.append((signals.time, signals.values["input"], signals.values["output"]))
    result = identify_family(logs, [22.0, 37.0, 52.0], (22.0, 37.0, 52.0))
    assert result.start.refinement is not None and not result.start.refinement.converged
    assert not [warning for warning in result.warnings if "max_iterations" in warning]


def test_a_start_is_fitted_at_a_given_lag():
    from msmatool.hysteresis.identification import fit_with_problem

    _, logs = _known_logs()
    with pytest.raises(ValueError, match="a start is fitted at a given lag"):
        fit_with_problem(logs, IdentificationSettings(bandwidth_per_s="auto", **KNOWN), None,
                         polish=False)
