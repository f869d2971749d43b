"""Reference trajectories and temperature profiles of the paper's experiments (§IV-C).

Scenario 1 (``steps``): a sequence of constant levels at room temperature.
Scenario 2 (``sines``): a sum of sinusoids; room temperature until t1, heating until t2,
cooling back to room temperature until t3 (80, 140 and 200 s in the paper).

Levels, offset, amplitudes and the steady-state band are given in output units (``levels_um``,
``offset_um``, ``amplitudes_um``, ``band_um``) or as fractions of a plant's output range
(``levels``, ``offset``, ``amplitudes``, ``band``), so that one preset runs on any actuator:
:meth:`Scenario.in_range` turns the fractions into output units for a given range.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Optional

import numpy as np

from msmatool.errors import ConfigError

SCENARIO_KINDS = ("steps", "sines")


@dataclass(frozen=True)
class Scenario:
    """A reference and a temperature profile.

    Attributes
    ----------
    kind : {"steps", "sines"}
    duration_s : float
    levels_um : tuple of float
        Steps: the successive reference levels, each held for ``hold_s``.
    hold_s : float
    settle_s : float
        Steps: time after each step before the steady-state window opens.
    offset_um : float
        Sines: the mean of the reference.
    amplitudes_um, frequencies_hz, phases_rad : tuple of float
        Sines: the components.
    levels, amplitudes : tuple of float, optional
        Fractions of the plant's output range: a level 0.3 is 30 % of the way from its lowest
        to its highest output, an amplitude 0.1 is 10 % of the range. When given they replace
        ``levels_um``, ``amplitudes_um`` once resolved (:meth:`in_range`).
    offset : float, optional
        Sines: the mean as a fraction of the range (0.5: its centre).
    band : float
        Steps: the steady-state band the tracking should stay within, as a fraction of the
        range (used when ``band_um`` is not given).
    band_um : float, optional
        The band in output units (the paper's ±2 um on its MSMA stroke).
    room_temperature_c, peak_temperature_c : float
    heating_start_s, heating_end_s, cooling_end_s : float
        Temperature rises linearly from room to peak between the first two instants and falls
        back to room between the last two; a peak equal to room keeps it constant.
    """

    kind: str = "steps"
    duration_s: float = 30.0
    levels_um: tuple = (250.0, 330.0, 200.0, 300.0, 380.0, 230.0)
    hold_s: float = 5.0
    settle_s: float = 1.0
    offset_um: float = 300.0
    amplitudes_um: tuple = (55.0, 25.0)
    frequencies_hz: tuple = (0.1, 0.37)
    phases_rad: tuple = (0.0, 0.5)
    room_temperature_c: float = 22.0
    peak_temperature_c: float = 22.0
    heating_start_s: float = 80.0
    heating_end_s: float = 140.0
    cooling_end_s: float = 200.0
    levels: Optional[tuple] = None
    offset: Optional[float] = None
    amplitudes: Optional[tuple] = None
    band: float = 0.005
    band_um: Optional[float] = None

    def __post_init__(self):
        if self.kind not in SCENARIO_KINDS:
            raise ConfigError(
                f"unknown scenario '{self.kind}' (choose from {', '.join(SCENARIO_KINDS)})"
            )
        for name in ("levels_um", "amplitudes_um", "frequencies_hz", "phases_rad", "levels",
                     "amplitudes"):
            values = getattr(self, name)
            if values is None and name in ("levels", "amplitudes"):
                continue
            if not isinstance(values, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values
            ):
                raise ConfigError(f"scenario {name} must be a list of numbers, got {values!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))
        for name in ("duration_s", "hold_s", "settle_s", "offset_um", "room_temperature_c",
                     "peak_temperature_c", "heating_start_s", "heating_end_s", "cooling_end_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"scenario {name} must be a finite number, got {value!r}")
        for name in ("offset", "band_um"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value)):
                raise ConfigError(f"scenario {name} must be a finite number, got {value!r}")
        if isinstance(self.band, bool) or not isinstance(self.band, (int, float)) \
                or not 0 < self.band < 1:
            raise ConfigError(f"scenario band must be a fraction in (0, 1), got {self.band!r}")
        if self.band_um is not None and not self.band_um > 0:
            raise ConfigError(f"scenario band_um must be > 0, got {self.band_um}")
        if not self.duration_s > 0:
            raise ConfigError(f"scenario duration_s must be > 0, got {self.duration_s}")
        if self.kind == "steps":
            if not (self.levels if self.levels is not None else self.levels_um):
                raise ConfigError("scenario levels_um must hold at least one level")
            if not self.hold_s > 0 or not 0 <= self.settle_s < self.hold_s:
                raise ConfigError(
                    f"scenario needs hold_s > 0 and 0 <= settle_s < hold_s, got hold_s = "
                    f"{self.hold_s}, settle_s = {self.settle_s}"
                )
        amplitudes = self.amplitudes if self.amplitudes is not None else self.amplitudes_um
        if not (len(amplitudes) == len(self.frequencies_hz) == len(self.phases_rad)):
            raise ConfigError("scenario amplitudes (or amplitudes_um), frequencies_hz and "
                              "phases_rad must have the same length")
        if not self.heating_start_s <= self.heating_end_s <= self.cooling_end_s:
            raise ConfigError("scenario needs heating_start_s <= heating_end_s <= cooling_end_s")

    def to_dict(self) -> dict:
        out = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @property
    def relative(self) -> bool:
        """Whether some values are fractions of a range still to be resolved."""
        return any(value is not None for value in (self.levels, self.offset, self.amplitudes)) \
            or self.band_um is None

    def in_range(self, low: float, high: float) -> "Scenario":
        """The scenario in output units for a plant whose output range is [low, high]."""
        span = high - low
        if not span > 0:
            raise ConfigError(f"an output range needs low < high, got {low:g}, {high:g}")
        values = {"levels": None, "offset": None, "amplitudes": None,
                  "band_um": self.band * span if self.band_um is None else self.band_um}
        if self.levels is not None:
            values["levels_um"] = tuple(low + fraction * span for fraction in self.levels)
        if self.offset is not None:
            values["offset_um"] = low + self.offset * span
        if self.amplitudes is not None:
            values["amplitudes_um"] = tuple(fraction * span for fraction in self.amplitudes)
        return replace(self, **values)

    def reference_extent(self) -> tuple:
        """(lowest, highest) reference value, output units (resolved scenarios)."""
        if self.kind == "steps":
            return min(self.levels_um), max(self.levels_um)
        swing = sum(abs(a) for a in self.amplitudes_um)
        return self.offset_um - swing, self.offset_um + swing

    def check_reachable(self, low: float, high: float, unit: str, plant: str) -> None:
        """A ConfigError when the reference leaves what the plant can reach."""
        if self.kind == "steps":
            for index, level in enumerate(self.levels_um):
                if not low <= level <= high:
                    raise ConfigError(
                        f"scenario level {index + 1} ({level:.4g} {unit}) lies outside what "
                        f"{plant} reaches ({low:.4g} .. {high:.4g} {unit})")
            return
        bottom, top = self.reference_extent()
        if bottom < low or top > high:
            raise ConfigError(
                f"the scenario's sinusoids span {bottom:.4g} .. {top:.4g} {unit}, outside what "
                f"{plant} reaches ({low:.4g} .. {high:.4g} {unit})")

    def reference(self, time) -> np.ndarray:
        """r(t), um."""
        if self.relative and any(value is not None for value in (self.levels, self.offset,
                                                                    self.amplitudes)):
            raise ConfigError("the scenario is given as fractions of a range: resolve it "
                              "with in_range(low, high) first")
        time = np.asarray(time, dtype=np.float64)
        if self.kind == "steps":
            index = np.minimum((time // self.hold_s).astype(int), len(self.levels_um) - 1)
            return np.asarray(self.levels_um)[index]
        out = np.full(time.shape, self.offset_um)
        for amplitude, frequency, phase in zip(self.amplitudes_um, self.frequencies_hz,
                                               self.phases_rad):
            out += amplitude * np.sin(2 * np.pi * frequency * time + phase)
        return out

    def temperature(self, time) -> np.ndarray:
        """T(t), degrees C."""
        time = np.asarray(time, dtype=np.float64)
        room, peak = self.room_temperature_c, self.peak_temperature_c
        rise = np.clip((time - self.heating_start_s)
                       / max(self.heating_end_s - self.heating_start_s, 1e-12), 0, 1)
        fall = np.clip((time - self.heating_end_s)
                       / max(self.cooling_end_s - self.heating_end_s, 1e-12), 0, 1)
        return room + (peak - room) * (rise - fall)

    @property
    def has_temperature_phases(self) -> bool:
        return self.peak_temperature_c != self.room_temperature_c

    def phase_masks(self, time) -> dict:
        """Boolean masks of the room, heating and cooling phases."""
        time = np.asarray(time)
        return {
            "room": time < self.heating_start_s,
            "heating": (time >= self.heating_start_s) & (time < self.heating_end_s),
            "cooling": (time >= self.heating_end_s) & (time < self.cooling_end_s),
        }

    def steady_state_mask(self, time) -> np.ndarray:
        """Steps: samples at least settle_s after their step and before the next one."""
        time = np.asarray(time)
        since_step = np.mod(time, self.hold_s)
        last_level_start = (len(self.levels_um) - 1) * self.hold_s
        since_step = np.where(time >= last_level_start, time - last_level_start, since_step)
        return since_step >= self.settle_s

