"""Results files: motionlab's own JSON, Gradescope's and PrairieLearn's ``results.json``.

* Gradescope autograder (https://gradescope-autograders.readthedocs.io/en/latest/specs/):
  ``/autograder/results/results.json`` with ``score``, ``execution_time`` (s), ``output``,
  ``output_format``, ``visibility``, ``stdout_visibility``, ``extra_data`` and ``tests[]``
  (``score``, ``max_score``, ``status`` passed/failed, ``name``, ``number``, ``output``,
  ``output_format``, ``tags``, ``visibility``). Gradescope applies the visibility itself at its
  own due date: a test is ``visible``, ``after_due_date`` or ``after_published``. When the
  assignment shows more after the deadline than before (e.g. hidden scores now, their
  feedback later), the later part goes into a 0-point companion test with
  ``after_due_date``. Gradescope shows no images: the plots are written next to results.json.
* PrairieLearn external grader (https://prairielearn.readthedocs.io/en/latest/externalGrading/):
  ``/grade/results/results.json`` with ``gradable``, ``score`` in [0, 1], ``message``,
  ``output``, ``tests[]`` (``name``, ``description``, ``points``, ``max_points``, ``message``,
  ``output``) and ``images[]`` (``label``, ``url`` = ``data:image/png;base64,…``); ``gradable =
  false`` with ``format_errors`` for a submission that is not gradable. PrairieLearn has no
  visibility rules, so the file shows what :func:`.result.student_view` allows at grading
  time; the score it records is always the full score. The file must stay under 1 MB: plots
  are dropped (and said so) when they would not fit.
"""

from __future__ import annotations

import base64
import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any

from app.grading.assignment import Assignment
from app.grading.result import GradeResult, TestResult, level_rank, student_view

FORMATS = ("json", "gradescope", "prairielearn")
PL_MAX_BYTES = 1_000_000


def _test_text(t: TestResult, rank: int) -> str:
    text = f"{'passed' if t.passed else 'failed'}: {t.points:g} / {t.max_points:g}"
    if rank >= 2:
        text += f"\nneeds: {t.threshold}\n{t.message}"
    return text


def _run_text(result: GradeResult, scenario: str) -> str:
    r = result.run(scenario)
    out = f"run: {r.status}" + (f" — {r.message}" if r.message else "")
    if r.output:
        out += f"\n--- output ---\n{r.output}"
    if r.failure and r.failure.get("traceback"):
        out += f"\n--- traceback ---\n{r.failure['traceback']}"
    return out


def _gs_visibility(before: int, after: int) -> str:
    if before >= 1:
        return "visible"
    return "after_due_date" if after >= 1 else "after_published"


def to_gradescope(a: Assignment, result: GradeResult) -> dict[str, Any]:
    tests: list[dict[str, Any]] = []
    if result.status != "graded":
        tests.append(
            {
                "name": "submission",
                "score": 0.0,
                "max_score": a.max_score,
                "status": "failed",
                "output": result.message,
                "output_format": "text",
                "visibility": "visible",
            }
        )
    for n, t in enumerate(result.tests, start=1):
        b = level_rank(a.before_deadline.level(t.public))
        af = level_rank(a.after_deadline.level(t.public))
        rank = b if b >= 1 else af
        text = _test_text(t, rank)
        if rank >= 3:
            text += "\n" + _run_text(result, t.scenario)
        tests.append(
            {
                "name": t.name,
                "number": str(n),
                "score": t.points,
                "max_score": t.max_points,
                "status": "passed" if t.passed else "failed",
                "output": text,
                "output_format": "text",
                "tags": [t.scenario, "public" if t.public else "hidden"],
                "visibility": _gs_visibility(b, af),
            }
        )
        if b >= 1 and af > b:  # more to show after the deadline: a 0-point companion test
            more = _test_text(t, af) + ("\n" + _run_text(result, t.scenario) if af >= 3 else "")
            tests.append(
                {
                    "name": f"{t.name} (details)",
                    "number": f"{n}.1",
                    "score": 0.0,
                    "max_score": 0.0,
                    "status": "passed" if t.passed else "failed",
                    "output": more,
                    "output_format": "text",
                    "tags": [t.scenario, "details"],
                    "visibility": "after_due_date",
                }
            )
    return {
        "score": result.score,
        "execution_time": max(0, round(result.elapsed)),
        "output": result.message,
        "output_format": "text",
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "extra_data": {
            "motionlab": {
                "status": result.status,
                "max_score": result.max_score,
                "runs": {r.scenario: r.metrics for r in result.runs},
                "sandbox": result.sandbox,
            }
        },
        "tests": tests,
    }


def to_prairielearn(
    a: Assignment, result: GradeResult, now: datetime | None = None
) -> dict[str, Any]:
    if result.status != "graded":
        return {
            "gradable": False,
            "message": result.message,
            "format_errors": [result.message],
            "tests": [],
            "images": [],
        }
    view = student_view(a, result, now)
    tests = []
    for t in view["tests"]:
        tests.append(
            {
                "name": t["name"],
                "description": t.get("threshold", ""),
                "points": t["points"],
                "max_points": t["max_points"],
                "message": t.get("message", "passed" if t["passed"] else "failed"),
                "output": "",
            }
        )
    images, outputs = [], []
    for r in view["runs"]:
        if r.get("plot_png"):
            images.append({"label": r["title"], "url": "data:image/png;base64," + r["plot_png"]})
        if "output" in r and (r["output"] or r.get("traceback")):
            outputs.append(f"=== {r['title']} ===\n{r['output']}{r.get('traceback', '')}")
    message = view["message"]
    out = {
        "gradable": True,
        "score": min(1.0, max(0.0, result.fraction)),
        "message": message,
        "output": "\n".join(outputs),
        "tests": tests,
        "images": images,
    }
    while len(json.dumps(out)) > PL_MAX_BYTES and out["images"]:
        out["images"].pop()
        out["message"] = message + " (some plots left out: PrairieLearn's 1 MB limit)"
    if len(json.dumps(out)) > PL_MAX_BYTES:
        out["output"] = out["output"][: PL_MAX_BYTES // 2] + "\n[output cut]"
    return out


def write_results(
    a: Assignment, result: GradeResult, fmt: str, out_dir: str | Path, now: datetime | None = None
) -> Path:
    """Write ``fmt``'s results file (and the plots as PNG files) into ``out_dir``; its path."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown results format {fmt!r}; choose one of {', '.join(FORMATS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "json":
        data, name = result.to_dict(), "result.json"
    elif fmt == "gradescope":
        data, name = to_gradescope(a, result), "results.json"
    else:
        data, name = to_prairielearn(a, result, now), "results.json"
    if fmt != "prairielearn":
        for r in result.runs:
            if r.plot_png:
                (out / f"plot_{r.scenario}.png").write_bytes(r.plot_png)
    path = out / name
    path.write_text(json.dumps(clean_json(data), indent=2, allow_nan=False) + "\n")
    return path


def clean_json(x: Any) -> Any:
    """JSON-safe copy: NaN and infinities become null, bytes become base64 text."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): clean_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean_json(v) for v in x]
    if isinstance(x, bytes):
        return base64.b64encode(x).decode()
    return x
