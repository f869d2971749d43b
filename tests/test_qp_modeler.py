"""The identification QP posed for Clarabel directly (the default) against its readable cvxpy
statement (``qp_modeler = "cvxpy"``): the same weights, and cvxpy off identify's path."""

import subprocess
import sys

import numpy as np
import pytest

from msmatool.workflows.demo import demo_data_path
from msmatool.errors import ConfigError, SolverError
from msmatool.formats.logs import extract_signals, read_table
from msmatool.hysteresis.identification import IdentificationSettings, identify
from msmatool.hysteresis.identification.qp_clarabel import ClarabelQP
from msmatool.hysteresis.identification.qp_cvxpy import CvxpyQP
from tests.test_identify import excitation, reference_model

RELATIVE = 1e-7


def demo_log():
    log = extract_signals(read_table(str(demo_data_path("msma_openloop.csv"))),
                          {"input": "current", "output": "displacement"})
    return (log.time, log.values["input"], log.values["output"]), {}


def piezo_log(piezo_dir):
    log = extract_signals(read_table(str(piezo_dir / "Model_Vi_Do.dat")),
                          {"input": "0", "output": "4"}, rate_hz=200.0)
    return (log.time, log.values["input"], log.values["output"]), {"warmup_s": 1.0}


def known_mpim_log():
    """Noise-free data from a known MPIM, its thresholds given (tests/test_identify.py)."""
    truth = reference_model()
    t, current = excitation()
    return (t, current, truth.predict(current)), {
        "play_thresholds": tuple(truth.play.thresholds),
        "deadzone_thresholds": tuple(truth.deadzone.inverse().thresholds),
        "input_offset": truth.input_offset,
    }


@pytest.fixture(params=["demo", "piezo", "known MPIM"])
def log(request):
    """(signals, settings, how closely the refined weights agree)."""
    if request.param == "demo":
        return (*demo_log(), RELATIVE)
    if request.param == "piezo":
        return (*piezo_log(request.getfixturevalue("piezo_dir")), 1e-4)
    return (*known_mpim_log(), RELATIVE)


def assert_same_weights(a, b, relative):
    for name in ("play", "deadzone"):
        x, y = getattr(a, name).weights, getattr(b, name).weights
        assert np.max(np.abs(x - y)) <= relative * np.max(np.abs(y)), name
    assert abs(a.offset - b.offset) <= relative * max(abs(b.offset), 1.0)


def test_both_modelers_give_the_same_qp_weights(log):
    signals, options, _ = log
    results = {modeler: identify(*signals, IdentificationSettings(
        refine=False, qp_modeler=modeler, **options)) for modeler in ("clarabel", "cvxpy")}
    direct, stated = results["clarabel"], results["cvxpy"]
    assert direct.status == stated.status == "optimal"
    assert direct.fit_dict()["solver"] == stated.fit_dict()["solver"] == "CLARABEL"
    assert_same_weights(direct.model, stated.model, RELATIVE)


def test_both_modelers_give_the_same_refined_model(log):
    """The refinement starts from QP solutions equal to about 1e-12 and ends at the same fit;
    where the output error is flat along a direction of the slopes (the piezo log), its
    stopping rule (a relative decrease of the cost below 1e-9) fixes the weights only to about
    the square root of that, so they agree to 1e-4 there (1e-5 measured) and to round-off on
    the demo log and the known MPIM."""
    signals, options, refined_relative = log
    direct, stated = (identify(*signals, IdentificationSettings(qp_modeler=modeler, **options))
                      for modeler in ("clarabel", "cvxpy"))
    assert direct.fit.nrmse_percent == pytest.approx(stated.fit.nrmse_percent, rel=1e-6)
    output_range = np.ptp(signals[2])
    assert np.max(np.abs(direct.predicted - stated.predicted)) <= 1e-6 * output_range
    assert_same_weights(direct.model, stated.model, refined_relative)


def test_the_same_weights_for_every_order_on_one_gram_matrix():
    """Both statements of (4.7) on random Gram matrices of every small (N, L), constraints
    active or not: the same constraints (an interior-point solution lies within about 1e-6 of
    an active bound, so the agreement is that solver accuracy, not round-off)."""
    rng = np.random.default_rng(0)
    for N in range(0, 4):
        for L in range(0, 3):
            size = N + 2 * L + 3
            for trial in range(3):
                regressors = rng.normal(size=(400, size))
                gram = regressors.T @ regressors / 400
                direct = ClarabelQP(N, L, 1e-3).solve(gram)
                stated = CvxpyQP(N, L, 1e-3).solve(gram)
                assert direct[3] == stated[3]
                x, y = (np.concatenate([p, w, [c]]) for p, w, c, _ in (direct, stated))
                assert np.max(np.abs(x - y)) <= 1e-5 * np.max(np.abs(y)), (N, L, trial)
                assert x @ gram @ x == pytest.approx(y @ gram @ y, rel=1e-6)


def test_the_direct_qp_keeps_the_constraints():
    gram = np.diag([1.0, 1.0, 1.0, 1e-9, 1.0, 1.0])  # N = 1, L = 1
    gram[0, 1] = gram[1, 0] = 0.9
    play, inverse, _, status = ClarabelQP(1, 1, 1e-3).solve(gram)
    assert status == "optimal"
    assert inverse[1] == 1.0
    assert np.all(np.cumsum(play) >= 1e-3 - 1e-9)
    assert np.all(np.cumsum(inverse[1:]) >= 1e-3 - 1e-9)
    assert np.all(np.cumsum(inverse[1::-1]) >= 1e-3 - 1e-9)


def test_a_non_finite_gram_matrix_is_a_solver_error():
    gram = np.eye(6)
    gram[0, 0] = np.nan
    with pytest.raises(SolverError):
        ClarabelQP(1, 1, 1e-3).solve(gram)


def test_qp_modeler_is_validated_and_recorded():
    with pytest.raises(ConfigError, match="clarabel, cvxpy"):
        IdentificationSettings(qp_modeler="mosek")
    assert IdentificationSettings().to_dict()["qp_modeler"] == "clarabel"
    assert IdentificationSettings(qp_modeler="cvxpy").to_dict()["qp_modeler"] == "cvxpy"


def test_identify_does_not_import_cvxpy():
    script = (
        "import sys\n"
        "from msmatool.workflows.demo import demo_data_path\n"
        "from msmatool.formats.logs import extract_signals, read_table\n"
        "from msmatool.hysteresis.identification import identify\n"
        "log = extract_signals(read_table(str(demo_data_path('msma_openloop.csv'))),\n"
        "                      {'input': 'current', 'output': 'displacement'})\n"
        "identify(log.time, log.values['input'], log.values['output'])\n"
        "assert 'cvxpy' not in sys.modules, 'cvxpy was imported'\n"
    )
    subprocess.run([sys.executable, "-c", script], check=True)


def test_clarabel_s_matrices_are_scipy_s_compressed_columns():
    """The QP's own compressed-sparse-column matrices hold what scipy.sparse.csc_matrix holds
    (Clarabel reads data, indices, indptr and shape) and give the dense matrix back."""
    import numpy as np
    from scipy import sparse

    from msmatool.hysteresis.identification.qp_clarabel import CscMatrix

    rng = np.random.default_rng(3)
    for _ in range(100):
        dense = rng.standard_normal((rng.integers(1, 9), rng.integers(1, 9)))
        dense[rng.random(dense.shape) < 0.5] = 0.0
        ours, theirs = CscMatrix.from_dense(dense), sparse.csc_matrix(dense)
        np.testing.assert_array_equal(ours.data, theirs.data)
        np.testing.assert_array_equal(ours.indices, theirs.indices)
        np.testing.assert_array_equal(ours.indptr, theirs.indptr)
        assert ours.shape == theirs.shape and ours.nnz == theirs.nnz
        rebuilt = sparse.csc_matrix((ours.data, ours.indices, ours.indptr), shape=ours.shape)
        np.testing.assert_array_equal(rebuilt.toarray(), dense)
