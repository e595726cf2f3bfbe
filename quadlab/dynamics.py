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

from .params import N_INPUTS, N_STATES, EulerRates, QuadParams

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
INPUT_NAMES = ("a1", "a2", "a3", "a4")

X, Y, Z, PHI, THETA, PSI, VX, VY, VZ, P, Q, R = range(N_STATES)
POS = slice(X, Z + 1)
ANG = slice(PHI, PSI + 1)
VEL = slice(VX, VZ + 1)
RATE = slice(P, R + 1)

EULER_RATE_VARIANTS = ("full", "small_angle")

__all__ = [
    "ANG",
    "INPUT_NAMES",
    "N_INPUTS",
    "N_STATES",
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
    """Body-to-world rotation ``Rz(psi) Ry(theta) Rx(phi)`` as a CasADi 3x3 expression."""
    cph, sph = ca.cos(phi), ca.sin(phi)
    cth, sth = ca.cos(theta), ca.sin(theta)
    cps, sps = ca.cos(psi), ca.sin(psi)
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cph, -sph), ca.horzcat(0, sph, cph))
    ry = ca.vertcat(ca.horzcat(cth, 0, sth), ca.horzcat(0, 1, 0), ca.horzcat(-sth, 0, cth))
    rz = ca.vertcat(ca.horzcat(cps, -sps, 0), ca.horzcat(sps, cps, 0), ca.horzcat(0, 0, 1))
    return rz @ ry @ rx


def euler_rates_full(phi, theta, p, q, r):
    """ZYX Euler-angle rates from body rates (singular at theta = +-pi/2)."""
    phi_dot = p + (q * ca.sin(phi) + r * ca.cos(phi)) * ca.tan(theta)
    theta_dot = q * ca.cos(phi) - r * ca.sin(phi)
    psi_dot = (q * ca.sin(phi) + r * ca.cos(phi)) / ca.cos(theta)
    return phi_dot, theta_dot, psi_dot


def euler_rates_small_angle(phi, theta, p, q, r):
    """The seed README's small-angle form: the Euler rates equal the body rates."""
    return p, q, r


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
    """
    if euler_rates == "full":
        kinematics = euler_rates_full
    elif euler_rates == "small_angle":
        kinematics = euler_rates_small_angle
    else:
        raise ValueError(
            f"euler_rates must be one of {EULER_RATE_VARIANTS}, got {euler_rates!r}"
        )
    phi, theta, psi = s[PHI], s[THETA], s[PSI]
    p, q, r = s[P], s[Q], s[R]
    f1, tau_phi, tau_theta, tau_psi = force_moments(a, params)

    # Only the third column of R is needed: the body z axis in the world frame.
    zb = ca.vertcat(
        ca.cos(phi) * ca.sin(theta) * ca.cos(psi) + ca.sin(phi) * ca.sin(psi),
        ca.cos(phi) * ca.sin(theta) * ca.sin(psi) - ca.sin(phi) * ca.cos(psi),
        ca.cos(phi) * ca.cos(theta),
    )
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
    params = QuadParams() if params is None else params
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
    params = QuadParams() if params is None else params
    return params.m * params.g / N_INPUTS


def hover_state(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0) -> np.ndarray:
    """A state (12,) at rest at the given position and heading."""
    s = np.zeros(N_STATES)
    s[X], s[Y], s[Z], s[PSI] = x, y, z, psi
    return s
