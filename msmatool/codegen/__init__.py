"""Code generation: dependency-free C for the inverse compensator and the controller step."""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {"c": ("generate_c", "check_template")})
