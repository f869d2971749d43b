"""Whether this process is msmatool's own command line, not a program that imports msmatool.

The console script (:func:`msmatool.cli.run`) sets :data:`console` before a command runs. The
command line may then make choices for the whole process that a library must not make for a
program that imports it (``hysteresis/_jit.py``: numba's optional integrations left out).
"""

#: True in the console script's process (and the local pool's workers forked from it)
console = False
