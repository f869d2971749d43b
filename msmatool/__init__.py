"""msmatool: identify, invert and control hysteretic smart-material actuators."""

__version__ = "0.1.0"
