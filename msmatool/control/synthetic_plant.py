"""The synthetic actuator: a simulated MSMA-like plant, deliberately *not* an MPIM (design §5).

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

from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

from msmatool.control.lag import first_order_lag
from msmatool.control.plant_kernel import SYNTHETIC_PLANT, PlantKernel
from msmatool.errors import ConfigError
from msmatool.hysteresis._jit import kernel
from msmatool.hysteresis.operators import play_bank, play_update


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

    def kernel(self, dt_s: float) -> PlantKernel:
        return synthetic_kernel(self, dt_s)

    def loop_kernel(self, dt_s: float) -> PlantKernel:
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


def synthetic_kernel(plant: SimulatedActuator, dt_s: float) -> PlantKernel:
    """The synthetic actuator as a :class:`PlantKernel` (demagnetized plays)."""
    return PlantKernel(SYNTHETIC_PLANT, plant_constants(plant, dt_s), plant.thresholds,
                       plant.play_weights, np.zeros(plant.thresholds.size), np.zeros(0),
                       np.zeros(0))
