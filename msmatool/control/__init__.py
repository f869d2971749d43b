"""Control: the adaptive controller on the MPIM, the plants it drives, and its runs.

The controller (its gains, its compiled step and that step's pieces), the simulated actuator
and a plant from a model file, the scenarios, closed-loop simulation and replay, tracking
metrics, lambda* from a step response, and the gain search. Imports msmatool.hysteresis only;
does no I/O.
"""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "controller": ("ControllerGains",),
    "controller_arrays": ("ControllerSetup", "controller_setup"),
    "controller_layout": ("CONTROLLER_CONSTANTS", "SCALAR_STATE"),
    "controller_twin": ("reference_step",),
    "synthetic_plant": ("PlantSettings", "SimulatedActuator"),
    "scenarios": ("Scenario",),
    "simulation": ("RunResult", "DivergenceError", "simulate", "replay"),
    "tracking": ("tracking_metrics", "steady_state_band", "temperature_phases",
                 "TemperaturePhases", "is_step_reference", "settled_mask"),
    "step_response": ("DynamicsFit", "estimate_bandwidth"),
    "gain_search": ("TuneSettings", "TuneResult", "tune"),
})
