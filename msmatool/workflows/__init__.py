"""One workflow per command: a typed, picklable request in, a typed outcome out.

What the CLI, the demo and an executor call. ``settings`` holds the one merge of settings
(command line over a ``-c`` file over the defaults) and its rule: a refused value from a file is
a ConfigError (exit 1), from the command line a UsageError (exit 2).
"""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "inputs": ("LogSpec",),
    "settings": ("resolve",),
    "identify": ("IdentifyOptions", "LogOptions", "IdentifyRequest", "IdentifyOutcome",
                 "identify_request", "run_identify"),
    "predict": ("PredictRequest", "PredictOutcome", "run_predict"),
    "compensate": ("CompensateRequest", "CompensateOutcome", "run_compensate"),
    "dynamics": ("DynamicsRequest", "DynamicsOutcome", "run_dynamics"),
    "control": ("ControlOptions", "ControlSettings", "RunOptions", "control_settings"),
    "simulate": ("SimulateRequest", "SimulateOutcome", "run_simulate"),
    "replay": ("ReplayRequest", "ReplayOutcome", "run_replay"),
    "tune": ("TuneRequest", "TuneOutcome", "tune_request", "run_tune"),
    "export_c": ("ExportCRequest", "ExportCOutcome", "run_export_c"),
    "report": ("ReportRequest", "ReportOutcome", "run_report"),
    "demo": ("DemoSummary", "run_demo", "demo_data_path"),
})
