"""The NMPC controller: build the solver once, pack P, solve, shift the warm start.

:class:`NMPC` solves the NLP of :mod:`quadlab.ocp` with a CasADi nlpsol plugin (IPOPT by
default). :meth:`NMPC.solve` is one solve of the OCP from a given guess; :meth:`NMPC.step` is one
sample of the receding horizon, started from the controller's own warm start (the last plan,
shifted by one node) and keeping the next. Retries, fallbacks and the record of which law flew
belong to the supervisor (:mod:`quadlab.safety`), not here.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import casadi as ca
import numpy as np

from . import _validate, codegen
from .dynamics import hover_thrust
from .grid import TimeGrid, control_period, time_grid
from .lqr import hover_lqr
from .moving import Moving
from .obstacles import Box, Cylinder, Obstacle
from .ocp import (
    ConstraintLayout,
    DecisionLayout,
    LayoutName,
    StageReference,
    Transcription,
    build_nlp,
    shift_rows,
    stage_rows,
)
from .params import TUNING_FIELDS, MPCConfig, QuadParams, Weights
from .prediction import prediction_blocks
from .sizes import N_INPUTS, N_STATES
from .solvers import default_solver_options
from .warmshift import PlanShift

log = logging.getLogger(__name__)

WarmStartMode = Literal["shift", "previous", "none"]
ColdGuess = Literal["hover", "zeros"]
ControlLaw = Literal["nmpc", "nmpc-soft", "shifted", "lqr", "cbf", "brake", "short-nmpc"]
"""Which law made a plan: a solve, a solve of the soft-obstacle twin, the previous plan advanced
one sample, or the LQR at hover (see :mod:`quadlab.safety`); or a fallback that knows the
obstacles (:mod:`quadlab.fallbacks`): the old fallback's command changed by the barrier filter,
the LQR along a backup plan that brakes to a hover, or the short soft NMPC."""

__all__ = [
    "NMPC",
    "ColdGuess",
    "ControlLaw",
    "MPCSolution",
    "WarmStart",
    "WarmStartMode",
    "build_count",
]

_BUILDS = 0

# The functions an nlpsol plugin evaluates, as CasADi names them in a compiled NLP library.
_NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")
# -O1: the exact Hessian makes the source large; -O2 takes several times longer for little gain.
NLP_COMPILE_FLAGS = ("-O1", "-shared", "-fPIC")


def build_count() -> int:
    """How many NLP solvers this process has built (to show that retuning never rebuilds)."""
    return _BUILDS


@dataclass(frozen=True, eq=False)
class WarmStart:
    """An initial guess for a solve: primal W and, optionally, the multipliers."""

    W: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class MPCSolution:
    """The result of one solve, or a fallback plan.

    Attributes
    ----------
    U : (N, 4) ndarray
        Planned thrusts [N]; ``U[0]`` is the one to apply now.
    X : (N+1, 12) ndarray
        Predicted states; ``X[0]`` is the measured s0.
    cost : float
        The objective J at the returned point (slack penalty excluded).
    status : str
        The solver's return status.
    success : bool
    iterations : int
    solve_time : float
        Wall time of the solver call [s] (every attempt of a retried sample).
    W, lam_x, lam_g : ndarray
        Primal and dual solution, for warm starts.
    layout, glayout : DecisionLayout, ConstraintLayout
        Where W's and g's blocks sit (for the shift).
    max_slack : float
        Largest slack (0 for hard constraints).
    function_time : float
        The part of ``solve_time`` spent evaluating the NLP's functions and derivatives [s];
        NaN where the solver does not report it.
    law : {"nmpc", "nmpc-soft", "shifted", "lqr", "cbf", "brake", "short-nmpc"}
        Which law made this plan (:data:`ControlLaw`).
    age : int
        Samples since the plan was made (each :meth:`advanced` adds 1).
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

    def shifted(self) -> WarmStart:
        """The next warm start: every block shifted by one node, the last repeated, multipliers
        included."""
        return WarmStart(
            self.layout.shift(self.W), self.layout.shift(self.lam_x), self.glayout.shift(self.lam_g)
        )

    def advanced(self) -> MPCSolution:
        """This plan one sample later: U, X, W and the multipliers shifted by one node,
        ``law="shifted"``."""
        warm = self.shifted()
        return replace(
            self, U=shift_rows(self.U), X=shift_rows(self.X), W=warm.W, lam_x=warm.lam_x,
            lam_g=warm.lam_g, law="shifted", age=self.age + 1,
        )


class NMPC:
    """A multiple-shooting NMPC, built once per structure and solved many times.

    Parameters
    ----------
    params : QuadParams, optional
        Prediction model parameters. Default ``QuadParams()``.
    config : MPCConfig, optional
        Default ``MPCConfig()``.
    obstacles : iterable of Cylinder, Box or Moving
        A moving one's predicted offsets come with each reference (:mod:`quadlab.prediction`).
    solver : str or None
        A CasADi nlpsol plugin: "ipopt" (default), "fatrop", "sqpmethod", ...; None builds the
        NLP and its parameters without a solver (for a controller that solves it its own way,
        :class:`quadlab.rti.RTIController`).
    solver_options : dict, optional
        Merged over :func:`quadlab.solvers.default_solver_options`.
    transcription : {"multiple", "single"}
    layout : {"seed", "stagewise"}, optional
        Defaults to "stagewise" for fatrop and "seed" otherwise.
    warm_start : {"shift", "previous", "none"}
        What :meth:`step` starts the next sample from: the shifted plan with its multipliers
        (default), the previous solution unshifted without multipliers (the seed), or nothing.
    cold_guess : {"hover", "zeros"}
        The guess without a warm start: hover at s0 (default), or all zeros (the seed).
    compiled : bool
        Run the NLP's functions from C compiled once per structure and cached on disk
        (:mod:`quadlab.codegen`). Without a compiler the solver stays interpreted and the log
        says so once. Default False.

    Attributes
    ----------
    N : int
        Horizon length.
    dt : float
        Sampling time [s] (with a grid, the nominal step of the cost).
    grid : TimeGrid
        The prediction's time grid (:mod:`quadlab.grid`).
    control_period : float
        How often the loop re-solves [s]; the warm start shifts by it (:mod:`quadlab.warmshift`).
    nlp : NLP
    warm_start : WarmStart or None
        The guess of the next :meth:`step`.
    build_time : float
        Wall time of building the solver [s].
    """

    def __init__(
        self,
        params: QuadParams | None = None,
        config: MPCConfig | None = None,
        obstacles: Iterable[Obstacle] = (),
        solver: str | None = "ipopt",
        solver_options: Mapping | None = None,
        transcription: Transcription = "multiple",
        layout: LayoutName | None = None,
        warm_start: WarmStartMode = "shift",
        cold_guess: ColdGuess = "hover",
        compiled: bool = False,
    ) -> None:
        global _BUILDS
        t0 = time.perf_counter()
        self.params = _validate.instance("params", params or QuadParams(), QuadParams)
        self.config = _validate.instance("config", config or MPCConfig(), MPCConfig)
        if isinstance(obstacles, (Cylinder, Box, Moving)) or not isinstance(obstacles, Iterable):
            raise ValueError(f"obstacles must be an iterable of obstacles, got {obstacles!r}")
        self.obstacles = tuple(obstacles)
        if solver is not None and (not isinstance(solver, str) or not ca.has_nlpsol(solver)):
            raise ValueError(f"unknown solver {solver!r}; try 'ipopt', 'fatrop' or 'sqpmethod'")
        self.solver_name = solver
        self.warm_start_mode = _validate.choice("warm_start", warm_start, WarmStartMode)
        self.cold_guess = _validate.choice("cold_guess", cold_guess, ColdGuess)
        cfg = self.config
        if cfg.thrust_min < self.params.thrust_min or cfg.thrust_max > self.params.thrust_max:
            raise ValueError(
                f"MPCConfig thrust bounds [{cfg.thrust_min}, {cfg.thrust_max}] exceed the "
                f"vehicle's [{self.params.thrust_min}, {self.params.thrust_max}]"
            )
        layout = layout or ("stagewise" if solver == "fatrop" else "seed")
        self.nlp = build_nlp(self.params, cfg, self.obstacles, transcription, layout)
        self.solver_options = default_solver_options(solver or "")
        if solver == "fatrop":
            self.solver_options["equality"] = self.nlp.equality
        self.solver_options.update(dict(solver_options or {}))
        try:
            self.solver = solver and ca.nlpsol("nmpc", solver, self.nlp.problem,
                                               self.solver_options)
        except RuntimeError as exc:
            raise ValueError(f"solver {solver!r} rejected its options: {exc}") from None
        self.compiled = False
        if _validate.boolean("compiled", compiled):
            self._load_compiled()
        self._riccati: dict = {}
        self._slacks = self.nlp.layout.slacks
        self.N, self.dt = cfg.N, cfg.dt
        self.grid, self.control_period, self.plan_shift = _timing(cfg, self.nlp)
        self.warm_start: WarmStart | None = None
        self.build_time = time.perf_counter() - t0
        _BUILDS += solver is not None

    def _load_compiled(self) -> None:
        """Swap the solver for one whose NLP functions run from a library compiled once per
        structure (:func:`quadlab.codegen.compile_functions`)."""
        names = [n for n in _NLP_FUNCTIONS if self.solver.has_function(n)]
        functions = [self.solver.oracle(), *(self.solver.get_function(n) for n in names)]
        library = codegen.compile_functions("nlp", functions, flags=NLP_COMPILE_FLAGS)
        if library is not None:
            self.solver = ca.nlpsol("nmpc", self.solver_name, str(library.path),
                                    self.solver_options)
            self.compiled, self.library = True, library

    def retune(self, **changes) -> None:
        """Change the config's NLP-parameter fields (:data:`quadlab.params.TUNING_FIELDS`)
        without a rebuild; any other field raises ``ValueError``: build a new NMPC."""
        config = self.config.with_(**changes)  # an unknown field or a bad value raises here
        structural = sorted(set(changes) - TUNING_FIELDS)
        if structural:
            raise ValueError(f"changing {structural} alters the NLP's structure; build a new NMPC")
        self.config = config

    def parameters(self, s0, reference, d=None) -> np.ndarray:
        """The NLP parameter vector P (n_p,).

        Parameters
        ----------
        s0 : (12,) array_like
            The measured state.
        reference : StageReference or array_like
            The references and weights; an array is the target state, (12,) or (N+1, 12).
        d : (3,) array_like, optional
            The estimated disturbance force [N]; 0 if None.
        """
        cfg = self.config
        ref = reference if isinstance(reference, StageReference) else StageReference(reference)
        w = cfg.weights if ref.weights is None else ref.weights
        w = _validate.instance("reference.weights", w, Weights)
        qf, qf_cross = w.qf_diag, 0.0
        if cfg.terminal_cost == "lqr":
            qf, qf_cross = self.terminal_weight(w)
        if ref.a is not None:
            a_ref = self._control_reference(ref.a)
        else:
            a_ref = hover_thrust(self.params) if cfg.control_cost == "hover_deviation" else 0.0
        return self.nlp.playout.pack(
            s0=_validate.state("s0", s0), s_ref=stage_rows("s_ref", ref.s, self.N + 1, N_STATES),
            q=w.q_diag, r=w.r_diag, qf=qf, a_ref=a_ref, rho=cfg.soft_penalty,
            d=0.0 if d is None else _validate.vector("d", d, 3), qf_cross=qf_cross,
            **prediction_blocks(ref.prediction, self.nlp.playout))

    def terminal_weight(self, weights: Weights) -> tuple[np.ndarray, np.ndarray]:
        """The terminal weight as its diagonal (12,) and off-diagonal part (12, 12):
        ``diag(qf_diag)``, or for ``terminal_cost="lqr"`` the Riccati solution P of the LQR at
        hover with the stage weights (cached per weights)."""
        if self.config.terminal_cost != "lqr":
            return np.asarray(weights.qf_diag), np.zeros((N_STATES, N_STATES))
        key = (weights.q_diag, weights.r_diag)
        if key not in self._riccati:
            cfg = self.config.with_(q_diag=weights.q_diag, r_diag=weights.r_diag)
            self._riccati[key] = hover_lqr(self.params, cfg).P
        P = self._riccati[key]
        return np.diag(P).copy(), P - np.diag(np.diag(P))

    def _control_reference(self, a_ref) -> np.ndarray:
        """a_ref for P: one row (4,) or one per stage (N, 4); zeros for the seed's
        ``"absolute"`` control cost."""
        rows = stage_rows("a_ref", a_ref, self.N, N_INPUTS)
        return rows if self.config.control_cost == "hover_deviation" else np.zeros_like(rows)

    def initial_guess(self, s0) -> np.ndarray:
        """The cold-start W: all zeros (seed) or hover thrust with every state at s0."""
        lay = self.nlp.layout
        if self.cold_guess == "zeros":
            return np.zeros(lay.size)
        U = np.full((self.N, N_INPUTS), hover_thrust(self.params))
        X = np.tile(np.asarray(s0, dtype=float), (self.N + 1, 1))
        return lay.pack(U, X[:, :0] if self.nlp.transcription == "single" else X)

    def solve(self, s0, reference, d=None, warm_start: WarmStart | None = None) -> MPCSolution:
        """One solve of the NLP from ``warm_start`` (the cold guess if None).

        Parameters
        ----------
        s0 : (12,) array_like
        reference : StageReference or array_like
            See :meth:`parameters`.
        d : (3,) array_like, optional
        warm_start : WarmStart, optional

        Returns
        -------
        MPCSolution
            Never raises for a solver failure: ``success`` is False and ``status`` says why.
            Bad input raises ``ValueError``.
        """
        nlp = self.nlp
        p = self.parameters(s0, reference, d)
        args = {"p": p, "lbx": nlp.lbw, "ubx": nlp.ubw, "lbg": nlp.lbg, "ubg": nlp.ubg}
        if warm_start is None:
            args["x0"] = self.initial_guess(s0)
        else:
            warm = _validate.instance("warm_start", warm_start, WarmStart)
            for name, key, n in (("W", "x0", nlp.n_w), ("lam_x", "lam_x0", nlp.n_w),
                                 ("lam_g", "lam_g0", nlp.n_g)):
                if getattr(warm, name) is not None:
                    args[key] = _validate.vector(f"warm_start.{name}",
                                                 np.ravel(getattr(warm, name)), n)
        t0 = time.perf_counter()
        try:
            out = self.solver(**args)
            stats = self.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            success = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", -1))
            W, lam_x, lam_g = out["x"].full().ravel(), out["lam_x"].full().ravel(), out[
                "lam_g"].full().ravel()
        except RuntimeError as exc:
            # An evaluation error (NaN, inf) inside CasADi: a failure like any other.
            status, success, iterations, stats = f"exception: {exc}".splitlines()[0], False, -1, {}
            W, lam_x, lam_g = np.asarray(args["x0"], dtype=float), np.zeros(nlp.n_w), np.zeros(
                nlp.n_g)
        solve_time = time.perf_counter() - t0
        success = success and bool(np.all(np.isfinite(W)))
        U, X = nlp.trajectory(W, p)
        slacks = W[self._slacks]
        function_time = _function_time(stats)
        if not success:
            log.info("NMPC solve failed: %s", status)
        return MPCSolution(
            U.full().T, X.full().T, float(nlp.cost(W, p)), status, success, iterations,
            solve_time, W, lam_x, lam_g, nlp.layout, nlp.glayout,
            float(slacks.max()) if slacks.size else 0.0, function_time,
        )

    def step(self, s0, reference, d=None) -> MPCSolution:
        """One sample of the receding horizon: solve from the own warm start, keep the next."""
        sol = self.solve(s0, reference, d, self.warm_start)
        self.warm_start = self.next_warm_start(sol)
        return sol

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`step` starts cold (a new flight)."""
        self.warm_start = None

    def next_warm_start(self, sol: MPCSolution) -> WarmStart | None:
        """The guess after this controller's own solution, as the warm-start mode says."""
        if self.warm_start_mode == "none":
            return None
        if self.warm_start_mode == "previous":
            return WarmStart(sol.W)
        return WarmStart(*self.plan_shift.apply(sol.W, sol.lam_x, sol.lam_g))


def _timing(config: MPCConfig, nlp) -> tuple[TimeGrid, float, PlanShift]:
    """The config's time grid, its control period [s] and the shift of a plan by it."""
    grid, period = time_grid(config), control_period(config)
    return grid, period, PlanShift.build(grid, period, nlp.layout, nlp.glayout)


def _function_time(stats: dict) -> float:
    """The solver's own timers of f, g, their derivatives and the Hessian [s] (NaN without)."""
    function_time = float("nan")
    for key, value in stats.items():
        if key.startswith("t_wall_nlp_"):
            function_time = np.nan_to_num(function_time) + value
    return function_time

