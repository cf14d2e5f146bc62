"""Class-wide grading on a local process pool: submissions in, results out (same order).

Each worker process runs :func:`app.grading.grade`; a controller file still gets a sandbox
child of its own inside the worker. The pool uses the "spawn" start method (a server's
threads are never forked). A worker that dies breaks the pool; the submissions still pending
are then graded again in a pool each (``workers`` at a time), so only the one that kills its
worker gets an ``error`` result. A later scale-out (Dask) can keep this signature.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Iterable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from datetime import UTC, datetime
from typing import Any

from app.grading.assignment import Assignment
from app.grading.grader import grade
from app.grading.result import GradeResult
from app.grading.submission import Submission


def _error(a: Assignment, sub: Submission, message: str) -> GradeResult:
    return GradeResult(
        assignment=a.id,
        title=a.title,
        submission={"kind": getattr(sub, "kind", "?")},  # not summary(): it may be what failed
        status="error",
        message=message,
        max_score=a.max_score,
        graded_at=datetime.now(UTC).isoformat(timespec="seconds"),
        id=sub.id,
    )


def _outcome(fut: Future[GradeResult], a: Assignment, sub: Submission) -> GradeResult | None:
    """The future's result; None when the worker died (the pool is broken)."""
    try:
        return fut.result()
    except BrokenProcessPool:
        return None
    except Exception:  # the grader itself failed on this submission
        return _error(a, sub, "grading this submission failed: " + traceback.format_exc(limit=2))


def _grade_one(a: Assignment, sub: Submission, options: dict[str, Any]) -> GradeResult:
    return grade(a, sub, **options)


def grade_many(
    a: Assignment,
    submissions: Iterable[Submission],
    *,
    workers: int | None = None,
    plots: bool = False,
    **options: Any,
) -> list[GradeResult]:
    """Grade every submission; ``workers`` processes (default: the CPU count; 1: in this one).

    ``options`` go to :func:`grade` (``private_paths``, ...). Plots are off by default here:
    a class's worth of PNGs is for the dashboard to ask for one at a time.
    """
    subs = list(submissions)
    options = {**options, "plots": plots}
    n = min(len(subs), workers or os.cpu_count() or 1)
    if n <= 1:
        return [_grade_one(a, s, options) for s in subs]
    results: list[GradeResult | None] = [None] * len(subs)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
        futures = {pool.submit(_grade_one, a, s, options): i for i, s in enumerate(subs)}
        for fut in as_completed(futures):
            results[futures[fut]] = _outcome(fut, a, subs[futures[fut]])
    # A worker died and broke the pool: grade what is left again, each in a pool of its own
    # (n at a time), so that only the submission that kills its worker gets an error.
    pending = [i for i, r in enumerate(results) if r is None]

    def alone(i: int) -> GradeResult:
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as one:
            r = _outcome(one.submit(_grade_one, a, subs[i], options), a, subs[i])
        return r or _error(a, subs[i], "the grading worker process died on this submission")

    with ThreadPoolExecutor(max_workers=n) as threads:
        for i, r in zip(pending, threads.map(alone, pending), strict=True):
            results[i] = r
    return [r for r in results if r is not None]
