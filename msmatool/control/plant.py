"""A simulated MSMA-like actuator, deliberately *not* an MPIM (docs/design.md §5).

Current -> displacement through

    v = sum_k rho_k H_{r_k}[sat(i)]                      (a dense, smooth play continuum)
    u_2 = sigma*(T) + a(T) g(v / v_sat)                  (a smooth, asymmetric saturating envelope)
    dx/dt = -lambda* x + lambda* u_2                     (first-order dynamics, exact ZOH)
    measured = x + noise

with g(s) = tanh(s) + c tanh(s)^2 (monotone for |c| < 1/2), play weights rho_k decaying with the
threshold, and an offset and amplitude that drift with temperature (heating raises the offset).
A smooth envelope and a dense threshold grid make the characteristic smooth in the current, so
an integral controller does not limit-cycle on a staircase. The same plant writes the shipped
demo logs, so identification on those logs is a real fit and not a circular one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

from msmatool.control.controller import family_table, family_values_into
from msmatool.control.lag import first_order_lag
from msmatool.errors import ConfigError, ModelError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.family import MPIMFamily
from msmatool.hysteresis.operators import play_bank, play_update, superposition_at


#: the largest play continuum of the synthetic actuator (a larger one only costs time)
MAX_PLAY_COUNT = 10_000


@dataclass(frozen=True)
class PlantSettings:
    """Parameters of :class:`SimulatedActuator` (units in the names).

    Attributes
    ----------
    current_limit_a : float
        Saturation of the driving current, ±A.
    play_count : int
        Number of plays in the continuum.
    max_threshold_a : float
        Largest play threshold, A.
    threshold_decay_a : float
        Play weights decay as exp(-r / threshold_decay_a).
    envelope_scale : float
        v_sat of the envelope, in the play continuum's output (A).
    envelope_asymmetry : float
        c in g(s) = tanh(s) + c tanh(s)^2, |c| < 0.5.
    amplitude_um : float
        a(T_room), half the stroke, um.
    offset_um : float
        sigma*(T_room), um.
    offset_per_kelvin_um : float
        d sigma*/dT, um/K (positive: heating raises the offset).
    amplitude_per_kelvin : float
        Relative change of the stroke per kelvin.
    room_temperature_c : float
    bandwidth_per_s : float
        lambda*, 1/s.
    noise_rms_um : float
        Sensor noise, um rms.
    """

    current_limit_a: float = 2.0
    play_count: int = 48
    max_threshold_a: float = 1.6
    threshold_decay_a: float = 0.8
    envelope_scale: float = 1.4
    envelope_asymmetry: float = 0.3
    amplitude_um: float = 210.0
    offset_um: float = 260.0
    offset_per_kelvin_um: float = 1.0
    amplitude_per_kelvin: float = -0.008
    room_temperature_c: float = 22.0
    bandwidth_per_s: float = 250.0
    noise_rms_um: float = 0.3

    def __post_init__(self):
        positive = (
            "current_limit_a",
            "max_threshold_a",
            "threshold_decay_a",
            "envelope_scale",
            "amplitude_um",
            "bandwidth_per_s",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"plant {name} must be > 0, got {getattr(self, name)}")
        if (isinstance(self.play_count, bool) or not isinstance(self.play_count, int)
                or not 2 <= self.play_count <= MAX_PLAY_COUNT):
            raise ConfigError(f"plant play_count must be an integer in 2 .. {MAX_PLAY_COUNT}, "
                              f"got {self.play_count!r}")
        if not abs(self.envelope_asymmetry) < 0.5:
            raise ConfigError(
                f"plant envelope_asymmetry must be in (-0.5, 0.5), got {self.envelope_asymmetry}"
            )
        if self.noise_rms_um < 0:
            raise ConfigError(f"plant noise_rms_um must be >= 0, got {self.noise_rms_um}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class OpenLoopRecord:
    """What the simulated actuator did: arrays of shape (n_samples,)."""

    time: np.ndarray
    current: np.ndarray
    position: np.ndarray
    measured: np.ndarray
    temperature: np.ndarray


class SimulatedActuator:
    """The plant of docs/design.md §5, configured by :class:`PlantSettings`."""

    def __init__(self, settings: PlantSettings = PlantSettings()):
        self.settings = settings
        self.thresholds = np.linspace(0.0, settings.max_threshold_a, settings.play_count)
        weights = np.exp(-self.thresholds / settings.threshold_decay_a)
        self.play_weights = weights / weights.sum()

    name = "synthetic"
    sha256 = None
    units = {"input": "A", "output": "um"}

    @property
    def noise_rms(self) -> float:
        return self.settings.noise_rms_um

    @property
    def bandwidth_per_s(self) -> float:
        return self.settings.bandwidth_per_s

    @property
    def input_limits(self) -> tuple:
        return (-self.settings.current_limit_a, self.settings.current_limit_a)

    def reachable_range(self, temperature_c: Optional[float] = None) -> tuple:
        """(lowest, highest) static output over a full swing between the current limits."""
        limit = self.settings.current_limit_a
        sweep = np.concatenate([np.linspace(0.0, limit, 200), np.linspace(limit, -limit, 400),
                                np.linspace(-limit, limit, 400)])
        continuum, _ = play_bank(sweep, self.thresholds)
        temperature = self.settings.room_temperature_c if temperature_c is None else temperature_c
        output = self.static_displacement(continuum @ self.play_weights, temperature)
        return float(np.min(output)), float(np.max(output))

    @property
    def output_range(self) -> tuple:
        """The major loop's range at room temperature (what fractional scenarios refer to)."""
        return self.reachable_range()

    @property
    def span(self) -> float:
        low, high = self.output_range
        return high - low

    def kernel(self, dt_s: float) -> "PlantKernel":
        return synthetic_kernel(self, dt_s)

    def loop_kernel(self, dt_s: float) -> "PlantKernel":
        """The plant as the closed loop runs it (:meth:`kernel`)."""
        return self.kernel(dt_s)

    def initial_position(self, temperature_c: float) -> float:
        """Demagnetized at zero current."""
        return float(self.static_displacement(0.0, temperature_c))

    def to_dict(self) -> dict:
        return self.settings.to_dict()

    def describe(self) -> str:
        s = self.settings
        return (f"plant synthetic (the demo's MSMA-like actuator): lambda* "
                f"{s.bandwidth_per_s:.4g} 1/s, input ±{s.current_limit_a:g} A, noise "
                f"{s.noise_rms_um:.3g} um rms, offset {s.offset_per_kelvin_um:+g} um/K")

    def static_displacement(self, play_output, temperature_c):
        """u_2 = sigma*(T) + a(T) g(v / v_sat), um."""
        s = self.settings
        heat = np.asarray(temperature_c, dtype=np.float64) - s.room_temperature_c
        squashed = np.tanh(np.asarray(play_output) / s.envelope_scale)
        shape = squashed + s.envelope_asymmetry * squashed**2
        amplitude = s.amplitude_um * (1.0 + s.amplitude_per_kelvin * heat)
        return s.offset_um + s.offset_per_kelvin_um * heat + amplitude * shape

    def open_loop(
        self,
        time,
        current,
        temperature_c=None,
        seed: int = 0,
        initial_position_um: Optional[float] = None,
    ) -> OpenLoopRecord:
        """Drive the actuator with a current signal (uniformly sampled).

        Parameters
        ----------
        time : (n,) array, s
        current : (n,) array, A (saturated at ±current_limit_a)
        temperature_c : (n,) array or float, optional
            Temperature profile; room temperature when omitted.
        seed : int
            Seed of the sensor noise.
        initial_position_um : float, optional
            Position before the first sample; default the static response to the first current.
        """
        s = self.settings
        time = np.asarray(time, dtype=np.float64)
        current = np.clip(np.asarray(current, dtype=np.float64), -s.current_limit_a, s.current_limit_a)
        if temperature_c is None:
            temperature_c = s.room_temperature_c
        temperature = np.broadcast_to(np.asarray(temperature_c, dtype=np.float64), time.shape).copy()
        continuum, _ = play_bank(current, self.thresholds)
        target = self.static_displacement(continuum @ self.play_weights, temperature)
        dt = float(np.median(np.diff(time)))
        decay = np.exp(-s.bandwidth_per_s * dt)
        start = target[0] if initial_position_um is None else initial_position_um
        # x_{k} = decay x_{k-1} + (1 - decay) u_2,{k-1}: exact for a zero-order-held u_2
        position = first_order_lag(target, decay, start)
        rng = np.random.default_rng(seed)
        measured = position + s.noise_rms_um * rng.standard_normal(time.size)
        return OpenLoopRecord(time, current, position, measured, temperature)


# -- per-sample plant for closed-loop simulation (the same equations as open_loop) ------------

PLANT_CONSTANT_NAMES = (
    "current_limit", "envelope_scale", "asymmetry", "amplitude", "offset", "offset_per_kelvin",
    "amplitude_per_kelvin", "room_temperature", "decay",
)


def plant_constants(plant: SimulatedActuator, dt_s: float) -> np.ndarray:
    """The plant's constants as a flat array for :func:`plant_step` (order: PLANT_CONSTANT_NAMES)."""
    s = plant.settings
    return np.array([
        s.current_limit_a, s.envelope_scale, s.envelope_asymmetry, s.amplitude_um, s.offset_um,
        s.offset_per_kelvin_um, s.amplitude_per_kelvin, s.room_temperature_c,
        np.exp(-s.bandwidth_per_s * dt_s),
    ])


@kernel()
def plant_step(play_state, position, current, temperature, constants, thresholds, weights):
    """Advance the actuator by one zero-order-held sample; returns the next true position (um).

    ``play_state`` (the continuum's plays) is updated in place.
    """
    limit = constants[0]
    if current > limit:
        current = limit
    elif current < -limit:
        current = -limit
    v = 0.0
    for j in range(thresholds.shape[0]):
        play_state[j] = play_update(play_state[j], current, thresholds[j])
        v += weights[j] * play_state[j]
    heat = temperature - constants[7]
    squashed = np.tanh(v / constants[1])
    target = (constants[4] + constants[5] * heat
              + constants[3] * (1.0 + constants[6] * heat) * (squashed + constants[2] * squashed**2))
    return constants[8] * position + (1.0 - constants[8]) * target


# -- a plant from the user's own identified model ---------------------------------------------

#: which plant a compiled loop runs (:attr:`PlantKernel.kind`)
SYNTHETIC_PLANT, MODEL_PLANT, FAMILY_PLANT = 0, 1, 2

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

    def kernel(self, dt_s: float) -> "PlantKernel":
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

    def loop_kernel(self, dt_s: float) -> "PlantKernel":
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


@dataclass(frozen=True, eq=False)
class PlantKernel:
    """A plant as the compiled closed loop runs it.

    Attributes
    ----------
    kind : int
        :data:`SYNTHETIC_PLANT` (:func:`plant_step`) or :data:`MODEL_PLANT`
        (:func:`model_plant_step`).
    constants : (n,) array
        The kind's constants.
    play_thresholds, play_weights, play_state0 : (n_plays,) arrays
    deadzone_thresholds, deadzone_weights : (2L+1,) arrays (empty for the synthetic plant)
    knot_temperatures : (K,) array, °C
        A family plant's knots (empty for the others).
    knot_table : (K, (N+1) + (2L+1) + 1) array
        A family plant's weights and offsets per knot
        (:func:`msmatool.control.controller.family_table`; no rows for the others).
    """

    kind: int
    constants: np.ndarray
    play_thresholds: np.ndarray
    play_weights: np.ndarray
    play_state0: np.ndarray
    deadzone_thresholds: np.ndarray
    deadzone_weights: np.ndarray
    knot_temperatures: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knot_table: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def scratch_size(self) -> int:
        """Length of the work vector :func:`family_plant_step` needs (1 for the others)."""
        return max(1, self.knot_table.shape[1])


def synthetic_kernel(plant: SimulatedActuator, dt_s: float) -> PlantKernel:
    """The synthetic actuator as a :class:`PlantKernel` (demagnetized plays)."""
    return PlantKernel(SYNTHETIC_PLANT, plant_constants(plant, dt_s), plant.thresholds,
                       plant.play_weights, np.zeros(plant.thresholds.size), np.zeros(0),
                       np.zeros(0))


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


def as_plant(plant):
    """The plant object for settings or a plant: PlantSettings make the synthetic actuator."""
    if isinstance(plant, PlantSettings):
        return SimulatedActuator(plant)
    if isinstance(plant, (SimulatedActuator, ModelPlant)):
        return plant
    raise TypeError(f"a plant is PlantSettings, SimulatedActuator or ModelPlant, not "
                    f"{type(plant).__name__}")
