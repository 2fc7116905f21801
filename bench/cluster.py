"""A campaign's trials on Dask distributed (issue "Cheap simulated seconds", requirement 4).

A campaign's trials are independent and each is seeded (its draw and its noise), so where one runs does not
change what it gives: the same seed gives the same table serially in one process, on a local cluster and on
one spread over machines. :func:`run_all` runs them

- ``jobs = 0`` and no scheduler: one after the other in this process (no engine at all);
- no scheduler: on a ``distributed.LocalCluster`` of ``jobs`` worker processes, one thread each (a trial is
  one Python thread of MuJoCo and NumPy; more threads per process only contend for the GIL);
- ``scheduler`` ("tcp://HOST:8786"): on that cluster, waiting for ``workers`` of its workers first.

The scheduler and every worker need this checkout at the same commit and its venv, and are started from
the checkout's root with it on their path (the scheduler unpickles the tasks too):

    PYTHONPATH=$PWD .venv/bin/dask scheduler --port 8786                                    # one machine
    PYTHONPATH=$PWD .venv/bin/dask worker tcp://SCHEDULER:8786 --nthreads 1 --nworkers 2   # each machine
    .venv/bin/python bench/person.py --scheduler tcp://SCHEDULER:8786 --workers 4

Each result comes back with the address of the worker that ran it ("in process" serially).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

R = TypeVar("R")

REPO = Path(__file__).resolve().parents[1]
IN_PROCESS = "in process"
WORKERS_TIMEOUT_S = 120.0  # s a --scheduler run waits for the workers it was told to expect


def _here(fn: Callable[..., R], args: tuple[Any, ...], kwargs: dict[str, Any]) -> tuple[R, str]:
    """On a worker: the call's result and the worker's address."""
    from distributed import get_worker

    return fn(*args, **kwargs), get_worker().address


def engine_name(jobs: int, scheduler: str | None) -> str:
    """What runs the trials, for the bench's output."""
    if scheduler is not None:
        return f"dask distributed, scheduler {scheduler}"
    if jobs == 0:
        return "serially, in process"
    return f"dask distributed, a local cluster of {jobs} worker processes"


def run_all(
    fn: Callable[..., R],
    calls: Sequence[tuple[tuple[Any, ...], dict[str, Any]]],
    *,
    jobs: int,
    scheduler: str | None = None,
    workers: int = 0,
    progress: Callable[[int], None] = lambda k: None,
) -> list[tuple[R, str]]:
    """``fn(*args, **kwargs)`` for each of ``calls``, in the order they finish: (result, worker address).

    ``fn`` must be importable by name on the workers (a module-level function of this checkout). A call that
    raises raises here, with the worker's traceback.
    """
    if scheduler is None and jobs == 0:
        out = []
        for k, (args, kwargs) in enumerate(calls, 1):
            out.append((fn(*args, **kwargs), IN_PROCESS))
            progress(k)
        return out
    from distributed import Client, LocalCluster, as_completed

    with contextlib.ExitStack() as scope:
        if scheduler is None:
            # Spawned workers import this checkout as the bench does: the repo root on their path.
            os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)
            cluster = scope.enter_context(
                LocalCluster(
                    n_workers=jobs,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = scope.enter_context(Client(cluster))
        else:
            client = scope.enter_context(Client(scheduler, timeout=30))
            if workers > 0:
                client.wait_for_workers(workers, timeout=WORKERS_TIMEOUT_S)
        futures = [client.submit(_here, fn, args, kwargs, pure=False) for args, kwargs in calls]
        out = []
        for k, fut in enumerate(as_completed(futures), 1):
            out.append(fut.result())
            progress(k)
        return out
