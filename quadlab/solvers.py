"""Default solver options, shared by the controllers and the estimators.

Each CasADi plugin gets quiet output and the options that suit this problem. A caller merges its
own over a copy; nobody edits these tables in place.
"""

from __future__ import annotations

__all__ = ["SEED_IPOPT_OPTIONS", "default_solver_options"]

_IPOPT: dict = {
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-6,
    "ipopt.max_iter": 200,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_strategy": "adaptive",
    # MUMPS's permutation to a large diagonal (ICNTL(6)) is redone at every solve; without it
    # the course's solves take the same iterations to the same plans, in less time (the bench
    # measures it).
    "ipopt.mumps_permuting_scaling": 0,
}

_FATROP: dict = {
    "print_time": False,
    "fatrop.print_level": 0,
    # fatrop does not scale the NLP: with J near 1e4 far from the target, its default tol
    # (1e-8, absolute) stalls on the dual infeasibility; 1e-2 is 1e-6 relative to J.
    "fatrop.tol": 1e-2,
    "fatrop.max_iter": 200,
    "structure_detection": "auto",
}

_SQPMETHOD: dict = {
    "print_time": False,
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
}

SEED_IPOPT_OPTIONS: dict = {
    "ipopt.max_iter": 800,
    "ipopt.tol": 1e-8,
    "ipopt.mu_strategy": "monotone",
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.acceptable_obj_change_tol": 1e-7,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.constr_viol_tol": 1e-4,
    # It makes a result depend on the machine's speed; it is the seed's choice and stays.
    "ipopt.max_cpu_time": 60.0,
    "ipopt.mumps_permuting_scaling": 7,
}
"""The seed code's IPOPT options, merged over the defaults: IPOPT's own defaults, which the seed
ran with."""


def default_solver_options(solver: str) -> dict:
    """The quiet default options of a CasADi nlpsol plugin, as a copy the caller may change.

    Parameters
    ----------
    solver : str
        The plugin's name ("ipopt", "fatrop", "sqpmethod", ...); others get ``print_time``
        off only.

    Returns
    -------
    dict
    """
    tables = {"ipopt": _IPOPT, "fatrop": _FATROP, "sqpmethod": _SQPMETHOD}
    options = tables.get(solver, {"print_time": False})
    return {k: dict(v) if isinstance(v, dict) else v for k, v in options.items()}
