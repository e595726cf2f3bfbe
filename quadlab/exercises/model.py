"""Self-checks for notebook 01, the quadcopter model.

Each check returns a :class:`~quadlab.exercises._feedback.Feedback`: "Right." or a hint. Neither
ever contains the right answer. In a notebook the returned verdict displays itself.

Two kinds of answer are not graded:

- ``None``, the notebooks' placeholder, gets a reminder to fill in the answer;
- an answer of the wrong kind (a string, a bool, a vector of the wrong length, NaN) raises
  ``ValueError``. That is a typing slip rather than a wrong physical answer, and a clear error
  says more than a hint would.

Numeric answers are right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %), floats and
ints alike. The build-it check :func:`check_rhs` runs the learner's own right-hand side on random
states and thrusts, for two vehicles that differ in every parameter, against
:func:`quadlab.dynamics.make_dynamics`, on numbers or on CasADi symbols, while the package's own
right-hand side is unavailable to it; it names the term that differs. The helper that calls a
learner's function, :func:`call_learner`, is shared by the build-it checks of the other
notebooks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from .._validate import instance, vector
from ..dynamics import (
    ANG,
    PHI,
    PSI,
    RATE,
    THETA,
    VEL,
    body_to_world,
    euler_rates_full,
    euler_rates_small_angle,
    force_moments,
    hover_thrust,
    make_dynamics,
    rhs,
)
from ..params import QuadParams
from ..sizes import N_INPUTS, N_STATES
from ._feedback import FILL_IN as _FILL_IN
from ._feedback import (
    Feedback,
    is_right,
    learner_function,
    raised,
    returned,
    verdict,
    without,
)
from ._feedback import as_number as _as_number
from ._feedback import close as _close

__all__ = [
    "FORCE_MOMENT_THRUSTS",
    "check_force_moments",
    "check_hover_thrust",
    "check_rhs",
    "check_rk4_order",
]

FORCE_MOMENT_THRUSTS = (1.0, 2.0, 3.0, 1.5)
"""The rotor thrusts ``(a1, a2, a3, a4)`` [N] of the force-moment exercise in notebook 01."""


def _first_match(value: float, traps: list[tuple[float, str]]) -> str | None:
    """The hint of the first trap that ``value`` hits by the one rule :func:`is_right`."""
    for trap, hint in traps:
        if is_right(value, trap):
            return hint
    return None


def check_hover_thrust(answer: float | None, params: QuadParams | None = None) -> Feedback:
    """Check the per-rotor thrust that holds the vehicle still.

    Parameters
    ----------
    answer : float or None
        The thrust of one rotor at hover [N], a float or an int. Right within
        :data:`~quadlab.exercises._feedback.RTOL` (0.5 %): three significant digits suffice.
    params : QuadParams, optional
        The vehicle; defaults to ``QuadParams()``.

    Returns
    -------
    Feedback
        Truthy when right; otherwise a hint.

    Raises
    ------
    ValueError
        If ``answer`` is not a single finite number (or None).
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The hover thrust")
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    (right,) = _right_hover_thrust(params)
    if is_right(value, right):
        return verdict(True, "")
    hint = _first_match(
        value,
        [
            (4 * right, "That is the thrust of all four rotors together; the question asks "
                        "for one."),
            (2 * right, "Count the rotors that share the weight."),
            (right / params.g, "A thrust is a force in newtons: a mass alone is not a force."),
            (params.g, "That is an acceleration, not a force in newtons."),
            (-right, "Rotor thrusts push the vehicle up: they are positive."),
        ],
    )
    if hint is None and _close(value, right, 0.05):
        hint = ("Close, but not within the 0.5 % the check accepts: redo the arithmetic with "
                "params.m and params.g, and round the result rather than cutting digits off.")
    if hint is None:
        hint = ("At hover nothing accelerates: which force do the rotors balance together, and "
                "how do they share it?")
    return verdict(False, hint)


def _moment_hint(name: str, value: float, traps: list[tuple[float, str]]) -> str | None:
    """A hint for one moment, or None when it is right; ``traps[0][0]`` is the right value."""
    if is_right(value, traps[0][0]):
        return None
    hint = _first_match(value, traps[1:])
    return hint or f"{name}: go through the force-moment map term by term."


def check_force_moments(
    answer,
    thrusts=FORCE_MOMENT_THRUSTS,
    params: QuadParams | None = None,
) -> Feedback:
    """Check the total thrust and the three body moments for given rotor thrusts.

    Parameters
    ----------
    answer : sequence of 4 float, or None
        ``(f1, roll, pitch, yaw)``: total thrust [N] and roll, pitch and yaw moments [N m].
        Each entry is right within :data:`~quadlab.exercises._feedback.RTOL` (0.5 %).
    thrusts : sequence of 4 float
        The rotor thrusts ``(a1, a2, a3, a4)`` [N]. Default: ``FORCE_MOMENT_THRUSTS``, the
        notebook's exercise.
    params : QuadParams, optional
        The vehicle (arm L and c_yaw); defaults to ``QuadParams()``.

    Returns
    -------
    Feedback
        Truthy when all four are right; otherwise a hint for each wrong entry.

    Raises
    ------
    ValueError
        If ``answer`` or ``thrusts`` is not a sequence of 4 finite numbers.
    """
    a = vector("thrusts", thrusts, N_INPUTS)
    if answer is None:
        return _FILL_IN
    f1, roll, pitch, yaw = (
        float(v) for v in vector("The answer (f1, roll, pitch, yaw)", answer, 4)
    )
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    f1_right, roll_right, pitch_right, yaw_right = _right_force_moments(a, params)
    hints = []
    if not is_right(f1, f1_right):
        hints.append("The total thrust f1 is the total of the four thrusts, not their mean."
                     if is_right(f1, f1_right / N_INPUTS) else
                     "The total thrust f1 differs: go through the force-moment map of section 2.")
    hints += _roll_pitch_hints((roll, pitch), (roll_right, pitch_right), params.arm)
    hints.append(_yaw_hint(yaw, yaw_right, params.c_yaw))
    hints = [h for h in hints if h]
    return verdict(not hints, " ".join(hints))


def _roll_pitch_hints(answer, right, arm: float) -> list[str | None]:
    """Hints for the (roll, pitch) answer against the right (roll, pitch) [N m]."""
    (roll, pitch), (roll_right, pitch_right) = answer, right
    swapped = roll_right != pitch_right and all(
        is_right(v, r) for v, r in ((roll, pitch_right), (pitch, roll_right))
    )
    if swapped:
        return ["Roll and pitch look swapped: roll turns about body x, pitch about body y."]
    hints = []
    for name, value, right_value, side in (
        ("Roll", roll, roll_right, "rotors 2 and 3 sit on the +y (left) side."),
        ("Pitch", pitch, pitch_right, "rotors 3 and 4 sit at the rear (-x)."),
    ):
        traps = [
            (right_value, ""),
            (-right_value, f"{name} has the wrong sign: {side}"),
            (right_value / arm, f"{name} is missing its lever arm L (QuadParams.arm)."),
        ]
        hints.append(_moment_hint(name, value, traps))
    return hints


def _yaw_hint(yaw: float, right: float, c_yaw: float) -> str | None:
    """A hint for the yaw moment [N m], or None when it is right."""
    seed_kd = 0.008  # the seed README text's drag-torque coefficient
    traps = [
        (right, ""),
        (-right, "Yaw has the seed code's sign; the course follows the seed README's yaw map."),
        (right / c_yaw, "Yaw is missing its drag-torque coefficient c_yaw."),
        (
            right * seed_kd / c_yaw,
            "Yaw uses the README text's Kd; the course uses QuadParams.c_yaw.",
        ),
    ]
    return _moment_hint("Yaw", yaw, traps)


_ORDER_HINTS: dict[int, str] = {
    1: "That is explicit Euler's order, not the classical Runge-Kutta method's.",
    2: "That is the order of the two-stage methods (midpoint, Heun), not of the classical "
    "Runge-Kutta method.",
    5: "That is the order of the error of a single step (the local error); the question asks "
    "for the global error over a fixed time span.",
}


def check_rk4_order(answer: int | None) -> Feedback:
    """Check the order of accuracy (global error) of the classical Runge-Kutta method.

    Parameters
    ----------
    answer : int or None
        The order p in ``error ~ h**p``. A float is accepted if it is a whole number.

    Returns
    -------
    Feedback

    Raises
    ------
    ValueError
        If ``answer`` is not a single finite number (or None).
    """
    if answer is None:
        return _FILL_IN
    value = _as_number(answer, "The order")
    if value != round(value):
        return verdict(False, "An order is a whole number: round your measured slope.")
    order = round(value)
    if (order,) == _right_rk4_order():
        return verdict(True, "")
    if order <= 0:
        return verdict(False, "An order is positive: the error shrinks as the step shrinks.")
    hint = _ORDER_HINTS.get(
        order,
        "Write one step for s' = lambda s and compare it with the Taylor series of "
        "exp(lambda h): up to which power of h do they agree?",
    )
    return verdict(False, hint)


# ---------------------------------------------------------------------------------------------
# Calling a learner's function (shared by the build-it checks)
# ---------------------------------------------------------------------------------------------


def call_learner(
    fn: Callable, args: Sequence, symbolic: Sequence[int] = (), size: int | None = None,
    expected: str = "numbers: a numpy array, a list of floats or a casadi.DM",
) -> np.ndarray | Feedback:
    """Run the learner's ``fn(*args)`` and return its result as a flat float array.

    ``args`` are numbers. When ``fn`` fails on them, it is tried once more on CasADi ``SX``
    symbols of the same sizes in the positions ``symbolic``; the expression it returns is
    wrapped in a ``casadi.Function`` and evaluated at the same numbers. So a function written
    for the NLP (symbols only) and one written with numpy (numbers only) are both graded.

    Parameters
    ----------
    fn : callable
    args : sequence
        The arguments, numbers (arrays are copied, so that ``fn`` cannot change the check's).
    symbolic : sequence of int
        The positions of the arguments that may be CasADi symbols instead.
    size : int, optional
        The number of finite values the result must hold.
    expected : str
        What ``fn`` should return, in the hint for a result of another form.

    Returns
    -------
    ndarray or Feedback
        The values, or the verdict to hand back at once: ``FILL_IN`` when ``fn`` returned None,
        a hint naming the exception when it raised on both (or naming the package's piece it
        called, inside :func:`~quadlab.exercises._feedback.without`), or a hint
        (:func:`~quadlab.exercises._feedback.returned`) when its result is not ``size`` finite
        numbers.
    """
    args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    try:
        out = fn(*args)
    except Exception as exc:  # the learner's code: any error becomes a hint
        if not symbolic:
            return raised(exc)
        out, values = _call_on_symbols(fn, args, symbolic, exc)
    else:
        values = None if out is None else _numbers(out)
    if isinstance(values, Feedback):
        return values
    if out is None:
        return _FILL_IN
    if values is None or (size is not None and values.shape != (size,)) or not np.all(
            np.isfinite(values)):
        return returned(out, expected)
    return values


def _numbers(out) -> np.ndarray | None:
    """The learner's result as a flat float array, or None if it is not numbers."""
    try:
        return np.asarray(ca.DM(_stacked(out)).full(), dtype=float).ravel()
    except Exception:  # symbols or objects where numbers belong
        return None


def _stacked(out):
    """A list or tuple of entries (floats, numpy or CasADi) as one CasADi column."""
    if isinstance(out, np.ndarray) and out.dtype == object:
        out = list(out.ravel())
    if isinstance(out, (list, tuple)):
        return ca.vertcat(*out) if out else ca.DM.zeros(0, 1)
    return out


def _call_on_symbols(fn, args, symbolic, numeric_error: Exception):
    """``(out, values)``: the learner's result on symbols and its values at the numbers, or
    ``(None, verdict)`` when it fails on symbols too (the numeric error says more)."""
    syms = {i: ca.SX.sym(f"arg{i}", int(np.size(args[i]))) for i in symbolic}
    sym_args = [syms.get(i, a) for i, a in enumerate(args)]
    try:
        out = fn(*sym_args)
        if out is None:
            return None, None
        expr = ca.SX(_stacked(out))
        f = ca.Function("learner", list(syms.values()), [expr])
        values = f(*(ca.DM(np.ravel(args[i])) for i in syms))
    except Exception:  # it fails on symbols too: the numeric error says more
        return None, raised(numeric_error)
    return out, np.asarray(values.full() if isinstance(values, ca.DM) else values,
                           dtype=float).ravel()


# ---------------------------------------------------------------------------------------------
# Build it: the right-hand side
# ---------------------------------------------------------------------------------------------

_OTHER_PARAMS = QuadParams(m=0.8, g=9.6, Ix=0.003, Iy=0.0045, Iz=0.006, arm=0.2, c_yaw=0.02,
                           thrust_min=0.2, thrust_max=12.0)
"""A vehicle unlike the default in every parameter (and with Ix != Iy), so that typed-in numbers
(9.81 for g, say) and swapped inertias show."""

_RHS_PIECES = (make_dynamics, rhs, euler_rates_full, euler_rates_small_angle)
"""The package's own right-hand side and its Euler-rate kinematics: unavailable to the learner's
function while :func:`check_rhs` runs it."""

_RHS_FORM = ("the 12 derivatives, finite, in the state's order x, y, z, phi, theta, psi, vx, vy, "
             "vz, p, q, r")

_BLOCKS = (
    (slice(0, 3), "rows 0-2, the position's rate, differ: which states are the velocities, and "
     "in which frame are they?"),
    (slice(3, 6), "rows 3-5, the Euler angles' rates, differ: check the Euler-rate kinematics "
     "term by term."),
    (slice(6, 9), "rows 6-8, the acceleration, differ: check the thrust's direction, the mass and "
     "gravity."),
    (slice(9, 12), "rows 9-11, the body rates' rates, differ: check Euler's equations term by term "
     "(the moments, the gyroscopic terms, the inertias)."),
)


def random_state_and_thrusts(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random state (angles within +-0.7 rad of level, any heading) and random thrusts [N]."""
    s = rng.normal(0.0, 1.0, N_STATES)
    s[PHI], s[THETA], s[PSI] = rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), rng.uniform(-3, 3)
    return s, rng.uniform(0.5, 3.0, N_INPUTS)


def _rotation_xyz(phi: float, theta: float, psi: float) -> np.ndarray:
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rx @ ry @ rz


def _rhs_traps(s: np.ndarray, a: np.ndarray, p: QuadParams, right: np.ndarray):
    """(hint, the right-hand side with that slip) for each plausible slip, on one case."""
    yield from _moment_traps(a, p, right)
    f1 = float(force_moments(a, p)[0])
    R, e3, v, acc = body_to_world(s[ANG]), np.array([0.0, 0, 1]), s[VEL], right[VEL]
    phi, theta, (wp, wq, wr) = s[PHI], s[THETA], s[RATE]
    euler_to_body = [wp - wr * np.sin(theta),  # body rates from Euler rates: the inverse map
                     wq * np.cos(phi) + wr * np.sin(phi) * np.cos(theta),
                     -wq * np.sin(phi) + wr * np.cos(phi) * np.cos(theta)]
    yield from (
        ("gravity has the wrong sign (z points up).", _rows(right, VEL, acc + 2 * p.g * e3)),
        ("gravity is missing from the acceleration.", _rows(right, VEL, acc + p.g * e3)),
        ("the thrust enters the acceleration without the mass: a force is not an acceleration.",
         _rows(right, VEL, (acc + p.g * e3) * p.m - p.g * e3)),
        ("the thrust does not tilt with the vehicle in yours: it acts along the body z axis.",
         _rows(right, VEL, f1 / p.m * e3 - p.g * e3)),
        ("the rotation's order: yours looks like Rx Ry Rz (XYZ), not the course's ZYX angles "
         "(section 1).", _rows(right, VEL, _rotation_xyz(*s[ANG]) @ e3 * f1 / p.m - p.g * e3)),
        ("the thrust's direction is a row of R in yours; body z seen from the world is a "
         "column.", _rows(right, VEL, R.T @ e3 * f1 / p.m - p.g * e3)),
        ("the position's rate rotates the velocity, but the state's velocities are world-frame "
         "already (the seed README's u, v, w list is body-frame; the course's is not).",
         _rows(right, slice(0, 3), R @ v)),
        ("that is a body-frame velocity equation; the course's velocities are world-frame, "
         "with no omega x v term.",
         _rows(right, VEL, f1 / p.m * e3 - p.g * R.T @ e3 - np.cross(s[RATE], v))),
        ("that is the small-angle form of the Euler rates; the course's model uses the full "
         "ZYX kinematics.", _rows(right, ANG, s[RATE])),
        ("that maps Euler rates to body rates; the state needs the inverse, the Euler rates "
         "from p, q, r.", _rows(right, ANG, euler_to_body)),
    )


def _rows(right: np.ndarray, where, values) -> np.ndarray:
    out = right.copy()
    out[where] = values
    return out


def _moment_traps(a: np.ndarray, p: QuadParams, right: np.ndarray):
    """The slips of the rotational rows: the force-moment map and Euler's equations."""
    _, t_phi, t_theta, t_psi = (float(v) for v in force_moments(a, p))
    inertia = np.array([p.Ix, p.Iy, p.Iz])
    gyro = right[RATE] - np.array([t_phi, t_theta, t_psi]) / inertia
    a1, a2, a3, a4 = a

    def moments(tp, tt, ty):
        return _rows(right, RATE, gyro + np.array([tp, tt, ty]) / inertia)

    return (
        ("the yaw moment has the seed code's sign; the course follows the seed README's yaw map.",
         moments(t_phi, t_theta, -t_psi)),
        ("the yaw moment is missing its drag-torque coefficient c_yaw.",
         moments(t_phi, t_theta, t_psi / p.c_yaw)),
        ("the roll moment's sign: rotors 2 and 3 sit on the +y (left) side.",
         moments(-t_phi, t_theta, t_psi)),
        ("the pitch moment's sign: rotors 3 and 4 sit at the rear (-x).",
         moments(t_phi, -t_theta, t_psi)),
        ("roll and pitch look swapped: roll turns about body x, pitch about body y.",
         moments(t_theta, t_phi, t_psi)),
        ("the roll/pitch arm pattern is a + frame's; this is an X frame, where every rotor acts "
         "on both roll and pitch.", moments(p.arm * (a2 - a4), p.arm * (a3 - a1), t_psi)),
        ("the roll and pitch moments are missing the lever arm L (params.arm).",
         moments(t_phi / p.arm, t_theta / p.arm, t_psi)),
        ("the gyroscopic terms of Euler's equations are missing.",
         _rows(right, RATE, right[RATE] - gyro)),
        ("the gyroscopic terms have the wrong sign.", _rows(right, RATE, right[RATE] - 2 * gyro)),
        ("the inertias are swapped between the p and q equations: each body rate's equation "
         "has its own moment of inertia.",
         _rows(right, RATE, right[RATE] * np.array([p.Ix / p.Iy, p.Iy / p.Ix, 1.0]))),
    )


def _close_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per column (one state row of the right-hand side), whether all cases agree."""
    return np.all(np.isclose(a, b, rtol=1e-6, atol=1e-8), axis=0)


def _rhs_hints(got: np.ndarray, want: np.ndarray, traps: dict[str, np.ndarray],
               n_default: int) -> list[str]:
    """Hints for the rows where ``got`` (cases, 12) differs from ``want``: a slip that explains
    the row, else the hint of its block (or of typed-in numbers, when only the other vehicle's
    cases differ)."""
    wrong = ~_close_rows(got, want)
    hints: list[str] = []
    unexplained = wrong.copy()
    for hint, slipped in traps.items():
        differs = ~_close_rows(slipped, want)
        explains = wrong & differs & _close_rows(got, slipped)
        if explains.any():
            hints.append(hint)
            unexplained &= ~explains
    for block, hint in _BLOCKS:
        if unexplained[block].any():
            default_ok = _close_rows(got[:n_default], want[:n_default])[block].all()
            hints.append(
                "right for QuadParams(), but not for another vehicle: read m, g, arm, c_yaw and "
                "the inertias from params instead of typing numbers." if default_ok else hint
            )
    return list(dict.fromkeys(hints))


def check_rhs(fn: Callable, params: QuadParams | None = None, trials: int = 4,
              seed: int = 0) -> Feedback:
    """Build it: the 12-state right-hand side ``fn(s, a, params) -> ds/dt (12,)``.

    Parameters
    ----------
    fn : callable or None
        ``fn(s, a, params)`` with the state ``s`` (12,), the rotor thrusts ``a`` (4,) [N] and a
        ``QuadParams``; it returns the 12 derivatives in the state's order. It may be written
        with CasADi (it is then called on numbers, or on ``SX`` symbols if numbers fail) or
        with numpy.
    params : QuadParams, optional
        The vehicle of the first ``trials`` cases; default ``QuadParams()``. As many cases
        again use a vehicle that differs from the default in every parameter.
    trials : int
        Random cases per vehicle.
    seed : int
        Seed of the random states and thrusts.

    Returns
    -------
    Feedback
        "Right." when ``fn`` matches :func:`quadlab.dynamics.make_dynamics` on every case;
        otherwise a hint for each term that differs. While ``fn`` runs, the package's
        ``make_dynamics``, ``rhs`` and Euler-rate kinematics are unavailable to it
        (:func:`~quadlab.exercises._feedback.without`): a function that calls them gets a hint
        saying so.

    Raises
    ------
    ValueError
        If ``fn`` is not callable (nor None).
    """
    if not learner_function("check_rhs", fn, "fn(s, a, params)"):
        return _FILL_IN
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    rng = np.random.default_rng(seed)
    vehicles = [params] * trials + [_OTHER_PARAMS] * trials
    cases = [(p, *random_state_and_thrusts(rng)) for p in vehicles]
    want = np.array([np.asarray(make_dynamics(p)(s, a)).ravel() for p, s, a in cases])
    got = []
    with without(fn, *_RHS_PIECES):
        for p, s, a in cases:
            values = call_learner(fn, (s, a, p), symbolic=(0, 1), size=N_STATES,
                                  expected=_RHS_FORM)
            if isinstance(values, Feedback):
                return values
            got.append(values)
    traps: dict[str, list] = {}
    for (p, s, a), right in zip(cases, want, strict=True):
        for hint, slipped in _rhs_traps(s, a, p, right):
            traps.setdefault(hint, []).append(slipped)
    hints = _rhs_hints(np.array(got), want, {h: np.array(v) for h, v in traps.items()}, trials)
    # Each hint after the first starts a sentence of its own.
    return verdict(not hints, " ".join(h if i == 0 else h[0].upper() + h[1:]
                                       for i, h in enumerate(hints)))


# ---------------------------------------------------------------------------------------------
# The right numbers of the numeric exercises (the checks above use them; so does the notebooks'
# no-leak test)
# ---------------------------------------------------------------------------------------------


def _right_hover_thrust(params: QuadParams | None = None) -> tuple[float]:
    return (hover_thrust(params),)


def _right_force_moments(thrusts=FORCE_MOMENT_THRUSTS, params: QuadParams | None = None):
    params = QuadParams() if params is None else params
    return tuple(float(v) for v in force_moments(vector("thrusts", thrusts, N_INPUTS), params))


def _right_rk4_order() -> tuple[int]:
    return (4,)


_ANSWERS = {
    "check_force_moments": _right_force_moments,
    "check_hover_thrust": _right_hover_thrust,
    "check_rk4_order": _right_rk4_order,
}
"""Check name -> the right numbers, a function of the check's arguments other than the answer."""
