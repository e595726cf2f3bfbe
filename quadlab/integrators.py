"""Fixed-step integrators for ds/dt = f(s, a) with the input held constant over a step.

They work for any ``f(s, a)``: a ``casadi.Function`` or any Python callable on CasADi symbols or
numbers. Nothing here knows about the quadcopter.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca

from ._validate import integer, positive

__all__ = ["euler_step", "make_euler", "make_rk4", "rk4_step"]


def rk4_step(f: Callable, s, a, dt: float):
    """One classical Runge-Kutta step of ds/dt = f(s, a), with a held constant."""
    k1 = f(s, a)
    k2 = f(s + dt / 2 * k1, a)
    k3 = f(s + dt / 2 * k2, a)
    k4 = f(s + dt * k3, a)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def euler_step(f: Callable, s, a, dt: float):
    """One explicit (forward) Euler step of ds/dt = f(s, a): first order, for contrast."""
    return s + dt * f(s, a)


def _make_stepper(step: Callable, name: str, f: ca.Function, dt: float, substeps: int):
    # The stepper reads its input sizes from f, which a plain Python callable does not have.
    if not isinstance(f, ca.Function):
        raise ValueError(f"f must be a casadi.Function, got {type(f).__name__}")
    positive("dt", dt)
    substeps = integer("substeps", substeps, minimum=1)
    s = ca.SX.sym("s", f.size1_in(0))
    a = ca.SX.sym("a", f.size1_in(1))
    h = dt / substeps
    s_next = s
    for _ in range(substeps):
        s_next = step(f, s_next, a, h)
    return ca.Function(name, [s, a], [s_next], ["s", "a"], ["s_next"])


def make_rk4(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """The RK4 map over one interval ``dt`` as a ``casadi.Function``.

    Parameters
    ----------
    f : casadi.Function
        ``f(s, a) -> ds/dt`` with vector inputs.
    dt : float
        Interval [s], > 0.
    substeps : int
        RK4 steps of length ``dt / substeps`` inside the interval.

    Returns
    -------
    casadi.Function
        ``F(s, a) -> s(t + dt)``, symbolic or numeric.
    """
    return _make_stepper(rk4_step, "F_rk4", f, dt, substeps)


def make_euler(f: ca.Function, dt: float, substeps: int = 1) -> ca.Function:
    """The explicit-Euler map over one interval ``dt``; see :func:`make_rk4`."""
    return _make_stepper(euler_step, "F_euler", f, dt, substeps)
