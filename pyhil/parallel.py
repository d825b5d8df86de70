"""Independent jobs on Dask distributed: a LocalCluster of single-threaded worker
processes on this machine by default, or an existing cluster (`scheduler`:
tcp://host:8786, whose workers see this checkout, its .venv and the jobs' files at the
same absolute paths). One worker, or one
job, runs in this process without Dask. Used by `make mutation` and `pyhil regress`."""

from __future__ import annotations

import contextlib
import logging
import sys
import uuid
from collections.abc import Callable, Sequence
from typing import TypeVar

from pyhil.errors import UserError

J = TypeVar("J")
R = TypeVar("R")
# A live scheduler answers within a second; a mistyped address should not hold a run
# for long (distributed waits 30 s by default).
SCHEDULER_TIMEOUT_S = 10


class ParallelError(UserError):
    """Dask is missing or the scheduler cannot be reached: a problem the user can fix."""


class Results(list):
    """The results in completion order; `interrupted`: Ctrl-C stopped the batch."""

    interrupted = False


def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], workers: int, scheduler: str | None = None,
             on_result: Callable[[R], None] | None = None, name: str = "job",
             on_error: Callable[[J, BaseException], R] | None = None,
             on_start: Callable[[], None] | None = None) -> Results:
    """`fn(job)` for every job; results in completion order (those done so far on
    Ctrl-C, with `interrupted` set). `fn` and the jobs must pickle (module-level
    function, plain data). `on_error(job, exc)`: a job that raised, or whose worker
    died, gives that result instead of stopping the batch (each job runs once).
    `on_start()`: called once the workers are there, before the first job."""
    results = Results()

    def deliver(r: R) -> None:
        results.append(r)
        if on_result is not None:
            on_result(r)

    def call(job: J) -> R:
        if on_error is None:
            return fn(job)
        try:
            return fn(job)
        except Exception as exc:  # one job's failure is its result, not the batch's end
            return on_error(job, exc)

    if not jobs or (scheduler is None and (workers <= 1 or len(jobs) <= 1)):
        if on_start is not None:
            on_start()
        try:
            for job in jobs:
                deliver(call(job))
        except KeyboardInterrupt:
            results.interrupted = True
            print(f"\ninterrupted: reporting the {name}s done so far", file=sys.stderr)
        return results
    try:
        import dask
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as e:
        raise ParallelError("dask.distributed is not installed: .venv/bin/pip install 'dask[distributed]' "
                            "(tools/setup.sh installs it)") from e
    with contextlib.ExitStack() as stack:
        # A job whose worker dies is not retried on another one (Dask's default: 3 times).
        stack.enter_context(dask.config.set({"distributed.scheduler.allowed-failures": 0}))
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout=SCHEDULER_TIMEOUT_S))
            except (OSError, ValueError, TypeError) as exc:
                raise ParallelError(f"cannot reach the Dask scheduler {scheduler} (waited {SCHEDULER_TIMEOUT_S} s): "
                                    f"{exc}; is it running, and is the address tcp://HOST:PORT?") from None
        else:
            # dashboard_address=None does not disable the dashboard (dask/distributed#8136):
            # a free port, so that two clusters on one machine do not warn
            cluster = stack.enter_context(LocalCluster(
                n_workers=min(workers, len(jobs)), threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.ERROR))
            client = stack.enter_context(Client(cluster))
        if on_start is not None:
            on_start()
        # Keys unique to this batch: on a shared scheduler another client's equal key
        # would hand over its result.
        batch = uuid.uuid4().hex[:12]
        futures = client.map(fn, list(jobs), key=[f"{name}-{batch}-{k}" for k in range(len(jobs))], pure=False,
                             retries=0)
        job_of = {f.key: j for f, j in zip(futures, jobs, strict=True)}
        try:
            for fut in as_completed(futures):
                try:
                    r = fut.result()
                except Exception as exc:  # the job raised, or its worker died (KilledWorker)
                    if on_error is None:
                        raise
                    r = on_error(job_of[fut.key], exc)
                deliver(r)
        except KeyboardInterrupt:
            client.cancel(futures)
            results.interrupted = True
            print(f"\ninterrupted: reporting the {name}s done so far", file=sys.stderr)
    return results
