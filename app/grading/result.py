"""A grade: one :class:`TestResult` per (criterion, scenario), one :class:`RunResult` per scenario.

The full result is the instructor's view and what the web side stores (``to_dict`` /
``from_dict``, plain JSON). :func:`student_view` is what a student may see *now*: per scenario
group (public or hidden) the assignment's visibility level before or after the deadline:

* ``none``     the scenario's tests and run are left out (PrairieLearn still counts them in the
  total score it records; Gradescope hides them until grades are published);
* ``score``    each test's name, points and pass/fail;
* ``feedback`` + the metric's value, the threshold, the message; the run's status and metrics;
* ``full``     + the captured output, the traceback and the plot.
"""

from __future__ import annotations

import base64
import dataclasses
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from app.grading.assignment import LEVELS, Assignment

STATUSES = ("graded", "invalid", "error")


@dataclass
class TestResult:
    __test__ = False  # not a pytest test class, despite the name

    name: str
    criterion: str
    scenario: str
    public: bool
    points: float
    max_points: float
    passed: bool
    value: float | None = None
    threshold: str = ""
    message: str = ""


@dataclass
class RunResult:
    scenario: str
    title: str
    public: bool
    status: str  # ok, diverged, controller_error, not_run
    message: str = ""
    failure: dict[str, Any] | None = None  # {kind, message, traceback} from the sandbox
    metrics: dict[str, Any] = field(default_factory=dict)
    torque_ratio: float | None = None  # max over steps and joints of |τ_cmd,i| / limit_i
    output: str = ""  # the student's captured stdout + stderr (controller files)
    elapsed: float = 0.0  # s, wall time of the run
    plot_png: bytes | None = None


@dataclass
class GradeResult:
    assignment: str
    title: str
    submission: dict[str, Any]
    status: str  # one of STATUSES: invalid = not gradable (the message says why)
    message: str
    score: float = 0.0
    max_score: float = 0.0
    tests: list[TestResult] = field(default_factory=list)
    runs: list[RunResult] = field(default_factory=list)
    graded_at: str = ""
    elapsed: float = 0.0
    sandbox: dict[str, Any] | None = None  # the isolation layers that were active
    id: str = ""  # the submission's label (class-wide grading)

    @property
    def fraction(self) -> float:
        return self.score / self.max_score if self.max_score > 0 else 0.0

    def run(self, scenario: str) -> RunResult:
        for r in self.runs:
            if r.scenario == scenario:
                return r
        raise KeyError(scenario)

    # -- plain data -------------------------------------------------------------------
    def to_dict(self, *, plots: bool = False) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for r in d["runs"]:
            png = r.pop("plot_png")
            if plots and png is not None:
                r["plot_png"] = base64.b64encode(png).decode()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GradeResult:
        d = dict(d)
        tests = [TestResult(**t) for t in d.pop("tests", [])]
        runs = []
        for r in d.pop("runs", []):
            r = dict(r)
            png = r.pop("plot_png", None)
            runs.append(RunResult(**r, plot_png=base64.b64decode(png) if png else None))
        return cls(**d, tests=tests, runs=runs)


def level_rank(level: str) -> int:
    return LEVELS.index(level)


def student_view(a: Assignment, result: GradeResult, now: datetime | None = None) -> dict[str, Any]:
    """What the student may see of ``result`` at time ``now`` (plain JSON-able data)."""
    vis = a.visibility(now)
    out: dict[str, Any] = {
        "assignment": result.assignment,
        "title": result.title,
        "status": result.status,
        "graded_at": result.graded_at,
        "past_deadline": a.past_deadline(now),
        "tests": [],
        "runs": [],
    }
    if result.status != "graded":
        out.update(message=result.message, score=0.0, max_score=a.max_score, hidden_tests=0)
        return out
    shown = hidden = 0.0
    score = 0.0
    n_hidden = 0
    for t in result.tests:
        rank = level_rank(vis.level(t.public))
        if rank == 0:
            n_hidden += 1
            hidden += t.max_points
            continue
        item: dict[str, Any] = {
            "name": t.name,
            "scenario": t.scenario,
            "points": t.points,
            "max_points": t.max_points,
            "passed": t.passed,
        }
        if rank >= 2:
            item.update(value=t.value, threshold=t.threshold, message=t.message)
        out["tests"].append(item)
        shown += t.max_points
        score += t.points
    for r in result.runs:
        rank = level_rank(vis.level(r.public))
        if rank == 0:
            continue
        item = {"scenario": r.scenario, "title": r.title, "public": r.public}
        if rank >= 2:
            item.update(status=r.status, message=r.message, metrics=r.metrics)
        if rank >= 3:
            item.update(
                output=r.output,
                traceback=(r.failure or {}).get("traceback", ""),
                plot_png=base64.b64encode(r.plot_png).decode() if r.plot_png else None,
            )
        out["runs"].append(item)
    out.update(
        score=score,
        max_score=shown,
        hidden_tests=n_hidden,
        hidden_points=hidden,
        message=_summary(score, shown, n_hidden),
    )
    return out


def _summary(score: float, max_score: float, n_hidden: int) -> str:
    text = f"{score:g} / {max_score:g} points"
    if n_hidden:
        text += f" shown; {n_hidden} hidden test(s) are graded and revealed later"
    return text
