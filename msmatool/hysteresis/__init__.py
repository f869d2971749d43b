"""The mathematics of hysteresis: operators, the MPIM and its inverse, identification, metrics.

Imports nothing of the other msmatool sub-packages and does no I/O.
"""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "operators": ("play_bank", "superposition", "pim_then_superposition", "forgetting_sample",
                  "reversal_amplitudes"),
    "mpim": ("PrandtlIshlinskii", "Superposition", "MPIM", "InverseMPIM"),
    "identification": ("IdentificationSettings", "IdentificationResult", "identify",
                       "find_glitches", "Glitches"),
    "thresholds": ("uniform_play_thresholds", "uniform_deadzone_thresholds",
                   "quantile_play_thresholds", "quantile_deadzone_thresholds",
                   "search_thresholds"),
    "validation": ("Validation", "OrderSelection", "validate_log", "validate_split",
                   "select_orders", "split_sample"),
    "evaluate": ("ModelEvaluation", "evaluate_model"),
    "metrics": ("FitMetrics", "fit_metrics"),
})
