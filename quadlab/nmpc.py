"""The multiple-shooting NMPC: the NLP builder and the controller.

The optimal control problem over the horizon N (seed README):

    min_{a_k, s_k}  J = sum_{k=0}^{N-1} (s_k - s_r)' Q (s_k - s_r) + (a_k - a_ref)' R (a_k - a_ref)
                        + (s_N - s_r)' Qf (s_N - s_r)
    s.t.  s_0 = s0,  s_{k+1} = F_rk4(s_k, a_k, dt),
          a_min <= a_k <= a_max,  s_lo <= s_k <= s_hi (k = 1..N),  h_j(s_k) >= 0 (k = 1..N)

with ``a_ref = 0`` for the seed's absolute control cost and ``a_ref = a_hover`` for the
``"hover_deviation"`` mode. The NLP parameters are s0, s_ref, the diagonals of Q, R and Qf, a_ref
and the soft-constraint penalty, so retuning never rebuilds the solver. The references are
stage-wise, ``s_r`` being s_ref_k at node k and a_ref a_ref_k at stage k: a trajectory is tracked
without a rebuild, and point-to-point is every node given the same target. Where each block sits in
W, g and P is the business of :mod:`quadlab.layout`.

:func:`build_nlp` writes the NLP in named steps: the decision symbols, the dynamics rows, the
obstacle rows, the state-bound rows, the objective and the bounds. The controller :class:`NMPC`
solves it, hands out the next warm start, and owns the plan to fly when a solve fails
(:meth:`NMPC.fallback`); each plan records the law that made it (``MPCSolution.law``).
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import casadi as ca
import numpy as np

from . import _validate, codegen, dynamics
from .dynamics import POS, PSI, VEL, Z, hover_thrust, make_dynamics
from .integrators import make_rk4
from .layout import (
    ConstraintLayout,
    DecisionLayout,
    LayoutName,
    ParameterLayout,
    shift_rows,
    translate,
)
from .lqr import LQR, hover_lqr
from .obstacles import Box, Cylinder, Obstacle, constraint
from .params import HoldWeights, MPCConfig, QuadParams
from .sizes import N_INPUTS, N_STATES

log = logging.getLogger(__name__)

Transcription = Literal["multiple", "single"]
WarmStartMode = Literal["shift", "previous", "none"]
ColdGuess = Literal["hover", "zeros"]
ControlLaw = Literal["nmpc", "nmpc-soft", "shifted", "lqr", "hold"]
"""Which law made a plan: a solve, the previous plan advanced one sample, or hover held."""

__all__ = [
    "NLP",
    "NMPC",
    "ColdGuess",
    "ControlLaw",
    "MPCSolution",
    "Transcription",
    "WarmStart",
    "WarmStartMode",
    "build_count",
    "build_nlp",
    "default_solver_options",
    "jit_options",
    "stage_cost",
]

# Options that make each solver quiet and reasonably fast on this problem.
_IPOPT_DEFAULTS: dict = {
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-6,
    "ipopt.max_iter": 200,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_strategy": "adaptive",
    # MUMPS's permutation to a large diagonal (ICNTL(6)), redone at every solve: without it
    # the five course scenarios took the same iterations to the same plans (final states equal
    # to 1e-14 m) and 9 % less time per solve at the median (6.24 to 5.68 ms, one run).
    "ipopt.mumps_permuting_scaling": 0,
}


def default_solver_options(solver: str) -> dict:
    """The quiet default options for a CasADi nlpsol plugin (a copy you may change)."""
    if solver == "ipopt":
        return dict(_IPOPT_DEFAULTS)
    if solver == "fatrop":
        # fatrop does not scale the NLP: with J near 1e4 far from the target, its default
        # tol (1e-8, absolute) stalls on the dual infeasibility; 1e-2 is 1e-6 relative to J.
        return {
            "print_time": False,
            "fatrop.print_level": 0,
            "fatrop.tol": 1e-2,
            "fatrop.max_iter": 200,
            "structure_detection": "auto",
        }
    if solver == "sqpmethod":
        return {
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
        }
    return {"print_time": False}


def jit_options(flags: tuple[str, ...] = ("-O1",)) -> dict:
    """CasADi options that compile the NLP's functions to machine code with the system gcc.

    ``ValueError`` if there is no gcc on the PATH. Compiling takes minutes for this NLP (the
    exact Hessian is large), once per build.
    """
    if shutil.which("gcc") is None:
        raise ValueError("jit=True needs a C compiler: no gcc found on the PATH")
    return {
        "jit": True,
        "compiler": "shell",
        "jit_options": {"compiler": "gcc", "flags": list(flags), "verbose": False},
    }


_BUILDS = 0


def build_count() -> int:
    """How many NLP solvers this process has built (for tests that count rebuilds)."""
    return _BUILDS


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

    @property
    def n_w(self) -> int:
        """Number of decision variables."""
        return self.layout.size

    @property
    def n_g(self) -> int:
        """Number of constraints (rows of g)."""
        return self.glayout.size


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
    obstacles : iterable of Cylinder or Box
        Their constraints act on s_1..s_N.
    transcription : {"multiple", "single"}
        Multiple shooting (states are decision variables) or single shooting (states eliminated
        by a forward rollout; kept for teaching).
    layout : {"seed", "stagewise"}
        Order of W and g (see :mod:`quadlab.layout`).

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
    # The prediction model takes the disturbance estimate d (a parameter) as an external force.
    F = make_rk4(make_dynamics(params, config.euler_rates, disturbance=True), config.dt)
    lay, glay, play = _layouts(config, len(obstacles), multiple, layout)
    traj = _decision_symbols(lay, play, F, multiple)
    g = _constraint_rows(glay, traj, F if multiple else None, obstacles, config)
    J = _objective(traj, play, config.terminal_cost == "lqr")
    penalty = _slack_penalty(traj) if config.soft or config.soft_states else 0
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
        _validate.instance(f"obstacles[{i}]", obs, (Cylinder, Box))
    return obstacles


def _layouts(
    config: MPCConfig, n_obs: int, multiple: bool, layout: LayoutName
) -> tuple[DecisionLayout, ConstraintLayout, ParameterLayout]:
    """The layouts of W, g and P. Soft bounds and single shooting write state bounds as rows."""
    N, soft_states = config.N, config.soft or config.soft_states
    if multiple:
        lay = DecisionLayout.build(N, n_obs, config.soft, layout, soft_states)
    else:
        lay = DecisionLayout.single_shooting(N, n_obs, config.soft, soft_states)
    state_rows = soft_states or not multiple
    glay = ConstraintLayout.build(N, n_obs, multiple, state_rows, stagewise=layout == "stagewise")
    return lay, glay, ParameterLayout.build(N)


def _decision_symbols(
    lay: DecisionLayout, play: ParameterLayout, F: ca.Function, multiple: bool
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
            S.append(F(S[k], ca.vertcat(A[k], par["d"])))
    return _Trajectory(lay, W, P, par, A, S)


def _constraint_rows(
    glay: ConstraintLayout,
    traj: _Trajectory,
    F: ca.Function | None,
    obstacles: tuple[Obstacle, ...],
    config: MPCConfig,
) -> ca.SX:
    """g: ``s_0 - s0``, the shooting gaps (multiple shooting: F given), the obstacle rows and,
    where the layout has them, the state-bound rows."""
    rows = _Rows(glay.size)
    rows.put(glay.init, traj.S[0] - traj.par["s0"])
    if F is not None:
        _dynamics_rows(rows, glay, traj, F)
    _obstacle_rows(rows, glay, traj, obstacles, config)
    if glay.state_lower.size:
        _state_bound_rows(rows, glay, traj, config.soft or config.soft_states)
    return rows.vertcat()


def _dynamics_rows(rows: _Rows, glay: ConstraintLayout, traj: _Trajectory, F) -> None:
    """The shooting gaps ``s_{k+1} - F(s_k, a_k, d) = 0``."""
    S, A, d = traj.S, traj.A, traj.par["d"]
    for k in range(len(A)):
        rows.put(glay.dynamics[k], S[k + 1] - F(S[k], ca.vertcat(A[k], d)))


def _obstacle_rows(
    rows: _Rows,
    glay: ConstraintLayout,
    traj: _Trajectory,
    obstacles: tuple[Obstacle, ...],
    config: MPCConfig,
) -> None:
    """``h_j(s_{k+1}) (+ slack) >= 0`` for every obstacle j on the nodes 1..N."""
    if not obstacles:
        return
    lay = traj.layout
    for k in range(lay.N):
        s = traj.S[k + 1]
        x, y, z = s[dynamics.X], s[dynamics.Y], s[dynamics.Z]
        h = [constraint(obs, x, y, z, config) for obs in obstacles]
        if config.soft:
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


def _objective(traj: _Trajectory, play: ParameterLayout, full_terminal: bool = False) -> ca.SX:
    """The seed objective J: the stage costs of nodes 0..N-1 and the terminal cost, each node
    against its own reference s_ref_k (and a_ref_k); point-to-point has every row equal. A full
    terminal weight (the LQR's P) adds its off-diagonal part ``qf_cross``."""
    par, S = traj.par, traj.S
    s_ref, a_ref = play.stage_symbols(traj.P, "s_ref"), play.stage_symbols(traj.P, "a_ref")
    J = 0
    for k, a in enumerate(traj.A):
        J += stage_cost(S[k] - s_ref[k], a - a_ref[k], par["q"], par["r"])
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
    if multiple and not (config.soft or config.soft_states):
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

@dataclass(frozen=True, eq=False)
class WarmStart:
    """An initial guess for the next solve: primal W and, optionally, the multipliers."""

    W: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class MPCSolution:
    """The result of one NMPC solve, or the controller's fallback plan.

    Attributes
    ----------
    U : (N, 4) ndarray
        Planned thrusts [N]; ``U[0]`` is the one to apply now.
    X : (N+1, 12) ndarray
        Predicted states; ``X[0]`` is the measured s0.
    cost : float
        The seed objective J at the returned point (slack penalty excluded).
    status : str
        The solver's return status.
    success : bool
    iterations : int
    solve_time : float
        Wall time of the solver call [s].
    W, lam_x, lam_g : ndarray
        Primal and dual solution, for warm starts.
    layout, glayout : DecisionLayout, ConstraintLayout
        Where W's and g's blocks sit (for the shift).
    max_slack : float
        Largest slack (0 for hard constraints): how far the soft constraints were violated.
    function_time : float
        The part of ``solve_time`` spent evaluating the NLP's functions and derivatives
        (the solver's calls of f, g, their Jacobians and the Hessian; the RTI's
        linearisation) [s]; NaN for a fallback plan or a solver that does not report it.
    law : {"nmpc", "nmpc-soft", "shifted", "lqr", "hold"}
        Which law made this plan: a solve, a solve of the soft-obstacle retry after a failed
        hard one, the previous plan advanced one sample (see :meth:`NMPC.fallback`), the LQR
        at hover rolled out over the horizon, or hover thrust held at the measured state (a
        controller without an LQR).
    age : int
        Samples since the plan was made (0 for a fresh one; each :meth:`advanced` adds 1).
    """

    U: np.ndarray
    X: np.ndarray
    cost: float
    status: str
    success: bool
    iterations: int
    solve_time: float
    W: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    layout: DecisionLayout = field(repr=False)
    glayout: ConstraintLayout = field(repr=False)
    max_slack: float = 0.0
    function_time: float = float("nan")
    law: ControlLaw = "nmpc"
    age: int = 0

    def __post_init__(self) -> None:
        _validate.choice("MPCSolution.law", self.law, ControlLaw)

    def shifted(self) -> WarmStart:
        """The next warm start: every block shifted by one node, the last repeated, multipliers
        included."""
        return WarmStart(
            self.layout.shift(self.W), self.layout.shift(self.lam_x), self.glayout.shift(self.lam_g)
        )

    def advanced(self) -> MPCSolution:
        """This plan one sample later: U and X shifted by one row with the last repeated, W and
        the multipliers shifted by their layouts, ``law="shifted"``; the rest is kept."""
        warm = self.shifted()
        return replace(
            self, U=shift_rows(self.U), X=shift_rows(self.X), W=warm.W, lam_x=warm.lam_x,
            lam_g=warm.lam_g, law="shifted", age=self.age + 1,
        )


class NMPC:
    """A point-to-point NMPC built once per structure and solved many times.

    Parameters
    ----------
    params : QuadParams, optional
        Prediction model parameters. Default ``QuadParams()``.
    config : MPCConfig, optional
        Default ``MPCConfig()``.
    obstacles : iterable of Cylinder or Box
    solver : str
        A CasADi nlpsol plugin name: "ipopt" (default), "fatrop", "sqpmethod", ...
    solver_options : dict, optional
        Merged over :func:`default_solver_options`.
    transcription : {"multiple", "single"}
    layout : {"seed", "stagewise"}, optional
        Defaults to "stagewise" for fatrop and "seed" otherwise.
    warm_start : {"shift", "previous", "none"}
        What :meth:`next_warm_start` hands the next solve: the shifted plan with multipliers
        (default), the previous solution unshifted without multipliers (the seed), or nothing.
    cold_guess : {"hover", "zeros"}
        First guess without a warm start: hover at s0 (default), or all zeros (the seed).
    jit : bool
        Compile the NLP's functions with the system gcc (see :func:`jit_options`). Off by
        default: the build then takes minutes instead of a second.
    retry_soft : bool
        Solve a measured state outside the state bounds with soft state bounds
        (``MPCConfig.soft_states``), and a failed sample again with soft obstacles and state
        bounds (``MPCConfig.soft``), before any fallback (see :meth:`solve`). Each twin is
        built at its first use (:meth:`build_twins` builds them now; interpreted, also for a
        compiled controller). Default True.
    max_shifted : int
        After a failure, fly the shifted previous plan for at most this many samples, >= 0;
        then (or at once, if the plan would fly into the floor) the LQR at hover. Default 3.
    compiled : bool
        Run the NLP's functions from C compiled by the system compiler, once per structure,
        and cached on disk (:mod:`quadlab.codegen`): the first build of a structure takes
        about 30 s of gcc, a cached one well under 1 s. Without a compiler the solver stays
        interpreted and the log says so once. Default False.

    Attributes
    ----------
    compiled : bool
        Whether the solver's NLP functions run compiled.
    build_time : float
        Wall time of building the solver [s] (compiling or loading the library included).
    """

    def __init__(
        self,
        params: QuadParams | None = None,
        config: MPCConfig | None = None,
        obstacles: Iterable[Obstacle] = (),
        solver: str = "ipopt",
        solver_options: Mapping | None = None,
        transcription: Transcription = "multiple",
        layout: LayoutName | None = None,
        warm_start: WarmStartMode = "shift",
        cold_guess: ColdGuess = "hover",
        jit: bool = False,
        retry_soft: bool = True,
        max_shifted: int = 3,
        compiled: bool = False,
    ) -> None:
        global _BUILDS
        self.params = _validate.instance(
            "params", QuadParams() if params is None else params, QuadParams
        )
        self.config = _validate.instance(
            "config", MPCConfig() if config is None else config, MPCConfig
        )
        if isinstance(obstacles, (Cylinder, Box)) or not isinstance(obstacles, Iterable):
            raise ValueError(
                f"obstacles must be an iterable of Cylinder or Box, got {obstacles!r}"
            )
        self.obstacles = tuple(obstacles)
        if not isinstance(solver, str) or not ca.has_nlpsol(solver):
            raise ValueError(f"unknown solver {solver!r}; try 'ipopt', 'fatrop' or 'sqpmethod'")
        self.solver_name = solver
        self.warm_start_mode = _validate.choice("warm_start", warm_start, WarmStartMode)
        self.cold_guess = _validate.choice("cold_guess", cold_guess, ColdGuess)
        self.retry_soft = _validate.boolean("retry_soft", retry_soft)
        self.max_shifted = _validate.integer("max_shifted", max_shifted, minimum=0)
        self._twin_args = (solver, solver_options, transcription, layout, warm_start, cold_guess)
        self._soft_twins: dict[str, NMPC] = {}
        self._lqr: LQR | None = None
        self._lqr_psi: float | None = None
        self._F = None
        self._hold: np.ndarray | None = None
        self._track: MPCSolution | None = None
        self._riccati: dict = {}
        _check_thrust_bounds(self.params, self.config)
        if layout is None:
            layout = "stagewise" if solver == "fatrop" else "seed"
        self.nlp = build_nlp(self.params, self.config, self.obstacles, transcription, layout)
        self.solver_options = _solver_options(solver, self.nlp, solver_options, jit)
        t0 = time.perf_counter()
        try:
            self.solver = ca.nlpsol("nmpc", solver, self.nlp.problem, self.solver_options)
        except RuntimeError as exc:
            raise ValueError(f"solver {solver!r} rejected its options: {exc}") from None
        self.compiled = False
        if _validate.boolean("compiled", compiled):
            self._load_compiled()
        self.build_time = time.perf_counter() - t0
        _BUILDS += 1

    def _load_compiled(self) -> None:
        """Swap the solver for one whose NLP functions (objective, constraints, their
        derivatives and the Lagrangian's Hessian) run from a compiled library, cached on disk
        by structure (:func:`quadlab.codegen.compile_functions`); without a compiler the
        interpreted solver stays, which the log says once."""
        # The library holds the NLP itself ("nlp") and the derivatives under the names the
        # plugin looks them up by, as nlpsol's generate_dependencies writes it.
        names = [n for n in _NLP_FUNCTIONS if self.solver.has_function(n)]
        functions = [self.solver.oracle(), *(self.solver.get_function(n) for n in names)]
        library = codegen.compile_functions("nlp", functions, flags=NLP_COMPILE_FLAGS)
        if library is None:
            return
        self.solver = ca.nlpsol("nmpc", self.solver_name, str(library.path), self.solver_options)
        self.compiled, self.library = True, library

    # -- parameters ---------------------------------------------------------------------------
    @property
    def N(self) -> int:
        """Horizon length."""
        return self.config.N

    @property
    def dt(self) -> float:
        """Sampling time [s]."""
        return self.config.dt

    def retune(self, **changes) -> None:
        """Change NLP-parameter fields of the config (weights, control-cost mode, soft penalty)
        without a rebuild. A change of structure raises ``ValueError``: build a new NMPC."""
        new = self.config.with_(**changes)
        if new.structure_key() != self.config.structure_key():
            changed = [k for k in changes if k not in _TUNING_FIELDS]
            raise ValueError(f"changing {changed} alters the NLP's structure; build a new NMPC")
        self.config = new

    def control_reference(self, a_steady=None) -> np.ndarray:
        """The a_ref (4,) of the control cost [N].

        For ``"hover_deviation"`` it is the thrust that holds the vehicle still at the target:
        ``a_steady`` when given (the steady thrusts under a disturbance, see
        :func:`quadlab.estimation.steady_target`), else hover thrust. For ``"absolute"`` (the
        seed's a' R a) it is zero whatever ``a_steady`` says.
        """
        if self.config.control_cost != "hover_deviation":
            return np.zeros(N_INPUTS)
        if a_steady is None:
            return np.full(N_INPUTS, hover_thrust(self.params))
        return _validate.vector("a_ref", a_steady, N_INPUTS)

    def parameters(self, s0, s_ref, d=None, a_ref=None, weights=None) -> np.ndarray:
        """The NLP parameter vector P for this state, the references, the disturbance and the
        weights (the config's, or those of ``weights``: a :class:`~quadlab.params.HoldWeights`).

        ``s_ref`` is one target (12,), handed to every node, or one reference per node
        (N+1, 12); ``a_ref`` is None (hover thrust), one row (4,) or one per stage (N, 4).
        """
        cfg = self.config
        w = cfg if weights is None else _validate.instance("weights", weights, HoldWeights)
        qf, qf_cross = self.terminal_weight(w)
        return self.nlp.playout.pack(
            s0=s0, s_ref=stage_rows("s_ref", s_ref, self.N + 1, N_STATES), q=w.q_diag,
            r=w.r_diag, qf=qf, a_ref=self._control_references(a_ref),
            rho=cfg.soft_penalty, d=np.zeros(3) if d is None else d, qf_cross=qf_cross,
        )

    def terminal_weight(self, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """The terminal weight as its diagonal (12,) and its off-diagonal part (12, 12).

        ``diag(qf_diag)`` and zeros for ``terminal_cost="diagonal"``; for ``"lqr"``, the
        Riccati solution P of the LQR at hover with the stage weights (the config's, or those
        of ``weights``), recomputed when they change.
        """
        w = self.config if weights is None else weights
        if self.config.terminal_cost != "lqr":
            return np.asarray(w.qf_diag), np.zeros((N_STATES, N_STATES))
        key = (tuple(w.q_diag), tuple(w.r_diag))
        if key not in self._riccati:
            cfg = self.config.with_(q_diag=w.q_diag, r_diag=w.r_diag)
            self._riccati[key] = hover_lqr(self.params, cfg).P
        P = self._riccati[key]
        return np.diag(P).copy(), P - np.diag(np.diag(P))

    def _control_references(self, a_ref) -> np.ndarray:
        """a_ref for P: :meth:`control_reference` of one row (4,), or the rows (N, 4) of a
        stage-wise reference (zeros for the ``"absolute"`` control cost)."""
        if a_ref is None or np.ndim(a_ref) != 2:
            return self.control_reference(a_ref)
        rows = stage_rows("a_ref", a_ref, self.N, N_INPUTS)
        return rows if self.config.control_cost == "hover_deviation" else np.zeros_like(rows)

    def initial_guess(self, s0) -> np.ndarray:
        """The cold-start W: all zeros (seed) or hover thrust with every state at s0."""
        lay = self.nlp.layout
        if self.cold_guess == "zeros":
            return np.zeros(lay.size)
        return self._pack(*self._hover_plan(s0))

    def _hover_plan(self, s0) -> tuple[np.ndarray, np.ndarray]:
        """U (N, 4) at hover thrust and X (N+1, 12) resting at s0."""
        U = np.full((self.N, N_INPUTS), hover_thrust(self.params))
        X = np.tile(np.asarray(s0, dtype=float), (self.N + 1, 1))
        return U, X

    def _pack(self, U: np.ndarray, X: np.ndarray) -> np.ndarray:
        """W of a plan; single shooting keeps no states in W."""
        if self.nlp.transcription == "single":
            X = X[:, :0]
        return self.nlp.layout.pack(U, X)

    # -- solving ------------------------------------------------------------------------------
    def solve(
        self, s0, s_ref, warm_start: WarmStart | None = None, d=None, a_ref=None, weights=None
    ) -> MPCSolution:
        """Solve the NLP from the measured state s0 (12,) towards s_ref: one target (12,) or
        one reference per node (N+1, 12), the tracking form.

        With ``retry_soft`` on, two softer twin NLPs stand behind it. A measured state more
        than 0.01 outside its state bounds (a gust pushed the plant past the speed bound) is
        solved by the twin with soft state bounds, without a hard attempt (``law="nmpc"``; a
        plan that breaks a bound by more than s0 does plus 0.1 is refused). When the hard NLP
        fails from inside the bounds, or the soft-state twin does, the same sample is solved by
        the twin that softens the obstacles too (``law="nmpc-soft"``). The wall time and
        iterations of a retried sample add every attempt. With ``bound_s0`` and s0 out of
        bounds there is no retry: every twin bounds s0 as hard.

        Parameters
        ----------
        s0 : (12,) array_like
            The measured state.
        s_ref : (12,) or (N+1, 12) array_like
            The target, or the reference state of each node s_0..s_N (a trajectory to
            track); a single row is the same as that row repeated for every node.
        warm_start : WarmStart, optional
        d : (3,) array_like, optional
            The estimated world-frame disturbance force [N] in the prediction model; 0 if None.
        a_ref : (4,) or (N, 4) array_like, optional
            The steady thrusts at s_ref under d [N], the reference of the ``"hover_deviation"``
            control cost, for every stage or one row per stage; hover thrust if None.
        weights : HoldWeights, optional
            Weights for this solve instead of the config's (the closed loop's hold weights).

        Never raises for a solver failure: the returned solution's ``success`` is False and its
        ``status`` says why. Bad input raises ``ValueError``.
        """
        s0 = _validate.state("s0", s0)
        ladder, excess = self.retries, self._bound_excess(s0)
        if self.config.bound_s0 and excess > 0:
            ladder = ()  # every twin bounds s0 as hard: none can help
        if ladder[:1] == ("states",) and excess > _STATE_BOUND_TOLERANCE:
            log.info("s0 outside the state bounds: solving with soft state bounds")
            return self._retry(ladder, s0, s_ref, warm_start, d, a_ref, None, weights, excess)
        sol = self._solve_once(s0, s_ref, warm_start, d, a_ref, weights)
        if sol.success:
            return sol
        # Not the measured state's doing: the softest twin (the one that softens obstacles).
        return self._retry(ladder[-1:], s0, s_ref, warm_start, d, a_ref, sol, weights, excess)

    @property
    def retries(self) -> tuple[str, ...]:
        """The soft twins behind the NLP, in order (see :meth:`solve`): ``"states"`` (soft
        state bounds, for a measured state out of bounds), ``"obstacles"`` (soft obstacles
        and state bounds, for a failure)."""
        if not self.retry_soft or self.nlp.layout.name != "seed" or self.config.soft:
            return ()
        ladder = () if self.config.soft_states else ("states",)
        return ladder + (("obstacles",) if self.obstacles else ())

    def _bound_excess(self, s0: np.ndarray) -> float:
        """How far s0 lies outside its state bounds, in the state's unit (0 inside).

        A measured state more than ``_STATE_BOUND_TOLERANCE`` outside goes to the soft-state
        twin without a hard attempt. The plant overshoots the plan's bounds by up to a few
        mm/s as it accelerates along them (its 0.01 s RK4 against the prediction's 0.1 s
        one), and the hard NLP solves those. Further out it may still solve (0.2 m/s over the
        speed bound took 18 iterations), but when it cannot, IPOPT spends up to its 200
        iterations (0.3-0.5 s) finding out: under 1 N of wind on two-pillars a tolerance of
        0.05-0.2 let one such attempt through per flight (worst solve 0.12-0.56 s), 0.01 none
        (worst 87 ms).
        """
        cfg = self.config
        below = np.subtract(cfg.state_lower, s0)
        above = np.subtract(s0, cfg.state_upper)
        return float(max(np.max(below), np.max(above), 0.0))

    def _twin_config(self, kind: str) -> MPCConfig:
        """The config of a soft twin, with the current weights."""
        if kind == "states":
            return self.config.with_(soft_states=True)
        return self.config.with_(soft_states=True, soft=True)

    def build_twins(self) -> float:
        """Build every soft twin the retries may need now rather than at its first use (an
        interactive tool's build then covers all of it). Returns the time taken [s]."""
        t0 = time.perf_counter()
        for kind in self.retries:
            self._twin(kind)
        return time.perf_counter() - t0

    def _twin(self, kind: str) -> NMPC:
        """The soft twin of this kind, built at its first use."""
        if kind not in self._soft_twins:
            solver, options, transcription, layout, warm, cold = self._twin_args
            self._soft_twins[kind] = twin = NMPC(
                self.params, self._twin_config(kind), self.obstacles, solver, options,
                transcription, layout, warm, cold, retry_soft=False,
            )
            log.info("built the soft twin (%s) in %.2f s", kind, twin.build_time)
        twin = self._soft_twins[kind]
        twin.config = self._twin_config(kind)  # retune may have changed the weights
        return twin

    def _translated(self, warm_start: WarmStart, twin: NMPC) -> WarmStart:
        """This NLP's warm start in the layout of a twin (primal only for single shooting)."""
        if self.nlp.transcription != "multiple" or warm_start.lam_x is None:
            return WarmStart(twin._pack(*self.nlp.layout.unpack(warm_start.W)))
        lam_g = np.zeros(self.nlp.n_g) if warm_start.lam_g is None else warm_start.lam_g
        return WarmStart(*translate(
            warm_start.W, warm_start.lam_x, lam_g, (self.nlp.layout, self.nlp.glayout),
            (twin.nlp.layout, twin.nlp.glayout), self.config.soft_penalty,
        ))

    def _retry(
        self, ladder, s0, s_ref, warm_start, d, a_ref, failed: MPCSolution | None, weights=None,
        excess: float = 0.0,
    ) -> MPCSolution:
        """Solve the sample with each twin of the ladder until one succeeds, from the warm
        start translated into the twin's layout, multipliers included.

        The soft-state twin is there to bring a measured state back inside its bounds: a plan
        of it that breaks a bound by more than ``excess`` (s0's own excess) plus
        ``_STATE_SLACK_ALLOWANCE`` is refused and the next twin asked. Keeping the obstacles
        hard at any price in the state bounds would otherwise buy a flip: shoved into a
        pillar's buffer, the vehicle planned a tilt of 1.75 rad against its 0.79 rad bound to
        leave the buffer within one interval, where the soft-obstacle twin eases out of it."""
        total, iterations, functions, sol = 0.0, 0, 0.0, failed
        if failed is not None:
            total, iterations = failed.solve_time, failed.iterations
            functions = failed.function_time
        for kind in ladder:
            twin = self._twin(kind)
            guess = None if warm_start is None else self._translated(warm_start, twin)
            attempt = twin._solve_once(s0, s_ref, guess, d, a_ref, weights)
            total, iterations = total + attempt.solve_time, iterations + attempt.iterations
            functions += attempt.function_time
            log.info("%s; soft twin (%s): %s",
                     "s0 out of bounds" if sol is None else f"failed ({sol.status})",
                     kind, attempt.status)
            sol = attempt
            if kind == "states" and attempt.max_slack > excess + _STATE_SLACK_ALLOWANCE:
                log.info("soft-state plan breaks a bound by %.3g: refused", attempt.max_slack)
                continue
            if attempt.success:
                law = "nmpc-soft" if kind == "obstacles" else "nmpc"
                return replace(attempt, law=law, solve_time=total, iterations=iterations,
                               function_time=functions)
        return replace(failed or sol, solve_time=total, iterations=iterations,
                       function_time=functions)

    def _solve_once(self, s0, s_ref, warm_start, d, a_ref, weights=None) -> MPCSolution:
        """One call of the NLP solver."""
        s0 = _validate.state("s0", s0)
        s_ref = stage_rows("s_ref", s_ref, self.N + 1, N_STATES)
        d = None if d is None else _validate.vector("d", d, 3)
        nlp = self.nlp
        if warm_start is not None:
            _check_warm_start(warm_start, nlp)
        args = self._solver_args(s0, s_ref, warm_start, d, a_ref, weights)
        t0 = time.perf_counter()
        try:
            out = self.solver(**args)
            stats = self.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            success = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", -1))
            function_time = _function_time(stats)
            W, lam_x, lam_g = (np.asarray(out[k]).ravel() for k in ("x", "lam_x", "lam_g"))
        except RuntimeError as exc:
            # An evaluation error (NaN, inf) inside CasADi; report it like any other failure.
            status, success, iterations = f"exception: {exc}".splitlines()[0], False, -1
            function_time = float("nan")
            W = np.asarray(args["x0"], dtype=float)
            lam_x, lam_g = np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        solve_time = time.perf_counter() - t0
        if not np.all(np.isfinite(W)):
            success = False
        U, X = (np.asarray(m).T for m in nlp.trajectory(W, args["p"]))
        cost = float(nlp.cost(W, args["p"]))
        slacks = W[nlp.layout.slacks]
        max_slack = float(slacks.max()) if slacks.size else 0.0
        if not success:
            log.info("NMPC solve failed: %s", status)
        return MPCSolution(
            U, X, cost, status, success, iterations, solve_time, W, lam_x, lam_g,
            nlp.layout, nlp.glayout, max_slack, function_time,
        )

    def _solver_args(
        self, s0, s_ref, warm_start: WarmStart | None, d=None, a_ref=None, weights=None
    ) -> dict:
        """The nlpsol call's arguments: the guess, P, the bounds and any multipliers."""
        nlp = self.nlp
        args = {
            "x0": self.initial_guess(s0) if warm_start is None else warm_start.W,
            "p": self.parameters(s0, s_ref, d, a_ref, weights),
            "lbx": nlp.lbw,
            "ubx": nlp.ubw,
            "lbg": nlp.lbg,
            "ubg": nlp.ubg,
        }
        if warm_start is not None and warm_start.lam_x is not None:
            args["lam_x0"] = warm_start.lam_x
        if warm_start is not None and warm_start.lam_g is not None:
            args["lam_g0"] = warm_start.lam_g
        return args

    # -- the plan when a solve fails, and the next guess -------------------------------------
    def fallback(
        self, previous: MPCSolution | None, s0, d=None, a_ref=None, s_ref=None
    ) -> MPCSolution:
        """The plan to fly when a solve failed.

        Parameters
        ----------
        previous : MPCSolution or None
            The plan flown at the last sample.
        s0 : (12,) array
            The measured (or estimated) state.
        d : (3,) array, optional
            The disturbance estimate [N], for the LQR's rollout.
        a_ref : (4,) array, optional
            The steady thrusts under d [N]: the LQR's trim (hover thrust if None).
        s_ref : (12,) array, optional
            The steady target state: the LQR holds its attitude (level if None).

        Returns
        -------
        MPCSolution
            The previous plan advanced one sample (``law="shifted"``, see
            :meth:`MPCSolution.advanced`) while it is at most ``max_shifted`` samples old and
            stays above the floor; otherwise the LQR at hover (``law="lqr"``), rolled out over
            the horizon on the model. The LQR follows what is left of the last good plan and
            then rests at its last node; without such a plan it rests where it took over. Its
            cost is nan; the next solve is warm started from it, and the NMPC flies again as
            soon as a solve succeeds.
        """
        s0 = _validate.state("s0", s0)
        # A stage-wise reference: the LQR holds still, so it takes the reference's last node.
        if s_ref is not None and np.ndim(s_ref) == 2:
            s_ref = np.asarray(s_ref)[-1]
        if a_ref is not None and np.ndim(a_ref) == 2:
            a_ref = np.asarray(a_ref)[-1]
        shiftable = previous is not None and previous.law in _SHIFTABLE
        if shiftable and previous.age < self.max_shifted:
            plan = previous.advanced()
            # An open-loop plan must never fly the vehicle into the ground.
            if np.min(plan.X[1:, Z]) >= 0:
                return plan
        if previous is None or previous.law != "lqr" or self._hold is None:
            self._enter_lqr(previous if shiftable else None, s0, s_ref)
        elif self._track is not None:
            self._track = self._track.advanced()
        return self._lqr_plan(s0, d, a_ref)

    def _enter_lqr(self, previous: MPCSolution | None, s0: np.ndarray, s_ref) -> None:
        """Where the LQR goes: along what is left of the last good plan (its nodes keep clear
        of the obstacles), to rest at its last node; or, without one, to rest where it is. A
        vehicle that took over at speed would otherwise brake blindly through an obstacle."""
        track = None if previous is None else previous.advanced()
        if track is not None and np.min(track.X[:, Z]) < 0:
            track = None
        self._track = track
        self._hold = _hold_point(s0 if track is None else track.X[-1], s_ref)

    def _lqr_plan(self, s0: np.ndarray, d, a_ref) -> MPCSolution:
        """The LQR at hover around the hold point, rolled out over the horizon on the model."""
        if self._lqr is None or self._lqr_psi != self._hold[PSI]:
            self._lqr = hover_lqr(self.params, self.config, psi=self._hold[PSI])
            self._lqr_psi = self._hold[PSI]
            self._F = make_rk4(
                make_dynamics(self.params, self.config.euler_rates, disturbance=True), self.dt
            )
        force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
        X = np.zeros((self.N + 1, s0.size))
        U = np.zeros((self.N, N_INPUTS))
        X[0] = s0
        for k in range(self.N):
            goal, trim = self._lqr_reference(k, a_ref)
            U[k] = self._lqr.control(X[k], goal, trim)
            X[k + 1] = np.asarray(self._F(X[k], np.concatenate([U[k], force]))).ravel()
        nlp = self.nlp
        return MPCSolution(
            U, X, float("nan"), "lqr", False, 0, 0.0, self._pack(U, X),
            np.zeros(nlp.n_w), np.zeros(nlp.n_g), nlp.layout, nlp.glayout, law="lqr",
        )

    def _lqr_reference(self, k: int, a_ref):
        """The LQR's reference at stage k: the tracked plan's node and thrust while the plan
        lasts (``age + k < N``), then the hold point and the steady trim."""
        track = self._track
        if track is not None and track.age + k < self.N:
            return track.X[k], track.U[k]
        return self._hold, a_ref

    def next_warm_start(self, plan: MPCSolution | None) -> WarmStart | None:
        """The guess for the solve after ``plan``.

        A ``"shifted"`` plan is already advanced: its own W and multipliers. An ``"lqr"`` plan
        gives its rollout (no multipliers); a ``"hold"`` plan (or None) no guess. A plan of the
        soft-obstacle twin is repacked into this NLP's layout, shifted, without multipliers. A
        solved plan gives what the warm-start mode says.
        """
        if plan is None or plan.law == "hold":
            return None
        if plan.layout is not self.nlp.layout:
            advanced = plan if plan.law == "shifted" else plan.advanced()
            if plan.law == "lqr" or self.nlp.transcription != "multiple":
                return WarmStart(self._pack(advanced.U, advanced.X))
            W, lam_x, lam_g = translate(
                advanced.W, advanced.lam_x, advanced.lam_g, (plan.layout, plan.glayout),
                (self.nlp.layout, self.nlp.glayout), self.config.soft_penalty,
            )
            return WarmStart(W, lam_x, lam_g)
        if plan.law in ("shifted", "lqr"):
            return WarmStart(plan.W, plan.lam_x if plan.law == "shifted" else None,
                             plan.lam_g if plan.law == "shifted" else None)
        if self.warm_start_mode == "none":
            return None
        if self.warm_start_mode == "previous":
            return WarmStart(plan.W)
        return plan.shifted()


_SHIFTABLE = ("nmpc", "nmpc-soft", "shifted")

# The functions an nlpsol plugin evaluates, as CasADi names them in a compiled NLP library.
_NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")
# -O1: the exact Hessian makes the source large (about 7 MB for three pillars); gcc -O1
# compiles it in about 30 s, -O2 takes several times longer for little gain.
NLP_COMPILE_FLAGS = ("-O1", "-shared", "-fPIC")

# How far outside a state bound [the state's unit: m, rad, m/s, rad/s] a measured s0 may lie
# and still be handed to the hard NLP first (see NMPC._bound_excess).
_STATE_BOUND_TOLERANCE = 0.01
# How much further than s0 itself a plan of the soft-state twin may break a state bound (see
# NMPC._retry); a vehicle that must speed up before it can slow down needs some.
_STATE_SLACK_ALLOWANCE = 0.1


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


def _hold_point(s0: np.ndarray, s_ref) -> np.ndarray:
    """Where the LQR holds: the current position and heading, at rest, with the steady
    attitude of s_ref (level without one)."""
    hold = np.zeros_like(s0)
    hold[POS] = s0[POS]
    hold[Z] = max(s0[Z], 0.0)
    if s_ref is not None:
        hold[dynamics.PHI], hold[dynamics.THETA] = s_ref[dynamics.PHI], s_ref[dynamics.THETA]
    hold[PSI] = s0[PSI]
    hold[VEL] = 0.0
    return hold


def _check_thrust_bounds(params: QuadParams, config: MPCConfig) -> None:
    """The controller may not plan thrusts the vehicle cannot make."""
    if config.thrust_min < params.thrust_min or config.thrust_max > params.thrust_max:
        raise ValueError(
            f"MPCConfig thrust bounds [{config.thrust_min}, {config.thrust_max}] "
            f"exceed the vehicle's [{params.thrust_min}, {params.thrust_max}]"
        )


def _solver_options(solver: str, nlp: NLP, user: Mapping | None, jit: bool) -> dict:
    """The plugin's quiet defaults, fatrop's equality flags, jit, then the user's options."""
    options = default_solver_options(solver)
    if solver == "fatrop":
        options["equality"] = nlp.equality
    if jit:
        options.update(jit_options())
    options.update(dict(user or {}))
    return options


def _function_time(stats: dict) -> float:
    """The wall time of the NLP's function evaluations in one solver call [s], from the
    solver's statistics (``t_wall_nlp_f``, ``t_wall_nlp_jac_g``, ...); NaN if it has none."""
    times = [v for k, v in stats.items() if k.startswith("t_wall_nlp_")]
    return float(sum(times)) if times else float("nan")


def _check_warm_start(warm_start: WarmStart, nlp: NLP) -> None:
    if not isinstance(warm_start, WarmStart):
        raise ValueError(f"warm_start must be a WarmStart or None, got {type(warm_start).__name__}")
    for name, n in (("W", nlp.n_w), ("lam_x", nlp.n_w), ("lam_g", nlp.n_g)):
        value = getattr(warm_start, name)
        if value is not None:
            _validate.vector(f"warm_start.{name}", np.ravel(value), n)


_TUNING_FIELDS = {"q_diag", "r_diag", "qf_diag", "control_cost", "soft_penalty", "dt_plant"}
