"""The solver's delay in the loop: a new control takes effect only after the solve has run.

In the plain loop a sample's control acts at the very instant the state was measured. On a
real vehicle it acts only once the solver has finished, ``delay`` later, and the previous
control holds meanwhile. :class:`Latency` is the object that, handed to
:func:`quadlab.simulate.closed_loop`, flies that: the plant holds the previous thrusts for the
delay, exactly (a delay that is not a whole number of plant steps splits its plant step into
two RK4 steps, one with each control), then the new thrusts for the rest of the period.

The delay is either fixed, or the solve's own measured wall time (``delay=None``), clipped to
the control period: a control that is later than the period takes effect with the next sample.

With ``compensate=True`` the latency also **predicts the measured state forward** over the delay
before the controller solves: with the controller's model, the thrusts that hold meanwhile and
the disturbance estimate, so that the plan starts where the vehicle will be when its first
control takes effect. A measured delay is not known before the solve: the prediction then
spans the last solve's time.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ._validate import boolean, nonnegative, positive
from .dynamics import make_dynamics
from .integrators import rk4_step
from .sizes import N_INPUTS, N_STATES

__all__ = ["Latency", "make_partial_step", "predict"]

_PARTIAL_CACHE: dict = {}
# Relative slack of splitting a delay into plant steps (0.03 / 0.01 is 2.9999999999999996).
_SPLIT_TOL = 1e-9


def make_partial_step(params, euler_rates: str = "full") -> ca.Function:
    """One RK4 step of any length, ``(s (12,), [a; F] (7,), h [s]) -> s_next``, of the model
    with these parameters and a world-frame force F [N]; cached per model."""
    key = (params, euler_rates)
    if key not in _PARTIAL_CACHE:
        f = make_dynamics(params, euler_rates, disturbance=True)
        s, u, h = ca.SX.sym("s", N_STATES), ca.SX.sym("u", N_INPUTS + 3), ca.SX.sym("h")
        _PARTIAL_CACHE[key] = ca.Function("rk4_partial", [s, u, h], [rk4_step(f, s, u, h)],
                                          ["s", "u", "h"], ["s_next"])
    return _PARTIAL_CACHE[key]


def _pieces(duration: float, step: float) -> list[float]:
    """``duration`` [s] cut into whole steps of ``step`` and one shorter rest (if any)."""
    whole = math.floor(duration / step + _SPLIT_TOL)
    rest = duration - whole * step
    return [step] * whole + ([rest] if rest > _SPLIT_TOL * step else [])


def predict(s, a, d, duration: float, params, euler_rates: str = "full",
            substep: float = 0.01) -> np.ndarray:
    """The state ``duration`` [s] after s (12,) with the thrusts a (4,) [N] and the force d
    (3,) [N] held: RK4 in steps of ``substep`` [s] and one shorter rest, from the start."""
    F = make_partial_step(params, euler_rates)
    u = np.concatenate([np.asarray(a, dtype=float), np.zeros(3) if d is None else d])
    s = np.asarray(s, dtype=float)
    for h in _pieces(duration, substep):
        s = np.asarray(F(s, u, h)).ravel()
    return s


class Latency:
    """The solver's delay, handed to :func:`quadlab.simulate.closed_loop`.

    Parameters
    ----------
    delay : float, optional
        The fixed delay from the measurement to the new control taking effect [s], >= 0;
        None (default): each solve's own measured wall time (``plan.solve_time``).
    compensate : bool
        Predict the measured state forward over the delay before solving (default False).
    substep : float
        The RK4 step of that prediction [s], > 0; the plant's step (default 0.01 s) makes the
        prediction of a plant of the controller's model exact.

    Attributes
    ----------
    delays : list of float
        The delay that each sample of the last flight flew with [s].
    """

    def __init__(self, delay: float | None = None, compensate: bool = False,
                 substep: float = 0.01) -> None:
        self.delay = None if delay is None else nonnegative("Latency.delay", delay)
        self.compensate = boolean("Latency.compensate", compensate)
        self.substep = positive("Latency.substep", substep)
        self.delays: list[float] = []
        self._mean: np.ndarray | None = None

    def reset(self) -> None:
        """A new flight: forget the delays flown."""
        self.delays, self._mean = [], None

    def applied(self, a) -> np.ndarray:
        """The thrusts (4,) [N] to tell an estimator were applied over the last period: their
        mean over it (a_held for the delay, then the new ones), since an estimator's model
        holds one control per sample; ``a`` itself before the first period."""
        return a if self._mean is None else self._mean

    def expected(self) -> float:
        """The delay the next control will take effect after [s]: the fixed one, or the last
        solve's measured time (0 before the first)."""
        if self.delay is not None:
            return self.delay
        return self.delays[-1] if self.delays else 0.0

    def predicted(self, t: float, s, a_held, d, controller) -> tuple[float, np.ndarray]:
        """The time [s] and the state (12,) to plan from: t and s themselves, or with
        ``compensate`` t + :meth:`expected` and the state the controller's model reaches by
        then with a_held (4,) and d (3,) held, so that the references are those of the time
        the plan starts at."""
        if not self.compensate:
            return t, s
        delay = self.expected()
        return t + delay, predict(s, a_held, d, delay, controller.params,
                                  controller.config.euler_rates, self.substep)

    def fly(self, record, step, plant, forces, a_held, a_new, plan, k0: int, k1: int) -> bool:
        """The plant steps k0..k1-1 of one control period: a_held until the delay is over, then
        a_new (the plant step the switch falls in is split); False once the flight ends.

        ``record`` is the loop's log (its ``fly(step, forces, a, k0, k1)`` flies whole plant
        steps with one control held), ``step`` the plant's RK4 step and ``forces`` (K, 3) the
        external force of every plant step."""
        dt = plant.dt_plant
        delay = plan.solve_time if self.delay is None else self.delay
        delay = min(delay, (k1 - k0) * dt)
        self.delays.append(delay)
        share = delay / ((k1 - k0) * dt)  # of the period that a_held flew
        self._mean = share * np.asarray(a_held) + (1 - share) * np.asarray(a_new)
        whole = min(math.floor(delay / dt + _SPLIT_TOL), k1 - k0)
        rest = delay - whole * dt
        k = k0 + whole
        if not record.fly(step, forces, a_held, k0, k):
            return False
        if rest > _SPLIT_TOL * dt and k < k1:
            partial = make_partial_step(plant.params, plant.euler_rates)

            def split(s, u):  # a_held for the rest of the delay, a_new (in u) after it
                held = np.concatenate([a_held, np.asarray(u).ravel()[N_INPUTS:]])
                return partial(partial(s, held, rest), u, dt - rest)

            if not record.fly(split, forces, a_new, k, k + 1):
                return False
            k += 1
        return record.fly(step, forces, a_new, k, k1)
