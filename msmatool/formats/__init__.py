"""File formats: lab logs and trajectories in, model files, configurations and tables out
(atomic writes)."""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "logs": ("Table", "Signals", "read_table", "extract_signals"),
    "modelfile": ("ModelDocument", "FitBlock", "ValidationBlock", "read_model",
                  "model_from_dict", "identified_document", "with_dynamics", "SCHEMA"),
    "config": ("load_config", "default_config", "gains_toml"),
    "tables": ("csv_text",),
    "atomic": ("write_atomic", "check_writable"),
})
