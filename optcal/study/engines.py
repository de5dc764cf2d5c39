"""Where a study's trials run: one interface, three engines, no home-made scheduler.

``Engine.run(spec, tasks, progress, on_result) -> list`` (the outcomes in the order of
``tasks``; ``on_result(task, outcome)`` is called as each one arrives, in any order).
``spec`` is any picklable object with a method ``run(task)`` (a study's ``StudySpec`` runs
``optcal.study.trial.run_task``; the planning benchmark's ``planning.confirm.Trials`` its
own trial function), so the numbers depend on the spec and the task only:

- ``Serial``: in this process, one trial after the other (``--workers 1``);
- ``LocalProcesses(workers)``: ``concurrent.futures.ProcessPoolExecutor`` with freshly
  spawned interpreters (as Dask's workers are), started ahead with ``start()`` or by
  ``run``; the trials go in chunks (``chunks``) with the study pickled once, unpickled
  once per worker, so a worker builds its compiled functions once and a trial costs one
  message in a chunk's. A pool that breaks (a worker
  process killed or crashed: ``BrokenProcessPool``) is recreated and the unfinished
  trials are submitted again, up to ``max_restarts`` times;
- ``DaskCluster(address)``: a ``distributed.Client`` on the scheduler at ``address``;
  ``client.map(..., pure=False, retries=...)`` over chunks of trials. A worker lost
  mid-study is the scheduler's business (it reschedules the chunks that were on it);
  ``retries`` covers a chunk that raised on a worker. Needs the optional extra ``distributed``.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

from optcal.exceptions import OptcalError
from optcal.study.trial import EngineMismatch

log = logging.getLogger(__name__)
ProgressFn = Callable[[int, int], None] | None
ResultFn = Callable[[object, object], None] | None
MAX_CHUNK = 16  # trials per chunk at most (a lost worker loses at most this many)
CHUNKS_PER_WORKER = 4  # at least this many chunks per worker (the load stays balanced)


class Runnable(Protocol):
    """What an engine runs: ``spec.run(task)`` for each task (spec and tasks picklable,
    tasks hashable)."""

    def run(self, task): ...


def run_one(spec: Runnable, task):
    """One task of ``spec`` (what every engine's workers call)."""
    return spec.run(task)


def run_chunk(spec: Runnable, tasks: Sequence) -> list:
    """The tasks of one chunk, in order (what the workers of a pool or cluster call)."""
    return [spec.run(task) for task in tasks]


def chunks(tasks: Sequence, workers: int) -> list[tuple]:
    """``tasks`` cut into consecutive chunks: at most ``MAX_CHUNK`` each and at least
    ``CHUNKS_PER_WORKER`` per worker when there are that many tasks."""
    size = max(1, min(MAX_CHUNK, len(tasks) // max(1, CHUNKS_PER_WORKER * workers)))
    return [tuple(tasks[i:i + size]) for i in range(0, len(tasks), size)]


class Engine:
    """Runs the tasks of a spec; subclasses say where."""

    description = "engine"

    def start(self) -> Engine:
        """Get the workers ready ahead of the first ``run`` (where there is anything to
        do); ``close()`` lets them go."""
        return self

    def close(self) -> None:
        return None

    def run(self, spec: Runnable, tasks: Sequence, progress: ProgressFn = None,
            on_result: ResultFn = None) -> list:
        raise NotImplementedError


@dataclass
class Serial(Engine):
    """Every trial in this process, in order."""

    description = "serial, in this process"

    def run(self, spec: Runnable, tasks: Sequence, progress: ProgressFn = None,
            on_result: ResultFn = None) -> list:
        out = []
        for task in tasks:
            out.append(_checked(run_one, spec, task))
            if on_result is not None:
                on_result(task, out[-1])
            if progress is not None:
                progress(len(out), len(tasks))
        return out


# --------------------------------------------------------------------- local processes
_WORKER_SPEC: tuple[int, Runnable] | None = None  # (key, spec) of the study this worker runs


def warm_worker() -> int:
    """Import what a trial needs (before the first trial's clock); the worker's pid."""
    import pandas  # noqa: F401  (the readings are read back as a table)
    import pinocchio  # noqa: F401  (the physical priors of the joint terms)

    import optcal.alignment  # noqa: F401
    import optcal.identify  # noqa: F401
    import optcal.study.batch_sim  # noqa: F401

    return os.getpid()


def _run_in_worker(key: int, payload: bytes, tasks):
    """A chunk of the study pickled as ``payload`` (unpickled once per worker and study)."""
    import pickle

    global _WORKER_SPEC
    if _WORKER_SPEC is None or _WORKER_SPEC[0] != key:
        _WORKER_SPEC = (key, pickle.loads(payload))
    return run_chunk(_WORKER_SPEC[1], tasks)


_STUDY_KEYS = iter(range(1, 1 << 62))  # one key per study sent from this process


@dataclass
class LocalProcesses(Engine):
    """``workers`` local processes (``concurrent.futures.ProcessPoolExecutor``, spawned).

    ``start()`` spawns them ahead (they import while this process prepares the study) and
    keeps them for every ``run`` until ``close()``; without it, ``run`` starts and closes
    its own. The study goes with each chunk, pickled once, and is unpickled once per
    worker."""

    workers: int
    max_restarts: int = 3
    _pool: object = field(default=None, init=False, repr=False, compare=False)

    @property
    def description(self) -> str:
        return f"{self.workers} local processes"

    def start(self) -> LocalProcesses:
        """Spawn the workers now (each imports what a trial needs)."""
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             mp_context=multiprocessing.get_context("spawn"))
            for _ in range(self.workers):
                self._pool.submit(warm_worker)
        return self

    def close(self) -> None:
        """Stop the workers."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> LocalProcesses:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, spec: Runnable, tasks: Sequence, progress: ProgressFn = None,
            on_result: ResultFn = None) -> list:
        import pickle
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        owned = self._pool is None
        key, payload = next(_STUDY_KEYS), pickle.dumps(spec)
        done: dict = {}
        restarts = 0
        try:
            while True:
                todo = [t for t in tasks if t not in done]
                if not todo:
                    return [done[t] for t in tasks]
                broken = None
                pool = self.start()._pool
                try:
                    futures = {}
                    for chunk in chunks(todo, self.workers):
                        futures[pool.submit(_run_in_worker, key, payload, chunk)] = chunk
                    for future in as_completed(futures):
                        exc = future.exception()
                        if exc is None:
                            for task, outcome in zip(futures[future], future.result(),
                                                     strict=True):
                                done[task] = outcome
                                if on_result is not None:
                                    on_result(task, outcome)
                            if progress is not None:
                                progress(len(done), len(tasks))
                        elif isinstance(exc, BrokenProcessPool):
                            broken = exc
                        else:
                            raise _engine_error(exc) from exc
                except BrokenProcessPool as exc:  # broken while submitting
                    broken = exc
                if broken is not None:
                    self.close()
                    restarts += 1
                    if restarts > self.max_restarts:
                        raise OptcalError(f"the local worker processes broke {restarts} "
                                          f"times ({broken}); {len(done)} of {len(tasks)} "
                                          "trials done")
                    log.warning("a worker process died (%s): restarting the pool for the "
                                "%d unfinished trials", broken, len(tasks) - len(done))
        finally:
            if owned:
                self.close()


# --------------------------------------------------------------------- Dask
def _spec_on_cluster(spec: Runnable) -> Runnable:
    return spec


@dataclass
class DaskCluster(Engine):
    """The workers of the Dask scheduler at ``address`` (``tcp://HOST:PORT``).

    ``start()`` connects a client and warms the workers (they import what a trial needs)
    and keeps them for every ``run`` until ``close()``; without it, ``run`` connects and
    closes its own."""

    address: str
    retries: int = 2
    timeout_s: float = 30.0
    _client: object = field(default=None, init=False, repr=False, compare=False)

    @property
    def description(self) -> str:
        return f"the Dask cluster at {self.address}"

    def start(self) -> DaskCluster:
        if self._client is None:
            Client, _ = require_distributed()
            try:
                self._client = Client(self.address, timeout=self.timeout_s,
                                      set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise OptcalError(f"cannot reach the Dask scheduler at {self.address} "
                                  f"({' '.join(str(exc).split())})") from None
            self._client.run(warm_worker)  # every worker imports what a trial needs
        return self

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def run(self, spec: Runnable, tasks: Sequence, progress: ProgressFn = None,
            on_result: ResultFn = None) -> list:
        _, as_completed = require_distributed()
        owned = self._client is None
        client = self.start()._client
        try:
            # the study as a task (not scattered data): if every worker holding it is
            # lost, the scheduler computes it again from the graph
            # the workers keep their own compile cache (this machine's path may not exist
            # there; where the compiled functions are kept changes no result)
            if hasattr(spec, "cache_dir"):
                spec = replace(spec, cache_dir=None)
            spec_future = client.submit(_spec_on_cluster, spec, pure=False)
            workers = max(1, sum(client.nthreads().values()))
            parts = chunks(list(tasks), workers)
            futures = client.map(run_chunk, [spec_future] * len(parts), parts,
                                 pure=False, retries=self.retries)
            chunk_of = {f.key: part for f, part in zip(futures, parts, strict=True)}
            count = 0
            try:
                for future in as_completed(futures, loop=client.loop):
                    outcomes = future.result()
                    for task, outcome in zip(chunk_of[future.key], outcomes, strict=True):
                        if on_result is not None:
                            on_result(task, outcome)
                    count += len(outcomes)
                    if progress is not None:
                        progress(count, len(tasks))
                return [o for part in client.gather(futures) for o in part]
            except Exception as exc:
                raise _engine_error(exc) from exc
        finally:
            if owned:
                self.close()


def require_distributed():
    """``(distributed.Client, distributed.as_completed)``, or a one-line OptcalError when
    the optional extra is missing."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise OptcalError("a Dask cluster (--scheduler) needs the 'distributed' package: "
                          "pip install 'optcal[distributed]'") from None
    return Client, as_completed


# --------------------------------------------------------------------- choosing
def make_engine(workers: int | None = None, scheduler: str | None = None) -> Engine:
    """The engine for ``--workers`` / ``--scheduler``: Dask when a scheduler address is
    given, else ``workers`` local processes (default: every core; 1: serial, in this
    process)."""
    if scheduler is not None:
        if workers is not None:
            raise OptcalError("--workers and --scheduler exclude each other (the cluster "
                              "has its own workers)")
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise OptcalError(f"--scheduler must be an address like tcp://HOST:PORT, got "
                              f"{scheduler!r}")
        require_distributed()
        return DaskCluster(scheduler)
    count = available_cores() if workers is None else workers
    if count < 1:
        raise OptcalError(f"--workers must be at least 1, got {count}")
    return Serial() if count == 1 else LocalProcesses(count)


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _checked(fn, *args):
    try:
        return fn(*args)
    except EngineMismatch as exc:
        raise OptcalError(str(exc)) from None


def _engine_error(exc: BaseException) -> OptcalError:
    """A worker's failure as one line (its trial cannot be completed)."""
    if isinstance(exc, OptcalError):
        return exc
    return OptcalError(f"a trial failed on a worker: {type(exc).__name__}: "
                       f"{' '.join(str(exc).split())}")
