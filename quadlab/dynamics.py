"""The quadcopter model: state and input names, the force-moment map and the right-hand side.

State ``s`` (12,): ``[x, y, z, phi, theta, psi, vx, vy, vz, p, q, r]``. Position and velocity are
in the world frame (z up); ``phi, theta, psi`` are ZYX Euler angles, so the body-to-world rotation
is ``R = Rz(psi) Ry(theta) Rx(phi)``; ``p, q, r`` are body angular rates.
Input ``a`` (4,): rotor thrusts ``[a1, a2, a3, a4]`` [N].

Where the seed disagrees with itself, this module follows:

- the seed *code's* state order with world-frame velocities (its README's first list says
  body-frame ``u, v, w``, but its own equations use world-frame velocities);
- the seed README's yaw map ``c_yaw (a1 - a2 + a3 - a4)`` (the code has the opposite sign; which
  is right depends only on which rotors spin which way, so we keep the documented one), with the
  table's and code's ``c_yaw = 0.01`` rather than the README text's ``Kd = 0.008``;
- the full ZYX Euler-rate kinematics of the seed code by default, with the README's small-angle
  form (``phi' = p`` ...) as the ``"small_angle"`` variant.

The right-hand side is written once, over CasADi symbols; numeric callers use the
``casadi.Function`` from :func:`make_dynamics`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._validate import choice, choices, instance, real, vector
from .params import EulerRates, QuadParams
from .sizes import N_INPUTS, N_STATES

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
INPUT_NAMES = ("a1", "a2", "a3", "a4")

X, Y, Z, PHI, THETA, PSI, VX, VY, VZ, P, Q, R = range(N_STATES)
POS = slice(X, Z + 1)
ANG = slice(PHI, PSI + 1)
VEL = slice(VX, VZ + 1)
RATE = slice(P, R + 1)

EULER_RATE_VARIANTS = choices(EulerRates)
"""The Euler-rate kinematics :func:`rhs` offers, read from ``params.EulerRates``."""

__all__ = [
    "ANG",
    "EULER_RATE_VARIANTS",
    "INPUT_NAMES",
    "PHI",
    "POS",
    "PSI",
    "RATE",
    "STATE_NAMES",
    "STATE_UNITS",
    "THETA",
    "VEL",
    "VX",
    "VY",
    "VZ",
    "P",
    "Q",
    "R",
    "X",
    "Y",
    "Z",
    "body_to_world",
    "euler_rates_full",
    "euler_rates_small_angle",
    "force_moments",
    "hover_state",
    "hover_thrust",
    "make_dynamics",
    "rhs",
    "rotation_matrix",
]


def force_moments(a, params: QuadParams):
    """Map rotor thrusts to the total thrust and the three body moments.

    Parameters
    ----------
    a : (4,) CasADi or numpy
        Rotor thrusts [N].
    params : QuadParams

    Returns
    -------
    f1, tau_phi, tau_theta, tau_psi
        Total thrust [N] and roll, pitch, yaw moments [N m]:
        ``f1 = sum(a)``, ``L (a2 + a3 - a1 - a4)``, ``L (a3 + a4 - a1 - a2)``,
        ``c_yaw (a1 - a2 + a3 - a4)``.
    """
    a1, a2, a3, a4 = a[0], a[1], a[2], a[3]
    f1 = a1 + a2 + a3 + a4
    tau_phi = params.arm * (a2 + a3 - a1 - a4)
    tau_theta = params.arm * (a3 + a4 - a1 - a2)
    tau_psi = params.c_yaw * (a1 - a2 + a3 - a4)
    return f1, tau_phi, tau_theta, tau_psi


def rotation_matrix(phi, theta, psi):
    """Body-to-world rotation ``R = Rz(psi) Ry(theta) Rx(phi)`` as a CasADi 3x3 expression.

    This is the one definition of the rotation: :func:`rhs` takes its third column, and
    :func:`body_to_world` evaluates it numerically. The product is written out, so that each
    entry is a single short expression.

    Parameters
    ----------
    phi, theta, psi : CasADi scalar or float
        ZYX Euler angles: roll, pitch, yaw [rad].

    Returns
    -------
    (3, 3) CasADi expression
        Columns are the body axes in the world frame.
    """
    # Each entry is its own expression, with no cos or sin node shared between entries: shared
    # nodes would change the order in which automatic differentiation sums the derivatives, and
    # with it the last bits of the Hessians that the solvers see.
    cos, sin = ca.cos, ca.sin
    return ca.vertcat(
        ca.horzcat(
            cos(theta) * cos(psi),
            sin(phi) * sin(theta) * cos(psi) - cos(phi) * sin(psi),
            cos(phi) * sin(theta) * cos(psi) + sin(phi) * sin(psi),
        ),
        ca.horzcat(
            cos(theta) * sin(psi),
            sin(phi) * sin(theta) * sin(psi) + cos(phi) * cos(psi),
            cos(phi) * sin(theta) * sin(psi) - sin(phi) * cos(psi),
        ),
        ca.horzcat(-sin(theta), sin(phi) * cos(theta), cos(phi) * cos(theta)),
    )


_ANGLES = ca.SX.sym("angles", 3)
_BODY_TO_WORLD = ca.Function(
    "body_to_world", [_ANGLES], [rotation_matrix(_ANGLES[0], _ANGLES[1], _ANGLES[2])]
)


def body_to_world(angles) -> np.ndarray:
    """The rotation matrix of :func:`rotation_matrix` as numbers.

    Parameters
    ----------
    angles : (3,) array_like
        ``(phi, theta, psi)`` [rad], for example ``s[ANG]``.

    Returns
    -------
    (3, 3) ndarray
        ``R`` with ``v_world = R @ v_body``.
    """
    return _BODY_TO_WORLD(vector("angles", angles, 3)).full()


def euler_rates_full(phi, theta, p, q, r):
    """ZYX Euler-angle rates from body rates (singular at theta = +-pi/2)."""
    phi_dot = p + (q * ca.sin(phi) + r * ca.cos(phi)) * ca.tan(theta)
    theta_dot = q * ca.cos(phi) - r * ca.sin(phi)
    psi_dot = (q * ca.sin(phi) + r * ca.cos(phi)) / ca.cos(theta)
    return phi_dot, theta_dot, psi_dot


def euler_rates_small_angle(phi, theta, p, q, r):
    """The seed README's small-angle form: the Euler rates equal the body rates."""
    return p, q, r


# Each variant name of EulerRates has its function euler_rates_<name>, so the names stay typed once.
_KINEMATICS = {name: globals()[f"euler_rates_{name}"] for name in EULER_RATE_VARIANTS}


def rhs(s, a, params: QuadParams, euler_rates: EulerRates = "full", force=None):
    """Time derivative ds/dt of the 12-state model.

    Parameters
    ----------
    s : (12,) CasADi symbol or expression
        State, see the module docstring.
    a : (4,) CasADi symbol or expression
        Rotor thrusts [N].
    params : QuadParams
    euler_rates : {"full", "small_angle"}
        Euler-rate kinematics.
    force : (3,) CasADi expression, optional
        An external world-frame force on the body [N], for example wind.

    Returns
    -------
    (12, 1) CasADi expression

    Raises
    ------
    ValueError
        If ``euler_rates`` is not one of ``EULER_RATE_VARIANTS``.
    """
    kinematics = _KINEMATICS[choice("euler_rates", euler_rates, EulerRates)]
    phi, theta, psi = s[PHI], s[THETA], s[PSI]
    p, q, r = s[P], s[Q], s[R]
    f1, tau_phi, tau_theta, tau_psi = force_moments(a, params)

    # The thrust acts along the body z axis, the third column of R in the world frame.
    zb = rotation_matrix(phi, theta, psi)[:, 2]
    acc = zb * f1 / params.m - ca.vertcat(0, 0, params.g)
    if force is not None:
        acc = acc + force / params.m

    # Euler's equations for a diagonal inertia.
    ix, iy, iz = params.Ix, params.Iy, params.Iz
    p_dot = ((iy - iz) * q * r + tau_phi) / ix
    q_dot = ((iz - ix) * p * r + tau_theta) / iy
    r_dot = ((ix - iy) * p * q + tau_psi) / iz

    ang_dot = kinematics(phi, theta, p, q, r)
    return ca.vertcat(s[VX], s[VY], s[VZ], *ang_dot, acc, p_dot, q_dot, r_dot)


def make_dynamics(
    params: QuadParams | None = None,
    euler_rates: EulerRates = "full",
    disturbance: bool = False,
) -> ca.Function:
    """Build the model as a ``casadi.Function``.

    Parameters
    ----------
    params : QuadParams, optional
        Defaults to ``QuadParams()``.
    euler_rates : {"full", "small_angle"}
    disturbance : bool
        If True the Function takes a 7-vector input ``[a; F_ext]``: the four thrusts [N] and a
        world-frame external force [N]. It still has the signature ``f(s, u)``, so every
        integrator in :mod:`quadlab.integrators` applies unchanged.

    Returns
    -------
    casadi.Function
        ``f(s, a) -> ds/dt``, with s (12,), a (4,) (or (7,)), callable with numpy arrays.
    """
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    s = ca.SX.sym("s", N_STATES)
    if disturbance:
        u = ca.SX.sym("u", N_INPUTS + 3)
        sdot = rhs(s, u[:N_INPUTS], params, euler_rates, force=u[N_INPUTS:])
    else:
        u = ca.SX.sym("a", N_INPUTS)
        sdot = rhs(s, u, params, euler_rates)
    return ca.Function("f", [s, u], [sdot], ["s", "a"], ["sdot"])


def hover_thrust(params: QuadParams | None = None) -> float:
    """Per-rotor thrust that holds the vehicle still: m g / 4 [N]."""
    params = QuadParams() if params is None else instance("params", params, QuadParams)
    return params.m * params.g / N_INPUTS


def hover_state(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0) -> np.ndarray:
    """A state (12,) at rest at the given position [m] and heading psi [rad], level."""
    s = np.zeros(N_STATES)
    for index, name, value in ((X, "x", x), (Y, "y", y), (Z, "z", z), (PSI, "psi", psi)):
        s[index] = real(f"hover_state: {name}", value)
    return s
