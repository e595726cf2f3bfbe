"""Where every block of the NLP lives: the decision vector W and the constraint vector g.

Nobody slices W or g by hand; they use the index arrays and the ``pack``/``unpack`` helpers here.

Two layouts of W exist:

- ``"seed"``: the seed's ``W = [a_0 .. a_{N-1}, s_0 .. s_N]`` (then the slacks, if any);
- ``"stagewise"``: ``W = [s_0, a_0, s_1, a_1, ..., s_{N-1}, a_{N-1}, s_N]``, the order that
  structure-exploiting solvers (fatrop) need. Its g is ordered stage by stage as well: the
  dynamics of step k, then the path constraints of node k.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .params import N_INPUTS, N_STATES

LayoutName = Literal["seed", "stagewise"]

__all__ = ["ConstraintLayout", "DecisionLayout", "shift_rows"]


def shift_rows(values: np.ndarray) -> np.ndarray:
    """Drop the first row and repeat the last: the receding-horizon shift of a (n, m) array."""
    values = np.asarray(values)
    return np.concatenate([values[1:], values[-1:]], axis=0)


class _Counter:
    def __init__(self) -> None:
        self.n = 0

    def take(self, count: int) -> np.ndarray:
        idx = np.arange(self.n, self.n + count)
        self.n += count
        return idx


@dataclass(frozen=True, eq=False)
class DecisionLayout:
    """Index arrays of the decision vector W.

    Attributes
    ----------
    N : int
        Horizon.
    name : {"seed", "stagewise"}
    u : (N, 4) int ndarray
        Positions of a_k in W.
    x : (N+1, 12) int ndarray
        Positions of s_k in W.
    slack_obs : (N, n_obs) int ndarray
        Positions of the obstacle slacks (empty unless soft).
    slack_state : (N, 12) int ndarray
        Positions of the state-bound slacks of s_1..s_N (empty unless soft).
    size : int
        Length of W.
    """

    N: int
    name: LayoutName
    u: np.ndarray
    x: np.ndarray
    slack_obs: np.ndarray
    slack_state: np.ndarray
    size: int

    @classmethod
    def build(
        cls, N: int, n_obs: int = 0, soft: bool = False, name: LayoutName = "seed"
    ) -> DecisionLayout:
        """Lay out W for horizon N, n_obs obstacles and optional slacks."""
        c = _Counter()
        if name == "seed":
            u = c.take(N * N_INPUTS).reshape(N, N_INPUTS)
            x = c.take((N + 1) * N_STATES).reshape(N + 1, N_STATES)
        elif name == "stagewise":
            if soft:
                raise ValueError("the 'stagewise' layout does not support soft constraints")
            xs, us = [], []
            for _ in range(N):
                xs.append(c.take(N_STATES))
                us.append(c.take(N_INPUTS))
            xs.append(c.take(N_STATES))
            u, x = np.array(us), np.array(xs)
        else:
            raise ValueError(f"layout must be 'seed' or 'stagewise', got {name!r}")
        slack_obs = c.take(N * n_obs if soft else 0).reshape(N, n_obs if soft else 0)
        slack_state = c.take(N * N_STATES if soft else 0).reshape(N, N_STATES if soft else 0)
        return cls(N, name, u, x, slack_obs, slack_state, c.n)

    def pack(self, U, X, slack_obs=None, slack_state=None) -> np.ndarray:
        """Stack U (N, 4), X (N+1, 12) and optional slacks into W (size,)."""
        W = np.zeros(self.size)
        W[self.u] = U
        W[self.x] = X
        if slack_obs is not None:
            W[self.slack_obs] = slack_obs
        if slack_state is not None:
            W[self.slack_state] = slack_state
        return W

    def unpack(self, W) -> tuple[np.ndarray, np.ndarray]:
        """Split W into U (N, 4) and X (N+1, 12)."""
        W = np.asarray(W, dtype=float).ravel()
        return W[self.u], W[self.x]

    def shift(self, W) -> np.ndarray:
        """The receding-horizon shift of a vector laid out like W (values or multipliers)."""
        W = np.asarray(W, dtype=float).ravel()
        out = W.copy()
        for idx in (self.u, self.x, self.slack_obs, self.slack_state):
            if idx.size:
                out[idx] = shift_rows(W[idx])
        return out


@dataclass(frozen=True, eq=False)
class ConstraintLayout:
    """Index arrays of the constraint vector g.

    Attributes
    ----------
    init : (12,) int ndarray
        ``s_0 - s0 = 0``.
    dynamics : (N, 12) int ndarray
        ``s_{k+1} - F(s_k, a_k) = 0`` (multiple shooting; empty for single shooting).
    obstacles : (N, n_obs) int ndarray
        ``h_j(s_{k+1}) (+ slack) >= 0``, row k for node k+1.
    state_lower, state_upper : (N, 12) int ndarray
        State bounds of s_1..s_N written as constraints (soft or single shooting; else empty).
    size : int
    """

    init: np.ndarray
    dynamics: np.ndarray
    obstacles: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    size: int

    @classmethod
    def build(
        cls,
        N: int,
        n_obs: int,
        multiple_shooting: bool = True,
        state_rows: bool = False,
        stagewise: bool = False,
    ) -> ConstraintLayout:
        """Lay out g. ``stagewise`` orders it per stage k as fatrop's structure detection reads
        it: first the gap-closing dynamics of step k (s_{k+1} - F(s_k, a_k)), then the path
        constraints of node k (the initial condition for k = 0, the obstacles for k >= 1), and
        last the path constraints of node N."""
        c = _Counter()
        n_state = N_STATES if state_rows else 0
        n_dyn = N_STATES if multiple_shooting else 0
        if not stagewise:
            init = c.take(N_STATES)
            dyn = c.take(N * n_dyn).reshape(N, n_dyn)
            obs = c.take(N * n_obs).reshape(N, n_obs)
            lo = c.take(N * n_state).reshape(N, n_state)
            hi = c.take(N * n_state).reshape(N, n_state)
            return cls(init, dyn, obs, lo, hi, c.n)
        if state_rows:
            raise ValueError("the 'stagewise' layout keeps state bounds as bounds on W")
        dyn = np.zeros((N, n_dyn), dtype=int)
        obs = np.zeros((N, n_obs), dtype=int)
        # A row that leads with identity on s_{k+1} opens stage k+1 for fatrop, so the
        # initial condition s_0 - s0 must not come first (it would open a stage of its own),
        # and the obstacle rows of node k (row k-1) must follow the dynamics of step k.
        dyn[0] = c.take(n_dyn)
        init = c.take(N_STATES)
        for k in range(1, N):
            dyn[k] = c.take(n_dyn)
            obs[k - 1] = c.take(n_obs)
        obs[N - 1] = c.take(n_obs)
        empty = np.zeros((N, 0), dtype=int)
        return cls(init, dyn, obs, empty, empty, c.n)

    def shift(self, lam_g) -> np.ndarray:
        """The receding-horizon shift of constraint multipliers."""
        lam_g = np.asarray(lam_g, dtype=float).ravel()
        out = lam_g.copy()
        for idx in (self.dynamics, self.obstacles, self.state_lower, self.state_upper):
            if idx.size:
                out[idx] = shift_rows(lam_g[idx])
        return out
