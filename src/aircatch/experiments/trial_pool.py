"""Where a campaign's and a sweep's trials run: in this process, in a local process pool (the
default), or on a Ray cluster (``aircatch[cluster]``; ``--backend ray [--address ADDR]``).

A trial is a pure function of its job (the scenario and the seed), so every backend gives the
same results for the same jobs; only the order they finish in differs, and the callers sort.
At most ``2 x workers`` trials are in flight: on Ctrl-C only those are lost (a sweep's journal
keeps the rest), and a cluster is not handed ten thousand scenarios at once.  Ray's own futures
(``ObjectRef.future()``) are ``concurrent.futures`` futures, so one loop serves both pools.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from aircatch.errors import AircatchError

# Trials in flight per worker: one running, one queued, so that no worker waits for the next job.
_IN_FLIGHT_PER_WORKER = 2


@dataclass(frozen=True)
class RayBackend:
    """Trials on Ray: ``address`` of a running cluster (what ``ray start --head`` prints, or
    ``auto``), or None for a local one of ``workers`` CPUs started for the run and stopped after
    it.  Every node of a cluster needs the same aircatch installed."""

    address: str | None = None


@contextmanager
def ray_session(ray: RayBackend | None, workers: int) -> Iterator[None]:
    """Ray started once for a command that runs several campaigns (a sensitivity table), and
    stopped after it; nothing without Ray.  The pools then find it running and leave it be."""
    if ray is None:
        yield
        return
    pool = _RayPool(max(1, workers), ray)
    try:
        yield
    finally:
        pool.close(cancel=False)


class _ProcessPool:
    """The local process pool, with the Ray pool's three calls."""

    def __init__(self, workers: int) -> None:
        self._ex = ProcessPoolExecutor(max_workers=workers)

    def submit(self, fn: Callable, job: Any) -> Future:
        return self._ex.submit(fn, job)

    def done(self, fut: Future) -> None:
        pass

    def close(self, cancel: bool) -> None:
        self._ex.shutdown(wait=not cancel, cancel_futures=cancel)


class _RayPool:
    """Trials as Ray tasks, each one's ObjectRef kept until it is done so it can be cancelled."""

    def __init__(self, workers: int, backend: RayBackend) -> None:
        try:
            import ray
        except ImportError:
            raise AircatchError("--backend ray needs Ray: pip install 'aircatch[cluster]'") from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            # The dashboard is a web server and a few hundred MB nobody looks at in a batch run.
            ray.init(address=backend.address, num_cpus=None if backend.address else workers,
                     include_dashboard=False, log_to_driver=False)
        self._refs: dict[Future, Any] = {}
        self._remote: dict[Callable, Any] = {}

    def submit(self, fn: Callable, job: Any) -> Future:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(fn)
        ref = remote.remote(job)
        fut = ref.future()
        self._refs[fut] = ref
        return fut

    def done(self, fut: Future) -> None:
        self._refs.pop(fut, None)

    def close(self, cancel: bool) -> None:
        if cancel:
            for ref in self._refs.values():
                self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            self._ray.shutdown()


def run_trials(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int,
               on_result: Callable[[Any], None], ray: RayBackend | None = None) -> None:
    """Run ``fn(job)`` for every job, calling ``on_result`` with each result in the order they
    finish: here for one worker and no Ray, else in ``workers`` processes or on Ray.  Ctrl-C
    cancels what is in flight and is raised again."""
    if ray is None and workers <= 1:
        for j in jobs:
            on_result(fn(j))
        return
    workers = max(1, workers)
    pool = _RayPool(workers, ray) if ray is not None else _ProcessPool(workers)
    queue = iter(jobs)
    cancel = True
    try:
        pending = {pool.submit(fn, j) for j in itertools.islice(queue, _IN_FLIGHT_PER_WORKER * workers)}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                pool.done(f)
                on_result(f.result())
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(pool.submit(fn, nxt))
        cancel = False
    finally:
        pool.close(cancel)
