"""Control: the simulated actuator (plant), and later the adaptive controller built on the MPIM.

Imports msmatool.hysteresis only; does no I/O.
"""
