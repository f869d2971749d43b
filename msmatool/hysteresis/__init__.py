"""The mathematics of hysteresis: operators, the MPIM and its inverse, identification, metrics.

Imports nothing of the other msmatool sub-packages and does no I/O.
"""
