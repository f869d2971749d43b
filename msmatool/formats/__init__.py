"""File formats: lab logs and trajectories in, model files and tables out (atomic writes)."""
