"""Control: the adaptive controller built on the MPIM, the simulated actuator (plant), the
scenarios, closed-loop simulation and replay, tracking metrics, dynamics and gain tuning.

Imports msmatool.hysteresis only; does no I/O.
"""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "controller": ("ControllerGains", "ControllerSetup", "controller_setup", "reference_step",
                   "CONTROLLER_CONSTANTS", "SCALAR_STATE"),
    "plant": ("PlantSettings", "SimulatedActuator"),
    "scenarios": ("Scenario",),
    "simulation": ("RunResult", "DivergenceError", "simulate", "replay"),
    "tracking": ("tracking_metrics", "steady_state_band", "temperature_phases",
                 "TemperaturePhases", "is_step_reference", "settled_mask"),
    "step_response": ("DynamicsFit", "estimate_bandwidth"),
    "gain_search": ("TuneSettings", "TuneResult", "tune"),
})
