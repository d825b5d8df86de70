"""Independent jobs on Dask distributed: a LocalCluster of single-threaded worker
processes on this machine by default, or an existing cluster (`scheduler`:
tcp://host:8786, whose workers see this checkout at the same path). One worker, or one
job, runs in this process without Dask. Used by `make mutation` and `pyhil regress`."""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Callable, Sequence
from typing import TypeVar

from pyhil.errors import UserError

J = TypeVar("J")
R = TypeVar("R")


class ParallelError(UserError):
    """Dask is missing: a set-up problem the user can fix."""


def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], workers: int, scheduler: str | None = None,
             on_result: Callable[[R], None] | None = None, name: str = "job") -> list[R]:
    """`fn(job)` for every job; results in completion order (those done so far on
    Ctrl-C). `fn` and the jobs must pickle (module-level function, plain data)."""
    results: list[R] = []
    if scheduler is None and (workers <= 1 or len(jobs) <= 1):
        try:
            for job in jobs:
                r = fn(job)
                results.append(r)
                if on_result is not None:
                    on_result(r)
        except KeyboardInterrupt:
            print(f"\ninterrupted: reporting the {name}s done so far", file=sys.stderr)
        return results
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as e:
        raise ParallelError("dask.distributed is not installed: .venv/bin/pip install 'dask[distributed]' "
                            "(tools/setup.sh installs it)") from e
    with contextlib.ExitStack() as stack:
        if scheduler:
            client = stack.enter_context(Client(scheduler))
        else:
            # dashboard_address=None does not disable the dashboard (dask/distributed#8136):
            # a free port, so that two clusters on one machine do not warn
            cluster = stack.enter_context(LocalCluster(
                n_workers=min(workers, len(jobs)), threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.ERROR))
            client = stack.enter_context(Client(cluster))
        futures = client.map(fn, list(jobs), key=[f"{name}-{k}" for k in range(len(jobs))], pure=False,
                             retries=0)
        try:
            for fut in as_completed(futures):
                r = fut.result()
                results.append(r)
                if on_result is not None:
                    on_result(r)
        except KeyboardInterrupt:
            client.cancel(futures)
            print(f"\ninterrupted: reporting the {name}s done so far", file=sys.stderr)
    return results
