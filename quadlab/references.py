"""Reference objects: what each solve aims at, given the time, the state and the estimate.

A reference is a callable ``reference(t, s, d) -> StageReference`` handed to
:func:`quadlab.simulate.closed_loop`. Each concept is one small object:

- :class:`Target`: the fixed target at every node (what the loop uses without a reference);
- :class:`CorrectedTarget`: the steady state and thrusts that hold the target under the
  estimated force d (:func:`quadlab.estimation.steady_target`), the offset-free target;
- :class:`Hold`: another reference, with stiffer weights once the vehicle is near the target;
- the planned-path guide and the trajectory tracker of :mod:`quadlab.guidance`.
"""

from __future__ import annotations

import numpy as np

from . import _validate
from .dynamics import POS
from .estimation import steady_target
from .ocp import StageReference
from .params import QuadParams, Weights

__all__ = ["FAST_HOLD_WEIGHTS", "HOLD_WEIGHTS", "CorrectedTarget", "Hold", "Target", "hold_weights"]

HOLD_WEIGHTS = Weights(
    q_diag=(500.0,) * 3 + (5.0,) * 3 + (50.0,) * 3 + (1.0,) * 3,
    r_diag=(0.3,) * 4,
    qf_diag=(5000.0,) * 3 + (5.0,) * 3 + (50.0,) * 3 + (1.0,) * 3,
)
"""Stiff weights for holding the target against gusts: position stiff, attitude and rates almost
free. Stiffer ones hold gusts tighter but turn a lighter plant into a limit cycle (notebook 09)."""

FAST_HOLD_WEIGHTS = Weights(
    q_diag=(16000.0,) * 3 + (5.0,) * 3 + (300.0,) * 3 + (1.0,) * 3,
    r_diag=(0.3,) * 4,
    qf_diag=(160000.0,) * 3 + (5.0,) * 3 + (300.0,) * 3 + (1.0,) * 3,
)
"""The hold weights of the fast loop (a control period of 20 ms): 32 times the position weight
and 6 times the velocity weight of :data:`HOLD_WEIGHTS`. Re-solved five times as often, the loop
holds these without the limit cycle: tuned on the fast full stack's six worst gusty flights of
the robustness sweep (1 N of wind with gusts and noise; their mean error over the last 2 s fell
from 1.8-3.3 cm to 1.0-1.8 cm, the position weight tried at 1000, 2000, 4000, 8000, 12000 and
16000) and checked on the lightest and the heaviest plants (mass x0.7 and x1.4), which hold
within 0.6 and 0.9 cm."""


def hold_weights(control_period: float) -> Weights:
    """The hold weights for a loop re-solved every ``control_period`` [s]: the course's at
    10 Hz, :data:`FAST_HOLD_WEIGHTS` when it re-solves faster."""
    if _validate.positive("control_period", control_period) >= 0.1 - 1e-9:
        return HOLD_WEIGHTS
    return FAST_HOLD_WEIGHTS


class Target:
    """The fixed target at every node, hover thrust as the control reference.

    Parameters
    ----------
    target : (12,) array_like
    """

    def __init__(self, target) -> None:
        self.target = _validate.state("target", target)

    def __call__(self, t: float, s, d=None) -> StageReference:
        """The reference at time t [s] for the state s (12,) under the estimate d (3,)."""
        return StageReference(self.target)


class CorrectedTarget:
    """The target corrected by the disturbance estimate: the steady state and thrusts that hold
    it under d; the plain target without an estimate.

    Parameters
    ----------
    target : (12,) array_like
    params : QuadParams, optional
        The prediction model.
    """

    def __init__(self, target, params: QuadParams | None = None) -> None:
        self.target = _validate.state("target", target)
        self.params = QuadParams() if params is None else params

    def __call__(self, t: float, s, d=None) -> StageReference:
        """The steady (s_ref, a_ref) under d."""
        if d is None:
            return StageReference(self.target)
        d = _validate.vector("d", d, 3)  # a malformed estimate is an error, not a transient
        try:
            return StageReference(*steady_target(self.target, d, self.params))
        except ValueError:
            # An estimate that cancels gravity (a transient, far from any real wind) has no
            # upright steady state; aim at the plain target until the estimate settles.
            return StageReference(self.target)


class Hold:
    """Another reference, with the hold weights while the vehicle is near the target.

    Flying to the target wants gentle weights: stiff ones fly at the speed bound and cut the
    corners between the nodes into the obstacle buffers. Holding it against gusts wants stiff
    ones. The weights are NLP parameters, so nothing is rebuilt.

    Parameters
    ----------
    inner : callable
        The reference to hold with (its references are kept).
    target : (12,) array_like
    weights : Weights
        Default :data:`HOLD_WEIGHTS`.
    radius : float
        Distance to the target below which the weights apply [m], > 0. Default 0.5.
    """

    def __init__(self, inner, target, weights: Weights = HOLD_WEIGHTS, radius: float = 0.5):
        self.inner = inner
        self.target = _validate.state("target", target)
        self.weights = _validate.instance("weights", weights, Weights)
        self.radius = _validate.positive("radius", radius)

    @property
    def path(self):
        """The inner reference's planned path, if it has one."""
        return getattr(self.inner, "path", None)

    @property
    def status(self) -> str:
        """The inner reference's guidance status (``"off"`` for a target)."""
        return getattr(self.inner, "status", "off")

    def __call__(self, t: float, s, d=None) -> StageReference:
        """The inner reference, with the hold weights within ``radius`` of the target."""
        ref = self.inner(t, s, d)
        if np.linalg.norm(np.asarray(s)[POS] - self.target[POS]) >= self.radius:
            return ref
        return StageReference(ref.s, ref.a, self.weights)
