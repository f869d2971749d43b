"""Code generation: dependency-free C for the inverse compensator and the controller step."""
