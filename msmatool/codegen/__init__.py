"""Code generation: dependency-free C for the inverse compensator and the controller step (of
a single model, or with the ``_t`` API of a temperature family)."""

from msmatool._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__, {"c": ("generate_c", "generate_family_c", "check_template")})
