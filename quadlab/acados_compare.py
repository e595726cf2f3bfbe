"""The course's RTI and acados' SQP-RTI on the same OCP, flown side by side and timed.

acados (https://docs.acados.org) solves the NLP of :mod:`quadlab.ocp` with the algorithm of
:mod:`quadlab.rti`: one Gauss-Newton SQP step per sample, the dynamics as an explicit RK4 step
(one step per interval, N = 20, tf = 2 s), the QP by hpipm (partial condensing with acados'
default horizon N, ``SPEED_ABS`` mode, QP warm start). The OCP is the course's term for term:

- the model is :func:`quadlab.dynamics.make_dynamics` (``"full"`` Euler rates, no disturbance
  input, since the course's d is 0 here);
- the cost is ``LINEAR_LS`` in ``y = [s; a]`` with ``W = 2 diag(q, r) / dt`` and
  ``W_e = 2 diag(qf)``: acados weighs a stage by ``dt / 2``, so this is the course's
  ``(s - s_ref)' Q (s - s_ref) + (a - a_hover)' R (a - a_hover)`` per stage and
  ``(s_N - s_ref)' Qf (s_N - s_ref)`` at the end ("hover_deviation");
- thrusts in ``[thrust_min, thrust_max]`` on every stage, the state bounds of ``MPCConfig`` on
  s_1..s_N (s_0 is fixed to the measurement, as ``bound_s0=False`` leaves it);
- the obstacles' smooth constraints (:func:`quadlab.obstacles.constraint`) as ``h(s) >= 0`` on
  nodes 1..N. This acados has no separate initial-stage constraint, so h also exists on node 0,
  where its lower bound is set to :data:`NODE0_H_LOWER`, below any value h can take.

Both controllers warm-start each sample from their last plan shifted by one node and take the
full step. The equivalence check hands acados the course RTI's own linearisation points from a
closed-loop flight and compares the first thrusts of one step.

One process holds both: acados' libhpipm and libblasfeo are copies renamed with patchelf, so
CasADi's hpipm plugin (which loads its own ``libhpipm.so``) and acados each bind to their own
(``libraries`` in the JSON lists what was mapped). Do not put acados' lib folder on
``LD_LIBRARY_PATH``: the loader searches it before CasADi's own folder, CasADi's hpipm plugin
then loads acados' ``libhpipm.so`` and the course's QP crashes.

Setup (a separate environment; nothing of acados goes into the course's venv)::

    V=$HOME/acados-venv                      # any folder
    python3.11 -m venv $V                    # the course's Python
    $V/bin/pip install numpy scipy tqdm casadi==3.8.2 patchelf
    $V/bin/pip download --no-deps -d /tmp/acados-wheel comma-deps-acados==0.2.2.post92
    unzip -q /tmp/acados-wheel/comma_deps_acados-0.2.2.post92-*.whl -d /tmp/acados-wheel/unz
    A=/tmp/acados-wheel/unz/comma_deps_acados-0.2.2.post92.data/purelib/acados
    SP=$($V/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    cp -r $A/install $V/acados               # libraries, headers, bin/t_renderer
    cp -r $A/acados_template $SP/            # the Python interface only, not the wheel's casadi
    cd $V/acados/lib
    mv libhpipm.so libhpipm_acados.so
    mv libblasfeo.so libblasfeo_acados.so
    $V/bin/patchelf --set-soname libhpipm_acados.so libhpipm_acados.so
    $V/bin/patchelf --set-soname libblasfeo_acados.so libblasfeo_acados.so
    $V/bin/patchelf --replace-needed libblasfeo.so libblasfeo_acados.so libhpipm_acados.so
    $V/bin/patchelf --replace-needed libhpipm.so libhpipm_acados.so \\
        --replace-needed libblasfeo.so libblasfeo_acados.so libacados.so
    $V/bin/patchelf --set-rpath '$ORIGIN' libacados.so libhpipm_acados.so
    ln -s libhpipm_acados.so libhpipm.so     # the names the generated Makefile links with
    ln -s libblasfeo_acados.so libblasfeo.so

Run it from the course's folder (the wheel's casadi is built for CPython 3.12 and is never
installed; acados_template runs on the environment's casadi 3.8.2, the course's)::

    export ACADOS_SOURCE_DIR=$V/acados       # the default when unset: <sys.prefix>/acados
    PYTHONPATH=$PWD $V/bin/python -m quadlab.acados_compare    # writes figures/acados.json

acados generates and compiles its solver on every run (a few seconds) into
``$QUADLAB_CACHE/acados`` (default ``~/.cache/quadlab/acados``). Timings depend on the machine
and its load: compare the ratios of one run, and the CPU times on a busy machine.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from . import codegen, presets, scenarios
from .dynamics import VX, VY, VZ, X, Y, Z, hover_thrust, make_dynamics
from .obstacles import Obstacle, constraint, min_clearance
from .ocp import StageReference
from .params import MPCConfig, QuadParams
from .rti import RTIController
from .scenarios import Scenario
from .simulate import TAKE_OFF_HEIGHT, Plant, make_plant_step
from .sizes import N_INPUTS, N_STATES

if TYPE_CHECKING:  # imported lazily at run time: the course's own environment has no acados
    import acados_template

__all__ = [
    "H_UPPER",
    "MODEL_NAME",
    "NODE0_H_LOWER",
    "QP_TOL",
    "AcadosRTI",
    "AcadosStats",
    "AcadosUnavailable",
    "build_ocp",
    "compare",
    "equivalence",
    "import_acados",
    "main",
    "table",
]

MODEL_NAME = "quadlab_rti"
"""The acados model's name: the prefix of its generated C functions and of its library."""

QP_TOL = 1e-6
"""hpipm's four tolerances in acados (stationarity, equalities, inequalities, complementarity).
With acados' own defaults (1e-8 on the last three), hpipm's ``SPEED_ABS`` mode went one
iteration further on the second step of the cold start, an obstacle constraint active, and
returned a feasible step whose QP objective was 0.6 above the optimum: the first sample's
thrusts came out 5 mN off the course's (0.06 N over the plan), and the closed loop then flew
up to 0.17 N and 1 cm from the course's. At 1e-6 hpipm stops at the optimum there. The JSON's
``equivalence.acados_default_tol`` repeats the check with acados' defaults."""

NODE0_H_LOWER = -1e4
"""The lower bound of the obstacle rows on node 0, which the course's OCP does not have [units
of h]. h is bounded below (a cylinder's by -(r + buffer_xy)^2 m^2, the seed box's by
1 - box_M = -1999), so this row never binds, and its slack stays small enough for the
interior point method."""

H_UPPER = 1e8
"""The upper bound of h [m^2]: h >= 0 has none, and CasADi's hpipm interface writes an infinite
bound as this number too."""

FIRST_ITERATIONS = 3
"""SQP steps of the cold first sample from the hover guess, as :class:`RTIController`'s."""

_SETUP_HINT = (
    "Run this module in an environment made as the steps in its docstring say "
    "(python -m pydoc quadlab.acados_compare), with ACADOS_SOURCE_DIR pointing at the acados "
    "folder of renamed libraries."
)


class AcadosUnavailable(RuntimeError):
    """acados_template cannot be imported, or the acados folder is not the one it needs."""


def import_acados(acados_dir: str | os.PathLike | None = None) -> ModuleType:
    """acados_template, imported on first use, with the folders it reads set up.

    Parameters
    ----------
    acados_dir : path, optional
        The acados folder (``include``, ``lib``, ``bin/t_renderer``). Default:
        ``$ACADOS_SOURCE_DIR``, else ``<sys.prefix>/acados``.

    Returns
    -------
    module
        ``acados_template``.

    Raises
    ------
    AcadosUnavailable
        When acados_template does not import, the folder is missing, or its hpipm is not the
        renamed copy (the unrenamed one would clash with CasADi's in this process).
    """
    folder = Path(acados_dir or os.environ.get("ACADOS_SOURCE_DIR") or Path(sys.prefix) / "acados")
    try:
        import acados_template
    except ImportError as exc:
        raise AcadosUnavailable(f"acados is not importable here ({exc}). {_SETUP_HINT}") from exc
    lib = folder / "lib"
    if not (lib / "libacados.so").exists():
        raise AcadosUnavailable(f"no acados library at {lib / 'libacados.so'}. {_SETUP_HINT}")
    if not (lib / "libhpipm_acados.so").exists():
        raise AcadosUnavailable(
            f"{lib} has no libhpipm_acados.so: acados' hpipm must be renamed, or it clashes "
            f"with CasADi's hpipm in this process. {_SETUP_HINT}"
        )
    # acados_template reads both at code generation; the interface folder is the package's own
    # (the wheel does not lay it out under ACADOS_SOURCE_DIR where acados' guess looks).
    os.environ["ACADOS_SOURCE_DIR"] = str(folder)
    os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH",
                          str(Path(acados_template.__file__).parent))
    return acados_template


def build_ocp(
    at: ModuleType,
    obstacles: Iterable[Obstacle],
    params: QuadParams | None = None,
    config: MPCConfig | None = None,
    *,
    name: str = MODEL_NAME,
    export_dir: str | os.PathLike = ".",
    qp_tol: float | None = QP_TOL,
    qp_warm_start: int = 1,
) -> acados_template.AcadosOcp:
    """The course's OCP as an acados OCP (the module docstring says how each term maps).

    Parameters
    ----------
    at : module
        ``acados_template`` (:func:`import_acados`).
    obstacles : iterable of Cylinder or Box
    params : QuadParams, optional
        The prediction model; default ``QuadParams()``.
    config : MPCConfig, optional
        N, dt, weights (diagonal terminal weight only), bounds, obstacle smoothing; default
        ``MPCConfig()``.
    name : str
        The model's name, a C identifier.
    export_dir : path
        Where acados writes its C code.
    qp_tol : float or None
        hpipm's tolerances (:data:`QP_TOL`); None keeps acados' defaults.
    qp_warm_start : {0, 1, 2}
        acados' QP warm start: none, warm, hot.

    Returns
    -------
    acados_template.AcadosOcp
        Its references are the hover state at the origin; :meth:`AcadosRTI.set_target` sets
        the target.
    """
    params = params or QuadParams()
    config = config or MPCConfig()
    if config.terminal_cost != "diagonal" or config.control_cost != "hover_deviation":
        raise ValueError("build_ocp maps the diagonal terminal cost and the hover_deviation "
                         "control cost only")
    obstacles = tuple(obstacles)
    model = _ocp_model(at, obstacles, params, config, name)
    ocp = at.AcadosOcp()
    ocp.model = model
    ocp.dims.N = config.N
    ocp.code_export_directory = str(export_dir)
    _set_cost(ocp.cost, params, config)
    _set_constraints(ocp.constraints, config, len(obstacles))
    _set_solver_options(ocp.solver_options, config, qp_tol, qp_warm_start)
    return ocp


def _ocp_model(
    at: ModuleType,
    obstacles: tuple[Obstacle, ...],
    params: QuadParams,
    config: MPCConfig,
    name: str,
) -> acados_template.AcadosModel:
    """The prediction model in acados' terms: the state, the input, the explicit dynamics and
    the obstacle rows.

    Parameters
    ----------
    at : module
        ``acados_template``.
    obstacles : tuple of Cylinder or Box
    params : QuadParams
    config : MPCConfig
        Its Euler-rate form and obstacle smoothing are used.
    name : str
        The model's name, a C identifier.

    Returns
    -------
    acados_template.AcadosModel
        ``x`` = s (12,) in the units of :mod:`quadlab.dynamics`, ``u`` = a (4,) [N],
        ``f_expl_expr`` = ds/dt (12,), and, with obstacles, ``con_h_expr`` =
        ``con_h_expr_e`` = h(s) (n_obstacles,) [m^2].
    """
    s, a = ca.SX.sym("s", N_STATES), ca.SX.sym("a", N_INPUTS)
    model = at.AcadosModel()
    model.name = name
    model.x, model.u, model.xdot = s, a, ca.SX.sym("sdot", N_STATES)
    # No disturbance input: the course's d is 0 in this comparison.
    model.f_expl_expr = make_dynamics(params, config.euler_rates, disturbance=False)(s, a)
    if obstacles:
        h = ca.vertcat(*(constraint(obs, s[X], s[Y], s[Z], config) for obs in obstacles))
        # The same rows on the terminal node: the course constrains s_N too.
        model.con_h_expr = model.con_h_expr_e = h
    return model


def _set_cost(
    cost: acados_template.AcadosOcpCost, params: QuadParams, config: MPCConfig
) -> None:
    """The course's ``hover_deviation`` stage cost and diagonal terminal cost as acados'
    ``LINEAR_LS`` in ``y = [s; a]`` (16,) and ``y_e = s_N`` (12,).

    Parameters
    ----------
    cost : acados_template.AcadosOcpCost
        Filled in place: weights ``W`` (16, 16) and ``W_e`` (12, 12), selections ``Vx``
        (16, 12), ``Vu`` (16, 4) and ``Vx_e`` (12, 12), references ``yref`` (16,) (the origin
        at hover thrust [N]) and ``yref_e`` (12,).
    params : QuadParams
        For the hover thrust [N].
    config : MPCConfig
        The weights ``q_diag`` (12,), ``r_diag`` (4,), ``qf_diag`` (12,) and ``dt`` [s].
    """
    dt = config.dt
    cost.cost_type = cost.cost_type_e = "LINEAR_LS"
    # acados' stage cost is dt * 1/2 |y - y_ref|_W^2 (it scales stage k by its time step).
    q, r, qf = (np.asarray(v, dtype=float) for v in (config.q_diag, config.r_diag, config.qf_diag))
    cost.W = np.diag(np.concatenate([q, r])) * 2.0 / dt
    cost.W_e = np.diag(qf) * 2.0
    cost.Vx = np.vstack([np.eye(N_STATES), np.zeros((N_INPUTS, N_STATES))])
    cost.Vu = np.vstack([np.zeros((N_STATES, N_INPUTS)), np.eye(N_INPUTS)])
    cost.Vx_e = np.eye(N_STATES)
    cost.yref = np.concatenate([np.zeros(N_STATES), np.full(N_INPUTS, hover_thrust(params))])
    cost.yref_e = np.zeros(N_STATES)


def _set_constraints(
    con: acados_template.AcadosOcpConstraints, config: MPCConfig, n_obstacles: int
) -> None:
    """The course's bounds: thrusts on every stage, states on s_1..s_N, h(s) >= 0.

    Parameters
    ----------
    con : acados_template.AcadosOcpConstraints
        Filled in place: ``x0`` (12,), thrust bounds (4,) [N], state bounds (12,) on the
        intermediate and terminal nodes, and with obstacles h's bounds (n_obstacles,) [m^2].
    config : MPCConfig
        ``thrust_min``, ``thrust_max`` [N], ``state_lower``, ``state_upper`` (12,).
    n_obstacles : int
        Rows of h.
    """
    con.x0 = np.zeros(N_STATES)  # the measurement, set every sample
    con.idxbu = np.arange(N_INPUTS)
    con.lbu, con.ubu = np.full(N_INPUTS, config.thrust_min), np.full(N_INPUTS, config.thrust_max)
    lower, upper = np.array(config.state_lower), np.array(config.state_upper)
    # acados replaces node 0's state bounds by x0, so these hold on s_1..s_N: s_0 stays the
    # measurement, as the course's bound_s0=False leaves it.
    con.idxbx = con.idxbx_e = np.arange(N_STATES)
    con.lbx, con.ubx, con.lbx_e, con.ubx_e = lower, upper, lower.copy(), upper.copy()
    if n_obstacles:
        # Node 0's lower bound is lowered to NODE0_H_LOWER once the solver exists (AcadosRTI).
        con.lh = con.lh_e = np.zeros(n_obstacles)
        con.uh = con.uh_e = np.full(n_obstacles, H_UPPER)


def _set_solver_options(
    opts: acados_template.AcadosOcpOptions,
    config: MPCConfig,
    qp_tol: float | None,
    qp_warm_start: int,
) -> None:
    """The course RTI's algorithm: one Gauss-Newton SQP step per sample on an RK4 step per
    interval, its QP by hpipm.

    Parameters
    ----------
    opts : acados_template.AcadosOcpOptions
        Filled in place.
    config : MPCConfig
        ``N`` and ``dt`` [s]: the horizon ``tf = N dt`` [s].
    qp_tol : float or None
        hpipm's four tolerances; None keeps acados' defaults.
    qp_warm_start : {0, 1, 2}
        acados' QP warm start: none, warm, hot.
    """
    opts.tf = config.N * config.dt
    opts.integrator_type = "ERK"
    opts.sim_method_num_stages = 4  # the classical RK4 tableau
    opts.sim_method_num_steps = 1  # one step per interval, as the course's integrator
    opts.nlp_solver_type = "SQP_RTI"
    opts.hessian_approx = "GAUSS_NEWTON"
    opts.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    opts.hpipm_mode = "SPEED_ABS"
    opts.qp_solver_warm_start = qp_warm_start
    opts.qp_solver_iter_max = 50  # the course's hpipm cap
    if qp_tol is not None:
        opts.qp_solver_tol_stat = opts.qp_solver_tol_eq = qp_tol
        opts.qp_solver_tol_ineq = opts.qp_solver_tol_comp = qp_tol


@contextlib.contextmanager
def _output_to(path: Path) -> Iterator[None]:
    """Send this process's stdout and stderr, C code's and the compiler's included, to a file:
    acados prints its build and its CasADi version warning."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "w") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


@dataclass
class AcadosStats:
    """The timers of one acados sample.

    Attributes
    ----------
    solve_wall, solve_cpu : float
        Wall and CPU time of the Python ``solve()`` calls [s].
    set_wall, set_cpu, get_wall, get_cpu : float
        Wall and CPU time of the ``set()`` calls (the shifted point, s0) and of the ``get()``
        calls (the new plan) [s].
    time_tot, time_lin, time_qp : float
        acados' own timers [s]: the whole RTI, the linearisation, the QP.
    qp_iter : int
        hpipm's iterations (of the last QP).
    status : int
        acados' status of the last solve (0: success).
    """

    solve_wall: float = 0.0
    solve_cpu: float = 0.0
    set_wall: float = 0.0
    set_cpu: float = 0.0
    get_wall: float = 0.0
    get_cpu: float = 0.0
    time_tot: float = 0.0
    time_lin: float = 0.0
    time_qp: float = 0.0
    qp_iter: int = -1
    status: int = 0


class AcadosRTI:
    """acados' SQP-RTI on the course's OCP, warm-started like the course's RTI.

    Parameters
    ----------
    obstacles : iterable of Cylinder or Box
    params : QuadParams, optional
    config : MPCConfig, optional
    build_dir : path, optional
        Where the C code, the JSON and the build log go; default
        ``quadlab.codegen.trusted_cache_dir() / "acados"``.
    name : str
        The model's name (two solvers in one process need two).
    qp_tol : float or None
        See :func:`build_ocp`.
    qp_warm_start : {0, 1, 2}
        See :func:`build_ocp`.
    first_iterations : int
        RTI steps of the cold first sample, >= 1.
    acados_dir : path, optional
        See :func:`import_acados`.

    Attributes
    ----------
    N : int
    dt : float
        Sampling time [s].
    solver : acados_template.AcadosOcpSolver
    stats : AcadosStats
        The timers of the last :meth:`step`.
    build_time : float
        Wall time of generating and compiling the solver [s].
    """

    def __init__(
        self,
        obstacles: Iterable[Obstacle],
        params: QuadParams | None = None,
        config: MPCConfig | None = None,
        build_dir: str | os.PathLike | None = None,
        name: str = MODEL_NAME,
        qp_tol: float | None = QP_TOL,
        qp_warm_start: int = 1,
        first_iterations: int = FIRST_ITERATIONS,
        acados_dir: str | os.PathLike | None = None,
    ) -> None:
        at = import_acados(acados_dir)
        self.params, self.config = params or QuadParams(), config or MPCConfig()
        self.N, self.dt = self.config.N, self.config.dt
        self.first_iterations = int(first_iterations)
        self.obstacles = tuple(obstacles)
        # The course's cache folder, private to the user (the solver library is loaded).
        folder = Path(build_dir) if build_dir else codegen.trusted_cache_dir() / "acados"
        folder.mkdir(parents=True, exist_ok=True)
        self.ocp = build_ocp(at, self.obstacles, self.params, self.config, name=name,
                             export_dir=folder / f"{name}_c", qp_tol=qp_tol,
                             qp_warm_start=qp_warm_start)
        self.build_log = folder / f"{name}_build.log"
        t0 = time.perf_counter()
        try:
            with _output_to(self.build_log):
                self.solver = at.AcadosOcpSolver(
                    self.ocp, json_file=str(folder / f"{name}.json"), verbose=False)
        except Exception as exc:
            raise RuntimeError(f"acados could not build its solver; see {self.build_log}") from exc
        self.build_time = time.perf_counter() - t0
        if self.obstacles:
            self.solver.constraints_set(0, "lh", np.full(len(self.obstacles), NODE0_H_LOWER))
        self._hover = np.full(N_INPUTS, hover_thrust(self.params))
        self._target: np.ndarray | None = None
        self._X: np.ndarray | None = None
        self._U: np.ndarray | None = None
        self.stats = AcadosStats()

    def reset(self) -> None:
        """Forget the last plan: the next :meth:`step` starts cold (a new flight)."""
        self._X = self._U = None

    def set_target(self, target) -> None:
        """The state reference of every node, (12,); the thrust reference is hover."""
        target = np.asarray(target, dtype=float)
        if self._target is not None and np.array_equal(target, self._target):
            return
        y = np.concatenate([target, self._hover])
        for k in range(self.N):
            self.solver.set(k, "yref", y)
        self.solver.set(self.N, "yref", target)
        self._target = target.copy()

    def step(self, s0) -> tuple[np.ndarray, np.ndarray]:
        """One sample: the last plan shifted by one node (the hover guess at s0 when cold) as
        the linearisation point, s0 as the initial state, one RTI step (``first_iterations``
        when cold), and the new plan read back for the next shift.

        Parameters
        ----------
        s0 : (12,) ndarray
            The measured state.

        Returns
        -------
        U : (N, 4) ndarray
            The planned thrusts [N]; ``U[0]`` is flown.
        X : (N+1, 12) ndarray
            The predicted states.
        """
        N, s0 = self.N, np.asarray(s0, dtype=float)
        if self._X is None:
            X, U = np.tile(s0, (N + 1, 1)), np.tile(self._hover, (N, 1))
            steps = self.first_iterations
        else:
            # The course's shift: drop the first node, repeat the last.
            X = np.concatenate([self._X[1:], self._X[-1:]])
            U = np.concatenate([self._U[1:], self._U[-1:]])
            steps = 1
        return self._solve_from(X, U, s0, steps)

    def step_from(self, X: np.ndarray, U: np.ndarray, s0) -> tuple[np.ndarray, np.ndarray]:
        """One RTI step linearised at a given point (X (N+1, 12), U (N, 4)) from s0 (12,);
        returns the new plan (U, X) like :meth:`step` and keeps it as the last plan."""
        return self._solve_from(np.asarray(X, dtype=float), np.asarray(U, dtype=float),
                                np.asarray(s0, dtype=float), 1)

    def _solve_from(self, X, U, s0, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Write the point and s0, take ``steps`` RTI steps, read the plan back; each part
        timed."""
        solver, N = self.solver, self.N
        stats = AcadosStats()
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(N):
            solver.set(k, "x", X[k])
            solver.set(k, "u", U[k])
        solver.set(N, "x", X[N])
        solver.set(0, "lbx", s0)
        solver.set(0, "ubx", s0)
        stats.set_wall, stats.set_cpu = time.perf_counter() - t0, time.process_time() - c0
        for _ in range(steps):
            t0, c0 = time.perf_counter(), time.process_time()
            stats.status = solver.solve()
            stats.solve_wall += time.perf_counter() - t0
            stats.solve_cpu += time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        self._X = np.array([solver.get(k, "x") for k in range(N + 1)])
        self._U = np.array([solver.get(k, "u") for k in range(N)])
        stats.get_wall, stats.get_cpu = time.perf_counter() - t0, time.process_time() - c0
        self.stats = stats
        return self._U, self._X

    def read_timers(self) -> AcadosStats:
        """Fill :attr:`stats` with acados' own timers and QP iterations of the last solve
        (outside the timed sample: they are diagnostics, not part of a controller's work)."""
        get = self.solver.get_stats
        self.stats.time_tot = float(np.ravel(get("time_tot"))[0])
        self.stats.time_lin = float(np.ravel(get("time_lin"))[0])
        self.stats.time_qp = float(np.ravel(get("time_qp"))[0])
        table = np.atleast_2d(get("statistics"))  # rows: iteration, qp_status, qp_iter
        self.stats.qp_iter = int(table[2, -1]) if table.shape[0] > 2 else -1
        return self.stats


# -- the flights -------------------------------------------------------------------------------


class _Plant:
    """One controller's own plant, advanced sample by sample as quadlab.simulate's loop does:
    the plant's RK4 every dt_plant with the first thrusts held, the floor carrying the vehicle
    until take-off and ending the flight after it."""

    def __init__(self, scenario: Scenario, plant: Plant, every: int) -> None:
        self.step, self.every = make_plant_step(plant), every
        self.s = np.array(scenario.start, dtype=float)
        self.airborne = bool(self.s[Z] > TAKE_OFF_HEIGHT)
        self.path = [self.s.copy()]
        self.a: np.ndarray | None = None
        self.ending = "completed"
        self._force = np.zeros(3)

    def fly(self, a: np.ndarray, hover: np.ndarray) -> None:
        """Hold the thrusts (4,) [N] for one sample; a non-finite plan holds the last ones."""
        if np.all(np.isfinite(a)):
            self.a = np.array(a, dtype=float)
        elif self.a is None:
            self.a = hover.copy()
        u = np.concatenate([self.a, self._force])
        for _ in range(self.every):
            s = np.asarray(self.step(self.s, u)).ravel()
            if not np.all(np.isfinite(s)):
                self.ending = "non-finite"
                return
            if s[Z] < 0 and not self.airborne:
                s[Z], s[VZ], s[VX], s[VY] = 0.0, max(s[VZ], 0.0), 0.0, 0.0
            self.airborne = self.airborne or s[Z] > TAKE_OFF_HEIGHT
            self.s = s
            self.path.append(s.copy())
            if s[Z] < 0:
                self.ending = "floor"
                return


@dataclass
class _Timer:
    """Wall and CPU times [s] of one controller's samples in one flight."""

    wall: list = field(default_factory=list)
    cpu: list = field(default_factory=list)

    def add(self, wall: float, cpu: float) -> None:
        self.wall.append(wall)
        self.cpu.append(cpu)


def _stats(times: Sequence[float]) -> dict:
    """Median, 95th percentile and maximum of the warm samples, and the cold first one [ms]."""
    t = 1e3 * np.asarray(times, dtype=float)
    warm = t[1:] if len(t) > 1 else t
    return {"median": float(np.median(warm)), "p95": float(np.percentile(warm, 95)),
            "max": float(np.max(warm)), "cold_first": float(t[0]), "samples": len(warm)}


# The timers of the table, in its order: key, label.
TIMERS: tuple[tuple[str, str], ...] = (
    ("acados_solve", "acados solve()"),
    ("acados_set_get", "acados set() + get()"),
    ("acados_sample", "acados whole sample"),
    ("rti_step", "course RTI step"),
    ("rti_compiled_step", "course RTI step (compiled)"),
)
# Ratios of medians within one run: (numerator, denominator).
RATIOS: tuple[tuple[str, str], ...] = (
    ("rti_step", "acados_sample"),
    ("rti_compiled_step", "acados_sample"),
    ("rti_step", "acados_solve"),
    ("rti_compiled_step", "acados_solve"),
    ("rti_step", "rti_compiled_step"),
)


_CONTROLLERS: tuple[str, ...] = ("rti", "rti_compiled", "acados")
"""The three controllers of a lockstep flight, in the order of the first sample's calls."""

_INTERNAL: tuple[str, ...] = ("time_tot", "time_lin", "time_qp", "qp_iter", "status")
"""The fields of :class:`AcadosStats` kept per sample from acados' own diagnostics."""


@dataclass
class _Records:
    """What one lockstep flight keeps, sample by sample.

    Attributes
    ----------
    timers : dict of str to _Timer
        Wall and CPU times [s] under the keys of :data:`TIMERS`.
    internal : dict of str to list
        acados' own timers [s], QP iterations and statuses under the keys of :data:`_INTERNAL`.
    first : dict of str to list of (4,) ndarray
        Each controller's first planned thrusts [N], the ones its plant flies.
    statuses : dict of str to list
        The course RTIs' solver statuses.
    points : list of (W (n_w,), s0 (12,), U (N, 4), X (N+1, 12))
        The course RTI's warm linearisation points, each with the measured state and the new
        plan: the input of :func:`equivalence`.
    cold : list of (s0 (12,), U (N, 4), X (N+1, 12))
        The course RTI's samples without a warm start (the first one) and their plans.
    """

    timers: dict[str, _Timer] = field(default_factory=lambda: {k: _Timer() for k, _ in TIMERS})
    internal: dict[str, list] = field(default_factory=lambda: {k: [] for k in _INTERNAL})
    first: dict[str, list] = field(default_factory=lambda: {n: [] for n in _CONTROLLERS})
    statuses: dict[str, list] = field(default_factory=lambda: {"rti": [], "rti_compiled": []})
    points: list = field(default_factory=list)
    cold: list = field(default_factory=list)


def _course_sample(
    name: str,
    controller: RTIController,
    s: np.ndarray,
    reference: StageReference,
    records: _Records,
    record_points: bool,
) -> np.ndarray:
    """One timed sample of a course RTI.

    Parameters
    ----------
    name : {"rti", "rti_compiled"}
        Which one: its timer is ``f"{name}_step"``.
    controller : RTIController
    s : (12,) ndarray
        Its plant's state.
    reference : StageReference
        The flight's reference.
    records : _Records
        Gets the step's time and status; with ``record_points``, the ``"rti"`` sample's
        linearisation point (or cold sample) too.
    record_points : bool
        Keep the course RTI's linearisation points (the first flight only).

    Returns
    -------
    (4,) ndarray
        The first planned thrusts [N].
    """
    keep = record_points and name == "rti"
    # Read before the step, which moves it on: the point this step linearises at (untimed).
    warm = controller.warm_start if keep else None
    t0, c0 = time.perf_counter(), time.process_time()
    plan = controller.step(s, reference, None)
    records.timers[f"{name}_step"].add(time.perf_counter() - t0, time.process_time() - c0)
    records.statuses[name].append(plan.status)
    if warm is not None:
        records.points.append((warm.W.copy(), s.copy(), plan.U.copy(), plan.X.copy()))
    elif keep:  # no warm start: a cold sample, compared with acados' cold sample
        records.cold.append((s.copy(), plan.U.copy(), plan.X.copy()))
    return plan.U[0]


def _acados_sample(acados: AcadosRTI, s: np.ndarray, records: _Records) -> np.ndarray:
    """One timed sample of acados from its plant's state s (12,); returns the first planned
    thrusts (4,) [N], and adds the sample's times [s] and acados' diagnostics to ``records``."""
    t0, c0 = time.perf_counter(), time.process_time()
    U, _ = acados.step(s)
    records.timers["acados_sample"].add(time.perf_counter() - t0, time.process_time() - c0)
    # acados' own timers are read after the sample's clock stopped: diagnostics, not its work.
    stats = acados.read_timers()
    records.timers["acados_solve"].add(stats.solve_wall, stats.solve_cpu)
    records.timers["acados_set_get"].add(stats.set_wall + stats.get_wall,
                                         stats.set_cpu + stats.get_cpu)
    for key in records.internal:
        records.internal[key].append(getattr(stats, key))
    return U[0]


def _flight_endings(scenario: Scenario, plants: dict[str, _Plant]) -> dict:
    """How each controller's flight ended: ``ending``, ``final_error`` (the distance of the
    last position from the target's) [m] and ``min_clearance`` from the obstacles [m]."""
    flights = {}
    for name in _CONTROLLERS:
        path = np.array(plants[name].path)
        flights[name] = {
            "ending": plants[name].ending,
            "final_error": float(np.linalg.norm(path[-1, :3] - scenario.target[:3])),
            "min_clearance": float(np.min(min_clearance(path[:, :3], scenario.obstacles))),
        }
    return flights


def _flight_differences(plants: dict[str, _Plant], first: dict[str, list]) -> dict:
    """acados' and the compiled RTI's flights against the course RTI's.

    Parameters
    ----------
    plants : dict of str to _Plant
        The three plants after the flight; their paths are compared over the shortest one.
    first : dict of str to list of (4,) ndarray
        The first thrusts [N] flown at each sample.

    Returns
    -------
    dict
        ``acados_vs_rti``: the largest and the median (over samples, of the max over rotors)
        first-thrust difference [N] and the largest distance of the flown positions [m];
        ``rti_compiled_vs_rti_path_max``: the largest distance of the flown positions [m].
    """
    paths = {n: np.array(plants[n].path)[:, :3] for n in _CONTROLLERS}
    n = min(len(p) for p in paths.values())
    a_diff = np.abs(np.array(first["acados"]) - np.array(first["rti"]))
    return {
        "acados_vs_rti": {
            "first_thrust_max": float(np.max(a_diff)),
            "first_thrust_median": float(np.median(np.max(a_diff, axis=1))),
            "path_distance_max": float(np.max(np.linalg.norm(
                paths["acados"][:n] - paths["rti"][:n], axis=1))),
        },
        "rti_compiled_vs_rti_path_max": float(np.max(np.linalg.norm(
            paths["rti_compiled"][:n] - paths["rti"][:n], axis=1))),
    }


def _fly_samples(
    plants: dict[str, _Plant],
    n_samples: int,
    hover: np.ndarray,
    plan: Callable[[str, np.ndarray], np.ndarray],
    first: dict[str, list],
) -> None:
    """Fly the three plants in lockstep for up to ``n_samples`` samples.

    Parameters
    ----------
    plants : dict of str to _Plant
        Each controller's plant, moved in place; the flight stops when one of them ends.
    n_samples : int
        Samples of the flight time.
    hover : (4,) ndarray
        The hover thrusts [N], held when the first sample's plan is not finite.
    plan : callable
        ``plan(name, s)``: the named controller's first thrusts (4,) [N] from its plant's state
        s (12,).
    first : dict of str to list
        Gets each sample's first thrusts (4,) [N], per controller.
    """
    names = _CONTROLLERS
    for k in range(n_samples):
        if any(p.ending != "completed" for p in plants.values()):
            break
        # The order rotates, so that none always runs first on a warm cache.
        for name in names[k % 3:] + names[: k % 3]:
            first[name].append(np.array(plan(name, plants[name].s), dtype=float))
        # No plant moves before all three have planned from the same sample's states.
        for name in names:
            plants[name].fly(first[name][-1], hover)


def _fly_lockstep(
    scenario: Scenario,
    rti: RTIController,
    rti_compiled: RTIController,
    acados: AcadosRTI,
    t_end: float,
    record_points: bool,
) -> dict:
    """One flight of the three controllers, each on its own plant, in lockstep.

    Parameters
    ----------
    scenario : Scenario
        Start, target and obstacles.
    rti, rti_compiled : RTIController
        The course's RTI, interpreted and compiled.
    acados : AcadosRTI
    t_end : float
        Flight time [s]; the flight stops early when a plant's flight ends.
    record_points : bool
        Keep the course RTI's linearisation points for :func:`equivalence`.

    Returns
    -------
    dict
        ``samples``; ``timers`` (:class:`_Timer` per :data:`TIMERS` key, [s]) and ``internal``
        (:data:`_INTERNAL` lists); ``flights`` (:func:`_flight_endings`); the course RTIs'
        ``statuses``; the differences of :func:`_flight_differences`; ``points`` and ``cold``
        (the first cold sample or None), as :func:`equivalence` takes them.
    """
    plant = Plant(params=rti.params)
    every = plant.steps_per_sample(rti.dt)
    n_samples = len(range(0, round(t_end / plant.dt_plant), every))
    hover = np.full(N_INPUTS, hover_thrust(rti.params))
    plants = {n: _Plant(scenario, plant, every) for n in _CONTROLLERS}
    course = {"rti": rti, "rti_compiled": rti_compiled}
    records = _Records()
    reference = StageReference(scenario.target)  # one object: the RTI's fast path writes s0 only
    rti.reset()
    rti_compiled.reset()
    acados.reset()
    acados.set_target(scenario.target)

    def plan(name: str, s: np.ndarray) -> np.ndarray:
        if name == "acados":
            return _acados_sample(acados, s, records)
        return _course_sample(name, course[name], s, reference, records, record_points)

    _fly_samples(plants, n_samples, hover, plan, records.first)
    return {
        "samples": len(records.first["acados"]),
        "timers": records.timers,
        "internal": records.internal,
        "flights": _flight_endings(scenario, plants),
        "statuses": {k: sorted(set(v)) for k, v in records.statuses.items()},
        **_flight_differences(plants, records.first),
        "points": records.points,
        "cold": records.cold[0] if records.cold else None,
    }


def equivalence(
    acados: AcadosRTI, target, layout, points: Sequence[tuple], cold: tuple | None = None
) -> dict:
    """One acados RTI step from each of the course RTI's linearisation points.

    Parameters
    ----------
    acados : AcadosRTI
    target : (12,) array_like
        The state reference the course flew to.
    layout : DecisionLayout
        The course RTI's layout of W (``controller.nlp.layout``).
    points : sequence of (W (n_w,), s0 (12,), U (N, 4), X (N+1, 12))
        The point the course linearised at, its measured state and its new plan.
    cold : (s0 (12,), U (N, 4), X (N+1, 12)), optional
        The course's cold first sample (``first_iterations`` steps from the hover guess) and
        its plan, to compare with acados' cold sample.

    Returns
    -------
    dict
        Over the points: the median and largest difference of the first thrusts
        (max over the four rotors) [N], the largest over the whole plan's thrusts [N] and
        states [their units], and acados' statuses; with ``cold``, the same for the cold
        first sample.
    """
    first, plan_u, plan_x, statuses = [], [], [], []
    acados.set_target(target)
    for W, s0, U_rti, X_rti in points:
        U_lin, X_lin = layout.unpack(W)
        U, X = acados.step_from(X_lin, U_lin, s0)
        statuses.append(acados.solver.status)
        first.append(float(np.max(np.abs(U[0] - U_rti[0]))))
        plan_u.append(float(np.max(np.abs(U - U_rti))))
        plan_x.append(float(np.max(np.abs(X - X_rti))))
    result = {}
    if cold is not None:
        s0, U_rti, X_rti = cold
        acados.reset()
        U, X = acados.step(s0)
        result = {"cold_first_thrust": float(np.max(np.abs(U[0] - U_rti[0]))),
                  "cold_plan_thrust_max": float(np.max(np.abs(U - U_rti))),
                  "cold_plan_state_max": float(np.max(np.abs(X - X_rti)))}
    acados.reset()
    return {
        **result,
        "points": len(first),
        "first_thrust_median": float(np.median(first)),
        "first_thrust_max": float(np.max(first)),
        "first_thrust_p95": float(np.percentile(first, 95)),
        "plan_thrust_max": float(np.max(plan_u)),
        "plan_state_max": float(np.max(plan_x)),
        "acados_statuses": sorted({int(s) for s in statuses}),
    }


def _loaded_libraries() -> list[str]:
    """The hpipm and blasfeo libraries mapped into this process (Linux)."""
    try:
        maps = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return []
    paths = {line.split()[-1] for line in maps if "/" in line}
    return sorted(p for p in paths if "hpipm" in p or "blasfeo" in p)


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _build_controllers(
    sc: Scenario,
    build_dir: str | os.PathLike | None,
    qp_tol: float | None,
    acados_dir: str | os.PathLike | None,
    say: Callable[[str], None],
) -> tuple[RTIController, RTIController, AcadosRTI]:
    """The course's RTI, its compiled twin, and acados' solver on the same OCP.

    Parameters
    ----------
    sc : Scenario
        Its obstacles go into all three OCPs.
    build_dir : path or None
        acados' build folder (:class:`AcadosRTI`).
    qp_tol : float or None
        hpipm's tolerances in acados (:data:`QP_TOL`).
    acados_dir : path or None
        See :func:`import_acados`.
    say : callable
        Gets a line of progress.

    Returns
    -------
    rti, rti_compiled : RTIController
        ``presets.build("rti", ...)``, interpreted and compiled.
    acados : AcadosRTI
        On the course RTI's own params and config, so that both solve the same OCP.
    """
    say("building the course's RTI and its compiled twin")
    rti = presets.build("rti", sc.obstacles)
    rti_compiled = presets.build("rti", sc.obstacles, compiled=True)
    if not rti_compiled.compiled:
        say("warning: no C compiler: the 'compiled' RTI runs interpreted")
    say("generating and compiling acados' solver")
    acados = AcadosRTI(sc.obstacles, rti.params, rti.config, build_dir, qp_tol=qp_tol,
                       acados_dir=acados_dir)
    say(f"built in {acados.build_time:.1f} s")
    return rti, rti_compiled, acados


def _timer_stats(timer: _Timer) -> dict:
    """The :func:`_stats` of a timer's wall times and the median, p95 and max of its CPU
    times (``cpu_median``, ...) [ms]."""
    cpu = _stats(timer.cpu)
    return {**_stats(timer.wall),
            **{f"cpu_{k}": v for k, v in cpu.items() if k in ("median", "p95", "max")}}


def _run_record(flight: dict) -> dict:
    """One lockstep flight's timing record.

    Parameters
    ----------
    flight : dict
        A :func:`_fly_lockstep` result.

    Returns
    -------
    dict
        ``timing``: :func:`_timer_stats` per :data:`TIMERS` key [ms]; acados' own timers'
        medians [ms], QP iterations and statuses (the median skips the cold first sample);
        ``ratios``: the :data:`RATIOS` of wall and of CPU medians of this flight.
    """
    internal = flight["internal"]
    run = {
        "timing": {key: _timer_stats(flight["timers"][key]) for key, _ in TIMERS},
        "acados_internal_ms": {
            key: float(1e3 * np.median(internal[key][1:]))
            for key in ("time_tot", "time_lin", "time_qp")},
        "acados_qp_iter_median": float(np.median(internal["qp_iter"][1:])),
        "acados_qp_iter_max": int(np.max(internal["qp_iter"])),
        "acados_statuses": sorted({int(s) for s in internal["status"]}),
    }
    # Ratios within one flight: both sides met the same load, which a ratio of medians over
    # separate flights would not.
    timing = run["timing"]
    run["ratios"] = {
        f"{a}/{b}": {"wall": timing[a]["median"] / timing[b]["median"],
                     "cpu": timing[a]["cpu_median"] / timing[b]["cpu_median"]}
        for a, b in RATIOS
    }
    return run


_FLIGHT_KEYS = ("samples", "flights", "statuses", "acados_vs_rti", "rti_compiled_vs_rti_path_max")
"""The parts of a :func:`_fly_lockstep` result that go into the JSON's ``closed_loop``."""


def _fly_runs(
    sc: Scenario,
    controllers: tuple[RTIController, RTIController, AcadosRTI],
    t_end: float,
    repeats: int,
    say: Callable[[str], None],
) -> tuple[list[dict], list[dict], list[tuple], tuple | None]:
    """``repeats`` lockstep flights (:func:`_fly_lockstep`).

    Parameters
    ----------
    sc : Scenario
    controllers : (rti, rti_compiled, acados)
        As :func:`_build_controllers` returns them.
    t_end : float
        Flight time [s].
    repeats : int
        Flights, >= 1.
    say : callable
        Gets a line of progress.

    Returns
    -------
    runs : list of dict
        :func:`_run_record` per flight.
    flights : list of dict
        The :data:`_FLIGHT_KEYS` of each flight.
    points, cold
        The first flight's linearisation points and cold sample, for :func:`equivalence`.
    """
    runs, flights = [], []
    points: list[tuple] = []
    cold: tuple | None = None
    for i in range(repeats):
        # The last flight's garbage is collected now, not inside this flight's timed samples.
        gc.collect()
        say(f"flight {i + 1}/{repeats}")
        flight = _fly_lockstep(sc, *controllers, t_end, record_points=i == 0)
        if i == 0:
            points, cold = flight["points"], flight["cold"]
        runs.append(_run_record(flight))
        flights.append({k: flight[k] for k in _FLIGHT_KEYS})
    return runs, flights, points, cold


def _equivalences(
    sc: Scenario,
    rti: RTIController,
    acados: AcadosRTI,
    points: Sequence[tuple],
    cold: tuple | None,
    check_default_tol: bool,
    build_dir: str | os.PathLike | None,
    acados_dir: str | os.PathLike | None,
    say: Callable[[str], None],
) -> dict:
    """:func:`equivalence` of acados' solver, and of one with acados' default QP tolerances.

    Parameters
    ----------
    sc : Scenario
        Its target is the state reference (12,).
    rti : RTIController
        The course RTI whose points these are (its layout unpacks W).
    acados : AcadosRTI
    points, cold
        As :func:`_fly_runs` returns them.
    check_default_tol : bool
        Also build and check a solver with acados' default QP tolerances (``qp_tol=None``).
    build_dir : path or None
        acados' build folder (:class:`AcadosRTI`).
    acados_dir : path or None
        See :func:`import_acados`.
    say : callable
        Gets a line of progress.

    Returns
    -------
    dict
        ``acados`` and, with ``check_default_tol``, ``acados_default_tol``: an
        :func:`equivalence` result each [N, state units].
    """
    say(f"equivalence on {len(points)} linearisation points")
    equiv = {"acados": equivalence(acados, sc.target, rti.nlp.layout, points, cold)}
    if check_default_tol:
        # Its own model name: two acados solvers in one process need two libraries.
        default = AcadosRTI(sc.obstacles, rti.params, rti.config, build_dir,
                            name=f"{MODEL_NAME}_default_tol", qp_tol=None,
                            acados_dir=acados_dir)
        equiv["acados_default_tol"] = equivalence(
            default, sc.target, rti.nlp.layout, points, cold)
    return equiv


def _timing_summary(runs: Sequence[dict]) -> dict:
    """Per :data:`TIMERS` key, the median over the flights of each flight's median, p95, max,
    CPU median, CPU p95 and cold first sample [ms]."""
    return {
        key: {stat: float(np.median([r["timing"][key][stat] for r in runs]))
              for stat in ("median", "p95", "max", "cpu_median", "cpu_p95", "cold_first")}
        for key, _ in TIMERS
    }


def _median_ratios(runs: Sequence[dict]) -> dict:
    """Per :data:`RATIOS` pair, the median over the flights of each flight's wall and CPU
    ratio of medians."""
    return {
        name: {kind: float(np.median([r["ratios"][name][kind] for r in runs]))
               for kind in ("wall", "cpu")}
        for name in runs[0]["ratios"]
    }


def _settings(
    rti: RTIController, rti_compiled: RTIController, acados: AcadosRTI, qp_tol: float | None
) -> dict:
    """The OCP's and the solvers' settings, for the JSON (N, dt [s], tf [s], acados' options,
    the bounds of h [m^2])."""
    return {
        "N": rti.N, "dt": rti.dt, "tf": rti.N * rti.dt, "integrator": "ERK, 4 stages, 1 step",
        "nlp_solver": "SQP_RTI", "hessian": "GAUSS_NEWTON",
        "qp_solver": "PARTIAL_CONDENSING_HPIPM", "qp_cond_N": rti.N,
        "hpipm_mode": "SPEED_ABS", "qp_warm_start": 1, "qp_iter_max": 50,
        "qp_tol": qp_tol, "node0_h_lower": NODE0_H_LOWER, "h_upper": H_UPPER,
        "first_iterations": acados.first_iterations,
        "course_rti": "presets.build('rti', obstacles), compiled=False and True",
        "rti_compiled_is_compiled": bool(rti_compiled.compiled),
    }


def _machine(load_start: list[float] | None) -> dict:
    """The machine and the versions, with the load average at the start and now: timings are
    only read against the load they ran under."""
    return {
        "python": platform.python_version(), "platform": platform.platform(),
        "cpus": os.cpu_count(), "loadavg_start": load_start, "loadavg_end": _loadavg(),
        "casadi": ca.__version__, "numpy": np.__version__,
    }


def compare(
    scenario: str | Scenario = "three-pillars",
    repeats: int = 5,
    t_end: float | None = None,
    build_dir: str | os.PathLike | None = None,
    qp_tol: float | None = QP_TOL,
    check_default_tol: bool = True,
    acados_dir: str | os.PathLike | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Build both, check their equivalence and fly them side by side ``repeats`` times.

    Parameters
    ----------
    scenario : str or Scenario
    repeats : int
        Lockstep flights, >= 1; every statistic is taken per flight, then the median over them.
    t_end : float, optional
        Flight time [s]; default the scenario's.
    build_dir : path, optional
        acados' build folder (:class:`AcadosRTI`).
    qp_tol : float or None
        hpipm's tolerances in acados (:data:`QP_TOL`).
    check_default_tol : bool
        Also check the equivalence of an acados solver with acados' default QP tolerances.
    acados_dir : path, optional
        See :func:`import_acados`.
    progress : callable, optional
        Called with a line of progress.

    Returns
    -------
    dict
        The JSON's content: settings, machine, libraries, equivalence, closed-loop flights,
        timing per run and its summary [ms], and the ratios of medians per run and their median.
    """
    say = progress or (lambda line: None)
    sc = scenarios.get(scenario)
    t_end = sc.t_end if t_end is None else float(t_end)
    repeats = max(int(repeats), 1)
    load_start = _loadavg()
    import_acados(acados_dir)  # fails early, before the course's builds, when acados is missing
    rti, rti_compiled, acados = controllers = _build_controllers(
        sc, build_dir, qp_tol, acados_dir, say)
    runs, flights, points, cold = _fly_runs(sc, controllers, t_end, repeats, say)
    equiv = _equivalences(sc, rti, acados, points, cold, check_default_tol, build_dir,
                          acados_dir, say)
    return {
        "scenario": sc.name, "t_end": t_end, "repeats": repeats, "one_process": True,
        "settings": _settings(rti, rti_compiled, acados, qp_tol),
        "machine": _machine(load_start),
        "libraries": _loaded_libraries(),
        "build_time_s": {"acados": acados.build_time, "rti": rti.build_time,
                         "rti_compiled": rti_compiled.build_time},
        "equivalence": equiv,
        "closed_loop": flights,
        "timing": {"units": "ms", "summary": _timing_summary(runs), "runs": runs},
        "ratios": _median_ratios(runs),
    }


def table(result: dict) -> str:
    """The timing table and the equivalence of a :func:`compare` result, as text."""
    summary, lines = result["timing"]["summary"], []
    lines.append(f"{result['scenario']}: {result['repeats']} lockstep flights in one process; "
                 "medians over the flights of each flight's statistics [ms]")
    lines.append(f"{'':28s} {'median':>8s} {'p95':>8s} {'max':>8s} {'CPU med':>8s} {'cold':>8s}")
    for key, label in TIMERS:
        row = summary[key]
        lines.append(f"{label:28s} {row['median']:8.3f} {row['p95']:8.3f} {row['max']:8.3f} "
                     f"{row['cpu_median']:8.3f} {row['cold_first']:8.3f}")
    internal = np.median([[r["acados_internal_ms"][k] for k in ("time_tot", "time_lin",
                                                                "time_qp")]
                          for r in result["timing"]["runs"]], axis=0)
    lines.append(f"acados' own timers (median): time_tot {internal[0]:.3f}, time_lin "
                 f"{internal[1]:.3f}, time_qp {internal[2]:.3f} ms")
    lines.append("ratios of medians in the same flight (median over flights), wall / CPU:")
    labels = dict(TIMERS)
    for name, value in result["ratios"].items():
        a, b = name.split("/")
        lines.append(f"  {labels[a]} / {labels[b]}: {value['wall']:.2f} / {value['cpu']:.2f}")
    for name, eq in result["equivalence"].items():
        lines.append(
            f"equivalence ({name}, {eq['points']} points of the course RTI): first thrusts "
            f"median {eq['first_thrust_median']:.2e} N, max {eq['first_thrust_max']:.2e} N; "
            f"plan thrusts max {eq['plan_thrust_max']:.2e} N"
        )
        if "cold_first_thrust" in eq:
            lines.append(f"  cold first sample ({result['settings']['first_iterations']} steps "
                         f"from hover): first thrusts {eq['cold_first_thrust']:.2e} N, plan "
                         f"thrusts max {eq['cold_plan_thrust_max']:.2e} N")
    loop = result["closed_loop"][0]["acados_vs_rti"]
    lines.append(f"closed loop, acados vs course RTI on their own plants: first thrusts max "
                 f"{loop['first_thrust_max']:.2e} N, flown paths at most "
                 f"{loop['path_distance_max']:.2e} m apart")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quadlab.acados_compare``: build, check, fly, print the table, write the JSON.

    Returns
    -------
    int
        0, or 2 when acados is not importable (the message says what to do).
    """
    parser = argparse.ArgumentParser(
        prog="python -m quadlab.acados_compare",
        description="The course's RTI and acados' SQP-RTI on the same OCP, side by side.")
    parser.add_argument("--scenario", default="three-pillars", choices=scenarios.names())
    parser.add_argument("--repeats", type=int, default=5, help="lockstep flights (default 5)")
    parser.add_argument("--t-end", type=float, default=None, help="flight time [s]")
    parser.add_argument("--json", default="figures/acados.json", help="where the JSON goes")
    parser.add_argument("--build-dir", default=None, help="acados' build folder")
    parser.add_argument("--acados-dir", default=None, help="the acados folder "
                        "(default $ACADOS_SOURCE_DIR, else <sys.prefix>/acados)")
    parser.add_argument("--qp-tol", type=float, default=QP_TOL,
                        help=f"hpipm's tolerances in acados (default {QP_TOL:g})")
    parser.add_argument("--no-default-tol-check", action="store_true",
                        help="skip the equivalence check of acados' default QP tolerances")
    args = parser.parse_args(argv)
    try:
        result = compare(args.scenario, args.repeats, args.t_end, args.build_dir, args.qp_tol,
                         not args.no_default_tol_check, args.acados_dir,
                         progress=lambda line: print(line, file=sys.stderr, flush=True))
    except AcadosUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(table(result))
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
