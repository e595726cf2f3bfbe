"""The NLP's one home: the layouts of W, g and P, and the transcription of the OCP.

The optimal control problem over the horizon N:

    min_{a_k, s_k}  J = sum_{k<N} (s_k - s_r,k)' Q (s_k - s_r,k) + (a_k - a_r,k)' R (a_k - a_r,k)
                        + (s_N - s_r,N)' Qf (s_N - s_r,N)
    s.t.  s_0 = s0,  s_{k+1} = F_rk4(s_k, a_k, dt),
          a_min <= a_k <= a_max,  s_lo <= s_k <= s_hi (k = 1..N),  h_j(s_k) >= 0 (k = 1..N)

on the course's uniform grid. On a grid of steps h_k (:mod:`quadlab.grid`) interval k is
integrated over h_k, and its stage cost is weighted by h_k / dt.

with ``a_r = 0`` for the seed's absolute control cost and ``a_r = a_hover`` for the
``"hover_deviation"`` mode. The references are stage-wise (one row per node); point-to-point is
every node given the same target.

Nobody slices W, g or P by hand; they use the index arrays and the ``pack``/``unpack`` helpers
here.

Names
-----
The math writes the state ``s`` (12,) and the rotor thrusts ``a`` (4,), and so do the layouts:
``DecisionLayout.s`` holds the positions of s_0..s_N in W, ``DecisionLayout.a`` those of
a_0..a_{N-1}. Results hold the same blocks as trajectory matrices: ``X`` (N+1, 12), row k the
state s_k, and ``U`` (N, 4), row k the thrusts a_k.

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
every node, the weights, the control reference of every stage, the soft penalty, the
disturbance estimate). Retuning, a new target or a new estimate changes P, never the solver.

:func:`build_nlp` writes the NLP in named steps: the decision symbols, the dynamics rows, the
obstacle rows, the state-bound rows, the objective and the bounds.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from . import _validate, dynamics
from .dynamics import make_dynamics
from .grid import stage_weights, time_grid
from .integrators import make_rk4
from .moving import Moving, split
from .obstacles import Box, Cylinder, Obstacle, constraint
from .params import MPCConfig, QuadParams, Weights
from .sizes import N_INPUTS, N_STATES

LayoutName = Literal["seed", "stagewise"]
Transcription = Literal["multiple", "single"]

__all__ = [
    "NLP",
    "ConstraintLayout",
    "DecisionLayout",
    "LayoutName",
    "ParameterLayout",
    "StageReference",
    "Transcription",
    "build_nlp",
    "shift_rows",
    "stage_cost",
    "stage_rows",
]


@dataclass(frozen=True, eq=False)
class StageReference:
    """What one solve aims at: the state and control references and the weights.

    Parameters
    ----------
    s : (12,) or (N+1, 12) array_like
        The target, handed to every node, or one reference state per node s_0..s_N.
    a : (4,) or (N, 4) array_like, optional
        The steady thrusts of the ``"hover_deviation"`` control cost [N], for every stage or
        one row per stage; None: hover thrust.
    weights : Weights, optional
        Weights for this solve instead of the config's.
    prediction : ObstaclePrediction, optional
        Where the moving obstacles will be at the nodes 1..N, and their margins
        (:mod:`quadlab.prediction`); needed when the NLP has moving obstacles.
    """

    s: np.ndarray
    a: np.ndarray | None = None
    weights: Weights | None = None
    prediction: object | None = None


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
        Positions of the obstacle slacks (empty unless ``soft_obstacles``).
    slack_state : (N, 12) int ndarray
        Positions of the state-bound slacks of s_1..s_N (empty unless ``soft_states``).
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
        soft_obstacles: bool = False,
        name: LayoutName = "seed",
        soft_states: bool = False,
    ) -> DecisionLayout:
        """Lay out W of multiple shooting for horizon N, n_obs obstacles and optional slacks:
        obstacle slacks with ``soft_obstacles``, state-bound slacks with ``soft_states``."""
        name = _validate.choice("layout", name, LayoutName)
        if name == "stagewise" and (soft_obstacles or soft_states):
            raise ValueError(
                "the 'stagewise' layout does not support soft constraints: use "
                "MPCConfig(soft_obstacles=False, soft_states=False)"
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
        return cls._with_slacks(c, N, name, a, s, n_obs, soft_obstacles, soft_states)

    @classmethod
    def single_shooting(
        cls, N: int, n_obs: int = 0, soft_obstacles: bool = False, soft_states: bool = False
    ) -> DecisionLayout:
        """Lay out W of single shooting: the thrusts, then the slacks; no states."""
        c = _Counter()
        a = c.block((N, N_INPUTS))
        s = np.zeros((N + 1, 0), dtype=int)
        return cls._with_slacks(c, N, "seed", a, s, n_obs, soft_obstacles, soft_states)

    @classmethod
    def _with_slacks(
        cls, c: _Counter, N, name, a, s, n_obs: int, soft_obstacles: bool, soft_states: bool
    ) -> DecisionLayout:
        slack_obs = c.block((N, n_obs if soft_obstacles else 0))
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


# -- the parameter vector P --------------------------------------------------------------------

# The blocks of P in their order: (name, shape, default), for horizon N. The references hold one
# row per node: s_ref_k for the nodes k = 0..N, a_ref_k for the controls k = 0..N-1; ``pack``
# broadcasts a single (12,) or (4,) row to every node, which is point-to-point. A block without a
# default must be given to ``pack``; one with a default may be left out, so a new block need not
# change the callers that pack P.
def _parameter_blocks(N: int, n_moving: int = 0) -> tuple[tuple[str, tuple[int, ...],
                                                                 float | None], ...]:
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
        # Each moving obstacle's predicted offset [m] and margin [m] at the nodes 1..N (row k for
        # node k+1); empty without moving obstacles, so a static NLP's P is as it was.
        ("moving_offset", (N, n_moving, 3), 0.0),
        ("moving_margin", (N, n_moving), 0.0),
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
    moving_offset : (N, n_moving, 3) int ndarray
        The predicted offset of each moving obstacle at the nodes 1..N [m] (default 0).
    moving_margin : (N, n_moving) int ndarray
        The margin [m] its buffers grow by at each node (default 0).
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
    moving_offset: np.ndarray
    moving_margin: np.ndarray
    size: int
    blocks: tuple = field(repr=False, default=())

    @classmethod
    def build(cls, N: int, n_moving: int = 0) -> ParameterLayout:
        """Lay out P for horizon N and n_moving moving obstacles, block after block in the
        order of the attributes above."""
        c = _Counter()
        table = _parameter_blocks(N, n_moving)
        blocks = {name: c.block(shape) for name, shape, _ in table}
        return cls(N, **blocks, size=c.n, blocks=table)

    @property
    def names(self) -> tuple[str, ...]:
        """The names of the blocks, in their order in P."""
        return tuple(name for name, _, _ in self.blocks)

    def pack(self, **values) -> np.ndarray:
        """P (size,) from its blocks by name; each value is broadcast to its block's shape.

        ``ValueError`` for an unknown or missing block, or a value that does not fit.
        """
        P = np.zeros(self.size)
        given = len(values)
        for name, shape, default in self.blocks:
            given -= name in values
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
        if given:
            unknown = sorted(set(values) - set(self.names))
            raise ValueError(f"ParameterLayout.pack: unknown blocks {unknown}; has {self.names}")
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
class NLP:
    """A transcribed NMPC problem, ready for ``casadi.nlpsol``.

    Attributes
    ----------
    problem : dict
        ``{"x": W, "p": P, "f": objective, "g": g}`` as CasADi SX.
    lbw, ubw : (n_w,) ndarray
        Bounds on W.
    lbg, ubg : (n_g,) ndarray
        Bounds on g.
    layout : DecisionLayout
        Where a_k, s_k and the slacks sit in W.
    glayout : ConstraintLayout
        Where each block of constraints sits in g.
    playout : ParameterLayout
        Where each block of parameters sits in P.
    trajectory : casadi.Function
        ``(W, P) -> (U (4 x N), X (12 x N+1))``; for single shooting it rolls the states out.
    cost : casadi.Function
        ``(W, P) -> J``, the seed objective without the slack penalty.
    transcription : {"multiple", "single"}
    equality : list of bool
        Which rows of g are equalities (for solvers that want to know).
    n_w, n_g : int
        Lengths of W and g.
    """

    problem: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    layout: DecisionLayout
    glayout: ConstraintLayout
    playout: ParameterLayout
    trajectory: ca.Function
    cost: ca.Function
    transcription: Transcription
    equality: list = field(default_factory=list)
    n_w: int = field(init=False)
    n_g: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_w", self.layout.size)
        object.__setattr__(self, "n_g", self.glayout.size)


def stage_cost(e, a_dev, q, r):
    """The stage cost ``e' diag(q) e + a_dev' diag(r) a_dev`` of the objective J.

    Parameters
    ----------
    e : (12,) array or CasADi column
        State error s_k - s_ref; numpy arrays may hold one error per row, (n, 12).
    a_dev : (4,) array or CasADi column
        Control deviation a_k - a_ref [N]; (n, 4) with ``e`` of (n, 12).
    q, r : (12,) and (4,) array or CasADi column
        Diagonals of Q and R.

    Returns
    -------
    float, (n,) ndarray or CasADi expression
        The cost; a CasADi expression if any argument is one, the NLP's own form.
    """
    if any(isinstance(v, (ca.SX, ca.MX, ca.DM)) for v in (e, a_dev, q, r)):
        return ca.dot(q * e, e) + ca.dot(r * a_dev, a_dev)
    e, a_dev = np.asarray(e, dtype=float), np.asarray(a_dev, dtype=float)
    q, r = np.asarray(q, dtype=float), np.asarray(r, dtype=float)
    cost = np.sum(q * e * e, axis=-1) + np.sum(r * a_dev * a_dev, axis=-1)
    return float(cost) if np.ndim(cost) == 0 else cost


@dataclass(frozen=True, eq=False)
class _Trajectory:
    """The NLP's symbols: W and P, P's blocks by name, and the thrusts and states they imply."""

    layout: DecisionLayout
    W: ca.SX
    P: ca.SX
    par: dict
    A: list
    S: list


class _Rows:
    """The rows of g, each block put where the constraint layout says."""

    def __init__(self, size: int) -> None:
        self.g: list = [None] * size

    def put(self, rows: np.ndarray, expr) -> None:
        for i, row in enumerate(rows):
            self.g[row] = expr[i]

    def vertcat(self) -> ca.SX:
        return ca.vertcat(*self.g)


def build_nlp(
    params: QuadParams,
    config: MPCConfig,
    obstacles: Iterable[Obstacle] = (),
    transcription: Transcription = "multiple",
    layout: LayoutName = "seed",
) -> NLP:
    """Transcribe the OCP into an NLP.

    Parameters
    ----------
    params : QuadParams
        The prediction model's physical parameters.
    config : MPCConfig
    obstacles : iterable of Cylinder, Box or Moving
        Their constraints act on s_1..s_N; a moving obstacle's at its predicted offset and
        margin of each node, read from P.
    transcription : {"multiple", "single"}
        Multiple shooting (states are decision variables) or single shooting (states eliminated
        by a forward rollout; kept for teaching).
    layout : {"seed", "stagewise"}
        Order of W and g (see :class:`DecisionLayout`).

    Returns
    -------
    NLP
    """
    obstacles = _obstacle_tuple(obstacles)
    transcription = _validate.choice("transcription", transcription, Transcription)
    layout = _validate.choice("layout", layout, LayoutName)
    multiple = transcription == "multiple"
    if not multiple and layout != "seed":
        raise ValueError("single shooting has no states in W; use layout='seed'")
    # The prediction model takes the disturbance estimate d (a parameter) as an external force;
    # F[k] integrates interval k over its own step, one RK4 map per distinct step length.
    f, steps = make_dynamics(params, config.euler_rates, disturbance=True), time_grid(config).steps
    maps = {h: make_rk4(f, h) for h in set(steps)}
    F = [maps[h] for h in steps]
    lay, glay, play = _layouts(config, obstacles, multiple, layout)
    traj = _decision_symbols(lay, play, F, multiple)
    g = _constraint_rows(glay, play, traj, F if multiple else None, obstacles, config)
    J = _objective(traj, play, config.terminal_cost == "lqr", stage_weights(config))
    penalty = _slack_penalty(traj) if config.soft_obstacles or config.soft_states else 0
    lbw, ubw = _decision_bounds(lay, config, multiple)
    lbg, ubg = _constraint_bounds(glay, config)
    equality = [bool(lo == hi) for lo, hi in zip(lbg, ubg, strict=True)]
    W, P = traj.W, traj.P
    trajectory = ca.Function(
        "trajectory", [W, P], [ca.horzcat(*traj.A), ca.horzcat(*traj.S)], ["W", "P"], ["U", "X"]
    )
    cost = ca.Function("cost", [W, P], [J], ["W", "P"], ["J"])
    problem = {"x": W, "p": P, "f": J + penalty, "g": g}
    return NLP(
        problem, lbw, ubw, lbg, ubg, lay, glay, play, trajectory, cost, transcription, equality
    )


def _obstacle_tuple(obstacles: Iterable[Obstacle]) -> tuple[Obstacle, ...]:
    obstacles = tuple(obstacles)
    for i, obs in enumerate(obstacles):
        _validate.instance(f"obstacles[{i}]", obs, (Cylinder, Box, Moving))
    return obstacles


def _layouts(
    config: MPCConfig, obstacles: tuple, multiple: bool, layout: LayoutName
) -> tuple[DecisionLayout, ConstraintLayout, ParameterLayout]:
    """The layouts of W, g and P. Soft bounds and single shooting write state bounds as rows."""
    N, soft_states, n_obs = config.N, config.soft_states, len(obstacles)
    if multiple:
        lay = DecisionLayout.build(N, n_obs, config.soft_obstacles, layout, soft_states)
    else:
        lay = DecisionLayout.single_shooting(N, n_obs, config.soft_obstacles, soft_states)
    state_rows = soft_states or not multiple
    glay = ConstraintLayout.build(N, n_obs, multiple, state_rows, stagewise=layout == "stagewise")
    return lay, glay, ParameterLayout.build(N, len(split(obstacles)[1]))


def _decision_symbols(
    lay: DecisionLayout, play: ParameterLayout, F: list, multiple: bool
) -> _Trajectory:
    """W and P, and the thrusts a_k and states s_k: read from W, or rolled out from s0."""
    W = ca.SX.sym("W", lay.size)
    P = ca.SX.sym("P", play.size)
    par = play.symbols(P)
    A = [W[lay.a[k].tolist()] for k in range(lay.N)]
    if multiple:
        S = [W[lay.s[k].tolist()] for k in range(lay.N + 1)]
    else:
        S = [par["s0"]]
        for k in range(lay.N):
            S.append(F[k](S[k], ca.vertcat(A[k], par["d"])))
    return _Trajectory(lay, W, P, par, A, S)


def _constraint_rows(
    glay: ConstraintLayout,
    play: ParameterLayout,
    traj: _Trajectory,
    F: list | None,
    obstacles: tuple[Obstacle, ...],
    config: MPCConfig,
) -> ca.SX:
    """g: ``s_0 - s0``, the shooting gaps (multiple shooting: F given), the obstacle rows and,
    where the layout has them, the state-bound rows."""
    rows = _Rows(glay.size)
    rows.put(glay.init, traj.S[0] - traj.par["s0"])
    if F is not None:
        _dynamics_rows(rows, glay, traj, F)
    _obstacle_rows(rows, glay, play, traj, obstacles, config)
    if glay.state_lower.size:
        _state_bound_rows(rows, glay, traj, config.soft_states)
    return rows.vertcat()


def _dynamics_rows(rows: _Rows, glay: ConstraintLayout, traj: _Trajectory, F) -> None:
    """The shooting gaps ``s_{k+1} - F(s_k, a_k, d) = 0``."""
    S, A, d = traj.S, traj.A, traj.par["d"]
    for k in range(len(A)):
        rows.put(glay.dynamics[k], S[k + 1] - F[k](S[k], ca.vertcat(A[k], d)))


def _obstacle_rows(
    rows: _Rows,
    glay: ConstraintLayout,
    play: ParameterLayout,
    traj: _Trajectory,
    obstacles: tuple[Obstacle, ...],
    config: MPCConfig,
) -> None:
    """``h_j(s_{k+1}) (+ slack) >= 0`` for every obstacle j on the nodes 1..N; a moving one's
    the same form, at the node's point minus its predicted offset, buffers grown by its
    margin."""
    if not obstacles:
        return
    lay = traj.layout
    for k in range(lay.N):
        s = traj.S[k + 1]
        x, y, z = s[dynamics.X], s[dynamics.Y], s[dynamics.Z]
        h, m = [], 0
        for obs in obstacles:
            if not isinstance(obs, Moving):
                h.append(constraint(obs, x, y, z, config))
                continue
            o = traj.P[play.moving_offset[k, m].tolist()]
            grow = traj.P[int(play.moving_margin[k, m])]
            h.append(constraint(obs.shape, x - o[0], y - o[1], z - o[2], config, grow))
            m += 1
        if config.soft_obstacles:
            h = [hj + traj.W[int(lay.slack_obs[k, j])] for j, hj in enumerate(h)]
        rows.put(glay.obstacles[k], ca.vertcat(*h))


def _state_bound_rows(rows: _Rows, glay: ConstraintLayout, traj: _Trajectory, soft: bool) -> None:
    """The state bounds of s_1..s_N as rows, ``s_lo <= s + slack`` and ``s - slack <= s_hi``."""
    lay = traj.layout
    for k in range(lay.N):
        s = traj.S[k + 1]
        slack = traj.W[lay.slack_state[k].tolist()] if soft else 0
        rows.put(glay.state_lower[k], s + slack)
        rows.put(glay.state_upper[k], s - slack)


def _objective(traj: _Trajectory, play: ParameterLayout, full_terminal: bool = False,
               weights: tuple = ()) -> ca.SX:
    """The seed objective J: the stage costs of nodes 0..N-1 and the terminal cost, each node
    against its own reference s_ref_k (and a_ref_k); point-to-point has every row equal. A full
    terminal weight (the LQR's P) adds its off-diagonal part ``qf_cross``. Stage k is weighted
    by ``weights[k]`` (h_k / dt, :func:`quadlab.grid.stage_weights`; none: 1)."""
    par, S = traj.par, traj.S
    s_ref, a_ref = play.stage_symbols(traj.P, "s_ref"), play.stage_symbols(traj.P, "a_ref")
    J = 0
    for k, a in enumerate(traj.A):
        cost = stage_cost(S[k] - s_ref[k], a - a_ref[k], par["q"], par["r"])
        # A weight of 1 leaves the expression as it is: the course's grid, the course's NLP.
        J += cost if not weights or weights[k] == 1.0 else weights[k] * cost
    eN = S[-1] - s_ref[-1]
    J += ca.dot(par["qf"] * eN, eN)
    if full_terminal:
        n = eN.numel()
        J += ca.bilin(ca.reshape(par["qf_cross"], n, n), eN, eN)
    return J


def _slack_penalty(traj: _Trajectory) -> ca.SX:
    """The exact L1 penalty rho * (sum of slacks); the slacks are >= 0."""
    W, lay = traj.W, traj.layout
    return traj.par["rho"] * (
        ca.sum1(W[lay.slack_obs.ravel().tolist()]) + ca.sum1(W[lay.slack_state.ravel().tolist()])
    )


def _decision_bounds(
    lay: DecisionLayout, config: MPCConfig, multiple: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on W: thrusts on every a_k, hard state bounds on s_1..s_N (s_0 too with
    ``bound_s0``), slacks >= 0."""
    lbw, ubw = np.full(lay.size, -np.inf), np.full(lay.size, np.inf)
    lbw[lay.a], ubw[lay.a] = config.thrust_min, config.thrust_max
    s_lo, s_hi = np.array(config.state_lower), np.array(config.state_upper)
    if multiple and not config.soft_states:
        first = 0 if config.bound_s0 else 1
        lbw[lay.s[first:]], ubw[lay.s[first:]] = s_lo, s_hi
    elif multiple and config.bound_s0:
        lbw[lay.s[0]], ubw[lay.s[0]] = s_lo, s_hi
    lbw[lay.slacks] = 0.0
    return lbw, ubw


def _constraint_bounds(glay: ConstraintLayout, config: MPCConfig) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on g: equalities for the gaps and s0, h >= 0, the state bounds' rows."""
    lbg, ubg = np.zeros(glay.size), np.zeros(glay.size)
    lbg[glay.obstacles], ubg[glay.obstacles] = 0.0, np.inf
    if glay.state_lower.size:
        s_lo, s_hi = np.array(config.state_lower), np.array(config.state_upper)
        lbg[glay.state_lower], ubg[glay.state_lower] = s_lo, np.inf
        lbg[glay.state_upper], ubg[glay.state_upper] = -np.inf, s_hi
    return lbg, ubg

def stage_rows(name: str, value, rows: int, width: int) -> np.ndarray:
    """A reference checked at the door: one row (width,), returned as it is, or one row per
    node (rows, width); finite numbers, else ``ValueError`` naming ``name`` and the value."""
    if np.ndim(value) != 2:
        return _validate.vector(name, value, width)
    arr = _validate.vector(name, np.ravel(value)).reshape(np.shape(value))
    if arr.shape != (rows, width):
        raise ValueError(
            f"{name} must have shape ({width},) or ({rows}, {width}), got {arr.shape}"
        )
    return arr


