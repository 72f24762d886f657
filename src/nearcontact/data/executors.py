"""Run dataset tasks serially, in local processes or on Ray.

Every executor runs the same pure task function (``fn(task) -> result``) on every
task and hands each result to ``on_result`` in the calling process as it arrives
(completion order; results do not depend on it). Workers limit their native thread
pools to one thread each (:data:`THREAD_ENV`, numba, torch) so ``workers`` processes
use ``workers`` cores.

``serial``
    In this process, in task order, as one worker: numba's and Open3D's ray-casting
    thread counts are set to 1 for the run (and restored), so the cost and the
    arithmetic match one process worker.
``process``
    :class:`concurrent.futures.ProcessPoolExecutor` with the ``spawn`` start method
    (no forked locks or thread pools). A pool broken by a killed worker is rebuilt and
    the unfinished tasks resubmitted, up to ``max_retries`` times.
``ray``
    One remote task per shard (``num_cpus=1``, ``max_retries``: Ray re-executes a task
    whose worker died). ``ray.init(address=ray_address)`` joins a cluster; without an
    address a local cluster of ``workers`` CPUs is started and shut down afterwards.
    The output directory must be visible to every node (a shared filesystem).

This module imports nothing heavy at import time, so a spawned worker sets the
thread limits before numpy / numba load.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Sequence

from ..errors import DatasetError, require_extra

EXECUTORS = ("serial", "process", "ray")

#: environment set in every worker before numerical libraries load
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


def limit_threads() -> None:
    """Limit this process to one native thread per library (call first in a worker):
    the :data:`THREAD_ENV` variables, numba, Open3D's ray casting and torch."""
    os.environ.update(THREAD_ENV)
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # pragma: no cover - numba's pool may be fixed already
        pass
    from ..geometry import raycast

    raycast.set_num_threads(1)  # Open3D's Embree pool ignores OMP_NUM_THREADS
    import sys

    if "torch" in sys.modules:  # pragma: no cover - only if something imported it
        sys.modules["torch"].set_num_threads(1)


@contextlib.contextmanager
def _single_threaded():
    """Run the serial executor as one worker: numba limited to 1 thread, then restored."""
    try:
        import numba
    except ImportError:  # pragma: no cover
        yield
        return
    from ..geometry import raycast

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    rays_before = raycast.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)
        raycast.set_num_threads(rays_before)


def default_workers() -> int:
    return max(
        1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    )


def run_tasks(
    fn: Callable,
    tasks: Sequence,
    on_result: Callable,
    *,
    executor: str = "serial",
    workers: int | None = None,
    ray_address: str | None = None,
    max_retries: int = 3,
) -> None:
    """Run ``fn(task)`` for every task; call ``on_result(task, result)`` as each finishes.

    ``fn`` must be a picklable top-level function for ``process`` and ``ray``. An
    exception raised by ``fn`` (a :class:`~nearcontact.errors.NearContactError`, e.g.
    a full disk) stops the run and is re-raised here; results already delivered stay
    delivered.
    """
    if executor not in EXECUTORS:
        raise DatasetError(f"unknown executor {executor!r} (known: {', '.join(EXECUTORS)})")
    if workers is not None and int(workers) < 1:
        raise DatasetError(f"workers must be >= 1, got {workers}")
    workers = int(workers) if workers else default_workers()
    tasks = list(tasks)
    if not tasks:
        return
    if executor == "serial":
        with _single_threaded():
            for t in tasks:
                on_result(t, fn(t))
    elif executor == "process":
        _run_process(fn, tasks, on_result, workers, max_retries)
    else:
        _run_ray(fn, tasks, on_result, workers, ray_address, max_retries)


def _run_process(fn, tasks, on_result, workers, max_retries):
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pending = list(range(len(tasks)))
    attempts = 0
    ctx = mp.get_context("spawn")
    while pending:
        broken = False
        with ProcessPoolExecutor(
            max_workers=min(workers, len(pending)), mp_context=ctx, initializer=limit_threads
        ) as pool:
            futures = {pool.submit(fn, tasks[i]): i for i in pending}
            done_ids = []
            try:
                not_done = set(futures)
                while not_done:
                    done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = futures[fut]
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            continue
                        on_result(tasks[i], result)
                        done_ids.append(i)
                    if broken:
                        break
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
        pending = [i for i in pending if i not in set(done_ids)]
        if broken:
            attempts += 1
            if attempts > max_retries:
                raise DatasetError(
                    f"worker processes died {attempts} times; {len(pending)} task(s) unfinished "
                    "(out of memory? re-run to resume)"
                )


def _run_ray(fn, tasks, on_result, workers, ray_address, max_retries):
    ray = require_extra("ray", "ray")
    started = False
    if not ray.is_initialized():
        kw = {
            "include_dashboard": False,
            "log_to_driver": False,
            "runtime_env": {"env_vars": dict(THREAD_ENV)},
        }
        if ray_address:
            ray.init(address=ray_address, **kw)
        else:
            # Ray renices its workers to 15 by default; a local cluster started for this
            # run exists only to do this work, so its workers keep normal priority
            ray.init(num_cpus=workers, _system_config={"worker_niceness": 0}, **kw)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_ray_entry)
        refs = {remote.remote(fn, t): i for i, t in enumerate(tasks)}
        not_done = list(refs)
        while not_done:
            done, not_done = ray.wait(not_done, num_returns=1)
            for ref in done:
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    for r in not_done:
                        ray.cancel(r, force=True)
                    cause = (
                        exc.as_instanceof_cause() if hasattr(exc, "as_instanceof_cause") else exc
                    )
                    if isinstance(getattr(exc, "cause", None), Exception):
                        raise exc.cause from None
                    raise cause from None
                on_result(tasks[refs[ref]], result)
    finally:
        if started:
            ray.shutdown()


def _ray_entry(fn, task):
    limit_threads()
    return fn(task)
