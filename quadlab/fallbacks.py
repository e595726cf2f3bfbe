"""Fallbacks that know the obstacles: what flies while the solver does not answer.

The supervisor (:mod:`quadlab.safety`) flies a fallback's plan whenever no solve of a sample is
usable. :class:`~quadlab.safety.ShiftThenLQR` flies the last good plan advanced for a few
samples, then an LQR that follows what is left of it; the LQR knows no obstacles, and a
vehicle that drifts off the old plan (a wind the plan did not know, say) can touch one. The
fallbacks here know them:

==============  ================================================================================
name            what flies while the solver is out
==============  ================================================================================
shift-then-lqr  the old fallback (:class:`~quadlab.safety.ShiftThenLQR`)
cbf             the old fallback's command, changed as little as it can be so that a control
                barrier function holds on every obstacle's clearance (:class:`BarrierFilter`)
brake           the LQR from the first failed sample along the last good plan, up to the
                latest node from which braking to a hover keeps clear (:class:`BrakeToHover`)
short-nmpc      a short soft NMPC of its own (:class:`ShortNMPC`)
==============  ================================================================================

Each has the interface of ShiftThenLQR: ``plan(controller, previous, s0, d, reference)`` after a
failed sample, ``reset()`` for a new flight. None acts while the solver answers, so a flight
without failed solves is the same, bit for bit, whichever flies.

The barrier (:func:`barrier_rows`): the position has relative degree two in the acceleration,
so for a clearance h(p) >= 0 the exponential control barrier function asks

    psi = h'' + k1 h' + k0 h = grad h . acc + v' hess h v + k1 grad h . v + k0 h  >=  0,

linear in the acceleration ``acc``; with ``k1 = 2 lam``, ``k0 = lam^2`` the bound
``h'' + k1 h' + k0 h = 0`` is a critically damped approach with rate lam that never crosses 0.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from . import _validate
from .dynamics import PHI, POS, PSI, RATE, THETA, VEL, Z, make_dynamics
from .grid import node_offsets, with_steps
from .integrators import make_rk4
from .lqr import hover_lqr
from .nmpc import NMPC, MPCSolution, WarmStart
from .obstacles import Obstacle, clearance, min_clearance
from .ocp import StageReference
from .prediction import snapshot, velocities
from .safety import ShiftThenLQR, _hold_point, usable
from .sizes import N_INPUTS

__all__ = [
    "Barrier",
    "BarrierFilter",
    "BrakeToHover",
    "FallbackName",
    "ShortNMPC",
    "attitude_for",
    "barrier_rows",
    "clearance_derivatives",
    "make",
    "names",
    "nearest_feasible",
]

FallbackName = Literal["shift-then-lqr", "cbf", "brake", "short-nmpc"]
"""The fallbacks' names, the old one first."""

GRAVITY_AXIS = np.array([0.0, 0.0, 1.0])
_STEP = 1e-4  # m, the central-difference step of the clearance's derivatives


def names() -> tuple[str, ...]:
    """Every fallback's name."""
    return _validate.choices(FallbackName)


def make(name: str):
    """A new fallback of this name (:data:`FallbackName`), with its default parameters."""
    name = _validate.choice("fallback", name, FallbackName)
    return {"shift-then-lqr": ShiftThenLQR, "cbf": BarrierFilter, "brake": BrakeToHover,
            "short-nmpc": ShortNMPC}[name]()


def _model(controller):
    """The prediction model's RK4 step over one sample, ``(s, [a; d]) -> s_next``."""
    f = make_dynamics(controller.params, controller.config.euler_rates, disturbance=True)
    return make_rk4(f, controller.dt)


def _rollout(F, s0: np.ndarray, U: np.ndarray, d) -> np.ndarray:
    """The states (N+1, 12) of the thrusts U (N, 4) held one sample each from s0, under d."""
    force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
    X = np.zeros((len(U) + 1, s0.size))
    X[0] = s0
    for k, a in enumerate(U):
        X[k + 1] = np.asarray(F(X[k], np.concatenate([a, force]))).ravel()
    return X


def _braking(F, lqr, s0: np.ndarray, first: np.ndarray, d, N: int):
    """The thrusts (N, 4) and states (N+1, 12) of ``first`` for one sample, then the LQR at
    hover braking to rest where that sample ends."""
    force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
    U, X = np.zeros((N, N_INPUTS)), np.zeros((N + 1, s0.size))
    X[0], U[0] = s0, first
    X[1] = np.asarray(F(s0, np.concatenate([first, force]))).ravel()
    hold = _hold_point(X[1], None)
    for k in range(1, N):
        U[k] = lqr.control(X[k], hold)
        X[k + 1] = np.asarray(F(X[k], np.concatenate([U[k], force]))).ravel()
    return U, X


def _as_plan(controller, U: np.ndarray, X: np.ndarray, law: str) -> MPCSolution:
    """A fallback's plan in the controller's layout (no multipliers, cost NaN)."""
    nlp = controller.nlp
    W = nlp.layout.pack(U, X[:, :0] if nlp.transcription == "single" else X)
    return MPCSolution(U, X, float("nan"), law, False, 0, 0.0, W, np.zeros(nlp.n_w),
                       np.zeros(nlp.n_g), nlp.layout, nlp.glayout, law=law)


# ---------------------------------------------------------------------------------------------
# (a) A control-barrier-function filter on the old fallback
# ---------------------------------------------------------------------------------------------


def clearance_derivatives(p, obstacle: Obstacle) -> tuple[float, np.ndarray, np.ndarray]:
    """The exact clearance h (:func:`quadlab.obstacles.clearance`) at p (3,) [m], its gradient
    (3,) [-] and Hessian (3, 3) [1/m], by central differences (exact where h is quadratic or
    less along each pair of axes: a plane, a cylinder's side)."""
    p = np.asarray(p, dtype=float)
    e = _STEP * np.eye(3)
    # Every point of the stencil in one call: p, p +- e_i, p +- e_i +- e_j.
    pts = [p] + [p + s * e[i] for i in range(3) for s in (1, -1)]
    pairs = list(itertools.combinations(range(3), 2))
    pts += [p + si * e[i] + sj * e[j] for i, j in pairs for si in (1, -1) for sj in (1, -1)]
    h = clearance(np.array(pts), obstacle)
    h0, plus, minus = h[0], h[1:7:2], h[2:7:2]
    grad = (plus - minus) / (2 * _STEP)
    hess = np.diag((plus - 2 * h0 + minus) / _STEP**2)
    for n, (i, j) in enumerate(pairs):
        pp, pm, mp, mm = h[7 + 4 * n: 11 + 4 * n]
        hess[i, j] = hess[j, i] = (pp - pm - mp + mm) / (4 * _STEP**2)
    return float(h0), grad, hess


@dataclass(frozen=True)
class Barrier:
    """The exponential control barrier function's parameters.

    Parameters
    ----------
    rate : float
        lam [1/s], > 0: the condition is ``h'' + 2 lam h' + lam^2 (h - margin) >= 0``.
    margin : float
        Clearance [m], >= 0, that the barrier keeps to every obstacle (its zero level).
    reach : float
        Obstacles farther than this [m], > margin, are left out of the filter.
    floor : bool
        Whether the floor (h = z) is an obstacle too, once the vehicle is airborne.
    """

    rate: float = 2.0
    margin: float = 0.05
    reach: float = 2.0
    floor: bool = True

    def __post_init__(self) -> None:
        _validate.positive("Barrier.rate", self.rate)
        _validate.nonnegative("Barrier.margin", self.margin)
        if not _validate.positive("Barrier.reach", self.reach) > self.margin:
            raise ValueError(f"Barrier.reach must be > margin = {self.margin!r}, got "
                             f"{self.reach!r}")
        _validate.boolean("Barrier.floor", self.floor)

    @property
    def gains(self) -> tuple[float, float]:
        """k1 [1/s] and k0 [1/s^2] of ``h'' + k1 h' + k0 h >= 0``."""
        return 2 * self.rate, self.rate**2


def barrier_rows(p, v, obstacles, barrier: Barrier = Barrier(),
                 airborne: bool = True, velocities=None) -> tuple[np.ndarray, np.ndarray]:
    """The barrier's condition on the acceleration as rows ``G acc >= b``.

    Parameters
    ----------
    p, v : (3,) array_like
        Position [m] and velocity [m/s].
    obstacles : iterable of Cylinder or Box
    barrier : Barrier
    airborne : bool
        Add the floor's row (with ``barrier.floor``).
    velocities : (n, 3) array_like, optional
        Each obstacle's velocity [m/s] (default 0): the clearance of a moving obstacle changes
        with the velocity relative to it, ``v - v_obstacle`` in place of ``v`` below (its
        acceleration taken as 0).

    Returns
    -------
    G : (m, 3) ndarray
        ``grad h`` of each obstacle within ``barrier.reach`` (and the floor).
    b : (m,) ndarray
        ``-(v' hess h v + k1 grad h . v + k0 (h - margin))`` [m/s^2].
    """
    p, v = (np.asarray(x, dtype=float) for x in (p, v))
    obstacles = tuple(obstacles)
    moved = np.zeros((len(obstacles), 3)) if velocities is None else np.asarray(velocities, float)
    k1, k0 = barrier.gains
    rows, rhs = [], []
    for obstacle, v_obstacle in zip(obstacles, moved, strict=True):
        h, grad, hess = clearance_derivatives(p, obstacle)
        w = v - v_obstacle
        if h - barrier.margin < barrier.reach:
            rows.append(grad)
            rhs.append(-(w @ hess @ w + k1 * grad @ w + k0 * (h - barrier.margin)))
    if barrier.floor and airborne:
        rows.append(GRAVITY_AXIS)
        rhs.append(-(k1 * v[2] + k0 * (p[2] - barrier.margin)))
    return np.array(rows, dtype=float).reshape(-1, 3), np.array(rhs, dtype=float)


def nearest_feasible(x0, G, b, tol: float = 1e-9) -> np.ndarray:
    """The point nearest x0 (n,) with ``G x >= b``: the QP ``min |x - x0|^2`` by its active
    sets (at most n rows active; for a few rows, every set is tried).

    Where no point meets every row, the least-squares point of the rows ``G x = b`` that
    x0 breaks.
    """
    x0, G, b = (np.asarray(a, dtype=float) for a in (x0, G, b))
    if np.all(G @ x0 >= b - tol):
        return x0
    m, n = G.shape
    for size in range(1, min(m, n) + 1):
        for active in itertools.combinations(range(m), size):
            Ga = G[list(active)]
            gram = Ga @ Ga.T
            if np.linalg.matrix_rank(gram) < size:
                continue
            lam = np.linalg.solve(gram, b[list(active)] - Ga @ x0)
            x = x0 + Ga.T @ lam
            # The KKT point of a strictly convex QP is its one minimiser.
            if np.all(lam >= -tol) and np.all(G @ x >= b - 1e-7 * (1 + np.abs(b))):
                return x
    broken = G @ x0 < b
    return x0 + np.linalg.lstsq(G[broken], b[broken] - G[broken] @ x0, rcond=None)[0]


def attitude_for(acc, psi: float, d, params, tilt_max: float) -> tuple[float, float, float]:
    """Roll, pitch [rad] and total thrust [N] that give the world acceleration acc (3,)
    [m/s^2] at heading psi under the force d (3,) [N]: the thrust vector
    ``m (acc + g e3) - d`` along the body z axis ``R e3 = Rz(psi) [s_theta c_phi, -s_phi,
    c_theta c_phi]``. The tilt is cut to ``tilt_max`` on each angle."""
    force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
    thrust = params.m * (np.asarray(acc, dtype=float) + params.g * GRAVITY_AXIS) - force
    thrust[2] = max(thrust[2], 1e-3)  # never ask for thrust downwards
    c, s = np.cos(psi), np.sin(psi)
    tx, ty, tz = c * thrust[0] + s * thrust[1], -s * thrust[0] + c * thrust[1], thrust[2]
    phi = np.clip(np.arctan2(-ty, np.hypot(tx, tz)), -tilt_max, tilt_max)
    theta = np.clip(np.arctan2(tx, tz), -tilt_max, tilt_max)
    return float(phi), float(theta), float(np.linalg.norm(thrust))


class BarrierFilter:
    """The old fallback with a safety filter on its command.

    Each sample the inner fallback's first command gives the acceleration it asks for over the
    sample (the model's, under d). If that meets the barrier's condition
    (:func:`barrier_rows`) on every obstacle near, the plan flies unchanged; else the nearest
    acceleration that meets it (:func:`nearest_feasible`) is mapped to a roll, pitch and thrust
    (:func:`attitude_for`), which the LQR at hover tracks for the sample (``law="cbf"``).

    Parameters
    ----------
    inner : fallback, optional
        The fallback filtered; default ``ShiftThenLQR(3)``.
    barrier : Barrier, optional
    """

    def __init__(self, inner=None, barrier: Barrier | None = None) -> None:
        self.inner = ShiftThenLQR(3) if inner is None else inner
        self.barrier = _validate.instance("barrier", barrier or Barrier(), Barrier)
        self._F, self._lqr, self._mine, self._theirs = None, None, None, None

    def reset(self) -> None:
        """A new flight: the inner fallback's too."""
        self.inner.reset()
        self._mine, self._theirs = None, None

    def plan(self, controller, previous: MPCSolution | None, s0, d, reference) -> MPCSolution:
        """The inner fallback's plan, its first command filtered."""
        if previous is not None and previous is self._mine:
            previous = self._theirs  # the inner fallback goes on from its own plan
        plan = self.inner.plan(controller, previous, s0, d, reference)
        self._theirs = plan
        self._mine = self._filter(controller, plan, np.asarray(s0, dtype=float), d,
                                  getattr(reference, "prediction", None))
        return self._mine

    def _filter(self, controller, plan: MPCSolution, s0: np.ndarray, d,
                prediction=None) -> MPCSolution:
        if self._F is None:
            self._F, self._lqr = _model(controller), hover_lqr(controller.params,
                                                               controller.config)
        force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
        s1 = np.asarray(self._F(s0, np.concatenate([plan.U[0], force]))).ravel()
        acc = (s1[VEL] - s0[VEL]) / controller.dt
        G, b = barrier_rows(s0[POS], s0[VEL], snapshot(controller.obstacles, prediction),
                            self.barrier, velocities=velocities(controller.obstacles, prediction,
                                                                _node_spacing(controller)),
                            airborne=s0[Z] > self.barrier.margin)
        if G.size == 0 or np.all(G @ acc >= b):
            return plan
        safe = nearest_feasible(acc, G, b)
        tilt = min(controller.config.state_upper[PHI], controller.config.state_upper[THETA])
        phi, theta, thrust = attitude_for(safe, s0[PSI], d, controller.params, 0.9 * tilt)
        goal = s0.copy()  # only the attitude is steered: no position or speed error
        goal[PHI], goal[THETA], goal[RATE] = phi, theta, 0.0
        first = self._lqr.control(s0, goal, np.full(N_INPUTS, thrust / N_INPUTS))
        # The rest of the plan: the LQR braking to rest where the filtered sample ends (a
        # smooth guess for the solver's return, never flown beyond its first command).
        U, X = _braking(self._F, self._lqr, s0, first, d, controller.N)
        return _as_plan(controller, U, X, "cbf")


# ---------------------------------------------------------------------------------------------
# (b) A backup plan: brake to a hover inside the free space
# ---------------------------------------------------------------------------------------------


class BrakeToHover(ShiftThenLQR):
    """The LQR, from the first failed sample on, along the last good plan up to the latest
    node from which braking to a hover keeps clear, then braking there (``law="brake"``).

    At the first failed sample the backup plan is made from the last good plan: for its nodes
    from the last back, the LQR's braking rollout on the model (under d) from the node to rest
    at its position; the first whose rollout keeps ``margin`` from every obstacle and the
    floor becomes the branch. The plan's nodes up to it, then the braking rollout, are the
    track the LQR follows; it rests at the braking's end. With no clear branch it brakes from
    where it is.

    Parameters
    ----------
    margin : float
        The clearance [m], >= 0, that the backup plan keeps (default 0.1).
    """

    def __init__(self, margin: float = 0.1) -> None:
        super().__init__(max_shifted=0)
        self.margin = _validate.nonnegative("BrakeToHover.margin", margin)
        self._F = None

    def plan(self, controller, previous, s0, d, reference) -> MPCSolution:
        """The LQR's plan along the backup plan."""
        if self._F is None:
            self._F = _model(controller)
        self._context = (controller, d, reference)
        if previous is not None and previous.law == "brake":
            previous = replace(previous, law="lqr")  # the LQR goes on along its track
        return replace(super().plan(controller, previous, s0, d, reference), law="brake")

    def _enter_lqr(self, previous, s0, s_ref) -> None:
        super()._enter_lqr(previous, s0, s_ref)
        controller, d, reference = self._context
        if self._lqr is None:
            self._lqr = hover_lqr(controller.params, controller.config, psi=self._hold[PSI])
            self._lqr_psi = self._hold[PSI]
        track = self._track
        if track is None:
            return
        ref = reference if isinstance(reference, StageReference) else StageReference(reference)
        a_ref = None if ref.a is None else np.asarray(ref.a)
        a_ref = a_ref[-1] if a_ref is not None and a_ref.ndim == 2 else a_ref
        N = controller.N
        for j in range(N, -1, -1):
            brake = self._braking(track.X[j], s_ref, a_ref, d, N)
            path = np.vstack([track.X[: j + 1], brake[1:]])
            if self._clear(path[:, POS], snapshot(controller.obstacles, ref.prediction)):
                U = np.vstack([track.U[:j], self._brake_U])[:N]
                self._track = replace(track, X=path[: N + 1], U=U)
                self._hold = _hold_point(brake[-1], s_ref)
                return
        self._track = None  # no clear branch: brake from where it is

    def _braking(self, s: np.ndarray, s_ref, a_ref, d, steps: int) -> np.ndarray:
        """The LQR's rollout (steps + 1, 12) from s to rest at its position."""
        hold = _hold_point(s, s_ref)
        X = np.zeros((steps + 1, s.size))
        X[0] = s
        U = np.zeros((steps, N_INPUTS))
        force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
        for k in range(steps):
            U[k] = self._lqr.control(X[k], hold, a_ref)
            X[k + 1] = np.asarray(self._F(X[k], np.concatenate([U[k], force]))).ravel()
        self._brake_U = U
        return X

    def _clear(self, points: np.ndarray, obstacles) -> bool:
        floor = np.all(points[:, 2] >= self.margin) or points[0, 2] < self.margin
        return bool(floor and np.all(min_clearance(points, obstacles) >= self.margin))


# ---------------------------------------------------------------------------------------------
# (c) A short soft NMPC of its own
# ---------------------------------------------------------------------------------------------

_SHORT: dict = {}  # the short NMPCs built, by structure: a sweep flies many flights with each


class ShortNMPC:
    """A short-horizon NMPC with soft obstacles and soft state bounds as the fallback's solver.

    Its NLP is the controller's, cut to ``horizon`` nodes, with soft obstacles and soft state
    bounds (exact L1 penalty), so that every state has a feasible plan and the plan keeps the
    obstacles' buffers whenever it can; it knows d, and it is warm started from its own last
    plan, or from the last good plan's next nodes. Its plan flies, extended to the
    controller's horizon by the LQR at hover resting at its last node (``law="short-nmpc"``).
    If it fails too, the LQR at hover flies (``ShiftThenLQR(0)``).

    Parameters
    ----------
    horizon : int
        Nodes of the short NLP, >= 1 (default 10: 1 s at the default dt).
    """

    def __init__(self, horizon: int = 10) -> None:
        self.horizon = _validate.integer("ShortNMPC.horizon", horizon, minimum=1)
        self.inner = ShiftThenLQR(0)
        self._warm, self._mine, self._F, self._lqr = None, None, None, None

    def reset(self) -> None:
        """A new flight."""
        self.inner.reset()
        self._warm, self._mine = None, None

    def solver(self, controller) -> NMPC:
        """The short soft NMPC of this controller, built at its first use."""
        cfg = with_steps(controller.config, min(self.horizon, controller.N)).with_(
            soft_obstacles=True, soft_states=True)
        key = (controller.params, cfg.structure_key(), tuple(controller.obstacles))
        if key not in _SHORT:
            _SHORT[key] = NMPC(controller.params, cfg, controller.obstacles)
        _SHORT[key].config = cfg  # the controller's current weights
        return _SHORT[key]

    def plan(self, controller, previous, s0, d, reference) -> MPCSolution:
        """The short NMPC's plan, or the old fallback's if it fails."""
        short = self.solver(controller)
        s0 = np.asarray(s0, dtype=float)
        guess = self._warm if previous is not None and previous is self._mine else \
            self._guess(short, previous)
        sol = short.solve(s0, self._cut(reference, short.N), d, guess)
        if not usable(sol):
            self._mine = None
            return self.inner.plan(controller, previous, s0, d, reference)
        self._warm = short.next_warm_start(sol)
        self._mine = self._extended(controller, sol, d)
        return self._mine

    @staticmethod
    def _guess(short: NMPC, previous) -> WarmStart | None:
        """The last good plan's next nodes in the short NLP's layout."""
        if previous is None or previous.law not in ("nmpc", "nmpc-soft", "shifted"):
            return None
        n = short.N
        U, X = previous.U[1:n + 1], previous.X[1:n + 2]
        if len(U) < n:
            return None
        return WarmStart(short.nlp.layout.pack(U, X))

    @staticmethod
    def _cut(reference, n: int) -> StageReference:
        """The reference over the short horizon's nodes."""
        ref = reference if isinstance(reference, StageReference) else StageReference(reference)
        s = np.asarray(ref.s)
        a = None if ref.a is None else np.asarray(ref.a)
        return StageReference(s[: n + 1] if s.ndim == 2 else s,
                              a[:n] if a is not None and a.ndim == 2 else a, ref.weights,
                              None if ref.prediction is None else ref.prediction.cut(n))

    def _extended(self, controller, sol: MPCSolution, d) -> MPCSolution:
        """The short plan over the controller's horizon: then the LQR rests at its end."""
        if self._F is None:
            self._F, self._lqr = _model(controller), hover_lqr(controller.params,
                                                               controller.config)
        N, n = controller.N, len(sol.U)
        hold = _hold_point(sol.X[-1], None)
        U = np.vstack([sol.U, np.zeros((N - n, N_INPUTS))])
        X = np.vstack([sol.X, np.zeros((N - n, sol.X.shape[1]))])
        force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
        for k in range(n, N):
            U[k] = self._lqr.control(X[k], hold)
            X[k + 1] = np.asarray(self._F(X[k], np.concatenate([U[k], force]))).ravel()
        plan = _as_plan(controller, U, X, "short-nmpc")
        return replace(plan, solve_time=sol.solve_time, iterations=sol.iterations)


def _node_spacing(controller) -> float:
    """The time from the controller's first node after now to the next [s]."""
    times = node_offsets(controller)[0]
    return float(times[2] - times[1]) if len(times) > 2 else float(controller.dt)
