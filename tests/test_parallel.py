"""Tests of quadlab.parallel: the number of workers, the scheduler's address, the order of the
results whatever the backend, and the message without Dask. (The sweeps' rows on every backend
are compared bit for bit in tests/test_robustness.py.)
"""

from __future__ import annotations

import os
import sys

import pytest
from joblib import delayed

from quadlab import parallel


def square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def test_no_jobs_means_one_worker_per_core():
    assert parallel.resolve_jobs(None) == (os.cpu_count() or 1)
    assert parallel.resolve_jobs(3) == 3


@pytest.mark.parametrize("jobs", [0, -1, 1.5, "2", True])
def test_a_bad_number_of_jobs_is_named_with_its_value(jobs):
    with pytest.raises(ValueError, match=rf"jobs must be .*got {jobs!r}"):
        parallel.resolve_jobs(jobs)
    with pytest.raises(ValueError, match="jobs"):
        parallel.run([delayed(square_and_pid)(1)], jobs=jobs)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "localhost:8786", "tls://a.b-c:1",
                                     "tcp://[::1]:65535", "ws://scheduler:80"])
def test_a_scheduler_address_is_protocol_host_and_port(address):
    assert parallel.scheduler_address("scheduler", address) == address


@pytest.mark.parametrize("address", ["", "localhost", "tcp://host", "http://host:8786",
                                     "host:0", "host:70000", "host:port", "tcp://:8786",
                                     "tcp://host:8786/path", 8786])
def test_any_other_address_is_refused_by_name_and_value(address):
    with pytest.raises(ValueError, match=rf"--scheduler must be .*got {address!r}"):
        parallel.scheduler_address("--scheduler", address)
    with pytest.raises(ValueError, match="scheduler"):
        parallel.run([delayed(square_and_pid)(1)], scheduler=address)


def test_jobs_and_a_scheduler_exclude_each_other():
    with pytest.raises(ValueError, match="jobs and scheduler"):
        parallel.run([delayed(square_and_pid)(1)], jobs=2, scheduler="localhost:8786")


@pytest.mark.parametrize("jobs", [1, 2])
def test_the_results_come_back_in_the_order_of_the_tasks(jobs):
    out = parallel.run([delayed(square_and_pid)(i) for i in range(7)], jobs=jobs)
    assert [value for value, _ in out] == [i * i for i in range(7)]
    pids = {pid for _, pid in out}
    assert (pids == {os.getpid()}) == (jobs == 1)


def test_without_dask_a_scheduler_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # makes the import fail
    with pytest.raises(ImportError, match=rf"\[{parallel.DASK_EXTRA}\]"):
        parallel.run([delayed(square_and_pid)(1)], scheduler="localhost:8786")


def test_on_a_dask_cluster_the_tasks_run_on_its_workers():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = parallel.run([delayed(square_and_pid)(i) for i in range(6)],
                           scheduler=cluster.scheduler_address)
        workers = {nanny.pid for nanny in cluster.workers.values()}
    assert [value for value, _ in out] == [i * i for i in range(6)]
    assert {pid for _, pid in out} <= workers and os.getpid() not in workers
