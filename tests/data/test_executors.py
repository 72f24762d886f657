"""Executors: every result delivered once, killed workers retried, errors propagated."""

from __future__ import annotations

import pytest

from nearcontact.data.executors import run_tasks
from nearcontact.errors import DatasetError

from . import _tasks


def collect(fn, tasks, **kw):
    got = {}

    def on_result(t, r):
        assert t not in got
        got[t] = r

    run_tasks(fn, tasks, on_result, **kw)
    return got


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_all_results_delivered(executor):
    got = collect(_tasks.square, list(range(7)), executor=executor, workers=2)
    assert {t: r[0] for t, r in got.items()} == {t: t * t for t in range(7)}
    if executor == "process":  # workers run single-threaded
        assert {r[1] for r in got.values()} == {"1"}


def test_process_worker_killed_is_retried(tmp_path):
    tasks = [(str(tmp_path), x) for x in range(4)]
    got = collect(_tasks.die_once, tasks, executor="process", workers=2)
    assert sorted(got.values()) == [0, 10, 20, 30]
    assert (tmp_path / "ran-1").exists()  # it really was killed once


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_task_error_propagates(executor):
    with pytest.raises(DatasetError, match="task 2 failed"):
        collect(_tasks.fail_on_two, [0, 1, 2, 3], executor=executor, workers=2)


def test_bad_executor_arguments():
    with pytest.raises(DatasetError, match="unknown executor 'dask'"):
        run_tasks(_tasks.square, [1], lambda t, r: None, executor="dask")
    with pytest.raises(DatasetError, match="workers must be >= 1"):
        run_tasks(_tasks.square, [1], lambda t, r: None, executor="process", workers=0)


# The Ray executor (retry of a killed worker, error propagation, identical arrays) is
# tested in test_generate.py::test_ray_executor_identical_retries_and_errors, sharing one
# local cluster.
