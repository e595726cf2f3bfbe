"""The sizes of the state and the input: the one home of ``N_STATES`` and ``N_INPUTS``.

Names and index constants (``X``, ``POS``, ...) live in :mod:`quadlab.dynamics`; the two sizes
sit here, below every other module, because the input checks of :mod:`quadlab._validate` and the
parameter sets of :mod:`quadlab.params` need them before any model exists.
"""

N_STATES = 12
"""Length of the state s = [x, y, z, phi, theta, psi, vx, vy, vz, p, q, r]."""

N_INPUTS = 4
"""Length of the input a = [a1, a2, a3, a4], the rotor thrusts [N]."""

__all__ = ["N_INPUTS", "N_STATES"]
