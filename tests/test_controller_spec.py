"""The controller's one spec (CONTROLLER_CONSTANTS, SCALAR_STATE, STEP_OUTPUTS): the numba
layout, the Python twin and the generated C read every slot by the same name."""

import math
import re
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from msmatool.codegen import c as codegen
from msmatool.control import controller_layout
from msmatool.control.controller import ControllerGains, _controller_step
from msmatool.control.controller_arrays import controller_setup
from msmatool.control.controller_layout import (
    CONSTANT_NAMES, CONTROLLER_CONSTANTS, LAMBDA, N_CONSTANTS, N_OUTPUTS, N_SCALARS, OUT_CURRENT,
    SCALAR_NAMES, SCALAR_STATE, SIGMA, STEP_OUTPUTS, pack_constants, unpack_constants,
)
from msmatool.control.controller_twin import reference_step
from msmatool.workflows.demo import demo_data_path
from msmatool.formats.logs import extract_signals, read_table
from msmatool.formats.modelfile import ModelDocument
from msmatool.hysteresis.identification import identify

COMPILER = shutil.which("gcc") or shutil.which("cc")
needs_compiler = pytest.mark.skipif(COMPILER is None, reason="no C compiler on this machine")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
STEPS = 1500

#: a change of each constant (from the constants by name and the model) that the trajectory
#: below feels within STEPS samples (the test fails when a constant is added to the spec
#: without one)
PERTURBATIONS = {
    "alpha": lambda c, model: 1.5 * c["alpha"],
    "k": lambda c, model: 2.0 * c["k"],
    "beta_sigma": lambda c, model: 5.0 * c["beta_sigma"],
    "beta_w": lambda c, model: 5.0 * c["beta_w"],
    "beta_p": lambda c, model: 5.0 * c["beta_p"],
    "gamma": lambda c, model: 10.0 * c["gamma"],
    "gamma_b": lambda c, model: 5.0 * c["gamma_b"],
    "lambda_min": lambda c, model: 250.0,  # above lambda_hat(0) = 200 1/s: the floor binds
    "play_floor": lambda c, model: 0.5 * np.max(model.play.partial_sums),  # binds
    "deadzone_floor": lambda c, model: 1.1 * np.max(model.deadzone.upper_slopes),  # binds
    "input_min": lambda c, model: -0.3,
    "input_max": lambda c, model: 0.3,
    "input_offset": lambda c, model: c["input_offset"] + 0.05,
    "dt": lambda c, model: 0.5 * c["dt"],
    "filter_decay": lambda c, model: c["filter_decay"] ** 2,
    "adapt": lambda c, model: 1.0 - c["adapt"],
    "bound_deadzone": lambda c, model: 10.0,
}


@pytest.fixture(scope="module")
def demo_model():
    log = extract_signals(read_table(str(demo_data_path("msma_openloop.csv"))),
                          {"input": "current", "output": "displacement"})
    return identify(log.time, log.values["input"], log.values["output"]).model


def trajectory():
    """(reference, measured) pairs, um, with a tracking error of ~15 um."""
    rng = np.random.default_rng(3)
    k = np.arange(STEPS)
    reference = 290 + 90 * np.sin(k / 200) + 20 * np.sin(k / 13)
    measured = reference + 15 * np.sin(k / 31) + rng.normal(size=STEPS)
    return reference, measured


def changed_setup(model, name):
    """The setup of the default gains with constant ``name`` changed, rebuilt by name."""
    setup = controller_setup(model, ControllerGains())
    if name is None:
        return setup
    constants = unpack_constants(setup.constants)
    constants[name] = PERTURBATIONS[name](constants, model)
    return replace(setup, constants=pack_constants(constants))


def run_kernel(setup):
    """Currents and scalar states after each sample of the compiled step."""
    reference, measured = trajectory()
    scalars, p, w, h = setup.initial_state(measured[0])
    out = np.zeros(N_OUTPUTS)
    currents = np.empty(STEPS)
    states = np.empty((STEPS, N_SCALARS))
    for k in range(STEPS):
        _controller_step(scalars, p, w, h, setup.play_thresholds, setup.deadzone_thresholds,
                         setup.constants, reference[k], measured[k], out)
        currents[k] = out[OUT_CURRENT]
        states[k] = scalars
    return currents, states


def test_every_name_has_its_module_level_index():
    for names in (CONSTANT_NAMES, SCALAR_NAMES):
        assert len(set(names)) == len(names)
        for index, name in enumerate(names):
            assert getattr(controller_layout, name.upper()) == index, name
    assert CONSTANT_NAMES == tuple(constant.name for constant in CONTROLLER_CONSTANTS)
    assert N_CONSTANTS == len(CONTROLLER_CONSTANTS) and N_SCALARS == len(SCALAR_STATE)
    assert [getattr(controller_layout, "OUT_" + suffix) for suffix in
            ("CURRENT", "U", "U_1", "E_F", "U_LOWER", "U_UPPER")] == list(range(N_OUTPUTS))
    assert set(PERTURBATIONS) == set(CONSTANT_NAMES)


def test_setup_is_built_by_name_with_the_spec_length(demo_model):
    gains = ControllerGains()
    setup = controller_setup(demo_model, gains)
    assert setup.constants.shape == (N_CONSTANTS,)
    assert setup.scalars0.shape == (N_SCALARS,)
    c = unpack_constants(setup.constants)
    assert c["alpha"] == gains.alpha_per_s and c["k"] == gains.k_per_s
    assert c["beta_sigma"] == gains.beta_per_s
    assert c["gamma"] == gains.gamma and c["gamma_b"] == gains.gamma_b
    assert c["lambda_min"] == gains.lambda_min_per_s
    assert (c["input_min"], c["input_max"]) == (gains.input_min, gains.input_max)
    assert c["input_offset"] == demo_model.input_offset
    assert c["dt"] == gains.dt_s
    assert c["filter_decay"] == math.exp(-gains.alpha_per_s * gains.dt_s)
    assert c["bound_deadzone"] == gains.bound_deadzone_um
    assert c["adapt"] == 1.0
    frozen = controller_setup(demo_model, gains, adapt=False)
    assert unpack_constants(frozen.constants)["adapt"] == 0.0
    assert setup.scalars0[SIGMA] == demo_model.offset
    assert setup.scalars0[LAMBDA] == gains.lambda_initial_per_s


def test_a_missing_or_unknown_name_is_an_error(demo_model):
    values = unpack_constants(controller_setup(demo_model, ControllerGains()).constants)
    np.testing.assert_array_equal(pack_constants(values), np.array(list(values.values())))
    with pytest.raises(ValueError, match="missing \\['alpha'\\]"):
        pack_constants({name: value for name, value in values.items() if name != "alpha"})
    with pytest.raises(ValueError, match="unknown \\['kappa'\\]"):
        pack_constants({**values, "kappa": 1.0})
    with pytest.raises(ValueError, match="spec has"):
        unpack_constants(np.zeros(N_CONSTANTS - 1))


@pytest.mark.parametrize("name", CONSTANT_NAMES)
def test_twin_and_kernel_agree_after_changing_one_constant(demo_model, name):
    """Both read the changed slot (the run changes) and agree: neither reads another one."""
    changed = changed_setup(demo_model, name)
    base_currents, _ = run_kernel(changed_setup(demo_model, None))
    currents, states = run_kernel(changed)
    assert np.max(np.abs(currents - base_currents)) > 1e-6, f"{name} changes nothing"

    reference, measured = trajectory()
    scalars, p, w, h = changed.initial_state(measured[0])
    state = {"scalars": scalars, "p": p, "w": w, "h": h}
    for k in range(STEPS):
        expected = reference_step(state, changed, reference[k], measured[k])
        assert set(expected) == set(STEP_OUTPUTS)
        assert currents[k] == pytest.approx(expected["current"], rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(states[k], state["scalars"], rtol=1e-9, atol=1e-9)


def document(model):
    return ModelDocument(model=model, units={"input": "A", "output": "um"})


def test_generated_c_declares_the_spec(demo_model):
    setup = controller_setup(demo_model, ControllerGains())
    files = codegen.generate_c(document(demo_model), ControllerGains(), "0" * 64)
    header, source = files[codegen.HEADER_NAME], files[codegen.SOURCE_NAME]
    declared = re.findall(r"^static const (msma_real|int) ctl_(\w+) = (\S+);$", source, re.M)
    assert [name for _, name, _ in declared] == list(CONSTANT_NAMES)
    for (c_type, name, literal), constant, value in zip(declared, CONTROLLER_CONSTANTS,
                                                        setup.constants):
        assert c_type == ("int" if constant.is_flag else "msma_real")
        assert float(literal) == value, name
    members = re.findall(r"^    msma_real (\w+); +/\*", header, re.M)
    assert members[:N_SCALARS] == [slot.c_field for slot in SCALAR_STATE]
    assert f"#define MSMA_SCALAR_COUNT {N_SCALARS} " in header
    for index, slot in enumerate(SCALAR_STATE):
        assert f"    {codegen.slot_identifier(slot.c_field)} = {index}" in source
    assert re.search(r"c->sigma = (\S+);", source).group(1) == codegen._literal(demo_model.offset)


def test_the_template_check_fails_loudly():
    template = codegen.read_template(codegen.SOURCE_NAME)
    codegen.check_template(template)
    with pytest.raises(RuntimeError, match="never uses: \\['ctl_gamma_b'\\]"):
        codegen.check_template(re.sub(r"\bctl_gamma_b\b", "0.5", template))
    with pytest.raises(RuntimeError, match="not in CONTROLLER_CONSTANTS: \\['ctl_kappa'\\]"):
        codegen.check_template(template + "\nstatic msma_real f(void) { return ctl_kappa; }\n")
    with pytest.raises(RuntimeError, match="not in SCALAR_STATE: \\['SLOT_TEMPERATURE'\\]"):
        codegen.check_template(template.replace("SLOT_SIGMA", "SLOT_TEMPERATURE"))
    with pytest.raises(RuntimeError, match="never reads or writes: \\['bound_upper'\\]"):
        codegen.check_template(template.replace("c->bound_upper", "c->bound_lower"))


def harness():
    """Reads (reference, measured) pairs, writes the current and every scalar member per step."""
    members = "\n".join(f"        row[{1 + index}] = (double)c.{slot.c_field};"
                        for index, slot in enumerate(SCALAR_STATE))
    return r"""
#include <stdio.h>
#include "msma_model.h"

int main(void)
{
    double x[2];
    double row[1 + MSMA_SCALAR_COUNT];
    msma_controller c;
    long k = 0;
    while (fread(x, sizeof(double), 2, stdin) == 2) {
        if (k++ == 0) {
            msma_controller_init(&c, x[1]);
        }
        row[0] = msma_controller_step(&c, x[0], x[1]);
""" + members + r"""
        fwrite(row, sizeof(double), 1 + MSMA_SCALAR_COUNT, stdout);
    }
    return 0;
}
"""


def run_c(model, setup, folder, monkeypatch):
    """The generated C of this setup, compiled strictly and run on the trajectory."""
    monkeypatch.setattr(codegen, "controller_setup", lambda *args, **kwargs: setup)
    for name, text in codegen.generate_c(document(model), ControllerGains(), "0" * 64).items():
        (folder / name).write_text(text)
    (folder / "harness.c").write_text(harness())
    binary = folder / "harness"
    built = subprocess.run([COMPILER, *STRICT, "-O2", "-I", str(folder),
                            str(folder / codegen.SOURCE_NAME), str(folder / "harness.c"),
                            "-o", str(binary), "-lm"], capture_output=True, text=True)
    assert built.returncode == 0 and built.stderr == "", built.stderr
    reference, measured = trajectory()
    result = subprocess.run([str(binary)], input=np.column_stack([reference, measured]).tobytes(),
                            capture_output=True, check=True)
    rows = np.frombuffer(result.stdout, dtype=np.float64).reshape(STEPS, 1 + N_SCALARS)
    return rows[:, 0], rows[:, 1:]


@needs_compiler
@pytest.mark.parametrize("name", (None,) + CONSTANT_NAMES)
def test_c_and_kernel_agree_after_changing_one_constant(demo_model, tmp_path, monkeypatch, name):
    """The generated C reads every constant by its spec name and keeps the scalar state in the
    struct members of SCALAR_STATE (None: the unchanged setup)."""
    setup = changed_setup(demo_model, name)
    currents, states = run_kernel(setup)
    c_currents, c_states = run_c(demo_model, setup, tmp_path, monkeypatch)
    np.testing.assert_allclose(c_currents, currents, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c_states, states, rtol=1e-12, atol=1e-9)
