"""An ensemble in chunks: the plan, the runners on this machine, the store, the combine.

:func:`lieflow.solve_ensemble` splits its trajectories into consecutive chunks
``[start, stop)`` and solves each with a :class:`lieflow.ensemble.ChunkSolver` (a callable
``solver(task) -> EnsembleSolution``). This module knows nothing of the integration: it
runs the chunks (:func:`run`: in this process, in forked processes
(:func:`local_executor`), or on Dask, whose executor is in :mod:`lieflow.distributed`),
skips those a :class:`Store` holds from an earlier run, and puts the pieces back together
(:func:`combine`) in the order of the trajectories, whatever order they finished in.

Every chunk's trajectories are solved as one batch, row by row the same arithmetic
whatever the batch's size, so the combined states equal those of one batch bit for bit
(the tests check it on every change of chunk size and worker count).
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import pickle
import sys
import types
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .outcomes import Outcome
from .result import EnsembleFailure, EnsembleSolution


@dataclass(frozen=True)
class Task:
    """One chunk: trajectories ``[start, stop)``, their initial values ``y0`` and
    parameters ``args`` (padded to ``len(y0) >= stop - start`` rows where the backend
    compiles for one shape; rows past ``stop - start`` are dropped from the result)."""

    start: int
    stop: int
    y0: object
    args: object


def bounds(n: int, size: int) -> list[tuple[int, int]]:
    """The chunks ``[(start, stop), ...]`` of ``n`` trajectories, ``size`` each (the last
    shorter)."""
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def available_cores() -> int:
    """The cores this process may run on (``os.sched_getaffinity`` where it exists)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS and Windows
        return os.cpu_count() or 1


# --- running the chunks ------------------------------------------------------------------

def run(solver, tasks, execute, t, store=None, progress=False):
    """Every task's :class:`~lieflow.result.EnsembleSolution`, in the order of ``tasks``.

    Parameters
    ----------
    solver : callable
        ``solver(task) -> EnsembleSolution`` (of the chunk's trajectories).
    tasks : list of Task
    execute : callable
        ``execute(solver, tasks)`` yields ``(position in tasks, result)`` as chunks finish
        (:func:`serial`, :func:`local_executor`, :func:`lieflow.distributed.executor`).
    t : array
        The run's time grid (for the store: which chunks ran to its end, :func:`reached`).
    store : Store, optional
        Chunks it holds are read instead of solved; each chunk solved is written to it as
        soon as it arrives, so that an interrupted run resumes where it stopped. A chunk
        that stopped before the end of the grid ``t`` (its generator raised: perhaps a
        passing fault) is not written, so that running again solves it again.
    progress : bool
        A tqdm progress bar over the chunks.
    """
    from tqdm.auto import tqdm

    parts = [store.load(t) if store is not None and store.holds(t) else None for t in tasks]
    todo = [i for i, part in enumerate(parts) if part is None]
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="chunk",
              disable=not progress, desc="ensemble") as bar:
        for j, part in execute(solver, [tasks[i] for i in todo]):
            parts[todo[j]] = part
            if store is not None and reached(part, t):
                store.save(tasks[todo[j]], part)
            bar.update()
    return parts


def serial(solver, tasks):
    """Solve the tasks one after the other in this process (an executor of :func:`run`)."""
    for j, task in enumerate(tasks):
        yield j, solver(task)


_adopted = []


def _adopt(solver):
    _adopted.append(solver)


def _solve_adopted(job):
    j, task = job
    return j, _adopted[0](task)


def forkable() -> bool:
    """Whether this process can fork its workers: ``fork`` exists (not on Windows) and
    no JAX runs here, whose threads make a forked child unsafe (it may inherit a lock
    held by one of them; Python warns of it)."""
    return "fork" in multiprocessing.get_all_start_methods() and "jax" not in sys.modules


def local_executor(workers: int):
    """An executor of :func:`run` over ``workers`` processes forked from this one.

    Forked, the processes inherit the solver (the user's generator included, a lambda or
    closure as well) without pickling it; only the chunks' inputs and results travel.
    Processes, not threads: a step of a Lie group method is many small array operations,
    each too short to release Python's lock for long (threads measured slower than one
    core). Where this process cannot fork (:func:`forkable`), the chunks run one after
    the other here.
    """
    if workers <= 1 or not forkable():
        return serial

    def execute(solver, tasks):
        if len(tasks) <= 1:
            yield from serial(solver, tasks)
            return
        context = multiprocessing.get_context("fork")
        with context.Pool(min(workers, len(tasks)), initializer=_adopt, initargs=(solver,)) as pool:
            yield from pool.imap_unordered(_solve_adopted, enumerate(tasks))

    return execute


# --- the store -----------------------------------------------------------------------------

class Store:
    """A folder of finished chunks, one ``chunk_START_STOP.npz`` each, and ``run.json``
    with the fingerprint of the run they belong to.

    A folder that holds another run's chunks is refused (its fingerprint differs), so a
    changed problem is never completed with stale pieces. The files are written whole
    (to a temporary name, then renamed), so an interrupted write leaves no half chunk. The
    npz holds the arrays; the outcome, message and failures as JSON; a reducer's partial
    result pickled, so open only stores you wrote.
    """

    def __init__(self, folder, fingerprint: str):
        self.folder = Path(folder).expanduser()
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(f"store={str(folder)!r} is a file; the store is a folder (it is "
                             "created if missing): pass the path of a folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        manifest = self.folder / "run.json"
        if manifest.exists():
            try:
                held = json.loads(manifest.read_text()).get("fingerprint")
            except (ValueError, AttributeError):
                raise ValueError(f"the store {self.folder} has a damaged run.json: pass a new "
                                 "folder, or empty this one") from None
            if held != fingerprint:
                raise ValueError(f"the store {self.folder} holds the chunks of another run "
                                 "(other initial values, parameters, grid, method, reducer or "
                                 "chunk size; the default chunk size depends on the number of "
                                 "workers, so give chunk_size= to resume with other workers): "
                                 "pass a new folder, or empty this one")
        else:
            if any(self.folder.iterdir()):
                raise ValueError(f"the store {self.folder} is a folder of other files (it has "
                                 "no run.json): pass a new or empty folder")
            manifest.write_text(json.dumps({"fingerprint": fingerprint}))

    def _path(self, task):
        return self.folder / f"chunk_{task.start:012d}_{task.stop:012d}.npz"

    def holds(self, task) -> bool:
        return self._path(task).exists()

    def save(self, task, part):
        meta = {"outcome": part.outcome.name, "message": part.message, "nfev": part.nfev,
                "method": part.method, "backend": part.backend,
                "reasons": [f.reason for f in part.failures]}
        arrays = {"t": np.asarray(part.t), "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8),
                  "reduced": np.frombuffer(pickle.dumps(part.reduced), np.uint8)}
        if part.y is not None:
            arrays["y"] = np.asarray(part.y)
        for k, f in enumerate(part.failures):
            arrays[f"failed_{k}"] = np.asarray(f.indices)
        tmp = self._path(task).with_suffix(".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, self._path(task))

    def load(self, task) -> EnsembleSolution:
        with np.load(self._path(task)) as z:
            meta = json.loads(z["meta"].tobytes().decode())
            failures = tuple(EnsembleFailure(indices=z[f"failed_{k}"], reason=r)
                             for k, r in enumerate(meta["reasons"]))
            return EnsembleSolution(t=z["t"], y=z["y"] if "y" in z else None, nfev=meta["nfev"],
                                    outcome=Outcome[meta["outcome"]], message=meta["message"],
                                    method=meta["method"], backend=meta["backend"],
                                    failures=failures, reduced=pickle.loads(z["reduced"].tobytes()))


def fingerprint(*parts) -> str:
    """A hash of the run's inputs for :class:`Store`: arrays by their bytes (``repr``
    abbreviates long arrays, so two different ones could look the same), lists, tuples
    and dicts item by item, functions by their name and code, other objects by their type
    and attributes (a reducer's settings), the rest by ``repr``."""
    digest = hashlib.sha256()
    for part in parts:
        _feed(digest, part, depth=0)
    return digest.hexdigest()


#: How deep :func:`fingerprint` follows attributes and containers before it takes ``repr``.
FINGERPRINT_DEPTH = 6


def _feed(digest, part, depth):
    """Add ``part`` to ``digest`` (see :func:`fingerprint`)."""
    if isinstance(part, np.ndarray) or (hasattr(part, "__array__") and not callable(part)):
        a = np.ascontiguousarray(np.asarray(part))
        digest.update(f"array {a.dtype}{a.shape}".encode())
        digest.update(a.tobytes())
        return
    if depth < FINGERPRINT_DEPTH:
        if isinstance(part, (list, tuple)):
            digest.update(f"{type(part).__name__}[{len(part)}]".encode())
            for item in part:
                _feed(digest, item, depth + 1)
            return
        if isinstance(part, dict):
            digest.update(f"dict[{len(part)}]".encode())
            for key in sorted(part, key=repr):
                digest.update(repr(key).encode())
                _feed(digest, part[key], depth + 1)
            return
        code = getattr(part, "__code__", None)
        if code is not None:  # a function: its name, code, constants and closed-over values
            digest.update(f"function {getattr(part, '__qualname__', '')}".encode())
            _feed(digest, code, depth + 1)
            for cell in getattr(part, "__closure__", None) or ():
                try:
                    contents = cell.cell_contents
                except ValueError:  # a cell not yet filled
                    contents = None
                _feed(digest, contents, depth + 1)
            return
        if isinstance(part, types.CodeType):  # by its bytes: its repr holds an address
            digest.update(part.co_code)
            _feed(digest, part.co_consts, depth + 1)  # nested code (comprehensions) too
            return
        if hasattr(part, "__dict__") and not isinstance(part, type):
            digest.update(f"object {type(part).__qualname__}".encode())
            _feed(digest, vars(part), depth + 1)
            return
    digest.update(repr(part).encode())


# --- putting the pieces together ----------------------------------------------------------

def reached(part, t) -> bool:
    """Whether a chunk's result ``part`` ran to the end of the grid ``t`` (some of its
    trajectories may have been lost on the way: NaN, listed in its failures)."""
    return len(part.t) > 0 and float(part.t[-1]) == float(t[-1])


def combine(parts, t, save, n, reduce=None, workers=1) -> EnsembleSolution:
    """The result of the whole ensemble from its chunks' results (in trajectory order).

    One chunk's result is the result (the steps before a failure kept, as for one
    batch). Of several, each chunk ran to its own end: the chunks sit side by side on the
    whole grid (``t``, or ``(t[0], t[-1])`` with ``save="final"``), and a chunk that ended
    early holds NaN after its last finite step; its trajectories are in ``failures`` with
    the reason. ``reduce.combine`` folds the partial results of the chunks that reached
    ``t1`` (:func:`reached`) from the first chunk to the last (a fixed order, so that
    every run with the same chunks gives the same numbers); the trajectories of those that
    did not are in ``failures``.
    """
    failures = tuple(f for p in parts for f in p.failures)
    first_bad = next((p for p in parts if not p.outcome.success), None)
    reduced = None
    if reduce is not None:
        done = [p.reduced for p in parts if p.reduced is not None]
        reduced = reduce.finish(functools.reduce(reduce.combine, done)) if done else None
    if len(parts) == 1:
        return replace(parts[0], workers=workers, reduced=reduced)
    grid = t if save == "all" or len(t) == 1 else np.array([t[0], t[-1]])
    y = None if reduce is not None else np.concatenate([on_grid(p, grid) for p in parts], axis=1)
    if first_bad is None:
        outcome, message = parts[0].outcome, parts[0].message
    else:
        lost = sum(len(f.indices) for f in failures)
        outcome = first_bad.outcome
        message = (f"{lost} of {n} trajectories, in {sum(not p.outcome.success for p in parts)} "
                   f"of {len(parts)} chunks, did not reach t1 (see failures); the others did. "
                   f"The first chunk that failed: {first_bad.message}")
    return EnsembleSolution(t=grid, y=y, nfev=max(p.nfev for p in parts), outcome=outcome,
                            message=message, method=parts[0].method, backend=parts[0].backend,
                            workers=workers, chunks=len(parts), failures=failures, reduced=reduced)


def on_grid(part, grid):
    """A chunk's states on the stored times ``grid`` of the whole run: as they are if it
    reached ``t1``, else NaN after its last finite step (with ``save="final"``, whose two
    times are ``t0`` and ``t1``, its final states)."""
    y, k = np.asarray(part.y), len(grid)
    if reached(part, grid):  # its lost trajectories, if any, are NaN already
        return y
    kept = y[:1] if k == 2 else y
    return np.concatenate([kept, np.full((k - kept.shape[0],) + y.shape[1:], np.nan)])
