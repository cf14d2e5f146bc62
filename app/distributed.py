"""Many independent jobs, in order: on a local process pool, or on a Dask cluster.

:func:`run_map` is what ``motionlab sweep`` and ``motionlab grade-class`` use. Without a
scheduler it runs a ``spawn`` process pool of ``workers`` processes on this machine (1: in this
process). With ``scheduler="tcp://HOST:8786"`` (or a ``dask.distributed.Client``) the jobs go to
that Dask cluster; its workers need the same motionlab installed (the Docker image, or
``pip install -c requirements.lock .``), since each job imports it. Start one with::

    dask scheduler                           # on one machine: prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nthreads 1 # on each machine, one per core

A job that raises gives an :class:`Failed` in its place (the others go on); a job whose
worker process dies is retried by Dask on another worker, and given up as Failed after that.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Failed:
    """A job that did not give a result; ``message`` says why."""

    message: str


def _safe(fn: Callable[[Any], Any], item: Any) -> Any:
    try:
        return fn(item)
    except Exception:
        return Failed(traceback.format_exc(limit=3))


def run_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    workers: int | None = None,
    scheduler: Any = None,
) -> list[Any]:
    """``[fn(x) for x in items]`` in parallel; ``fn`` must be a module-level function (it is
    pickled). ``scheduler``: a Dask scheduler address or Client; else ``workers`` local
    processes (default: the CPU count)."""
    if scheduler is not None:
        return _on_dask(fn, items, scheduler)
    n = min(len(items), workers or os.cpu_count() or 1)
    if n <= 1:
        return [_safe(fn, x) for x in items]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
        futures = [pool.submit(_safe, fn, x) for x in items]
        out = []
        for f in futures:
            try:
                out.append(f.result())
            except BrokenProcessPool:
                out.append(Failed("the worker process died on this job"))
        return out


def _on_dask(fn: Callable[[Any], Any], items: Sequence[Any], scheduler: Any) -> list[Any]:
    from dask.distributed import Client

    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout=20) if own else scheduler
    except OSError as ex:
        raise ValueError(
            f"--scheduler {scheduler}: no Dask scheduler answers there ({ex}); start one with "
            "`dask scheduler` and give its tcp://HOST:8786 address"
        ) from None
    try:
        futures = client.map(_safe, [fn] * len(items), list(items), pure=False)
        out = []
        for f in futures:
            try:
                out.append(f.result())
            except Exception as ex:  # e.g. KilledWorker: Dask gave up on it
                out.append(Failed(f"the Dask cluster could not run this job: {ex}"))
        return out
    finally:
        if own:
            client.close()
