"""export-c of a temperature family: the ``*_t`` C API compiles under the strictest flags and
matches :class:`MPIMFamily` (run, compensate, outside) and the family's controller (simulate,
replay) to 1e-9, at knots, between them and outside them (held ends).

The compiler tests skip where neither gcc nor cc is installed, except under ``CI=true``, where
a missing compiler fails them.
"""

import hashlib
import os
import re
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from msmatool.codegen.c import generate_c, generate_family_c
from msmatool.control.controller import ControllerGains
from msmatool.control.simulation import replay, simulate
from msmatool.workflows.demo import demo_data_path
from msmatool.formats.config import load_config, scenario_settings
from msmatool.errors import ModelError
from msmatool.formats.modelfile import SCHEMA, ModelDocument, read_model
from msmatool.hysteresis.family import MPIMFamily
from tests.cli_helpers import assert_data_error, assert_ok, invoke

COMPILER = shutil.which("gcc") or shutil.which("cc")
UNDER_CI = os.environ.get("CI", "").strip().lower() in {"1", "true", "yes"}
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
SAMPLES = 100_000
UNITS = {"input": "A", "output": "um"}
SHA = "5e" * 32

# Reads n pairs (value, temperature), or for the controller n triples (reference, measured
# position, temperature), and writes one double per sample. Each model mode also drives the
# struct's other half with unrelated values, so a forward run and a compensator that shared
# their play states would show; the controller runs beside a second instance.
HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "msma_model.h"

int main(int argc, char **argv)
{
    FILE *in, *out;
    long n, k;
    double x[3], y;
    msma_model_state model;
    msma_controller controller;
    msma_controller other;
    int width;
    if (argc != 5) {
        return 2;
    }
    width = strcmp(argv[1], "controller") == 0 ? 3 : 2;
    n = atol(argv[4]);
    in = fopen(argv[2], "rb");
    out = fopen(argv[3], "wb");
    if (!in || !out) {
        return 3;
    }
    msma_model_init(&model);
    for (k = 0; k < n; ++k) {
        if (fread(x, sizeof(double), (size_t)width, in) != (size_t)width) {
            return 4;
        }
        if (width == 3) {
            if (k == 0 && (msma_controller_init_t(&controller, x[1], x[2]) != 0
                           || msma_controller_init_t(&other, x[1], x[2] + 9.0) != 0)) {
                return 5;
            }
            y = msma_controller_step_t(&controller, x[0], x[1], x[2]);
            msma_controller_step_t(&other, x[0] + 50.0, x[1], x[2] + 9.0);
        } else if (strcmp(argv[1], "forward") == 0) {
            y = msma_forward_step_t(&model, x[0], x[1]);
            msma_inverse_step_t(&model, 300.0 + 100.0 * x[0], x[1] + 7.0);
        } else if (strcmp(argv[1], "inverse") == 0) {
            y = msma_inverse_step_t(&model, x[0], x[1]);
            msma_forward_step_t(&model, -x[0] / 200.0, x[1] - 7.0);
        } else {
            y = (double)msma_outside_knots(x[1]);
        }
        fwrite(&y, sizeof(double), 1, out);
    }
    fclose(in);
    fclose(out);
    return 0;
}
"""


def identified_family() -> MPIMFamily:
    """K = 3: the models identified from data/msma_22c.csv, msma_37c.csv and msma_52c.csv with
    ``--deadzone-order 0 --play-thresholds 0,0.3,0.6,0.9,1.2,1.5`` (weights to 4 decimals)."""
    return MPIMFamily(
        [22.0, 37.0, 52.0], [0.0, 0.3, 0.6, 0.9, 1.2, 1.5],
        [[18.7843, 48.1888, 29.3370, 19.9295, 26.4402, -69.8015],
         [16.5432, 42.4128, 25.7938, 17.5475, 23.2662, -61.4176],
         [14.2890, 36.5961, 22.2905, 15.2457, 19.9650, -53.0047]],
        [0.0], [[1.0], [1.0], [1.0]], [265.4585, 279.8052, 294.1481],
        input_offset=-0.0671)


def synthetic_family(temperatures) -> MPIMFamily:
    """K knots with three dead zones on each side, weights that move unevenly with the
    temperature (so the interpolation is exercised, not a uniform scaling) and an initial
    play state whose identity-play entry (1.5) the compensator must first move into the band
    of the next play (0.4 +- 0.3), as MPIMFamily.compensate does."""
    temperatures = np.asarray(temperatures, dtype=float)
    heat = (temperatures - temperatures[0]) / np.ptp(temperatures)  # 0 .. 1
    wobble = np.sin(3.0 * heat)
    play_weights = [[20.0 - 6 * h, 45.0 - 10 * h + 3 * s, 28.0 + 2 * s, 18.0 - 4 * h,
                     24.0 - 5 * h, -60.0 + 9 * h] for h, s in zip(heat, wobble)]
    deadzone_weights = [[0.12 + 0.05 * h, -0.18 + 0.04 * s, 0.25, 1.0 - 0.2 * h,
                         0.3 - 0.1 * s, -0.22 + 0.05 * h, 0.15] for h, s in zip(heat, wobble)]
    return MPIMFamily(temperatures, [0.0, 0.3, 0.6, 0.9, 1.2, 1.5], play_weights,
                      [-130.0, -75.0, -30.0, 0.0, 35.0, 80.0, 125.0], deadzone_weights,
                      265.0 + 29.0 * heat + 3.0 * wobble, input_offset=0.05,
                      initial_state=[1.5, 0.4, 0.3, 0.2, 0.1, 0.0])


def one_play_family() -> MPIMFamily:
    """K = 6 knots of the smallest model: the identity play alone and no dead zones (N = L = 0),
    the edge of every loop over plays and breakpoints."""
    temperatures = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    return MPIMFamily(temperatures, [0.0], [[95.0 + 8.0 * np.sin(t / 7.0)] for t in temperatures],
                      [0.0], [[1.0 + 0.1 * np.cos(t / 9.0)] for t in temperatures],
                      262.0 + temperatures / 3.0)


FAMILIES = {
    "K2": lambda: synthetic_family([20.0, 60.0]),
    "K3-identified": identified_family,
    "K4": lambda: synthetic_family([15.0, 30.0, 45.0, 60.0]),
    "K6-one-play": one_play_family,
}


@pytest.fixture(scope="module")
def compiler():
    if COMPILER is None:
        if UNDER_CI:
            pytest.fail("no C compiler (gcc or cc) on this machine, and under CI=true the C "
                        "parity tests must run")
        pytest.skip("no C compiler on this machine")
    return COMPILER


@pytest.fixture(scope="module", params=sorted(FAMILIES))
def exported(request, tmp_path_factory):
    family = FAMILIES[request.param]()
    folder = tmp_path_factory.mktemp(f"family-{request.param}")
    files = generate_family_c(family, UNITS, ControllerGains(), SHA)
    for name, text in files.items():
        (folder / name).write_text(text)
    return {"family": family, "dir": folder, "files": files}


def build(exported, folder, flags=()):
    source = exported["dir"]
    (folder / "harness.c").write_text(HARNESS)
    binary = folder / "harness"
    result = subprocess.run([COMPILER, *STRICT, "-O2", *flags, "-I", str(source),
                             str(source / "msma_model.c"), str(folder / "harness.c"), "-o",
                             str(binary), "-lm"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return binary


def run(binary, mode, *columns, folder):
    rows = np.ascontiguousarray(np.column_stack(columns), dtype=np.float64)
    (folder / "in.bin").write_bytes(rows.tobytes())
    subprocess.run([str(binary), mode, str(folder / "in.bin"), str(folder / "out.bin"),
                    str(rows.shape[0])], check=True)
    return np.frombuffer((folder / "out.bin").read_bytes(), dtype=np.float64)


def temperature_sweep(family, samples, seed):
    """Triangles from 12 °C below the first knot to 12 °C above the last, with noise, and
    every 997th sample exactly on a knot."""
    low, high = family.temperatures_c[0] - 12.0, family.temperatures_c[-1] + 12.0
    phase = np.arange(samples) / (samples / 3.0)
    triangle = 2.0 * np.abs(phase - np.floor(phase + 0.5))  # 0 .. 1
    rng = np.random.default_rng(seed)
    temperature = low + (high - low) * triangle + rng.normal(scale=0.3, size=samples)
    on_knot = np.arange(0, samples, 997)
    temperature[on_knot] = family.temperatures_c[np.arange(on_knot.size) % family.knots]
    return temperature


def currents(samples, seed):
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(scale=0.05, size=samples))
    return np.clip(1.6 * np.sin(np.arange(samples) / 700.0) + 0.3 * np.tanh(walk), -2, 2)


def test_the_sweep_covers_every_knot_interval_and_both_held_ends():
    family = synthetic_family([15.0, 30.0, 45.0, 60.0])
    temperature = temperature_sweep(family, SAMPLES, 0)
    knots = family.temperatures_c
    assert np.mean(temperature < knots[0]) > 0.05 and np.mean(temperature > knots[-1]) > 0.05
    for low, high in zip(knots[:-1], knots[1:]):
        assert np.mean((temperature > low) & (temperature < high)) > 0.05
    for knot in knots:
        assert np.sum(temperature == knot) > 10


def test_the_family_files_declare_the_t_api_and_carry_their_provenance(exported):
    header, source = exported["files"]["msma_model.h"], exported["files"]["msma_model.c"]
    family = exported["family"]
    for text in (header, source):
        assert SCHEMA in text
        assert SHA in text
        assert "generated by msmatool" in text.lower()
    for declaration in (
        "extern const msma_real msma_knot_temperatures_c[MSMA_KNOT_COUNT];",
        "void msma_model_init(msma_model_state *s);",
        "double msma_forward_step_t(msma_model_state *s, double current, double temperature_c);",
        "double msma_inverse_step_t(msma_model_state *s, double displacement, "
        "double temperature_c);",
        "int msma_outside_knots(double temperature_c);",
        "int msma_controller_init_t(msma_controller *c, double initial_position, "
        "double temperature_c);",
        "double msma_controller_step_t(msma_controller *c, double reference, double "
        "measured_position,\n                              double temperature_c);",
    ):
        assert declaration in header
    assert f"#define MSMA_KNOT_COUNT {family.knots} " in header
    # no temperature-free API for a family (it would need a temperature it does not have)
    assert re.search(r"msma_(forward_step|inverse_step|controller_step|controller_init)\(",
                     header + source) is None
    # the knot table, one weights row per knot marked with its temperature
    table = re.search(r"msma_knot_temperatures_c\[K\] = \{([^}]*)\};", source).group(1)
    assert [float(value) for value in table.split(",")] == family.temperatures_c.tolist()
    for temperature in family.temperatures_c:
        assert source.count(f"/* {temperature:g} degC */") == 2  # play and dead-zone rows
    # no heap, nothing beyond math.h, no global mutable state
    assert "malloc" not in source and "free(" not in source
    includes = [line for line in source.splitlines() if line.startswith("#include")]
    assert includes == ["#include <math.h>", '#include "msma_model.h"']
    globals_ = [line for line in source.splitlines()
                if re.match(r"(static |const |msma_real |double |int )", line) and "=" in line
                and "(" not in line]
    assert globals_ and all(line.startswith(("static const ", "const ")) for line in globals_)


@pytest.mark.heavy
@pytest.mark.parametrize("flags", [[], ["-DMSMA_FLOAT"]], ids=["double", "float"])
def test_compiles_warning_free(exported, compiler, tmp_path, flags):
    result = subprocess.run([compiler, *STRICT, *flags, "-c", str(exported["dir"] / "msma_model.c"),
                             "-o", str(tmp_path / "m.o")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""


@pytest.mark.heavy
def test_forward_and_inverse_match_the_family(exported, compiler, tmp_path):
    family = exported["family"]
    binary = build(exported, tmp_path)
    temperature = temperature_sweep(family, SAMPLES, 1)
    current = currents(SAMPLES, 2)
    expected = family.predict(current, temperature)
    np.testing.assert_allclose(run(binary, "forward", current, temperature, folder=tmp_path),
                               expected, rtol=0, atol=1e-9)
    # a desired trajectory the actuator can reach, plus sensor-like noise
    rng = np.random.default_rng(3)
    desired = family.predict(currents(SAMPLES, 4), temperature[::-1]) + rng.normal(
        scale=0.5, size=SAMPLES)
    compensated = run(binary, "inverse", desired, temperature, folder=tmp_path)
    np.testing.assert_allclose(compensated, family.compensate(desired, temperature)[0], rtol=0,
                               atol=1e-9)
    # and the C compensator is the family's inverse: driving it gives the desired trajectory
    np.testing.assert_allclose(family.predict(compensated, temperature), desired, rtol=0,
                               atol=1e-9 * np.ptp(desired))


@pytest.mark.heavy
def test_the_compensator_starts_from_the_initial_play_state(exported, compiler, tmp_path):
    # the trajectory a current starting at 0.8 makes from the family's initial state: the
    # compensator recovers that current only if it starts from the same state (the synthetic
    # families' identity-play entry, 1.5, is one the compensator must first move to 0.7)
    family = exported["family"]
    binary = build(exported, tmp_path)
    samples = 3000
    current = 0.8 + 0.4 * np.sin(np.arange(samples) / 60.0)
    temperature = temperature_sweep(family, samples, 12)
    desired = family.predict(current, temperature)
    compensated = run(binary, "inverse", desired, temperature, folder=tmp_path)
    np.testing.assert_allclose(compensated, family.compensate(desired, temperature)[0], rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(compensated, current, rtol=0, atol=1e-9)


@pytest.mark.heavy
def test_outside_knots_matches_the_family(exported, compiler, tmp_path):
    family = exported["family"]
    binary = build(exported, tmp_path)
    knots = family.temperatures_c
    temperature = np.concatenate([temperature_sweep(family, 5000, 5), knots,
                                  [np.nextafter(knots[0], -np.inf),
                                   np.nextafter(knots[-1], np.inf), -273.15, 1e6]])
    flags = run(binary, "outside", np.zeros(temperature.size), temperature, folder=tmp_path)
    np.testing.assert_array_equal(flags, family.outside(temperature).astype(float))
    assert 0 < flags.mean() < 1


@pytest.mark.heavy
def test_non_finite_samples_return_nan_and_leave_the_state_alone(exported, compiler, tmp_path):
    family = exported["family"]
    binary = build(exported, tmp_path)
    samples = 4000
    temperature = temperature_sweep(family, samples, 6)
    current = currents(samples, 7)
    bad_temperature = np.zeros(samples, dtype=bool)
    bad_temperature[[11, 500, 501, 2999]] = True
    bad_value = np.zeros(samples, dtype=bool)
    bad_value[[40, 1700, 3998]] = True
    fed_temperature = np.where(bad_temperature, [np.nan, np.inf, -np.inf, np.nan] * 1000,
                               temperature)
    fed_current = np.where(bad_value, [np.nan, np.inf, -np.inf, np.nan] * 1000, current)
    good = ~(bad_temperature | bad_value)
    forward = run(binary, "forward", fed_current, fed_temperature, folder=tmp_path)
    assert np.all(np.isnan(forward[~good]))
    np.testing.assert_allclose(forward[good], family.predict(current[good], temperature[good]),
                               rtol=0, atol=1e-9)
    desired = family.predict(currents(samples, 8), temperature)
    fed_desired = np.where(bad_value, np.nan, desired)
    inverse = run(binary, "inverse", fed_desired, fed_temperature, folder=tmp_path)
    assert np.all(np.isnan(inverse[~good]))
    np.testing.assert_allclose(inverse[good],
                               family.compensate(desired[good], temperature[good])[0], rtol=0,
                               atol=1e-9)


@pytest.mark.heavy
def test_single_precision_build_is_close(exported, compiler, tmp_path):
    family = exported["family"]
    binary = build(exported, tmp_path, ["-DMSMA_FLOAT"])
    temperature = temperature_sweep(family, SAMPLES, 9)
    current = currents(SAMPLES, 10)
    forward = family.predict(current, temperature)
    difference = np.abs(run(binary, "forward", current, temperature, folder=tmp_path) - forward)
    assert np.max(difference) <= 1e-3 * np.max(np.abs(forward))
    desired = family.predict(currents(SAMPLES, 11), temperature)
    inverse = family.compensate(desired, temperature)[0]
    difference = np.abs(run(binary, "inverse", desired, temperature, folder=tmp_path) - inverse)
    assert np.max(difference) <= 1e-3 * np.ptp(inverse)


def closed_loop_run(family, duration_s=50.0):
    """The sines scenario on the synthetic actuator (50 s: 100,000 steps), its temperature
    from 8 °C below the first knot up to 8 °C above the last and back, read with the sensor's
    noise."""
    knots = family.temperatures_c
    scenario = replace(scenario_settings(load_config(None, "sines")), duration_s=duration_s,
                       heating_start_s=0.2 * duration_s, heating_end_s=0.6 * duration_s,
                       cooling_end_s=duration_s,
                       room_temperature_c=knots[0] - 8.0, peak_temperature_c=knots[-1] + 8.0)
    return simulate(family, ControllerGains(), scenario)


@pytest.mark.heavy
def test_controller_matches_the_closed_loop_run(exported, compiler, tmp_path):
    family = exported["family"]
    columns = closed_loop_run(family).columns
    reference, position = columns["reference"], columns["position"]
    temperature = columns["temperature_measured"]
    assert reference.size == SAMPLES
    knots = family.temperatures_c
    assert temperature.min() < knots[0] < knots[-1] < temperature.max()
    binary = build(exported, tmp_path)
    currents_c = run(binary, "controller", reference, position, temperature, folder=tmp_path)
    assert np.max(np.abs(currents_c - columns["input"])) <= 1e-9


@pytest.mark.heavy
def test_controller_matches_replay_on_a_random_trajectory(exported, compiler, tmp_path):
    # a run the controller never closed: the errors are large and keep the adaptation and
    # the projection busy while the temperature wanders across and beyond the knots
    family = exported["family"]
    rng = np.random.default_rng(13)
    gains = ControllerGains()
    time = np.arange(SAMPLES) * gains.dt_s
    reference = 300 + 60 * np.sin(2 * np.pi * 0.7 * time) + np.cumsum(
        rng.normal(size=SAMPLES)) * 0.05
    position = reference + 5 * np.sin(2 * np.pi * 1.9 * time) + rng.normal(scale=0.5,
                                                                        size=SAMPLES)
    # starting between two knots: the estimates start at the family's model there
    temperature = np.roll(temperature_sweep(family, SAMPLES, 14), -(SAMPLES // 12))
    assert not np.isin(temperature[0], family.temperatures_c)
    assert family.temperatures_c[0] < temperature[0] < family.temperatures_c[-1]
    expected = replay(family, gains, time, reference, position,
                      temperature=temperature).columns["input"]
    binary = build(exported, tmp_path)
    currents_c = run(binary, "controller", reference, position, temperature, folder=tmp_path)
    assert np.max(np.abs(currents_c - expected)) <= 1e-9


@pytest.mark.heavy
def test_controller_skips_a_sample_without_a_temperature(exported, compiler, tmp_path):
    # a NaN or infinite temperature returns NaN and leaves the controller as it was: the run
    # equals a replay of the samples that had one
    family = exported["family"]
    columns = closed_loop_run(family, duration_s=5.0).columns
    reference, position = columns["reference"], columns["position"]
    temperature = columns["temperature_measured"].copy()
    missing = np.zeros(reference.size, dtype=bool)
    missing[[3, 700, 701, 702, 5000, 9999]] = True
    fed = temperature.copy()
    fed[missing] = [np.nan, np.inf, -np.inf, np.nan, np.nan, np.inf]
    binary = build(exported, tmp_path)
    currents_c = run(binary, "controller", reference, position, fed, folder=tmp_path)
    assert np.all(np.isnan(currents_c[missing]))
    kept = ~missing
    gains = ControllerGains()
    expected = replay(family, gains, np.arange(kept.sum()) * gains.dt_s, reference[kept],
                      position[kept], temperature=temperature[kept]).columns["input"]
    assert np.max(np.abs(currents_c[kept] - expected)) <= 1e-9


@pytest.mark.heavy
def test_controller_init_refuses_a_temperature_that_is_not_finite(exported, compiler,
                                                                   tmp_path):
    program = tmp_path / "init.c"
    program.write_text(r"""
#include <math.h>
#include <stdio.h>
#include "msma_model.h"

int main(void)
{
    msma_controller c;
    printf("%d %d %d %d\n", msma_controller_init_t(&c, 300.0, NAN),
           msma_controller_init_t(&c, 300.0, INFINITY),
           msma_controller_init_t(&c, 300.0, -INFINITY),
           msma_controller_init_t(&c, 300.0, msma_knot_temperatures_c[0] - 40.0));
    return 0;
}
""")
    binary = tmp_path / "init"
    result = subprocess.run([compiler, *STRICT, "-I", str(exported["dir"]),
                             str(exported["dir"] / "msma_model.c"), str(program), "-o",
                             str(binary), "-lm"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert subprocess.run([str(binary)], capture_output=True, text=True,
                          check=True).stdout == "-1 -1 -1 0\n"


@pytest.mark.heavy
def test_firmware_written_for_a_single_model_does_not_build_on_a_family(exported, compiler,
                                                                         tmp_path):
    # the untimed API does not exist for a family: code that calls it fails to build (no
    # silent evaluation at some default temperature)
    program = tmp_path / "untimed.c"
    program.write_text(r"""
#include "msma_model.h"

int main(void)
{
    msma_model_state s;
    msma_model_init(&s);
    return msma_forward_step(&s, 0.5) > 0.0;
}
""")
    result = subprocess.run([compiler, *STRICT, "-I", str(exported["dir"]),
                             str(exported["dir"] / "msma_model.c"), str(program), "-o",
                             str(tmp_path / "untimed"), "-lm"], capture_output=True, text=True)
    assert result.returncode != 0
    # gcc: "implicit declaration of function 'msma_forward_step'"; clang: "call to
    # undeclared function" (quotes as the locale has them)
    assert re.search(r"(implicit declaration of|undeclared) function .msma_forward_step\W",
                     result.stderr), result.stderr


@pytest.mark.heavy
def test_single_precision_controller_is_close(exported, compiler, tmp_path):
    family = exported["family"]
    columns = closed_loop_run(family).columns
    expected = columns["input"]
    binary = build(exported, tmp_path, ["-DMSMA_FLOAT"])
    currents_c = run(binary, "controller", columns["reference"], columns["position"],
                     columns["temperature_measured"], folder=tmp_path)
    # where e_F is within single-precision round-off of 0 either branch of the switching
    # term is right, and the two builds may take different ones for that sample
    ambiguous = np.abs(columns["e_F"]) < 1e-3
    assert ambiguous.mean() < 1e-2
    difference = np.abs(currents_c - expected)
    assert np.max(difference[~ambiguous]) <= 1e-3 * np.ptp(expected)
    assert np.median(difference) <= 1e-4 * np.ptp(expected)


def test_the_shared_controller_section_fails_loudly_without_its_marks(monkeypatch):
    from msmatool.codegen import c as codegen

    template = codegen.read_template(codegen.SOURCE_NAME)
    assert template.count(codegen.CONTROLLER_BEGIN) == template.count(codegen.CONTROLLER_END) == 1
    files = generate_family_c(identified_family(), UNITS, ControllerGains(), SHA)
    assert codegen.controller_functions() in files["msma_model.c"]
    monkeypatch.setattr(codegen, "read_template",
                        lambda name: template.replace(codegen.CONTROLLER_END, ""))
    with pytest.raises(RuntimeError) as caught:
        generate_family_c(identified_family(), UNITS, ControllerGains(), SHA)
    assert str(caught.value) == ("the C template msma_model.c.in has lost the marks around the "
                                 "controller's functions")


def test_a_single_models_files_have_no_t_api():
    family = synthetic_family([20.0, 60.0])
    document = ModelDocument(family.knot(1), dict(UNITS))
    files = generate_c(document, ControllerGains(), SHA)
    text = files["msma_model.h"] + files["msma_model.c"]
    assert "double msma_forward_step(msma_model_state *s, double current);" in text
    assert re.search(r"_(step|init)_t\b", text) is None
    assert "msma_knot" not in text and "temperature" not in text and "anchor" not in text


def test_each_generator_refuses_the_other_kind_of_model():
    family = identified_family()
    with pytest.raises(ModelError) as caught:
        generate_c(ModelDocument(family, dict(UNITS)), ControllerGains(), SHA)
    assert str(caught.value) == ("the single-model C needs one MPIM, got a temperature family "
                                 "of 3 knots (its C comes from generate_family_c)")
    with pytest.raises(ModelError) as caught:
        generate_family_c(family.knot(0), UNITS, ControllerGains(), SHA)
    assert str(caught.value) == "the family C needs a temperature family, got MPIM"


@pytest.fixture(scope="module")
def family_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("family-file") / "family.json"
    path.write_text(ModelDocument(synthetic_family([15.0, 30.0, 45.0, 60.0]),
                                  dict(UNITS)).to_json())
    return path


def test_cli_writes_the_family_c(family_file, tmp_path):
    out = tmp_path / "c"
    result = invoke("export-c", family_file, "-o", out)
    assert_ok(result)
    assert result.stdout == ""
    sha = hashlib.sha256(family_file.read_bytes()).hexdigest()
    assert result.stderr.strip() == (
        f"wrote {out / 'msma_model.h'} and {out / 'msma_model.c'} (temperature family, "
        f"4 knots at 15, 30, 45, 60 °C: the _t API; dt = 0.0005 s, model SHA-256 "
        f"{sha[:12]}…)")
    expected = generate_family_c(read_model(str(family_file)).model, UNITS, ControllerGains(),
                                 sha)
    assert sorted(path.name for path in out.iterdir()) == ["msma_model.c", "msma_model.h"]
    for name, text in expected.items():
        assert (out / name).read_text() == text
    assert "static const int ctl_adapt = 1;" in expected["msma_model.c"]


def test_cli_writes_the_fixed_compensator_of_a_family(family_file, tmp_path):
    out = tmp_path / "fixed"
    result = invoke("export-c", family_file, "-o", out, "--no-adapt", "-q")
    assert_ok(result)
    assert result.stdout == "" and result.stderr == ""
    source = (out / "msma_model.c").read_text()
    assert "static const int ctl_adapt = 0;" in source
    assert "double msma_controller_step_t(" in source


def test_cli_refuses_a_family_file_with_a_bad_folder(family_file, tmp_path):
    taken = tmp_path / "taken"
    taken.write_text("x")
    assert_data_error(invoke("export-c", family_file, "-o", taken),
                      f"{taken}: exists and is not a folder")
    assert taken.read_text() == "x"


@pytest.mark.heavy
def test_a_family_identified_from_three_logs_exports_c_that_matches_it(compiler, tmp_path):
    # the whole path: three logs -> one family file -> export-c -> the firmware's numbers
    family_path = tmp_path / "family.json"
    logs = [demo_data_path(f"msma_{knot}c.csv") for knot in (22, 37, 52)]
    assert_ok(invoke("identify", *logs, "--temperature", "22,37,52", "--deadzone-order", "0",
                     "--play-thresholds", "0,0.3,0.6,0.9,1.2,1.5", "-o", family_path, "-q"))
    out = tmp_path / "c"
    assert_ok(invoke("export-c", family_path, "-o", out, "-q"))
    document = read_model(str(family_path))
    family = document.model
    assert isinstance(family, MPIMFamily) and family.temperatures_c.tolist() == [22, 37, 52]
    binary = build({"dir": out}, tmp_path)
    # the 45 °C log's current and displacement, at a temperature drifting from 12 to 62 °C
    log = np.genfromtxt(demo_data_path("msma_45c.csv"), delimiter=",", skip_header=1)
    time, current, displacement = log[:, 0], log[:, 1], log[:, 2]
    temperature = 37.0 - 25.0 * np.cos(2 * np.pi * time / time[-1])
    np.testing.assert_allclose(run(binary, "forward", current, temperature, folder=tmp_path),
                               family.predict(current, temperature), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run(binary, "inverse", displacement, temperature, folder=tmp_path),
                               family.compensate(displacement, temperature)[0], rtol=0,
                               atol=1e-9)
    # the controller with the limits export-c took from the identification logs
    low, high = document.fit.input_range
    gains = replace(ControllerGains(), input_min=low, input_max=high)
    step_time = np.arange(time.size) * gains.dt_s
    position = displacement + np.random.default_rng(15).normal(scale=0.3, size=time.size)
    expected = replay(family, gains, step_time, displacement, position,
                      temperature=temperature).columns["input"]
    currents_c = run(binary, "controller", displacement, position, temperature, folder=tmp_path)
    assert np.max(np.abs(currents_c - expected)) <= 1e-9


PIEZO_UNITS = {"input": "V", "output": "nm"}
# the lines of a family's files that carry a unit of the model's: in UNITS (the text the
# export has always written) and in PIEZO_UNITS
FAMILY_UNIT_LINES = [
    ("/* beta_w: adaptation rate of w_hat, weights_rate beta / R_x^2 [1/(s um^2)] */",
     "/* beta_w: adaptation rate of w_hat, weights_rate beta / R_x^2 [1/(s nm^2)] */"),
    ("/* beta_p: adaptation rate of p_hat, weights_rate beta / R_i^2 [1/(s A^2)] */",
     "/* beta_p: adaptation rate of p_hat, weights_rate beta / R_i^2 [1/(s V^2)] */"),
    ("/* gamma: adaptation rate of lambda_hat [1/(s^2 um^2)] */",
     "/* gamma: adaptation rate of lambda_hat [1/(s^2 nm^2)] */"),
    ("/* input_offset: the model's input offset (its plays see i minus it) [A] */",
     "/* input_offset: the model's input offset (its plays see i minus it) [V] */"),
    ("/* bound_deadzone: b_L, b_U adapt only while |e_F| exceeds this [um] */",
     "/* bound_deadzone: b_L, b_U adapt only while |e_F| exceeds this [nm] */"),
    (" * Units: current in A, displacement in um, temperature in degrees Celsius.",
     " * Units: voltage (the functions' `current`) in V, displacement in nm, temperature in "
     "degrees Celsius."),
    ("    msma_real desired;     /* x_D: the reference filter's output (the desired position), "
     "um */",
     "    msma_real desired;     /* x_D: the reference filter's output (the desired position), "
     "nm */"),
    ("    msma_real support;     /* z: the support variable of the saturated input, um */",
     "    msma_real support;     /* z: the support variable of the saturated input, nm */"),
    ("    msma_real integral;    /* the integral of e_M, um s */",
     "    msma_real integral;    /* the integral of e_M, nm s */"),
    ("    msma_real sigma;       /* sigma_hat: the offset estimate, um */",
     "    msma_real sigma;       /* sigma_hat: the offset estimate, nm */"),
    ("    msma_real bound_lower; /* b_L: the lower-bound estimate, um/s */",
     "    msma_real bound_lower; /* b_L: the lower-bound estimate, nm/s */"),
    ("    msma_real bound_upper; /* b_U: the upper-bound estimate, um/s */",
     "    msma_real bound_upper; /* b_U: the upper-bound estimate, nm/s */"),
]


def test_a_family_in_volts_and_nanometres_has_its_units_in_every_comment():
    family = synthetic_family([15.0, 30.0, 45.0, 60.0])
    msma = generate_family_c(family, UNITS, ControllerGains(), SHA)
    piezo = generate_family_c(family, PIEZO_UNITS, ControllerGains(), SHA)
    text = piezo["msma_model.h"] + piezo["msma_model.c"]
    for _, line in FAMILY_UNIT_LINES:
        assert line in text.splitlines()
    assert re.search(r"\bum\b", text) is None
    assert re.search(r"\[A\]|\bA\^|\bA\)|, A\b| A \*/", text) is None
    units = re.findall(r"^/\* \w+: .* \[([^\]]*)\] \*/$", piezo["msma_model.c"], re.MULTILINE)
    assert sorted(set(units)) == ["1", "1/(s V^2)", "1/(s nm^2)", "1/(s^2 nm^2)", "1/s",
                                  "1/s^2", "V", "flag", "input unit", "nm", "p_hat units", "s",
                                  "w_hat units"]
    # the family in A and um keeps its text: the two differ in exactly the lines with units
    changed = set()
    for name in msma:
        old, new = msma[name].splitlines(), piezo[name].splitlines()
        assert len(old) == len(new)
        changed |= {(a, b) for a, b in zip(old, new) if a != b}
    assert changed == set(FAMILY_UNIT_LINES)


def test_cli_writes_a_familys_c_in_the_units_of_its_file(tmp_path):
    path = tmp_path / "piezo-family.json"
    path.write_text(ModelDocument(synthetic_family([20.0, 60.0]), dict(PIEZO_UNITS)).to_json())
    out = tmp_path / "c"
    assert_ok(invoke("export-c", path, "-o", out, "-q"))
    header = (out / "msma_model.h").read_text()
    source = (out / "msma_model.c").read_text()
    assert "/* beta_p: adaptation rate of p_hat, weights_rate beta / R_i^2 [1/(s V^2)] */" in source
    assert "    msma_real integral;    /* the integral of e_M, nm s */" in header
    assert re.search(r"\bum\b", header + source) is None
