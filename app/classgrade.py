"""``motionlab grade-class``: a whole class's submissions, on a process pool or a Dask cluster.

    motionlab grade-class ASSIGNMENT SUBMISSIONS [--workers N | --scheduler tcp://HOST:8786]
                          [--out DIR]

``SUBMISSIONS`` is a folder with one entry per student: a gains file (``.toml``/``.json``), a
controller file (``.py``) or a folder holding one (as ``motionlab grade`` takes them); the
entry's name (without its suffix) is the submission's id. Without ``--scheduler`` the class
is graded by :func:`app.grading.grade_many` on a local process pool; with it, each
submission is one Dask task (:func:`grade_on_dask`; a controller file still runs in its
sandbox child, on the Dask worker's machine). ``DIR`` gets ``grades.csv`` (id, status, score,
max score, message) and ``results/ID.json`` per submission; entries that cannot be read are
listed as ``invalid`` with the reason.
"""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app.distributed import Failed, run_map


def _grade_packed(job: tuple[Any, Any, dict[str, Any]]) -> Any:
    from app.grading.grader import grade

    a, sub, options = job
    return grade(a, sub, **options)


def grade_on_dask(a: Any, submissions: list[Any], scheduler: Any, **options: Any) -> list[Any]:
    """Like ``grade_many`` (results in order, plots off by default), on a Dask cluster."""
    from app.grading.batch import _error

    options.setdefault("plots", False)
    out = run_map(_grade_packed, [(a, s, options) for s in submissions], scheduler=scheduler)
    return [
        _error(a, s, f"grading this submission failed: {r.message}") if isinstance(r, Failed) else r
        for s, r in zip(submissions, out, strict=True)
    ]


def load_class(folder: Path) -> tuple[list[Any], list[tuple[str, str]]]:
    """(submissions, [(id, why it cannot be read)]) of a class folder."""
    from app.grading.submission import load_submission

    if not folder.is_dir():
        raise ValueError(f"{folder}: expected a folder with one submission per student")
    subs, bad = [], []
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or not (p.is_dir() or p.suffix in (".py", ".toml", ".json")):
            continue
        sid = p.stem if p.is_file() else p.name
        try:
            subs.append(load_submission(p, id=sid))
        except (ValueError, OSError) as ex:
            bad.append((sid, str(ex)))
    if not subs and not bad:
        raise ValueError(f"{folder}: no .toml, .json or .py submissions (or folders of one)")
    return subs, bad


def add_command(sub: Any) -> None:
    g = sub.add_parser("grade-class", help="grade a folder of submissions (pool or Dask)")
    g.add_argument("assignment", help="the assignment file")
    g.add_argument("submissions", help="a folder: one gains/controller file or folder each")
    g.add_argument("--workers", type=int, default=None, help="local processes (default: cores)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a Dask scheduler")
    g.add_argument("--out", default=None, metavar="DIR", help="default runs/grades_ASSIGNMENT")
    g.set_defaults(fn=cmd_grade_class)


def cmd_grade_class(args: Any) -> int:
    from app.grading import grade_many, load_assignment

    a = load_assignment(args.assignment)
    subs, bad = load_class(Path(args.submissions))
    if args.scheduler:
        results = grade_on_dask(a, subs, args.scheduler)
    else:
        results = grade_many(a, subs, workers=args.workers)
    out = Path(args.out or Path("runs") / f"grades_{a.id}")
    (out / "results").mkdir(parents=True, exist_ok=True)
    rows = []
    for r in results:
        (out / "results" / f"{r.id}.json").write_text(json.dumps(r.to_dict(), indent=2) + "\n")
        rows.append([r.id, r.status, r.score, r.max_score, r.message])
    now = datetime.now(UTC).isoformat(timespec="seconds")
    rows += [[sid, "invalid", 0.0, a.max_score, f"could not be read: {why}"] for sid, why in bad]
    with (out / "grades.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", "status", "score", "max_score", "message"])
        w.writerows(rows)
    graded = [r for r in results if r.status == "graded"]
    mean = sum(r.score for r in graded) / len(graded) if graded else 0.0
    where = f"Dask at {args.scheduler}" if args.scheduler else "a local process pool"
    print(
        f"{a.id}: {len(rows)} submissions graded on {where} at {now}: {len(graded)} graded "
        f"(mean {mean:.2f} / {a.max_score:g}), {len(rows) - len(graded)} not"
    )
    print(f"  wrote {out}/grades.csv and results/*.json")
    return 0
