"""Class-wide grading on a local process pool: submissions in, results out (same order).

Each worker process runs :func:`app.grading.grade`; a controller file still gets a sandbox
child of its own inside the worker. The pool uses the "spawn" start method (a server's
threads are never forked). A worker that dies breaks the pool; the submissions still pending
are then graded again one pool each, so only the one that kills its worker gets an ``error``
result. A later scale-out (Dask) can keep this signature.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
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
    pending = list(range(len(subs)))
    # Round 0 shares one pool; if a worker dies the pool breaks, and every submission still
    # pending is graded again in a pool of its own, so only the one that kills its worker fails.
    for round_ in range(2):
        groups = [pending] if round_ == 0 else [[i] for i in pending]
        for group in groups:
            with ProcessPoolExecutor(max_workers=min(n, len(group)), mp_context=ctx) as pool:
                futures = {pool.submit(_grade_one, a, subs[i], options): i for i in group}
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        results[i] = fut.result()
                    except BrokenProcessPool:
                        pass  # graded again (alone) in the next round
                    except Exception:  # the grader failed on this submission
                        msg = "grading this submission failed: " + traceback.format_exc(limit=2)
                        results[i] = _error(a, subs[i], msg)
        pending = [i for i in pending if results[i] is None]
        if not pending:
            break
    for i in pending:
        results[i] = _error(a, subs[i], "the grading worker process died on this submission")
    return [r for r in results if r is not None]
