"""The multiple-shooting NMPC: the NLP builder and the controller.

The optimal control problem over the horizon N (seed README):

    min_{a_k, s_k}  J = sum_{k=0}^{N-1} (s_k - s_r)' Q (s_k - s_r) + (a_k - a_ref)' R (a_k - a_ref)
                        + (s_N - s_r)' Qf (s_N - s_r)
    s.t.  s_0 = s0,  s_{k+1} = F_rk4(s_k, a_k, dt),
          a_min <= a_k <= a_max,  s_lo <= s_k <= s_hi (k = 1..N),  h_j(s_k) >= 0 (k = 1..N)

with ``a_ref = 0`` for the seed's absolute control cost and ``a_ref = a_hover`` for the
``"hover_deviation"`` mode. The NLP parameters are s0, s_ref, the diagonals of Q, R and Qf, a_ref
and the soft-constraint penalty, so retuning never rebuilds the solver.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from .dynamics import hover_thrust, make_dynamics
from .integrators import make_rk4
from .layout import ConstraintLayout, DecisionLayout, LayoutName
from .obstacles import Box, Cylinder, Obstacle, constraint
from .params import N_INPUTS, N_STATES, MPCConfig, QuadParams

log = logging.getLogger(__name__)

Transcription = Literal["multiple", "single"]
WarmStartMode = Literal["shift", "previous", "none"]
ColdGuess = Literal["hover", "zeros"]

__all__ = [
    "NLP",
    "NMPC",
    "MPCSolution",
    "ParamLayout",
    "WarmStart",
    "build_count",
    "build_nlp",
    "check_state",
    "default_solver_options",
    "jit_options",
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


def check_state(value, name: str) -> np.ndarray:
    """A finite state vector of shape (12,), or ``ValueError`` naming the argument."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of 12 numbers, got {value!r}") from exc
    if arr.shape != (N_STATES,):
        raise ValueError(f"{name} must have shape ({N_STATES},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


_BUILDS = 0


def build_count() -> int:
    """How many NLP solvers this process has built (for tests that count rebuilds)."""
    return _BUILDS


class ParamLayout:
    """Positions of the NLP parameters in P: s0, s_ref, diag Q, diag R, diag Qf, a_ref, rho."""

    s0 = slice(0, 12)
    s_ref = slice(12, 24)
    q = slice(24, 36)
    r = slice(36, 40)
    qf = slice(40, 52)
    a_ref = slice(52, 56)
    rho = slice(56, 57)
    size = 57


PARAMS = ParamLayout()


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
    glayout : ConstraintLayout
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


def _stage_cost(e, a_dev, q, r):
    return ca.dot(q * e, e) + ca.dot(r * a_dev, a_dev)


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
    obstacles = tuple(obstacles)
    for obs in obstacles:
        if not isinstance(obs, (Cylinder, Box)):
            raise ValueError(f"obstacles must hold Cylinder or Box, got {type(obs).__name__}")
    if transcription not in ("multiple", "single"):
        raise ValueError(
            f"transcription must be 'multiple' or 'single', got {transcription!r}"
        )
    N, n_obs = config.N, len(obstacles)
    multiple = transcription == "multiple"
    if not multiple and layout != "seed":
        raise ValueError("single shooting has no states in W; use layout='seed'")
    F = make_rk4(make_dynamics(params, config.euler_rates), config.dt)

    if multiple:
        lay = DecisionLayout.build(N, n_obs, config.soft, layout)
    else:
        # Single shooting: W holds the controls (and slacks); the "x" block is empty.
        lay = _single_shooting_layout(N, n_obs, config.soft)
    state_rows = config.soft or not multiple
    glay = ConstraintLayout.build(N, n_obs, multiple, state_rows, stagewise=layout == "stagewise")

    W = ca.SX.sym("W", lay.size)
    P = ca.SX.sym("P", PARAMS.size)
    s0, s_ref = P[PARAMS.s0], P[PARAMS.s_ref]
    q, r, qf, a_ref, rho = P[PARAMS.q], P[PARAMS.r], P[PARAMS.qf], P[PARAMS.a_ref], P[PARAMS.rho]

    U = [W[lay.u[k].tolist()] for k in range(N)]
    if multiple:
        S = [W[lay.x[k].tolist()] for k in range(N + 1)]
    else:
        S = [s0]
        for k in range(N):
            S.append(F(S[k], U[k]))

    g = [None] * glay.size

    def put(rows: np.ndarray, expr) -> None:
        for i, row in enumerate(rows):
            g[row] = expr[i]

    put(glay.init, S[0] - s0)
    for k in range(N):
        if multiple:
            put(glay.dynamics[k], S[k + 1] - F(S[k], U[k]))
        pos = S[k + 1]
        h = [constraint(obs, pos[0], pos[1], pos[2], config) for obs in obstacles]
        if config.soft and h:
            h = [hj + W[int(lay.slack_obs[k, j])] for j, hj in enumerate(h)]
        if h:
            put(glay.obstacles[k], ca.vertcat(*h))
        if state_rows:
            slack = W[lay.slack_state[k].tolist()] if config.soft else 0
            put(glay.state_lower[k], S[k + 1] + slack)
            put(glay.state_upper[k], S[k + 1] - slack)
    g = ca.vertcat(*g)

    J = 0
    for k in range(N):
        J += _stage_cost(S[k] - s_ref, U[k] - a_ref, q, r)
    eN = S[N] - s_ref
    J += ca.dot(qf * eN, eN)
    penalty = rho * (ca.sum1(W[lay.slack_obs.ravel().tolist()]) + ca.sum1(
        W[lay.slack_state.ravel().tolist()]
    )) if config.soft else 0

    lbw, ubw = np.full(lay.size, -np.inf), np.full(lay.size, np.inf)
    lbw[lay.u], ubw[lay.u] = config.thrust_min, config.thrust_max
    x_lo, x_hi = np.array(config.state_lower), np.array(config.state_upper)
    if multiple and not config.soft:
        first = 0 if config.bound_s0 else 1
        lbw[lay.x[first:]], ubw[lay.x[first:]] = x_lo, x_hi
    elif multiple and config.bound_s0:
        lbw[lay.x[0]], ubw[lay.x[0]] = x_lo, x_hi
    for idx in (lay.slack_obs, lay.slack_state):
        lbw[idx] = 0.0

    lbg, ubg = np.zeros(glay.size), np.zeros(glay.size)
    lbg[glay.obstacles], ubg[glay.obstacles] = 0.0, np.inf
    if state_rows:
        lbg[glay.state_lower], ubg[glay.state_lower] = x_lo, np.inf
        lbg[glay.state_upper], ubg[glay.state_upper] = -np.inf, x_hi
    equality = [bool(lo == hi) for lo, hi in zip(lbg, ubg, strict=True)]

    U_mat = ca.horzcat(*U)
    X_mat = ca.horzcat(*S)
    trajectory = ca.Function("trajectory", [W, P], [U_mat, X_mat], ["W", "P"], ["U", "X"])
    cost = ca.Function("cost", [W, P], [J], ["W", "P"], ["J"])
    problem = {"x": W, "p": P, "f": J + penalty, "g": g}
    return NLP(problem, lbw, ubw, lbg, ubg, lay, glay, trajectory, cost, transcription, equality)


def _single_shooting_layout(N: int, n_obs: int, soft: bool) -> DecisionLayout:
    n_u = N * N_INPUTS
    u = np.arange(n_u).reshape(N, N_INPUTS)
    n_so = N * n_obs if soft else 0
    slack_obs = (n_u + np.arange(n_so)).reshape(N, n_obs if soft else 0)
    n_ss = N * N_STATES if soft else 0
    slack_state = (n_u + n_so + np.arange(n_ss)).reshape(N, N_STATES if soft else 0)
    x = np.zeros((N + 1, 0), dtype=int)
    return DecisionLayout(N, "seed", u, x, slack_obs, slack_state, n_u + n_so + n_ss)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """An initial guess for the next solve: primal W and, optionally, the multipliers."""

    W: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class MPCSolution:
    """The result of one NMPC solve.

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
    max_slack : float
        Largest slack (0 for hard constraints): how far the soft constraints were violated.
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

    def shifted(self) -> WarmStart:
        """The next warm start: every block shifted by one node, the last repeated, multipliers
        included."""
        return WarmStart(
            self.layout.shift(self.W), self.layout.shift(self.lam_x), self.glayout.shift(self.lam_g)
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
    ) -> None:
        global _BUILDS
        self.params = QuadParams() if params is None else params
        self.config = MPCConfig() if config is None else config
        if not isinstance(self.params, QuadParams):
            raise ValueError(f"params must be a QuadParams, got {type(self.params).__name__}")
        if not isinstance(self.config, MPCConfig):
            raise ValueError(f"config must be an MPCConfig, got {type(self.config).__name__}")
        if isinstance(obstacles, (Cylinder, Box)) or not isinstance(obstacles, Iterable):
            raise ValueError(
                f"obstacles must be an iterable of Cylinder or Box, got {obstacles!r}"
            )
        self.obstacles = tuple(obstacles)
        if not isinstance(solver, str) or not ca.has_nlpsol(solver):
            raise ValueError(f"unknown solver {solver!r}; try 'ipopt', 'fatrop' or 'sqpmethod'")
        if warm_start not in ("shift", "previous", "none"):
            raise ValueError(
                f"warm_start must be 'shift', 'previous' or 'none', got {warm_start!r}"
            )
        if cold_guess not in ("hover", "zeros"):
            raise ValueError(f"cold_guess must be 'hover' or 'zeros', got {cold_guess!r}")
        if self.config.thrust_min < self.params.thrust_min or (
            self.config.thrust_max > self.params.thrust_max
        ):
            raise ValueError(
                f"MPCConfig thrust bounds [{self.config.thrust_min}, {self.config.thrust_max}] "
                f"exceed the vehicle's [{self.params.thrust_min}, {self.params.thrust_max}]"
            )
        self.solver_name = solver
        self.warm_start_mode = warm_start
        self.cold_guess = cold_guess
        if layout is None:
            layout = "stagewise" if solver == "fatrop" else "seed"
        self.nlp = build_nlp(self.params, self.config, self.obstacles, transcription, layout)
        options = default_solver_options(solver)
        if solver == "fatrop":
            options["equality"] = self.nlp.equality
        if jit:
            options.update(jit_options())
        options.update(dict(solver_options or {}))
        self.solver_options = options
        t0 = time.perf_counter()
        try:
            self.solver = ca.nlpsol("nmpc", solver, self.nlp.problem, options)
        except RuntimeError as exc:
            raise ValueError(f"solver {solver!r} rejected its options: {exc}") from None
        self.build_time = time.perf_counter() - t0
        _BUILDS += 1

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

    def parameters(self, s0, s_ref) -> np.ndarray:
        """The NLP parameter vector P (57,) for this state, target and the current weights."""
        cfg = self.config
        p = np.zeros(PARAMS.size)
        p[PARAMS.s0] = s0
        p[PARAMS.s_ref] = s_ref
        p[PARAMS.q] = cfg.q_diag
        p[PARAMS.r] = cfg.r_diag
        p[PARAMS.qf] = cfg.qf_diag
        p[PARAMS.a_ref] = hover_thrust(self.params) if cfg.control_cost == "hover_deviation" else 0
        p[PARAMS.rho] = cfg.soft_penalty
        return p

    def initial_guess(self, s0) -> np.ndarray:
        """The cold-start W: all zeros (seed) or hover thrust with every state at s0."""
        lay = self.nlp.layout
        if self.cold_guess == "zeros":
            return np.zeros(lay.size)
        U = np.full((self.N, N_INPUTS), hover_thrust(self.params))
        X = np.tile(np.asarray(s0, dtype=float), (self.N + 1, 1))
        if self.nlp.transcription == "single":
            X = np.zeros((self.N + 1, 0))
        return lay.pack(U, X)

    # -- solving ------------------------------------------------------------------------------
    def solve(self, s0, s_ref, warm_start: WarmStart | None = None) -> MPCSolution:
        """Solve the NLP from the measured state s0 (12,) towards s_ref (12,).

        Never raises for a solver failure: the returned solution's ``success`` is False and its
        ``status`` says why. Bad input raises ``ValueError``.
        """
        s0 = check_state(s0, "s0")
        s_ref = check_state(s_ref, "s_ref")
        nlp = self.nlp
        if warm_start is not None:
            _check_warm_start(warm_start, nlp)
        args = {
            "x0": self.initial_guess(s0) if warm_start is None else warm_start.W,
            "p": self.parameters(s0, s_ref),
            "lbx": nlp.lbw,
            "ubx": nlp.ubw,
            "lbg": nlp.lbg,
            "ubg": nlp.ubg,
        }
        if warm_start is not None and warm_start.lam_x is not None:
            args["lam_x0"] = warm_start.lam_x
        if warm_start is not None and warm_start.lam_g is not None:
            args["lam_g0"] = warm_start.lam_g
        t0 = time.perf_counter()
        try:
            out = self.solver(**args)
            stats = self.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            success = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", -1))
            W = np.asarray(out["x"]).ravel()
            lam_x = np.asarray(out["lam_x"]).ravel()
            lam_g = np.asarray(out["lam_g"]).ravel()
        except RuntimeError as exc:
            # An evaluation error (NaN, inf) inside CasADi; report it like any other failure.
            status, success, iterations = f"exception: {exc}".splitlines()[0], False, -1
            W = np.asarray(args["x0"], dtype=float)
            lam_x, lam_g = np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        solve_time = time.perf_counter() - t0
        if not np.all(np.isfinite(W)):
            success = False
        U, X = (np.asarray(m).T for m in nlp.trajectory(W, args["p"]))
        cost = float(nlp.cost(W, args["p"]))
        slacks = W[np.concatenate([nlp.layout.slack_obs.ravel(), nlp.layout.slack_state.ravel()])]
        max_slack = float(slacks.max()) if slacks.size else 0.0
        if not success:
            log.info("NMPC solve failed: %s", status)
        return MPCSolution(
            U, X, cost, status, success, iterations, solve_time, W, lam_x, lam_g,
            nlp.layout, nlp.glayout, max_slack,
        )

    def next_warm_start(self, solution: MPCSolution | None) -> WarmStart | None:
        """The guess for the solve after ``solution``, by this controller's warm-start mode."""
        if solution is None or self.warm_start_mode == "none":
            return None
        if self.warm_start_mode == "previous":
            return WarmStart(solution.W)
        return solution.shifted()


def _check_warm_start(warm_start: WarmStart, nlp: NLP) -> None:
    if not isinstance(warm_start, WarmStart):
        raise ValueError(f"warm_start must be a WarmStart or None, got {type(warm_start).__name__}")
    for name, n in (("W", nlp.n_w), ("lam_x", nlp.n_w), ("lam_g", nlp.n_g)):
        value = getattr(warm_start, name)
        if value is None:
            continue
        arr = np.asarray(value, dtype=float).ravel()
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(
                f"warm_start.{name} must hold {n} finite numbers, got shape {arr.shape}"
            )


_TUNING_FIELDS = {"q_diag", "r_diag", "qf_diag", "control_cost", "soft_penalty", "dt_plant"}
