"""The safety net: a supervisor that wraps any controller with retries and a fallback.

A plain controller (:class:`~quadlab.nmpc.NMPC`, :class:`~quadlab.rti.RTIController`) answers
every sample with its own solve, failed or not. The :class:`Supervisor` stands around it:

1. it asks its **retries** for the samples the controller cannot solve: the soft twins of an NMPC
   (:class:`SoftTwins`: exact-penalty copies with soft state bounds, and with soft obstacles too),
   or a rescue controller for a fast solver (:class:`Rescue`);
2. when no solve can be flown, its **fallback** flies instead (:class:`ShiftThenLQR`: the last
   good plan advanced for a few samples, then an LQR at hover; :mod:`quadlab.fallbacks` holds
   fallbacks that know the obstacles);
3. it keeps the controller's warm start in step with the plan that flew, translated between the
   layouts of the twins, and records which law flew in each plan's ``law``.

    safe = Supervisor(NMPC(params, config, obstacles), SoftTwins(), ShiftThenLQR(3))
    result = closed_loop(safe, scenario)

An :class:`Outage` in place of the retries (wrapping them) forces the solver out for chosen
samples, to test a fallback: ``Supervisor(nmpc, Outage(SoftTwins(), start=40, duration=10),
fallback)``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Protocol

import numpy as np

from . import _validate, dynamics
from .dynamics import PSI, Z, make_dynamics
from .integrators import make_rk4
from .lqr import hover_lqr
from .nmpc import NMPC, MPCSolution, WarmStart
from .ocp import NLP, ConstraintLayout, DecisionLayout, StageReference
from .sizes import N_INPUTS
from .warmshift import advanced

log = logging.getLogger(__name__)

__all__ = [
    "OUTAGE_STATUS", "ROLLOUT_LAWS", "Outage", "Rescue", "ShiftThenLQR", "SoftTwins", "Supervisor",
    "bound_excess", "carried_over", "translate", "usable",
]

# How far outside a state bound [the state's unit: m, rad, m/s, rad/s] a measured s0 may lie and
# still go to the hard NLP first. The plant overshoots the plan's bounds by a few mm/s as it
# accelerates along them (its 0.01 s RK4 against the prediction's 0.1 s one), and the hard NLP
# solves those; further out, an attempt that cannot succeed costs IPOPT its whole iteration cap.
STATE_BOUND_TOLERANCE = 0.01
# How much further than s0 itself a soft-state plan may break a bound: a vehicle that must speed
# up before it can slow down needs some; far more buys a flip to keep an obstacle hard.
STATE_SLACK_ALLOWANCE = 0.1
_SHIFTABLE = ("nmpc", "nmpc-soft", "shifted")
# The laws whose plan is a fallback's rollout from s0 on the model, without multipliers to
# carry: the next solve starts from its primal point (quadlab.fallbacks holds the last three).
ROLLOUT_LAWS = ("lqr", "cbf", "brake", "short-nmpc")
OUTAGE_STATUS = "outage"
"""The status of a solve that an :class:`Outage` failed without calling the solver."""


def usable(plan: MPCSolution) -> bool:
    """Whether a solve may fly: it succeeded and its plan is finite."""
    return bool(plan.success and np.all(np.isfinite(plan.U)) and np.all(np.isfinite(plan.X)))


def bound_excess(config, s0: np.ndarray) -> float:
    """How far s0 (12,) lies outside the config's state bounds, in the state's unit (0 inside)."""
    below = np.subtract(config.state_lower, s0)
    above = np.subtract(s0, config.state_upper)
    return float(max(np.max(below), np.max(above), 0.0))


def _with_totals(sol: MPCSolution, attempts: list[MPCSolution], **changes) -> MPCSolution:
    """``sol`` reporting the wall time, iterations and function time of every attempt."""
    return replace(
        sol, solve_time=sum(a.solve_time for a in attempts),
        iterations=sum(a.iterations for a in attempts),
        function_time=sum(a.function_time for a in attempts), **changes,
    )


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


def carried_over(plan: MPCSolution, nlp: NLP, rho: float) -> WarmStart:
    """The warm start that ``plan`` (any layout of the same horizon) gives an NLP: the plan's
    point in the NLP's layout, multipliers translated (:func:`translate`)."""
    if plan.law in ROLLOUT_LAWS or nlp.transcription != "multiple":
        X = plan.X[:, :0] if nlp.transcription == "single" else plan.X
        return WarmStart(nlp.layout.pack(plan.U, X))
    return WarmStart(*translate(plan.W, plan.lam_x, plan.lam_g, (plan.layout, plan.glayout),
                               (nlp.layout, nlp.glayout), rho))


class Retry(Protocol):
    """What a supervisor's retries do: solve a sample, given the controller's own attempt."""

    def solve(self, controller, s0, reference, d, warm_start, attempt) -> MPCSolution:
        """The sample's solution; ``attempt()`` is the controller's own solve."""


class SoftTwins:
    """The retry ladder of an NMPC: its soft-state twin and its soft-obstacle twin.

    A measured state more than :data:`STATE_BOUND_TOLERANCE` outside the state bounds goes to
    the soft-state twin without a hard attempt (a plan of it that breaks a bound by more than s0
    does plus :data:`STATE_SLACK_ALLOWANCE` is refused). A failed hard solve goes to the twin
    that softens the obstacles too (``law="nmpc-soft"``). The penalty is exact, so each twin
    flies the hard plan whenever one exists. Each twin is built at its first use, warm started
    from the controller's guess translated into its layout, multipliers included.
    """

    def __init__(self) -> None:
        self.twins: dict[str, NMPC] = {}

    def ladder(self, nmpc: NMPC) -> tuple[str, ...]:
        """The twins behind this NMPC, in order: ``"states"``, then ``"obstacles"``."""
        cfg = nmpc.config
        if nmpc.nlp.layout.name != "seed" or cfg.soft_obstacles:
            return ()
        return (() if cfg.soft_states else ("states",)) + (("obstacles",) if nmpc.obstacles
                                                           else ())

    def build(self, nmpc: NMPC) -> float:
        """Build every twin of the NMPC's ladder now rather than at its first use (an
        interactive tool's build then covers all of it). Returns the time taken [s]."""
        t0 = time.perf_counter()
        for kind in self.ladder(nmpc):
            self.twin(nmpc, kind)
        return time.perf_counter() - t0

    def twin(self, nmpc: NMPC, kind: str) -> NMPC:
        """The twin of this kind, built at its first use, with the NMPC's current weights."""
        config = nmpc.config.with_(soft_states=True, soft_obstacles=kind == "obstacles")
        if kind not in self.twins:
            self.twins[kind] = NMPC(
                nmpc.params, config, nmpc.obstacles, nmpc.solver_name, nmpc.solver_options,
                nmpc.nlp.transcription, nmpc.nlp.layout.name, nmpc.warm_start_mode,
                nmpc.cold_guess,
            )
            log.info("built the soft twin (%s) in %.2f s", kind, self.twins[kind].build_time)
        self.twins[kind].config = config  # a retune may have changed the weights
        return self.twins[kind]

    def solve(self, nmpc: NMPC, s0, reference, d, warm_start, attempt) -> MPCSolution:
        """The sample's solution: the hard attempt, or the twins of the ladder."""
        s0 = _validate.state("s0", s0)
        ladder, excess = self.ladder(nmpc), bound_excess(nmpc.config, s0)
        if nmpc.config.bound_s0 and excess > 0:
            ladder = ()  # every twin bounds s0 as hard: none can help
        if ladder[:1] == ("states",) and excess > STATE_BOUND_TOLERANCE:
            log.info("s0 outside the state bounds: solving with soft state bounds")
            return self._climb(nmpc, ladder, s0, reference, d, warm_start, None, excess)
        sol = attempt()
        if sol.success:
            return sol
        return self._climb(nmpc, ladder[-1:], s0, reference, d, warm_start, sol, excess)

    def _climb(self, nmpc, ladder, s0, reference, d, warm_start, failed, excess):
        """Each twin in turn until one succeeds; the times and iterations of all add up."""
        attempts = [] if failed is None else [failed]
        for kind in ladder:
            twin = self.twin(nmpc, kind)
            guess = None
            if warm_start is not None:
                guess = _translated(warm_start, nmpc, twin)
            sol = twin.solve(s0, reference, d, guess)
            attempts.append(sol)
            log.info("soft twin (%s): %s", kind, sol.status)
            if kind == "states" and sol.max_slack > excess + STATE_SLACK_ALLOWANCE:
                log.info("soft-state plan breaks a bound by %.3g: refused", sol.max_slack)
                continue
            if sol.success:
                return _with_totals(sol, attempts, law="nmpc-soft" if kind == "obstacles"
                                    else "nmpc")
        return _with_totals(failed or attempts[-1], attempts)


def _translated(warm_start: WarmStart, nmpc: NMPC, twin: NMPC) -> WarmStart:
    """The NMPC's warm start in a twin's layout (primal only for single shooting)."""
    nlp = nmpc.nlp
    if nlp.transcription != "multiple" or warm_start.lam_x is None:
        return WarmStart(twin.nlp.layout.pack(*nlp.layout.unpack(warm_start.W)))
    lam_g = np.zeros(nlp.n_g) if warm_start.lam_g is None else warm_start.lam_g
    return WarmStart(*translate(warm_start.W, warm_start.lam_x, lam_g, (nlp.layout, nlp.glayout),
                                (twin.nlp.layout, twin.nlp.glayout), nmpc.config.soft_penalty))


class Rescue:
    """A second controller for the samples a fast solver fails: the course's NMPC (with its
    own retries, a :class:`Supervisor` without a fallback), from the failed controller's guess
    (primal only: the fast solver's multipliers do not carry over).

    Parameters
    ----------
    controller : Supervisor or NMPC
    """

    def __init__(self, controller) -> None:
        self.controller = controller

    def solve(self, failing, s0, reference, d, warm_start, attempt) -> MPCSolution:
        """The fast solver's attempt, or the rescue's solve of the same sample."""
        sol = attempt()
        if sol.success:
            return sol
        log.info("%s failed (%s); the rescue solves the sample", type(failing).__name__,
                 sol.status)
        guess = None
        if warm_start is not None:
            U, X = failing.nlp.layout.unpack(np.ravel(warm_start.W))
            guess = WarmStart(self.controller.nlp.layout.pack(U, X))
        rescued = self.controller.solve(s0, reference, d, guess)
        return _with_totals(rescued, [sol, rescued])


class Outage:
    """A forced solver outage, for tests and sweeps: every solve of the chosen samples fails.

    Placed as a supervisor's retries around the real ones, ``Supervisor(nmpc, Outage(SoftTwins(),
    start=40, duration=10), fallback)``, it fails the solves of samples ``start`` to
    ``start + duration - 1`` without calling any solver (status :data:`OUTAGE_STATUS`), so the
    whole retry ladder is out, as when the solver stalls; every other sample goes to the
    wrapped retries (or to the controller's own attempt) untouched. The n-th call of
    :meth:`solve` since the last :meth:`reset` is sample n: :meth:`Supervisor.step` solves
    once per sample.

    Parameters
    ----------
    retries : SoftTwins or Rescue, optional
        The retries to wrap (None: the controller's own attempt only).
    start : int
        The first failing sample, >= 0.
    duration : int
        How many samples in a row fail, >= 0.
    """

    def __init__(self, retries: Retry | None = None, start: int = 0, duration: int = 1) -> None:
        self.retries = retries
        self.start = _validate.integer("Outage.start", start, minimum=0)
        self.duration = _validate.integer("Outage.duration", duration, minimum=0)
        self.sample = 0

    @classmethod
    def seeded(cls, retries: Retry | None, duration: int, first: int, last: int,
               seed: int) -> Outage:
        """An outage of ``duration`` samples whose start is drawn uniformly from the samples
        ``first`` to ``last`` (both included) by ``numpy.random.default_rng(seed)``."""
        first = _validate.integer("Outage.seeded: first", first, minimum=0)
        last = _validate.integer("Outage.seeded: last", last, minimum=first)
        rng = np.random.default_rng(_validate.seed("Outage.seeded: seed", seed))
        return cls(retries, int(rng.integers(first, last + 1)), duration)

    @property
    def samples(self) -> range:
        """The failing samples."""
        return range(self.start, self.start + self.duration)

    def reset(self) -> None:
        """A new flight: count the samples from 0 again."""
        self.sample = 0

    def solve(self, controller, s0, reference, d, warm_start, attempt) -> MPCSolution:
        """A failed solve during the outage (the guess, unsolved), else the wrapped retries'."""
        sample, self.sample = self.sample, self.sample + 1
        if sample not in self.samples:
            if self.retries is None:
                return attempt()
            return self.retries.solve(controller, s0, reference, d, warm_start, attempt)
        return _unsolved(controller, _validate.state("s0", s0), warm_start)


def _unsolved(controller, s0: np.ndarray, warm_start: WarmStart | None) -> MPCSolution:
    """A failed solution that is the guess the solver would have started from, never called."""
    nlp, N = controller.nlp, controller.N
    if warm_start is None:  # a cold start: hover at s0
        U, X = np.full((N, N_INPUTS), dynamics.hover_thrust(controller.params)), np.tile(s0, (
            N + 1, 1))
        W = nlp.layout.pack(U, X[:, :0] if nlp.transcription == "single" else X)
        lam_x, lam_g = np.zeros(nlp.n_w), np.zeros(nlp.n_g)
    else:
        W = np.asarray(warm_start.W, dtype=float).ravel()
        lam_x = np.zeros(nlp.n_w) if warm_start.lam_x is None else warm_start.lam_x
        lam_g = np.zeros(nlp.n_g) if warm_start.lam_g is None else warm_start.lam_g
    U, X = nlp.layout.unpack(W)
    if X.shape[1] == 0:  # single shooting keeps no states in W
        X = np.tile(s0, (N + 1, 1))
    X = np.array(X, dtype=float)
    X[0] = s0
    return MPCSolution(np.array(U, dtype=float), X, float("nan"), OUTAGE_STATUS, False, 0, 0.0,
                       W, np.asarray(lam_x, dtype=float), np.asarray(lam_g, dtype=float),
                       nlp.layout, nlp.glayout)


class ShiftThenLQR:
    """The fallback: the last good plan advanced for a few samples, then an LQR at hover.

    The shifted plan flies while it is at most ``max_shifted`` samples old and stays above the
    floor. Then the LQR at hover follows what is left of the last good plan (whose nodes keep
    clear of the obstacles) and rests at its last node; without one it rests where it took over.
    Its plan is rolled out over the horizon on the model; its cost is NaN.

    Parameters
    ----------
    max_shifted : int
        Samples the shifted plan may fly, >= 0. Default 3.
    """

    def __init__(self, max_shifted: int = 3) -> None:
        self.max_shifted = _validate.integer("max_shifted", max_shifted, minimum=0)
        self._lqr, self._lqr_psi, self._hold, self._track = None, None, None, None

    def reset(self) -> None:
        """Forget the hold point (a new flight)."""
        self._hold, self._track = None, None

    def plan(self, controller, previous: MPCSolution | None, s0, d, reference) -> MPCSolution:
        """The plan to fly after ``previous`` (the plan flown at the last sample) failed."""
        ref = reference if isinstance(reference, StageReference) else StageReference(reference)
        s_ref = None if ref.s is None else np.asarray(ref.s)
        a_ref = None if ref.a is None else np.asarray(ref.a)
        # A stage-wise reference: the LQR holds still, so it takes the reference's last node.
        s_ref = s_ref[-1] if s_ref is not None and s_ref.ndim == 2 else s_ref
        a_ref = a_ref[-1] if a_ref is not None and a_ref.ndim == 2 else a_ref
        shiftable = previous is not None and previous.law in _SHIFTABLE
        if shiftable and previous.age < self.max_shifted:
            plan = advanced(previous, controller.config)
            if np.min(plan.X[1:, Z]) >= 0:  # an open-loop plan must never fly into the ground
                return plan
        if previous is None or previous.law != "lqr" or self._hold is None:
            self._config = controller.config  # whose grid and control period it advances on
            self._enter_lqr(previous if shiftable else None, s0, s_ref)
        elif self._track is not None:
            self._track = advanced(self._track, controller.config)
        return self._lqr_plan(controller, s0, d, a_ref)

    def _enter_lqr(self, previous: MPCSolution | None, s0: np.ndarray, s_ref) -> None:
        """Where the LQR goes: along what is left of the last good plan, or where it is."""
        track = None if previous is None else advanced(previous, self._config)
        if track is not None and np.min(track.X[:, Z]) < 0:
            track = None
        self._track = track
        self._hold = _hold_point(s0 if track is None else track.X[-1], s_ref)

    def _lqr_plan(self, controller, s0: np.ndarray, d, a_ref) -> MPCSolution:
        """The LQR at hover around the hold point, rolled out over the horizon on the model."""
        params, config, N = controller.params, controller.config, controller.N
        if self._lqr is None or self._lqr_psi != self._hold[PSI]:
            self._lqr, self._lqr_psi = hover_lqr(params, config, psi=self._hold[PSI]), self._hold[
                PSI]
            self._F = make_rk4(make_dynamics(params, config.euler_rates, disturbance=True),
                               config.dt)
        force = np.zeros(3) if d is None else np.asarray(d, dtype=float)
        X, U = np.zeros((N + 1, s0.size)), np.zeros((N, N_INPUTS))
        X[0] = s0
        for k in range(N):
            track = self._track
            if track is not None and track.age + k < N:
                goal, trim = track.X[k], track.U[k]
            else:
                goal, trim = self._hold, a_ref
            U[k] = self._lqr.control(X[k], goal, trim)
            X[k + 1] = np.asarray(self._F(X[k], np.concatenate([U[k], force]))).ravel()
        nlp = controller.nlp
        W = nlp.layout.pack(U, X[:, :0] if nlp.transcription == "single" else X)
        return MPCSolution(U, X, float("nan"), "lqr", False, 0, 0.0, W, np.zeros(nlp.n_w),
                           np.zeros(nlp.n_g), nlp.layout, nlp.glayout, law="lqr")


def _hold_point(s0: np.ndarray, s_ref) -> np.ndarray:
    """Where the LQR holds: the position and heading, at rest, with the attitude of s_ref."""
    hold = np.zeros_like(s0)
    hold[dynamics.POS] = s0[dynamics.POS]
    hold[Z] = max(s0[Z], 0.0)
    if s_ref is not None:
        hold[dynamics.PHI], hold[dynamics.THETA] = s_ref[dynamics.PHI], s_ref[dynamics.THETA]
    hold[PSI] = s0[PSI]
    hold[dynamics.VEL] = 0.0
    return hold


class Supervisor:
    """Any controller, with retries for the samples it fails and a fallback when none solves.

    It has the controller's interface (``solve``, ``step``, ``reset``, ``N``, ``dt``, ``params``,
    ``config``, ``nlp``), so the loop flies it as it flies the controller.

    Parameters
    ----------
    controller : NMPC or RTIController
    retries : SoftTwins or Rescue, optional
        Who solves a sample the controller fails (None: nobody).
    fallback : ShiftThenLQR or a fallback of quadlab.fallbacks, optional
        What flies when no solve is usable (None: the failed plan flies, as the plain loop
        does): anything with ``plan(controller, previous, s0, d, reference)`` and ``reset()``.
    """

    def __init__(self, controller, retries: Retry | None = None,
                 fallback: ShiftThenLQR | None = None) -> None:
        self.controller, self.retries, self.fallback = controller, retries, fallback
        self._previous: MPCSolution | None = None

    def __getattr__(self, name: str):
        # N, dt, params, config, nlp, obstacles, logs: the controller's own.
        if name == "controller":
            raise AttributeError(name)
        return getattr(self.controller, name)

    def solve(self, s0, reference, d=None, warm_start: WarmStart | None = None) -> MPCSolution:
        """One sample's solve from ``warm_start``, with the retries; no fallback."""
        ctrl = self.controller

        def attempt() -> MPCSolution:
            return ctrl.solve(s0, reference, d, warm_start)

        if self.retries is None:
            return attempt()
        return self.retries.solve(ctrl, s0, reference, d, warm_start, attempt)

    def step(self, s0, reference, d=None) -> MPCSolution:
        """One sample: solve from the controller's warm start (with the retries), or fly the
        fallback; the next warm start follows the plan that flew."""
        ctrl = self.controller
        sol = self.solve(s0, reference, d, ctrl.warm_start)
        plan = sol
        if not usable(sol) and self.fallback is not None:
            plan = self.fallback.plan(ctrl, self._previous, _validate.state("s0", s0), d,
                                      reference)
            log.warning("solve failed (%s); flying the %s fallback", sol.status, plan.law)
            plan = replace(plan, status=sol.status, success=False, iterations=sol.iterations,
                           solve_time=sol.solve_time, cost=sol.cost, max_slack=sol.max_slack)
        ctrl.warm_start = self._next_warm_start(plan)
        self._previous = plan
        return plan

    def _next_warm_start(self, plan: MPCSolution) -> WarmStart | None:
        """The controller's next guess from the plan that flew, in the controller's layout."""
        ctrl = self.controller
        if plan.layout is not ctrl.nlp.layout:
            later = plan if plan.law == "shifted" else advanced(plan, ctrl.config)
            return carried_over(later, ctrl.nlp, ctrl.config.soft_penalty)
        if plan.law == "shifted":
            return WarmStart(plan.W, plan.lam_x, plan.lam_g)
        if plan.law in ROLLOUT_LAWS:
            return WarmStart(plan.W)
        return ctrl.next_warm_start(plan)

    def reset(self) -> None:
        """A new flight: the controller starts cold, the fallback forgets its hold point, and
        retries that count samples (an :class:`Outage`) start counting again."""
        self.controller.reset()
        self._previous = None
        if self.fallback is not None:
            self.fallback.reset()
        if hasattr(self.retries, "reset"):
            self.retries.reset()
