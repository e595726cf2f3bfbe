"""Where independent flights run: in this process, in worker processes, or on a Dask cluster.

The sweeps (:func:`quadlab.robustness.run_sweep`, :func:`quadlab.robustness.run_outages`,
:func:`quadlab.montecarlo.run_monte_carlo`) and the bench's untimed flights
(:func:`quadlab.bench.run_bench` with ``jobs``) hand their flights to :func:`run` as joblib
tasks (``joblib.delayed(f)(*args)``). They run

- in this process, one after the other, with ``jobs=1``;
- in ``jobs`` worker processes on this machine (joblib's loky backend), one per core by default;
- or, with ``scheduler``, on the workers of a running Dask cluster: a
  ``distributed.Client(scheduler)`` and joblib's ``"dask"`` backend. That needs the ``dask``
  extra (``pip install -e ".[dask]"``), and every worker must import ``quadlab``.

A task must not depend on the process that runs it: its seeds come from its arguments, and it
builds its own controllers. Then the results, returned in the order of the tasks, are the same
whatever the backend and the number of workers.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
from collections.abc import Iterator, Sequence

from joblib import Parallel, parallel_config
from tqdm.auto import tqdm

from . import _validate

__all__ = ["DASK_EXTRA", "dask_available", "resolve_jobs", "run", "scheduler_address"]

DASK_EXTRA = "dask"
"""The optional dependency group (pyproject.toml) that brings ``dask[distributed]``."""

_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(
    rf"^(?:(?:{'|'.join(_PROTOCOLS)})://)?"
    r"(?:[A-Za-z0-9](?:[A-Za-z0-9.\-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:.]+\]):(\d{1,5})$"
)


def resolve_jobs(jobs: int | None) -> int:
    """The number of worker processes: ``jobs`` (an integer >= 1), or one per core for None."""
    if jobs is None:
        return os.cpu_count() or 1
    return _validate.integer("jobs", jobs, minimum=1)


def scheduler_address(name: str, address) -> str:
    """A Dask scheduler's address, ``[PROTOCOL://]HOST:PORT``, checked for its form only.

    Parameters
    ----------
    name : str
        The field, for the message (``"scheduler"``, ``"--scheduler"``).
    address : str
        E.g. ``"tcp://10.0.0.5:8786"`` or ``"localhost:8786"``; the protocol is one of tcp, tls,
        ws, wss or ucx, the port 1-65535.

    Raises
    ------
    ValueError
        Naming the field and the value, for anything else.
    """
    match = _ADDRESS.match(address) if isinstance(address, str) else None
    if match is None or not 0 < int(match.group(1)) < 65536:
        raise ValueError(
            f"{name} must be a Dask scheduler address [PROTOCOL://]HOST:PORT (protocol one of "
            f"{', '.join(_PROTOCOLS)}), got {address!r}"
        )
    return address


def dask_available() -> bool:
    """Whether ``distributed`` (the ``dask`` extra) can be imported."""
    return importlib.util.find_spec("distributed") is not None


def _missing_dask(name: str) -> ImportError:
    return ImportError(
        f"{name} needs Dask's distributed scheduler, the {DASK_EXTRA!r} extra of quadlab: "
        f"pip install -e \".[{DASK_EXTRA}]\" (or pip install \"dask[distributed]\")"
    )


@contextlib.contextmanager
def _backend(jobs: int | None, scheduler: str | None) -> Iterator[int]:
    """joblib's backend for the run, and the ``n_jobs`` to give ``Parallel``."""
    if scheduler is None:
        yield resolve_jobs(jobs)
        return
    try:
        from distributed import Client
    except ImportError:
        raise _missing_dask("scheduler") from None
    # Closing a client that connected by address leaves the cluster running.
    with Client(scheduler) as client, parallel_config(backend="dask", client=client):
        yield -1  # every thread of every worker of the cluster


def run(
    tasks: Sequence,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    desc: str = "flights",
    unit: str = "task",
) -> list:
    """Run joblib tasks and return their results in the order of ``tasks``.

    Parameters
    ----------
    tasks : sequence of joblib delayed calls
        ``joblib.delayed(f)(*args)``; ``f`` and ``args`` must pickle.
    jobs : int, optional
        Worker processes on this machine (None: one per core; 1: in this process). Not with
        ``scheduler``, whose cluster decides.
    scheduler : str, optional
        The address of a running Dask scheduler (:func:`scheduler_address`).
    progress : bool
        A tqdm bar over the tasks as they finish.
    desc, unit : str
        The bar's label and unit.

    Returns
    -------
    list
        One result per task, in order.
    """
    if scheduler is not None:
        scheduler = scheduler_address("scheduler", scheduler)
        if jobs is not None:
            raise ValueError(f"jobs and scheduler exclude each other (the cluster's workers "
                             f"run the tasks), got jobs={jobs!r} and scheduler={scheduler!r}")
    else:
        resolve_jobs(jobs)
    tasks = list(tasks)
    with _backend(jobs, scheduler) as n_jobs:
        results = Parallel(n_jobs=n_jobs, return_as="generator")(tasks)
        return list(tqdm(results, total=len(tasks), disable=not progress, desc=desc, unit=unit))
