"""The ``local`` executor: clips in parallel worker processes of one machine.

``concurrent.futures.ProcessPoolExecutor`` with the *spawn* start method (fresh interpreters: no
forked copies of the parent's threads, torch state or open files), :func:`umr_pin.batch.worker.init_worker`
as initializer (the shared correspondence is loaded once per worker), at most ``workers`` clips in
flight, outcomes handed back as they complete.

Threads: each worker's OpenMP/BLAS pools (numpy, torch) are capped at ``threads`` (default 1), so
``workers`` processes on ``workers`` cores do not oversubscribe them.  The caps are environment
variables read when those libraries load, i.e. while a spawned worker starts: they are set in this
process's environment while the pool runs and restored afterwards (spawn copies the environment; a
library that is already loaded here is not affected).

A worker that dies (segfault, out-of-memory kill) breaks the whole pool.  The clips that were in flight
are then *suspects*: each is re-run alone in a fresh pool, so the clip that kills its worker again is
marked failed ("worker process died") and the innocent ones finish; the others continue afterwards.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from umr_pin.batch.jobs import STATUS_FAILED, BatchContext, ClipJob, ClipOutcome
from umr_pin.batch.worker import init_worker, run_clip
from umr_pin.errors import ConfigError

log = logging.getLogger(__name__)

OnOutcome = Callable[[ClipOutcome], None]
#: Environment variables that size the thread pools of OpenMP, OpenBLAS, MKL (numpy, scipy, torch).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def _thread_caps(threads: int | None) -> Iterator[None]:
    """Set :data:`THREAD_VARS` to ``threads`` for the spawned workers, restore them afterwards."""
    if not threads:
        yield
        return
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: str(int(threads)) for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


@dataclass(frozen=True)
class LocalExecutor:
    """Run clips in ``workers`` spawned processes; ``threads`` caps OMP/BLAS/torch threads per worker."""

    workers: int = 1
    threads: int | None = 1
    name: str = "local"

    def __post_init__(self) -> None:
        if int(self.workers) < 1:
            raise ConfigError(f"--workers is {self.workers}; expected a positive number of processes")

    def run(self, jobs: Sequence[ClipJob], context: BatchContext, on_outcome: OnOutcome) -> None:
        """Run every job; call ``on_outcome`` (in this process) once per job as it completes."""
        queue = deque(jobs)
        suspects: deque[ClipJob] = deque()
        with _thread_caps(self.threads):
            self._run_all(queue, suspects, context, on_outcome)

    def _run_all(self, queue: deque, suspects: deque, context: BatchContext, on_outcome: OnOutcome) -> None:
        while queue or suspects:
            alone = bool(suspects)
            source = suspects if alone else queue
            width = 1 if alone else min(int(self.workers), len(queue))
            crashed = self._run_pool(source, width, context, on_outcome, alone)
            if alone:
                for job in crashed:
                    on_outcome(ClipOutcome(job.name, job.input_path, job.output_path, STATUS_FAILED,
                                           error="the worker process died while running this clip "
                                                 "(crash or out-of-memory kill)"))
            else:
                suspects.extend(crashed)

    @staticmethod
    def _collect(fut: Future, job: ClipJob, on_outcome: OnOutcome) -> bool:
        """Hand a finished future's outcome on; False when its worker died (the pool broke)."""
        try:
            outcome = fut.result()
        except BrokenProcessPool:
            return False
        except Exception as exc:  # noqa: BLE001 - the job could not reach a worker (e.g. it does not pickle)
            outcome = ClipOutcome(job.name, job.input_path, job.output_path, STATUS_FAILED,
                                  error=f"{type(exc).__name__}: {exc}")
        on_outcome(outcome)
        return True

    def _run_pool(self, source: deque, width: int, context: BatchContext, on_outcome: OnOutcome,
                  alone: bool) -> list[ClipJob]:
        """Drain ``source`` through one pool (``width`` in flight); returns the in-flight jobs of a broken pool."""
        pool = ProcessPoolExecutor(max_workers=width, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=init_worker, initargs=(context, os.getpid()))
        in_flight: dict[Future, ClipJob] = {}
        try:
            while source or in_flight:
                broken = False
                while source and len(in_flight) < width and not broken:
                    job = source.popleft()
                    try:
                        in_flight[pool.submit(run_clip, job, context)] = job
                    except BrokenProcessPool:  # broke before this job was handed over: it never ran
                        source.appendleft(job)
                        broken = True
                    if alone:
                        break
                done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                crashed = []
                for fut in done:
                    job = in_flight.pop(fut)
                    if not self._collect(fut, job, on_outcome):
                        crashed.append(job)
                if crashed or broken:  # the pool is broken: every other in-flight clip ends now too
                    wait(in_flight)
                    crashed += [job for fut, job in in_flight.items() if not self._collect(fut, job, on_outcome)]
                    if crashed:
                        log.warning("a worker process died; re-running %s one at a time",
                                    ", ".join(j.name for j in crashed))
                    return crashed
                if alone and not in_flight:
                    return []
            return []
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
