"""A plant from the user's own model file: its MPIM (or family), lag, limits, noise and drift.

The MPIM (or a temperature family) with first-order dynamics, input limits, sensor noise and
an assumed temperature drift.

Its per-sample steps (:func:`model_plant_step`, :func:`family_plant_step`) are what the compiled
loops run; a family's weights at the true temperature come from the controller's own
interpolation of its knots (:func:`~msmatool.control.controller.family_values_into`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

from msmatool.control.controller import family_table, family_values_into
from msmatool.control.plant_kernel import FAMILY_PLANT, MODEL_PLANT, PlantKernel
from msmatool.errors import ConfigError, ModelError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.operators import play_update, superposition_at


MODEL_PLANT_CONSTANT_NAMES = (
    "input_min", "input_max", "input_offset", "offset", "centre", "offset_per_kelvin",
    "gain_per_kelvin", "room_temperature", "decay",
)
(_INPUT_MIN, _INPUT_MAX, _INPUT_OFFSET, _OFFSET, _CENTRE, _OFFSET_PER_KELVIN, _GAIN_PER_KELVIN,
 _ROOM, _DECAY) = range(len(MODEL_PLANT_CONSTANT_NAMES))


@dataclass(frozen=True)
class TemperatureDrift:
    """How a plant that is a single model moves with temperature: an assumption, stated.

    u_2(T) = c + (1 + g ΔT)(Γ[i] + σ − c) + f R ΔT, with ΔT = T − room, c and R the centre and
    span of the model's output range: heating shifts the loop by ``f`` of the range per kelvin
    and scales the stroke about its centre by ``g`` per kelvin.

    Attributes
    ----------
    offset_per_kelvin_fraction : float
        f, 1/K (positive: heating raises the output).
    gain_per_kelvin : float
        g, 1/K (negative: heating shrinks the stroke); 1 + g ΔT must stay > 0.
    room_temperature_c : float
        The temperature the model was identified at.
    """

    offset_per_kelvin_fraction: float = 0.0
    gain_per_kelvin: float = 0.0
    room_temperature_c: float = 22.0

    def __post_init__(self):
        for name in ("offset_per_kelvin_fraction", "gain_per_kelvin", "room_temperature_c"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not np.isfinite(value):
                raise ConfigError(f"plant {name} must be a finite number, got {value!r}")

    @property
    def stated(self) -> bool:
        """Whether the plant moves with temperature at all."""
        return self.offset_per_kelvin_fraction != 0.0 or self.gain_per_kelvin != 0.0

    def describe(self, output_unit: str, span: float) -> str:
        return (f"assumed drift: offset {100 * self.offset_per_kelvin_fraction:+.3g} %/K of the "
                f"range ({self.offset_per_kelvin_fraction * span:+.3g} {output_unit}/K), gain "
                f"{100 * self.gain_per_kelvin:+.3g} %/K, from {self.room_temperature_c:g} °C")


@dataclass(frozen=True, eq=False)
class ModelPlant:
    """An actuator simulated from an identified model: the MPIM, first-order dynamics, input
    limits, sensor noise and an assumed temperature drift, all in the model's own units.

    A plant that is a temperature family (an :class:`~msmatool.hysteresis.family.MPIMFamily`)
    has its own temperature dependence: its output is the family's at the true temperature,
    and the assumed drift is not applied (:attr:`drift` is ignored; :meth:`describe` says
    so). It runs in the closed loop only (:meth:`loop_kernel`).

    Attributes
    ----------
    model : MPIM or MPIMFamily
        Γ + σ, from its own initial play state.
    bandwidth_per_s : float
        λ* of P(s) = λ*/(s + λ*), 1/s.
    noise_rms : float
        Sensor noise, output units rms.
    input_limits : (float, float)
        The drive saturates there (input units).
    output_range : (float, float)
        The output range of the model's identification log (what fractional scenarios and
        the drift refer to).
    drift : TemperatureDrift
    units : dict with "input" and "output"
    name : str
        Where it came from (the model file).
    sha256 : str, optional
        Of the model file.
    """

    model: object
    bandwidth_per_s: float
    noise_rms: float
    input_limits: tuple
    output_range: tuple
    drift: TemperatureDrift = TemperatureDrift()
    units: dict = None
    name: str = "model"
    sha256: Optional[str] = None

    def __post_init__(self):
        if not (np.isfinite(self.bandwidth_per_s) and self.bandwidth_per_s > 0):
            raise ConfigError(f"the plant's bandwidth must be a finite number > 0 1/s, got "
                              f"{self.bandwidth_per_s!r}")
        if not (np.isfinite(self.noise_rms) and self.noise_rms >= 0):
            raise ConfigError(f"the plant's noise rms must be >= 0, got {self.noise_rms!r}")
        low, high = self.input_limits
        if not (np.isfinite(low) and np.isfinite(high) and low < high):
            raise ConfigError(f"the plant's input limits must be LO < HI, got {low:g}, {high:g}")
        out_low, out_high = self.output_range
        if not out_low < out_high:
            raise ConfigError(f"the plant's output range is empty: {out_low:g} .. {out_high:g}")
        object.__setattr__(self, "units", dict(self.units or {"input": "A", "output": "um"}))

    @property
    def span(self) -> float:
        return float(self.output_range[1] - self.output_range[0])

    @property
    def is_family(self) -> bool:
        """Whether the plant is a temperature family."""
        return isinstance(self.model, MPIMFamily)

    def kernel(self, dt_s: float) -> PlantKernel:
        """Flat arrays for the compiled loops of a single model (closed and open loop).

        Raises
        ------
        ModelError
            The plant is a family, which only the closed loop runs (:meth:`loop_kernel`).
        """
        if self.is_family:
            raise ModelError(f"{self.name}: a plant that is a temperature family runs only in "
                             "the controller's closed loop, not open loop (drive a single "
                             "model, or the synthetic actuator, open loop)")
        model = self.model
        constants = self._constants(dt_s)
        constants[_OFFSET] = model.offset
        return PlantKernel(MODEL_PLANT, constants, model.play.thresholds.copy(),
                           model.play.weights.copy(), model.play.initial_state.copy(),
                           model.deadzone.thresholds.copy(), model.deadzone.weights.copy())

    def _constants(self, dt_s: float) -> np.ndarray:
        low, high = self.input_limits
        constants = np.zeros(len(MODEL_PLANT_CONSTANT_NAMES))
        constants[_INPUT_MIN], constants[_INPUT_MAX] = low, high
        constants[_INPUT_OFFSET] = self.model.input_offset
        constants[_CENTRE] = 0.5 * (self.output_range[0] + self.output_range[1])
        if not self.is_family:  # a family has its own temperature dependence
            constants[_OFFSET_PER_KELVIN] = self.drift.offset_per_kelvin_fraction * self.span
            constants[_GAIN_PER_KELVIN] = self.drift.gain_per_kelvin
        constants[_ROOM] = self.drift.room_temperature_c
        constants[_DECAY] = np.exp(-self.bandwidth_per_s * dt_s)
        return constants

    def loop_kernel(self, dt_s: float) -> PlantKernel:
        """The plant as the closed loop runs it: :meth:`kernel`'s, or a family's
        (:data:`FAMILY_PLANT`, :func:`family_plant_step`)."""
        if not self.is_family:
            return self.kernel(dt_s)
        family = self.model
        knot_temperatures, knot_table = family_table(family)
        return PlantKernel(FAMILY_PLANT, self._constants(dt_s), family.play_thresholds.copy(),
                           np.zeros(family.play_thresholds.size),
                           family.initial_state.copy(), family.deadzone_thresholds.copy(),
                           np.zeros(family.deadzone_thresholds.size), knot_temperatures,
                           knot_table)

    def _model_at(self, temperature_c: Optional[float]):
        """The plant's MPIM at a temperature (a single model: itself; a family at None: its
        first knot)."""
        if not self.is_family:
            return self.model
        if temperature_c is None:
            return self.model.knot(0)
        return self.model.at(temperature_c)

    def initial_position(self, temperature_c: float) -> float:
        """Where it rests before the first sample: the static output of its initial state."""
        model = self._model_at(temperature_c)
        v = float(model.play.initial_state @ model.play.weights)
        static = superposition_at(v, model.deadzone.thresholds, model.deadzone.weights) \
            + model.offset
        if self.is_family:
            return float(static)
        return float(_drifted(static, temperature_c, self._constants(1.0)))

    def reachable_range(self, temperature_c: Optional[float] = None) -> tuple:
        """(lowest, highest) static output over a full swing between the input limits.

        A family without a temperature: what it reaches at every knot (the intersection of
        the knots' ranges), which the reference must keep within at any temperature.
        """
        low, high = self.input_limits
        sweep = np.concatenate([np.linspace(low, high, 400), np.linspace(high, low, 400),
                                np.linspace(low, high, 400)])
        if self.is_family:
            temperatures = (self.model.temperatures_c if temperature_c is None
                            else [temperature_c])
            outputs = [self.model.predict(sweep, float(t)) for t in temperatures]
            return (float(max(np.min(output) for output in outputs)),
                    float(min(np.max(output) for output in outputs)))
        output = self.model.predict(sweep)
        if temperature_c is not None:
            output = _drifted(output, temperature_c, self._constants(1.0))
        return float(np.min(output)), float(np.max(output))

    def to_dict(self) -> dict:
        return {"name": self.name, "sha256": self.sha256, "units": dict(self.units),
                "bandwidth_per_s": self.bandwidth_per_s, "noise_rms": self.noise_rms,
                "input_limits": list(self.input_limits),
                "output_range": list(self.output_range), "drift": asdict(self.drift)}

    def describe(self) -> str:
        low, high = self.input_limits
        text = (f"plant {self.name}: lambda* {self.bandwidth_per_s:.4g} 1/s, input "
                f"{low:g} .. {high:g} {self.units['input']}, noise {self.noise_rms:.3g} "
                f"{self.units['output']} rms")
        if self.is_family:
            knots = self.model.temperatures_c
            text += (f"; a temperature family of {knots.size} knots ({knots[0]:g} .. "
                     f"{knots[-1]:g} °C): its own temperature dependence, no assumed drift")
        elif self.drift.stated:
            text += "; " + self.drift.describe(self.units["output"], self.span)
        return text


def _drifted(static, temperature_c, constants):
    heat = np.asarray(temperature_c) - constants[_ROOM]
    centre = constants[_CENTRE]
    return (centre + (1.0 + constants[_GAIN_PER_KELVIN] * heat) * (static - centre)
            + constants[_OFFSET_PER_KELVIN] * heat)


@kernel()
def model_plant_step(play_state, position, current, temperature, constants, thresholds,
                     weights, deadzone_thresholds, deadzone_weights):
    """Advance a :class:`ModelPlant` by one zero-order-held sample; the next true position.

    ``play_state`` is updated in place.
    """
    if current > constants[_INPUT_MAX]:
        current = constants[_INPUT_MAX]
    elif current < constants[_INPUT_MIN]:
        current = constants[_INPUT_MIN]
    centred = current - constants[_INPUT_OFFSET]
    v = 0.0
    for j in range(thresholds.shape[0]):
        play_state[j] = play_update(play_state[j], centred, thresholds[j])
        v += weights[j] * play_state[j]
    static = superposition_at(v, deadzone_thresholds, deadzone_weights) + constants[_OFFSET]
    heat = temperature - constants[_ROOM]
    centre = constants[_CENTRE]
    target = (centre + (1.0 + constants[_GAIN_PER_KELVIN] * heat) * (static - centre)
              + constants[_OFFSET_PER_KELVIN] * heat)
    return constants[_DECAY] * position + (1.0 - constants[_DECAY]) * target


@kernel()
def family_plant_step(play_state, position, current, temperature, constants, thresholds,
                      deadzone_thresholds, knot_temperatures, knot_table, scratch):
    """Advance a :class:`ModelPlant` that is a family by one zero-order-held sample at the
    true ``temperature`` (°C); the next true position.

    The family's weights and offset at the temperature (into ``scratch``, a
    :func:`~msmatool.control.controller.family_table` row) act on the play states, which
    are updated in place; no drift is applied.
    """
    if current > constants[_INPUT_MAX]:
        current = constants[_INPUT_MAX]
    elif current < constants[_INPUT_MIN]:
        current = constants[_INPUT_MIN]
    family_values_into(knot_temperatures, knot_table, temperature, scratch)
    plays = thresholds.shape[0]
    centred = current - constants[_INPUT_OFFSET]
    v = 0.0
    for j in range(plays):
        play_state[j] = play_update(play_state[j], centred, thresholds[j])
        v += scratch[j] * play_state[j]
    deadzones = deadzone_thresholds.shape[0]
    target = (superposition_at(v, deadzone_thresholds, scratch[plays:plays + deadzones])
              + scratch[plays + deadzones])
    return constants[_DECAY] * position + (1.0 - constants[_DECAY]) * target
