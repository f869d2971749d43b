import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from msmatool.errors import ConfigError, DataError
from msmatool.formats.logs import extract_signals, read_table
from msmatool.hysteresis.identification import IdentificationSettings, identify
from msmatool.hysteresis.output_error import Loss, SlopeLayout
from msmatool.hysteresis.mpim import MPIM, PrandtlIshlinskii, Superposition
from msmatool.hysteresis.operators import play_bank


def reference_model(input_offset=0.2):
    return MPIM(
        play=PrandtlIshlinskii([0.0, 0.3, 0.6, 0.9, 1.2, 1.5], [30.0, 10.0, -5.0, 4.0, -8.0, 2.0]),
        deadzone=Superposition([-20.0, -9.0, -4.0, 0.0, 5.0, 11.0, 19.0],
                               [0.3, -0.2, 0.4, 1.2, -0.5, 0.3, -0.4]),
        offset=3.0,
        input_offset=input_offset,
    )


def excitation(n=20000, dt=1e-3, input_offset=0.2):
    t = np.arange(n) * dt
    current = (input_offset + 1.8 * np.sin(2 * np.pi * 1.3 * t) * np.exp(-t / 15)
               + 0.3 * np.sin(2 * np.pi * 3.1 * t))
    return t, current


@pytest.mark.parametrize("refine_starts", [1, 4])
def test_recovers_a_known_mpim_to_round_off(refine_starts):
    truth = reference_model()
    t, current = excitation()
    displacement = truth.predict(current)
    settings_ = IdentificationSettings(
        play_thresholds=tuple(truth.play.thresholds),
        deadzone_thresholds=tuple(truth.deadzone.inverse().thresholds),
        input_offset=truth.input_offset,
        refine_starts=refine_starts,
    )
    result = identify(t, current, displacement, settings_)
    assert result.fit.max_error_percent_of_range < 1e-3
    # the model is recovered up to the scale shared by p and w (w_0 is normalized to 1)
    ratio = result.model.play.weights / truth.play.weights
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)
    assert result.model.offset == pytest.approx(truth.offset, abs=1e-6)
    # the same model predicts a trajectory it never saw
    _, other = excitation(5000, input_offset=-0.3)
    np.testing.assert_allclose(result.model.predict(other), truth.predict(other), atol=1e-6)


def test_identification_is_deterministic():
    truth = reference_model()
    t, current = excitation(6000)
    noisy = truth.predict(current) + np.random.default_rng(3).normal(scale=0.5, size=t.size)
    a = identify(t, current, noisy)
    b = identify(t, current, noisy)
    np.testing.assert_array_equal(a.model.play.weights, b.model.play.weights)
    np.testing.assert_array_equal(a.model.deadzone.weights, b.model.deadzone.weights)


def test_refinement_improves_on_the_qp_and_reports_it():
    truth = reference_model()
    t, current = excitation(6000)
    noisy = truth.predict(current) + np.random.default_rng(4).normal(scale=0.2, size=t.size)
    qp_only = identify(t, current, noisy, IdentificationSettings(refine=False))
    refined = identify(t, current, noisy)
    assert qp_only.refinement is None
    assert qp_only.status == "optimal"
    assert refined.fit.rms_error <= qp_only.fit.rms_error
    assert refined.refinement.final_rms <= refined.refinement.initial_rms
    assert refined.fit_dict()["solver"] == "CLARABEL"


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 6), st.integers(0, 4))
def test_identified_model_is_always_invertible(seed, play_order, deadzone_order):
    """Whatever the data (here: a noisy, hysteresis-free trend), the constraints keep the model
    invertible."""
    rng = np.random.default_rng(seed)
    t = np.arange(800) * 0.01
    current = np.cumsum(rng.normal(size=t.size))
    trend = 20 * (current - current.mean()) / current.std()
    displacement = rng.normal(size=t.size) * 10 + trend
    settings_ = IdentificationSettings(play_order=play_order, deadzone_order=deadzone_order,
                                       warmup_s=0.0, refine_starts=2, max_iterations=30)
    result = identify(t, current, displacement, settings_)
    eps = settings_.epsilon
    model = result.model
    assert model.is_invertible()
    assert model.inverse().play.is_invertible() and model.inverse().deadzone.is_invertible()
    # slopes stay above the floor in normalized units
    input_scale = np.max(np.abs(current - model.input_offset))
    output_scale = 0.5 * np.ptp(displacement)
    assert np.all(model.play.partial_sums * input_scale / output_scale >= eps * (1 - 1e-9))
    probe = np.linspace(-60, 60, 50)
    np.testing.assert_allclose(model.predict(model.inverse().compensate(probe)), probe,
                               atol=1e-9 * 120)


def test_jacobian_matches_finite_differences_and_model():
    rng = np.random.default_rng(5)
    thresholds = np.array([0.0, 0.25, 0.5, 0.75])
    plays, _ = play_bank(np.sin(np.linspace(0, 20, 400)) * 1.1, thresholds)
    breaks = np.array([-0.6, -0.35, -0.1, 0.0, 0.2, 0.5, 0.7])
    slopes = SlopeLayout(3, 3, breaks)
    theta = np.concatenate([rng.uniform(0.5, 1.5, 4), rng.uniform(0.4, 2.0, 6), [0.05]])
    prediction, jac = slopes.predict_and_jacobian(plays, theta)
    for column in range(theta.size):
        step = np.zeros_like(theta)
        step[column] = 1e-6
        plus, _ = slopes.predict_and_jacobian(plays, theta + step, want_jacobian=False)
        minus, _ = slopes.predict_and_jacobian(plays, theta - step, want_jacobian=False)
        np.testing.assert_allclose(jac[:, column], (plus - minus) / 2e-6, atol=1e-6)
    play_weights, inverse_weights, sigma = slopes.to_weights(theta)
    model = MPIM(PrandtlIshlinskii(thresholds, play_weights),
                 Superposition(breaks, inverse_weights).inverse(), offset=sigma)
    centred = np.sin(np.linspace(0, 20, 400)) * 1.1
    np.testing.assert_allclose(model.predict(centred), prediction, atol=1e-12)


def test_constant_input_is_an_error():
    t = np.arange(100) * 0.01
    with pytest.raises(DataError, match="the input is constant"):
        identify(t, np.ones(100), np.sin(t))


def test_too_few_samples_is_an_error():
    t = np.arange(10) * 0.01
    with pytest.raises(DataError, match="fewer than the 14 needed for 13 parameters"):
        identify(t, np.sin(t * 50), np.sin(t * 50), IdentificationSettings(warmup_s=0.0))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(play_thresholds=(0.1, 0.5)), "play thresholds must start at 0"),
        (dict(deadzone_thresholds=(-1.0, 0.5, 1.0)), "dead-zone thresholds must be 2L\\+1"),
        (dict(epsilon=0.0), "epsilon must be in \\(0, 1\\)"),
        (dict(play_order=-1), "play_order must be an integer >= 0"),
        (dict(warmup_s=-1.0), "warmup must be >= 0 seconds"),
    ],
)
def test_settings_are_validated(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        IdentificationSettings(**kwargs)


def test_piezo_log_matches_the_published_model(piezo_dir):
    """Real measured data: N = 5, L = 3, metrics after the first second must at least match the
    data's authors' own 72-value model (nrmse 0.56 %, max error 2.25 % of range)."""
    table = read_table(str(piezo_dir / "Model_Vi_Do.dat"))
    log = extract_signals(table, {"input": "0", "output": "4"}, rate_hz=200.0)
    result = identify(log.time, log.values["input"], log.values["output"],
                      IdentificationSettings(play_order=5, deadzone_order=3, warmup_s=1.0))
    assert result.fit.samples == 8027 - 200
    assert result.fit.nrmse_percent <= 0.6
    assert result.fit.max_error_percent_of_range <= 2.5
    assert result.model.is_invertible()
    # the exported inverse still round-trips on the measured range
    desired = log.values["output"]
    np.testing.assert_allclose(result.model.predict(result.model.inverse().compensate(desired)),
                               desired, atol=1e-9 * np.ptp(desired))


def test_compiled_residuals_and_jacobian_match_the_numpy_reference():
    rng = np.random.default_rng(6)
    thresholds = np.array([0.0, 0.2, 0.45, 0.7, 0.9])
    plays, _ = play_bank(np.cumsum(rng.normal(size=3000)) * 0.05, thresholds)
    breaks = np.array([-0.7, -0.3, 0.0, 0.25, 0.6])
    slopes = SlopeLayout(4, 2, breaks)
    theta = np.concatenate([rng.uniform(0.5, 1.5, 5), rng.uniform(0.4, 2.0, 4), [0.1]])
    target = rng.normal(size=3000) * 0.3
    prediction, jac = slopes.predict_and_jacobian(plays, theta)
    residual = target - prediction
    compiled_residual, compiled_jac = slopes.residuals(plays, target, theta)
    np.testing.assert_allclose(compiled_residual, residual, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(compiled_jac, jac, rtol=1e-12, atol=1e-13)
    cost, gram, gradient = Loss("l2").normal_equations(compiled_residual, compiled_jac)
    assert cost == pytest.approx(residual @ residual, rel=1e-12)
    np.testing.assert_allclose(gram, jac.T @ jac, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(gradient, jac.T @ residual, rtol=1e-10, atol=1e-9)


def test_long_logs_are_fitted_on_a_subsample_but_scored_on_all():
    truth = reference_model()
    t, current = excitation(30000)
    displacement = truth.predict(current)
    settings_ = IdentificationSettings(
        play_thresholds=tuple(truth.play.thresholds),
        deadzone_thresholds=tuple(truth.deadzone.inverse().thresholds),
        input_offset=truth.input_offset, max_fit_samples=5000,
    )
    result = identify(t, current, displacement, settings_)
    assert result.refinement.samples <= 5000
    assert result.fit.samples == t.size - result.warmup_samples
    assert result.fit.max_error_percent_of_range < 1e-3


def test_a_falling_output_is_refused():
    truth = reference_model()
    t, current = excitation(4000)
    with pytest.raises(DataError, match="the output falls as the input rises"):
        identify(t, current, -truth.predict(current))


@pytest.mark.parametrize("signal, message", [
    ("current", "the current is not finite at sample 7"),
    ("displacement", "the displacement is not finite at sample 7"),
])
def test_non_finite_samples_are_refused(signal, message):
    t, current = excitation(1000)
    data = {"current": current, "displacement": reference_model().predict(current)}
    data[signal] = data[signal].copy()
    data[signal][7] = np.nan
    with pytest.raises(DataError, match=message):
        identify(t, data["current"], data["displacement"])


def test_input_offset_outside_the_input_range_is_refused():
    t, current = excitation(1000)
    with pytest.raises(ConfigError, match="lies outside the input's range"):
        identify(t, current, reference_model().predict(current),
                 IdentificationSettings(input_offset=1e3))


def test_unreached_deadzone_segments_copy_their_neighbour():
    truth = reference_model()
    t, current = excitation(6000)
    displacement = truth.predict(current)
    spread = np.ptp(displacement)
    far = (-3 * spread, -2 * spread, -0.1 * spread, 0.0, 0.1 * spread, 2 * spread, 3 * spread)
    result = identify(t, current, displacement, IdentificationSettings(deadzone_thresholds=far))
    assert any("no sample reaches beyond the dead-zone breakpoint" in w for w in result.warnings)
    inverse = result.model.deadzone.inverse()
    upper, lower = inverse.upper_slopes, inverse.lower_slopes
    assert upper[2] == pytest.approx(upper[1]) and upper[3] == pytest.approx(upper[1])
    assert lower[2] == pytest.approx(lower[1]) and lower[3] == pytest.approx(lower[1])


@pytest.mark.parametrize("kwargs, message", [
    (dict(refine_starts=2.5), "refine_starts must be an integer >= 1"),
    (dict(seed=-1), "seed must be an integer >= 0"),
    (dict(play_order=5.0), "play_order must be an integer >= 0"),
    (dict(play_thresholds=5), "play_thresholds must be a list of numbers"),
    (dict(play_thresholds=("a", "b")), "play_thresholds must be a list of numbers"),
    (dict(refine="yes"), "refine must be true or false"),
])
def test_settings_of_the_wrong_type_are_refused(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        IdentificationSettings(**kwargs)


def test_kernels_compile_where_numba_finds_no_writable_cache_folder(tmp_path):
    """A read-only install run by an account without a writable home: numba refuses
    cache=True at import; the kernels then cache in a per-user temporary folder instead."""
    import subprocess
    import sys

    script = (
        "import numba.core.caching as caching\n"
        "def refuse(self):\n"
        "    raise PermissionError('read-only')\n"
        "caching.InTreeCacheLocator.ensure_cache_path = refuse\n"
        "caching.UserWideCacheLocator.ensure_cache_path = refuse\n"
        "import numba, numpy as np\n"
        "from msmatool.hysteresis._jit import kernel\n"
        "@kernel(nogil=True)\n"
        "def twice(x):\n"
        "    return 2.0 * x\n"
        "assert twice(np.float64(1.5)) == 3.0\n"
        "assert numba.config.CACHE_DIR.endswith(str(__import__('os').getuid()))\n"
        "from msmatool.hysteresis.operators import play_bank\n"
        "print(play_bank(np.linspace(0, 1, 5), np.array([0.0, 0.25]))[0][-1])\n"
    )
    environment = {key: value for key, value in __import__("os").environ.items()
                   if key != "NUMBA_CACHE_DIR"}
    environment["TMPDIR"] = str(tmp_path)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=environment)
    assert done.returncode == 0, done.stderr
    assert any(tmp_path.glob("msmatool-numba-cache-*/**/*.nbi"))


def test_an_installed_msmatool_caches_its_kernels_outside_its_own_folder(tmp_path):
    """pip removes only the files it installed: cache files beside an installed package would
    outlive its uninstall, and the folder left behind would be imported (empty) in place of a
    later editable install. An installed msmatool caches in the user's cache folder; any other
    function keeps numba's usual place, beside its source."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import msmatool

    site = tmp_path / "venv" / "lib" / "site-packages"
    shutil.copytree(Path(msmatool.__file__).parent, site / "msmatool",
                    ignore=shutil.ignore_patterns("__pycache__"))
    users = tmp_path / "scripts"
    users.mkdir()
    (users / "own.py").write_text(
        "import numba\n"
        "@numba.njit(cache=True)\n"
        "def thrice(x):\n"
        "    return 3.0 * x\n")
    script = (
        "import sys\n"
        f"sys.path[:0] = [{str(site)!r}, {str(users)!r}]\n"
        "import numpy as np\n"
        "import msmatool\n"
        f"assert msmatool.__file__.startswith({str(site)!r}), msmatool.__file__\n"
        "from msmatool.hysteresis.operators import play_bank\n"
        "print(play_bank(np.linspace(0, 1, 5), np.array([0.0, 0.25]))[0][-1])\n"
        "import own\n"
        "assert own.thrice(2.0) == 6.0\n")
    environment = {key: value for key, value in os.environ.items()
                   if key not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    environment["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=environment, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert not list(site.rglob("*.nbi"))  # nothing left behind in the installed package
    cached = {path.parent.name.rsplit("_", 1)[0] for path in
              (tmp_path / "cache" / "numba").rglob("*.nbi")}
    assert cached == {"hysteresis"}  # operators.py's kernels, under their folder's name
    assert list((users / "__pycache__").glob("own.thrice-*.nbi"))  # the usual place


def test_msmatool_s_locator_declines_what_is_not_an_installed_msmatool():
    from msmatool.hysteresis._jit import InstalledPackageLocator, installed_in_site_packages

    assert installed_in_site_packages("/usr/lib/python3/dist-packages/msmatool/a.py")
    assert installed_in_site_packages("/x/venv/lib/python3.11/site-packages/msmatool/a.py")
    assert not installed_in_site_packages("/home/me/src/msmatool/msmatool/a.py")

    def outside():
        pass

    outside.__module__ = "someone_else"
    assert InstalledPackageLocator.from_function(
        outside, "/x/venv/lib/python3.11/site-packages/someone_else.py") is None
    outside.__module__ = "msmatool.hysteresis.operators"
    assert InstalledPackageLocator.from_function(outside, __file__) is None  # a checkout


def test_round_off_is_not_a_glitch():
    """Noise-free data from a known MPIM: residuals of 1e-13 of the range are not glitches."""
    from msmatool.hysteresis.identification import find_glitches

    t = np.arange(20000) * 1e-3
    measured = 350.0 + 350.0 * np.sin(2 * np.pi * 0.5 * t)
    rng = np.random.default_rng(4)
    predicted = measured + 1e-13 * 700.0 * rng.standard_normal(t.size)
    predicted[[100, 5000, 12000]] += 1e-11 * 700.0  # still round-off
    assert find_glitches(t, measured, predicted).count == 0
    predicted[7000] += 5.0  # a real glitch is still found
    assert find_glitches(t, measured, predicted).count >= 1


def test_hysteresis_identify_is_the_function_whatever_was_imported():
    """``from msmatool.hysteresis import identify`` is the function, also after the
    identification's modules were imported (the old module ``hysteresis/identify.py`` made it
    the module once imported); the old module path is gone."""
    import importlib

    import msmatool.hysteresis as hysteresis
    import msmatool.hysteresis.identification.entry_points as entry_points
    from msmatool.hysteresis import identify as imported

    assert imported is entry_points.identify is hysteresis.identify
    assert callable(hysteresis.identify)
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("msmatool.hysteresis.identify")
