"""Ensembles on a Dask cluster (extra ``lieflow[dask]``): ``solve_ensemble(..., client=)``.

lieflow invents no cluster: it hands the chunks of an ensemble to an existing
``dask.distributed`` scheduler as tasks and collects their results as they finish
(:func:`lieflow.chunking.run` puts them back in order, stores them, shows progress).

* The solver of the chunks (the generator, method, grid; everything but the
  trajectories) is scattered to every worker once, so each worker holds one copy of
  it: the JAX backend's compile cache (keyed on the generator object) then compiles once
  per worker, not once per chunk; and each chunk task carries only its trajectories.
* A worker that dies takes its running tasks with it: the scheduler reruns them on
  another worker (Dask's own rule, up to ``distributed.scheduler.allowed-failures``
  deaths per task); a task that raises is rerun ``retries`` times, then its error is
  raised here. A generator that raises, or a trajectory that goes NaN, is no error: the
  chunk ends, or the trajectory is lost, and the result says so
  (``EnsembleSolution.failures``).
* A worker computes with one CPU device for JAX and one thread for NumPy: Dask's worker
  threads are the unit of parallelism.

This module imports Dask when first used, and only from :func:`lieflow.solve_ensemble`.
"""

from __future__ import annotations

import math

#: Seconds to wait for a scheduler given by its address (Dask's default is 30).
CONNECT_TIMEOUT = 10

#: What installs Dask, named in the error when it is missing.
DASK_EXTRA = "pip install 'lieflow[dask]'  (or pip install 'dask[distributed]')"


def _dask():
    """The ``dask.distributed`` module, or ImportError naming the extra."""
    try:
        import dask.distributed
    except ImportError as err:
        raise ImportError(f"solve_ensemble(client=...) runs on Dask, which is not installed: "
                          f"{DASK_EXTRA}") from err
    return dask.distributed


def connect(client):
    """``(client, owned)``: a ``dask.distributed.Client`` as given, or connected to the
    scheduler at the address ``client`` (``owned``: lieflow closes it when done)."""
    distributed = _dask()
    if isinstance(client, str):
        try:
            return distributed.Client(client, set_as_default=False,
                                      timeout=CONNECT_TIMEOUT), True
        except (OSError, TimeoutError) as err:
            raise ValueError(f"cannot reach a Dask scheduler at {client!r} within "
                             f"{CONNECT_TIMEOUT} s ({type(err).__name__}): check the address "
                             "(tcp://host:port) and that the scheduler runs") from None
    if not isinstance(client, distributed.Client):
        raise TypeError(f"client must be a dask.distributed.Client or a scheduler address "
                        f"'tcp://host:port'; got {type(client).__name__}")
    if client.status in ("closing", "closed"):
        raise ValueError(f"the Dask client is {client.status}: pass an open client (or the "
                         "scheduler's address)")
    return client, False


def threads(client) -> int:
    """The worker threads of the cluster behind ``client`` (at least 1)."""
    return max(1, sum(client.nthreads().values()))


def executor(client, n, chunk_size=None, retries=2):
    """``(execute, workers, chunk size)`` of a run of ``n`` trajectories on Dask.

    Parameters
    ----------
    client : dask.distributed.Client or str
    n : int
        Trajectories.
    chunk_size : int, optional
        Default: four chunks per worker thread (so a slow or lost worker delays a quarter
        of its share), at least 1.
    retries : int
        Reruns of a task that raised (Dask's ``retries``).

    Returns
    -------
    (callable, int, int)
        ``execute(solver, tasks)`` for :func:`lieflow.chunking.run`; the worker threads;
        the chunk size.
    """
    from .validation import check_count

    if chunk_size is not None:
        chunk_size = check_count(chunk_size, "chunk_size")
    client, owned = connect(client)
    workers = threads(client)
    size = chunk_size or max(1, math.ceil(n / (4 * workers)))

    def execute(solver, tasks):
        distributed = _dask()
        try:
            if not tasks:
                return
            held = client.scatter(solver, broadcast=True, hash=False)
            futures = {client.submit(_solve, held, task, retries=retries, pure=False): j
                       for j, task in enumerate(tasks)}
            # results fetched as they finish, several per round trip
            for future, result in distributed.as_completed(futures, with_results=True):
                yield futures[future], result
                future.release()
        finally:
            if owned:
                client.close()

    return execute, workers, size


def _solve(solver, task):
    """The task run on a worker: one chunk."""
    return solver(task)
