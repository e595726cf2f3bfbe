"""Where every block of the NLP lives: the decision vector W, the constraints g, the parameters P.

Nobody slices W, g or P by hand; they use the index arrays and the ``pack``/``unpack`` helpers
here. Every layout is built from the sizes in :mod:`quadlab.sizes`.

Names
-----
The math writes the state ``s`` (12,) and the rotor thrusts ``a`` (4,), and so do the layouts:
``DecisionLayout.s`` holds the positions of s_0..s_N in W, ``DecisionLayout.a`` those of
a_0..a_{N-1}. Results hold the same blocks as trajectory matrices, named as in the OCP's
matrix form: ``X`` (N+1, 12), row k the state s_k, and ``U`` (N, 4), row k the thrusts a_k.

Decision vector W
-----------------
- ``"seed"`` (multiple shooting): the seed's ``W = [a_0 .. a_{N-1}, s_0 .. s_N]``, then the
  slacks, if any;
- ``"stagewise"`` (multiple shooting): ``W = [s_0, a_0, s_1, a_1, ..., s_{N-1}, a_{N-1}, s_N]``,
  the order that structure-exploiting solvers (fatrop, hpipm) need. Its g is ordered stage by
  stage as well: the dynamics of step k, then the path constraints of node k;
- single shooting (:meth:`DecisionLayout.single_shooting`): ``W = [a_0 .. a_{N-1}]`` and the
  slacks; the states are rolled out, so the ``s`` block is empty.

Parameters P
------------
:class:`ParameterLayout` names the blocks of P (the measured state, the state reference of
every node, the weights, the control reference of every stage, the soft penalty). A new block
is one more row of its table; callers that ``pack`` by name do not change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import _validate
from .sizes import N_INPUTS, N_STATES

LayoutName = Literal["seed", "stagewise"]

__all__ = [
    "ConstraintLayout",
    "DecisionLayout",
    "EstimationLayout",
    "LayoutName",
    "ParameterLayout",
    "shift_rows",
    "translate",
]


def shift_rows(values: np.ndarray) -> np.ndarray:
    """Drop the first row and repeat the last: the receding-horizon shift of a (n, m) array."""
    values = np.asarray(values)
    return np.concatenate([values[1:], values[-1:]], axis=0)


class _Counter:
    """Hands out consecutive positions, block by block."""

    def __init__(self) -> None:
        self.n = 0

    def take(self, count: int) -> np.ndarray:
        idx = np.arange(self.n, self.n + count)
        self.n += count
        return idx

    def block(self, shape: tuple[int, ...]) -> np.ndarray:
        return self.take(int(np.prod(shape, dtype=int))).reshape(shape)


# -- the decision vector W ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DecisionLayout:
    """Index arrays of the decision vector W.

    Attributes
    ----------
    N : int
        Horizon.
    name : {"seed", "stagewise"}
        The order of W (single shooting uses the seed's order of the controls).
    a : (N, 4) int ndarray
        Positions of the thrusts a_k in W.
    s : (N+1, 12) int ndarray
        Positions of the states s_k in W; (N+1, 0) for single shooting.
    slack_obs : (N, n_obs) int ndarray
        Positions of the obstacle slacks (empty unless soft).
    slack_state : (N, 12) int ndarray
        Positions of the state-bound slacks of s_1..s_N (empty unless soft).
    size : int
        Length of W.
    """

    N: int
    name: LayoutName
    a: np.ndarray
    s: np.ndarray
    slack_obs: np.ndarray
    slack_state: np.ndarray
    size: int

    @classmethod
    def build(
        cls,
        N: int,
        n_obs: int = 0,
        soft: bool = False,
        name: LayoutName = "seed",
        soft_states: bool | None = None,
    ) -> DecisionLayout:
        """Lay out W of multiple shooting for horizon N, n_obs obstacles and optional slacks:
        obstacle slacks with ``soft``, state-bound slacks with ``soft_states`` (default: as
        ``soft``)."""
        name = _validate.choice("layout", name, LayoutName)
        soft_states = soft if soft_states is None else soft_states
        if name == "stagewise" and (soft or soft_states):
            raise ValueError(
                "the 'stagewise' layout does not support soft constraints: use "
                "MPCConfig(soft=False, soft_states=False)"
            )
        c = _Counter()
        if name == "seed":
            a = c.block((N, N_INPUTS))
            s = c.block((N + 1, N_STATES))
        else:
            s_rows, a_rows = [], []
            for _ in range(N):
                s_rows.append(c.take(N_STATES))
                a_rows.append(c.take(N_INPUTS))
            s_rows.append(c.take(N_STATES))
            a, s = np.array(a_rows), np.array(s_rows)
        return cls._with_slacks(c, N, name, a, s, n_obs, soft, soft_states)

    @classmethod
    def single_shooting(
        cls, N: int, n_obs: int = 0, soft: bool = False, soft_states: bool | None = None
    ) -> DecisionLayout:
        """Lay out W of single shooting: the thrusts, then the slacks; no states."""
        c = _Counter()
        a = c.block((N, N_INPUTS))
        s = np.zeros((N + 1, 0), dtype=int)
        soft_states = soft if soft_states is None else soft_states
        return cls._with_slacks(c, N, "seed", a, s, n_obs, soft, soft_states)

    @classmethod
    def _with_slacks(
        cls, c: _Counter, N, name, a, s, n_obs: int, soft: bool, soft_states: bool
    ) -> DecisionLayout:
        slack_obs = c.block((N, n_obs if soft else 0))
        slack_state = c.block((N, N_STATES if soft_states else 0))
        return cls(N, name, a, s, slack_obs, slack_state, c.n)

    @property
    def slacks(self) -> np.ndarray:
        """Positions of every slack, obstacle slacks first (1-D)."""
        return np.concatenate([self.slack_obs.ravel(), self.slack_state.ravel()])

    def pack(self, U, X, slack_obs=None, slack_state=None) -> np.ndarray:
        """Stack U (N, 4), X (N+1, 12) and optional slacks into W (size,)."""
        W = np.zeros(self.size)
        W[self.a] = U
        W[self.s] = X
        if slack_obs is not None:
            W[self.slack_obs] = slack_obs
        if slack_state is not None:
            W[self.slack_state] = slack_state
        return W

    def unpack(self, W) -> tuple[np.ndarray, np.ndarray]:
        """Split W into U (N, 4) and X (N+1, 12) ((N+1, 0) for single shooting)."""
        W = np.asarray(W, dtype=float).ravel()
        return W[self.a], W[self.s]

    def shift(self, W) -> np.ndarray:
        """The receding-horizon shift of a vector laid out like W (values or multipliers)."""
        W = np.asarray(W, dtype=float).ravel()
        out = W.copy()
        for idx in (self.a, self.s, self.slack_obs, self.slack_state):
            if idx.size:
                out[idx] = shift_rows(W[idx])
        return out


# -- the constraint vector g -------------------------------------------------------------------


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
            dyn = c.block((N, n_dyn))
            obs = c.block((N, n_obs))
            lo = c.block((N, n_state))
            hi = c.block((N, n_state))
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


def translate(
    W, lam_x, lam_g, src: tuple[DecisionLayout, ConstraintLayout],
    dst: tuple[DecisionLayout, ConstraintLayout], rho: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A primal-dual point of one multiple-shooting NLP in the layout of a harder or softer
    twin of the same horizon and obstacles (hard and soft state bounds, hard and soft
    obstacles), so that a switch between them keeps the warm start's multipliers.

    W's thrusts and states carry over and new slacks start at 0. A state bound's multiplier
    moves between a bound on W (``lam_x``, hard) and its two rows of g (``lam_g``, soft: the
    negative part on the lower row, the positive part on the upper); the rows of s0, the
    dynamics and the obstacles keep theirs. A new slack at 0 gets the multiplier of its
    bound sigma >= 0 that stationarity asks for, ``-(rho - |multiplier of its row(s)|)``, with
    CasADi's sign convention (``L = J + lam_x' W + lam_g' g``).

    Parameters
    ----------
    W, lam_x : (src.size,) array_like
    lam_g : (gsrc.size,) array_like
    src, dst : (DecisionLayout, ConstraintLayout)
        The layouts of the point and of the result.
    rho : float
        The exact penalty's weight.

    Returns
    -------
    W, lam_x : (dst.size,) ndarray
    lam_g : (gdst.size,) ndarray
    """
    (lay, glay), (lay2, glay2) = src, dst
    W, lam_x, lam_g = (np.asarray(v, dtype=float).ravel() for v in (W, lam_x, lam_g))
    W2 = lay2.pack(*lay.unpack(W))
    lam_x2 = lay2.pack(*lay.unpack(lam_x))
    lam_g2 = np.zeros(glay2.size)
    for name in ("init", "dynamics", "obstacles"):
        a, b = getattr(glay, name), getattr(glay2, name)
        if a.shape == b.shape:
            lam_g2[b] = lam_g[a]
    # The multiplier of each state bound of s_1..s_N, from wherever src keeps it.
    if glay.state_lower.size:
        m = lam_g[glay.state_lower] + lam_g[glay.state_upper]
    else:
        m = lam_x[lay.s[1:]]
    if glay2.state_lower.size:
        lam_x2[lay2.s[1:]] = 0.0
        lam_g2[glay2.state_lower], lam_g2[glay2.state_upper] = np.minimum(m, 0), np.maximum(m, 0)
        if lay2.slack_state.size:
            lam_x2[lay2.slack_state] = -np.maximum(rho - np.abs(m), 0.0)
    else:
        lam_x2[lay2.s[1:]] = m
    if lay2.slack_obs.size and not lay.slack_obs.size:
        lam_x2[lay2.slack_obs] = -np.maximum(rho - np.abs(lam_g2[glay2.obstacles]), 0.0)
    elif lay2.slack_obs.size:
        lam_x2[lay2.slack_obs] = lam_x[lay.slack_obs]
        W2[lay2.slack_obs] = W[lay.slack_obs]
    if lay2.slack_state.size and lay.slack_state.size:
        lam_x2[lay2.slack_state] = lam_x[lay.slack_state]
        W2[lay2.slack_state] = W[lay.slack_state]
    return W2, lam_x2, lam_g2


# -- the parameter vector P --------------------------------------------------------------------

# The blocks of P in their order: (name, shape, default), for horizon N. The references hold one
# row per node: s_ref_k for the nodes k = 0..N, a_ref_k for the controls k = 0..N-1; ``pack``
# broadcasts a single (12,) or (4,) row to every node, which is point-to-point. A block without a
# default must be given to ``pack``; one with a default may be left out, so a new block need not
# change the callers that pack P.
def _parameter_blocks(N: int) -> tuple[tuple[str, tuple[int, ...], float | None], ...]:
    return (
        ("s0", (N_STATES,), None),
        ("s_ref", (N + 1, N_STATES), None),
        ("q", (N_STATES,), None),
        ("r", (N_INPUTS,), None),
        ("qf", (N_STATES,), None),
        ("a_ref", (N, N_INPUTS), None),
        ("rho", (), None),
        # The disturbance estimate (a world-frame force [N]); zero for a nominal controller.
        ("d", (3,), 0.0),
        # The off-diagonal part of a full terminal weight (the LQR's P); zero for a diagonal one.
        ("qf_cross", (N_STATES, N_STATES), 0.0),
    )


@dataclass(frozen=True, eq=False)
class ParameterLayout:
    """Index arrays of the NLP parameter vector P.

    Attributes
    ----------
    N : int
        Horizon.
    s0 : (12,) int ndarray
        The measured state.
    s_ref : (N+1, 12) int ndarray
        The reference state of each node, row k for s_k (all rows equal: point-to-point).
    q, qf : (12,) int ndarray
        Diagonals of the stage and terminal state weights Q and Qf.
    r : (4,) int ndarray
        Diagonal of the control weight R.
    a_ref : (N, 4) int ndarray
        The control reference of the control cost [N], row k for a_k.
    rho : () int ndarray
        The soft-constraint penalty (one entry).
    d : (3,) int ndarray
        The estimated world-frame disturbance force [N] in the prediction model (default 0).
    qf_cross : (12, 12) int ndarray
        The off-diagonal part of a full terminal weight (default 0; used by the NLP only with
        ``MPCConfig(terminal_cost="lqr")``).
    size : int
        Length of P.
    """

    N: int
    s0: np.ndarray
    s_ref: np.ndarray
    q: np.ndarray
    r: np.ndarray
    qf: np.ndarray
    a_ref: np.ndarray
    rho: np.ndarray
    d: np.ndarray
    qf_cross: np.ndarray
    size: int

    @classmethod
    def build(cls, N: int) -> ParameterLayout:
        """Lay out P for horizon N, block after block in the order of the attributes above."""
        c = _Counter()
        blocks = {name: c.block(shape) for name, shape, _ in _parameter_blocks(N)}
        return cls(N, **blocks, size=c.n)

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the blocks, in their order in P."""
        return tuple(name for name, _, _ in _parameter_blocks(self.N))

    def pack(self, **values) -> np.ndarray:
        """P (size,) from its blocks by name; each value is broadcast to its block's shape.

        ``ValueError`` for an unknown or missing block, or a value that does not fit.
        """
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise ValueError(f"ParameterLayout.pack: unknown blocks {unknown}; has {self.names}")
        P = np.zeros(self.size)
        for name, shape, default in _parameter_blocks(self.N):
            if name not in values and default is None:
                raise ValueError(f"ParameterLayout.pack needs the block {name!r}")
            value = values.get(name, default)
            try:
                P[getattr(self, name)] = np.broadcast_to(np.asarray(value, dtype=float), shape)
            except (TypeError, ValueError):
                raise ValueError(
                    f"ParameterLayout.pack: {name} must be numbers of shape {shape}, "
                    f"got {value!r}"
                ) from None
        return P

    def unpack(self, P) -> dict[str, np.ndarray]:
        """The blocks of P (size,) by name, each in its block's shape."""
        P = np.asarray(P, dtype=float).ravel()
        if P.shape != (self.size,):
            raise ValueError(f"P must have shape ({self.size},), got {P.shape}")
        return {name: P[getattr(self, name)] for name in self.names}

    def symbols(self, P) -> dict:
        """The blocks of a symbolic (CasADi) P, each as a column, by name."""
        return {name: P[getattr(self, name).ravel().tolist()] for name in self.names}

    def stage_symbols(self, P, name: str) -> list:
        """The rows of a per-node block (``"s_ref"``, ``"a_ref"``) of a symbolic P, one column
        per node."""
        return [P[row.tolist()] for row in getattr(self, name)]


@dataclass(frozen=True, eq=False)
class EstimationLayout:
    """Index arrays of the moving-horizon estimator's NLP (see :class:`quadlab.estimation.MHE`).

    Its decision vector holds the augmented states ``z_j = [s_j; d_j]`` of the window nodes
    j = 0..M; its parameter vector holds the measurements y_0..y_M, the applied thrusts
    a_0..a_{M-1} and the arrival prior z_bar.

    Attributes
    ----------
    M : int
        Window length [samples].
    z : (M+1, n_z) int ndarray
        Positions of z_j in the decision vector.
    y : (M+1, n_s) int ndarray
        Positions of the measurements in the parameter vector.
    a : (M, n_a) int ndarray
        Positions of the applied thrusts in the parameter vector.
    prior : (n_z,) int ndarray
        Position of the arrival prior in the parameter vector.
    size, param_size : int
        Lengths of the decision and the parameter vectors.
    """

    M: int
    z: np.ndarray
    y: np.ndarray
    a: np.ndarray
    prior: np.ndarray
    size: int
    param_size: int

    @classmethod
    def build(
        cls, M: int, n_s: int = N_STATES, n_d: int = 3, n_a: int = N_INPUTS
    ) -> EstimationLayout:
        """Lay out a window of M samples for n_s states, n_d disturbances and n_a inputs."""
        w, p = _Counter(), _Counter()
        z = w.take((M + 1) * (n_s + n_d)).reshape(M + 1, n_s + n_d)
        y = p.take((M + 1) * n_s).reshape(M + 1, n_s)
        a = p.take(M * n_a).reshape(M, n_a)
        prior = p.take(n_s + n_d)
        return cls(M, z, y, a, prior, w.n, p.n)

    def pack(self, Z) -> np.ndarray:
        """The decision vector from the window's augmented states Z (M+1, n_z)."""
        w = np.zeros(self.size)
        w[self.z] = Z
        return w

    def pack_params(self, Y, A, prior) -> np.ndarray:
        """The parameter vector from Y (M+1, n_s), A (M, n_a) and the prior (n_z,)."""
        p = np.zeros(self.param_size)
        p[self.y], p[self.a], p[self.prior] = Y, A, prior
        return p

    def shift(self, w) -> np.ndarray:
        """The window moved on by one sample, the last node repeated (a warm start)."""
        w = np.asarray(w, dtype=float).ravel()
        out = w.copy()
        out[self.z] = shift_rows(w[self.z])
        return out
