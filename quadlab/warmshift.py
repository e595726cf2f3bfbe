"""The warm start shifted by one control period on the prediction's time grid.

After a control period tau the next solve's node k sits at ``t_k + tau`` on the old plan's time
axis (``t_k`` the node times of :class:`quadlab.grid.TimeGrid`). The shifted guess is the old
plan evaluated there:

- states linearly interpolated between the old nodes around ``t_k + tau``;
- thrusts piecewise constant: new interval k gets the old thrust in force at ``t_k + tau``;
- past the horizon's end the last node and the last thrust are repeated;
- slacks, and every multiplier, come from the nearest old node (or the interval in force): a
  multiplier belongs to an active constraint, which interpolation would half switch off.

On the course's uniform grid with tau = dt this is the one-node shift of
:meth:`quadlab.ocp.DecisionLayout.shift` (drop the first row, repeat the last), and it is
computed by it. The shift of W is linear, ``W_new = (1 - w) W[lo] + w W[hi]`` entry by entry,
so it can also run inside a CasADi Function (:meth:`PlanShift.symbolic`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .grid import TIME_TOL, TimeGrid, control_period, time_grid
from .ocp import ConstraintLayout, DecisionLayout

__all__ = ["PlanShift", "advanced", "locate"]


def locate(node_times: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where times fall on a grid: the interval index j (the last node at or before each time,
    N past the end) and the fraction w in [0, 1) of interval j they lie at.

    Parameters
    ----------
    node_times : (N+1,) ndarray
        Increasing node times [s], from 0.
    query : (M,) ndarray
        Times [s] >= 0.

    Returns
    -------
    j : (M,) int ndarray
        In 0..N; N for a time at or past the last node (then w = 0).
    w : (M,) ndarray
        ``(q - t_j) / (t_{j+1} - t_j)``; a fraction within 1e-9 of a node is that node.
    """
    T, N = node_times[-1], len(node_times) - 1
    j = np.searchsorted(node_times, query + TIME_TOL * T, side="right") - 1
    j = np.clip(j, 0, N)
    inside = j < N
    w = np.zeros(len(query))
    h = np.diff(node_times)
    w[inside] = (query[inside] - node_times[j[inside]]) / h[j[inside]]
    w = np.where(np.abs(w) < TIME_TOL, 0.0, np.clip(w, 0.0, 1.0))
    return j, w


@dataclass(frozen=True, eq=False)
class PlanShift:
    """The shift of a plan (W and its multipliers) by one control period.

    Attributes
    ----------
    lo, hi : (n_w,) int ndarray
        The entries of the old W that each new entry interpolates between.
    weight : (n_w,) ndarray
        The interpolation weight of ``hi`` (0 for every entry that is not a state).
    dual_x : (n_w,) int ndarray
        The old entry of lam_x that each new one takes.
    dual_g : (n_g,) int ndarray
        The old entry of lam_g that each new one takes.
    one_node : bool
        Whether this is the plain one-node shift (uniform grid, tau = its step).
    layout, glayout : DecisionLayout, ConstraintLayout
    """

    lo: np.ndarray
    hi: np.ndarray
    weight: np.ndarray
    dual_x: np.ndarray
    dual_g: np.ndarray
    one_node: bool
    layout: DecisionLayout
    glayout: ConstraintLayout

    @classmethod
    def build(cls, grid: TimeGrid, period: float, layout: DecisionLayout,
              glayout: ConstraintLayout) -> PlanShift:
        """The shift by ``period`` [s] on ``grid`` of a W laid out by ``layout`` and a g by
        ``glayout``."""
        t = grid.node_times
        N = grid.N
        node, w = locate(t, t + period)              # new node k <- old nodes node, node + 1
        interval = np.minimum(node, N - 1)           # the old thrust in force at t_k + tau
        nearest = np.minimum(node + (w >= 0.5), N)   # the old node closest to t_k + tau
        # Per-node rows of the blocks: states (N+1), thrusts (N), node-k+1 slacks (N).
        rows_s = nearest
        rows_a = interval[:N]
        rows_path = np.maximum(nearest[1:] - 1, 0)   # row k is node k+1
        lo, hi, weight = (np.arange(layout.size), np.arange(layout.size),
                          np.zeros(layout.size))
        dual_x = np.arange(layout.size)
        for block, rows in ((layout.a, rows_a), (layout.slack_obs, rows_path),
                            (layout.slack_state, rows_path)):
            if block.size:
                lo[block] = hi[block] = dual_x[block] = block[rows]
        if layout.s.size:
            lo[layout.s] = layout.s[node]
            hi[layout.s] = layout.s[np.minimum(node + 1, N)]
            weight[layout.s] = w[:, None]
            dual_x[layout.s] = layout.s[rows_s]
        dual_g = np.arange(glayout.size)
        for block, rows in ((glayout.dynamics, rows_a), (glayout.obstacles, rows_path),
                            (glayout.state_lower, rows_path), (glayout.state_upper, rows_path)):
            if block.size:
                dual_g[block] = block[rows]
        one_node = grid.is_uniform() and abs(period - grid.steps[0]) <= TIME_TOL * period
        return cls(lo, hi, weight, dual_x, dual_g, one_node, layout, glayout)

    def W(self, W) -> np.ndarray:
        """The shifted primal point (n_w,)."""
        W = np.asarray(W, dtype=float).ravel()
        if self.one_node:
            return self.layout.shift(W)
        out = W[self.lo]
        frac = self.weight > 0
        out[frac] = (1 - self.weight[frac]) * W[self.lo[frac]] + self.weight[frac] * W[
            self.hi[frac]]
        return out

    def lam_x(self, lam_x) -> np.ndarray:
        """The shifted bound multipliers (n_w,)."""
        lam_x = np.asarray(lam_x, dtype=float).ravel()
        return self.layout.shift(lam_x) if self.one_node else lam_x[self.dual_x]

    def lam_g(self, lam_g) -> np.ndarray:
        """The shifted constraint multipliers (n_g,)."""
        lam_g = np.asarray(lam_g, dtype=float).ravel()
        return self.glayout.shift(lam_g) if self.one_node else lam_g[self.dual_g]

    def apply(self, W, lam_x, lam_g) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The shifted primal point and multipliers."""
        return self.W(W), self.lam_x(lam_x), self.lam_g(lam_g)

    def symbolic(self, w: ca.MX) -> ca.MX:
        """The shift of a symbolic W (n_w, 1), for a CasADi Function."""
        if self.one_node or not np.any(self.weight > 0):
            return w[ca.DM(self.lo.astype(float)).nonzeros()]
        lo, hi = (w[ca.DM(i.astype(float)).nonzeros()] for i in (self.lo, self.hi))
        return (1 - ca.DM(self.weight)) * lo + ca.DM(self.weight) * hi


def advanced(plan, config):
    """A plan (:class:`~quadlab.nmpc.MPCSolution`) one control period of ``config`` later, on
    its grid: X interpolated and U held as in the shift of W, which shifts W and the
    multipliers; ``law="shifted"``, ``age`` one more. On the course's grid this is
    ``plan.advanced()``, the one-node shift."""
    grid, period = time_grid(config), control_period(config)
    shift = PlanShift.build(grid, period, plan.layout, plan.glayout)
    if shift.one_node:
        return plan.advanced()
    t = grid.node_times
    node, w = locate(t, t + period)
    X = plan.X[node] + w[:, None] * (plan.X[np.minimum(node + 1, grid.N)] - plan.X[node])
    W, lam_x, lam_g = shift.apply(plan.W, plan.lam_x, plan.lam_g)
    return replace(plan, U=plan.U[np.minimum(node[:-1], grid.N - 1)], X=X, W=W, lam_x=lam_x,
                   lam_g=lam_g, law="shifted", age=plan.age + 1)
