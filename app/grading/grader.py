"""Grade one submission: run every scenario through the one simulation loop, score the criteria.

* gains: ``Simulation(scenario, controller=name, params=values)`` in this process (the law is a
  built-in one; the values were validated against its schema);
* a controller file: the plant runs here, the student's law runs in the sandbox
  (:mod:`.sandbox`, :mod:`.remote`): one child process for the public scenarios and another one
  for the hidden ones, so output is never mixed between the two; a child that dies is
  replaced for the next scenario.

Metrics come from :func:`scenes.metrics.compute_metrics`, plots from :func:`app.plots.plot_trace`.
:func:`grade` never raises for a bad submission: it returns a result whose ``status`` is
``invalid`` (not gradable: the message says why) or ``graded`` (possibly 0 points, each failed
run saying why). ``error`` means the grader itself failed (a bug: the message says so).
"""

from __future__ import annotations

import tempfile
import time
import traceback
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from app.grading.assignment import Assignment, ScenarioSpec
from app.grading.criteria import METRICS, Criterion, metric_value, score_metric
from app.grading.remote import RemoteController
from app.grading.result import GradeResult, RunResult, TestResult
from app.grading.sandbox import Sandbox, SandboxError
from app.grading.submission import (
    ControllerSubmission,
    Submission,
    SubmissionError,
    check_submission,
)
from controllers.base import controller_classes
from scenes.metrics import compute_metrics
from scenes.simulation import Simulation
from scenes.trace import Trace

__all__ = ["grade"]


def grade(
    a: Assignment,
    sub: Submission,
    *,
    plots: bool = True,
    private_paths: Iterable[str | Path] = (),
    isolate: bool = True,
    audit: bool = True,
) -> GradeResult:
    """Grade ``sub`` against ``a``. ``private_paths``: more files and folders the student's
    code must not read (other submissions, the database); the assignment's own file, its
    hidden scenario files and the submission's folder are private already. ``isolate`` and
    ``audit`` switch sandbox layers off (tests of the layers only)."""
    t0 = time.perf_counter()
    base = GradeResult(
        assignment=a.id,
        title=a.title,
        submission=sub.summary(),
        status="graded",
        message="",
        max_score=a.max_score,
        graded_at=datetime.now(UTC).isoformat(timespec="seconds"),
        id=sub.id,
    )
    try:
        resolved = check_submission(a, sub)
    except SubmissionError as ex:
        base.status, base.message = "invalid", str(ex)
        return base
    try:
        if isinstance(sub, ControllerSubmission):
            private = [*map(str, private_paths), *map(str, a.private_paths())]
            runs = _run_file(
                a, sub, resolved.get("class_name"), private, plots, isolate, audit, base
            )
        else:
            runs = [
                _run_gains(s, resolved["controller"], resolved["params"], plots)
                for s in a.scenarios
            ]
    except Exception:  # a grader bug: say so rather than blame the student
        base.status = "error"
        base.message = "the grader failed (not your submission's fault): " + traceback.format_exc(
            limit=3
        )
        base.elapsed = time.perf_counter() - t0
        return base
    if base.status == "invalid":
        base.elapsed = time.perf_counter() - t0
        return base
    base.runs = runs
    base.tests = _score(a, runs)
    base.score = sum(t.points for t in base.tests)
    base.message = _message(base)
    base.elapsed = time.perf_counter() - t0
    return base


# --------------------------------------------------------------------------- runs


def _finish_run(
    spec: ScenarioSpec, sim: Simulation, trace: Trace, t0: float, plots: bool, name: str
) -> RunResult:
    metrics = compute_metrics(trace, spec.scenario)
    metrics["controller"] = name
    ratio = None
    if len(trace):
        ratio = float(np.max(np.abs(trace.tau_cmd) / sim.tau_limit))
        ratio = ratio if np.isfinite(ratio) else None
    run = RunResult(
        scenario=spec.name,
        title=spec.title,
        public=spec.public,
        status=metrics["status"],
        message=metrics["message"],
        metrics=metrics,
        torque_ratio=ratio,
        elapsed=time.perf_counter() - t0,
    )
    if plots and len(trace):
        run.plot_png = _plot(trace, sim, spec, metrics, name)
    return run


def _plot(
    trace: Trace, sim: Simulation, spec: ScenarioSpec, metrics: dict[str, Any], name: str
) -> bytes:
    from app.plots import plot_trace

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "plot.png"
        plot_trace(
            trace, path, title=f"{spec.title}: {name}", tau_limit=sim.tau_limit, metrics=metrics
        )
        return path.read_bytes()


def _run_gains(
    spec: ScenarioSpec, controller: str, params: dict[str, Any], plots: bool
) -> RunResult:
    t0 = time.perf_counter()
    sim = Simulation(spec.scenario, controller=controller, params=params)
    trace = sim.run()
    return _finish_run(spec, sim, trace, t0, plots, controller)


def _failed_run(spec: ScenarioSpec, f: SandboxError, output: str = "") -> RunResult:
    return RunResult(
        scenario=spec.name,
        title=spec.title,
        public=spec.public,
        status="controller_error",
        message=f.message,
        failure=f.to_dict(),
        output=output,
    )


def _run_file(
    a: Assignment,
    sub: ControllerSubmission,
    class_name: str | None,
    private: list[str],
    plots: bool,
    isolate: bool,
    audit: bool,
    result: GradeResult,
) -> list[RunResult]:
    runs: dict[str, RunResult] = {}
    for group in (a.public_scenarios, a.hidden_scenarios):
        box: Sandbox | None = None
        load_output = ""
        try:
            for i, spec in enumerate(group):
                if box is None or not box.alive:
                    box = Sandbox(
                        sub.source,
                        sub.safe_filename,
                        limits=a.limits,
                        robots={s.scenario.robot for s in group},
                        runs=len(group) - i,
                        class_name=class_name,
                        forbidden_imports=a.submission.forbidden_imports,
                        allowed_imports=a.submission.allowed_imports,
                        private=private,
                        isolate=isolate,
                        audit=audit,
                    )
                    try:
                        info = box.start()
                        result.sandbox = info.get("sandbox")
                        load_output = box.take_output()
                    except SandboxError as f:
                        if f.kind == "invalid":
                            result.status, result.message = "invalid", f.message
                            return []
                        out = box.take_output()
                        for s in group[i:]:  # the file does not even load: no run can start
                            runs[s.name] = _failed_run(s, f, out)
                        break
                    name = str(info.get("name", "submission"))
                run = _run_in_box(box, spec, name, plots)
                run.output = load_output + run.output
                load_output = ""
                runs[spec.name] = run
                if run.failure is not None and run.failure.get("fatal"):
                    box.close()
                if run.failure is not None and run.failure.get("kind") == "forbidden":
                    break
        finally:
            if box is not None:
                box.close()
        cheat = next(
            (r for r in runs.values() if (r.failure or {}).get("kind") == "forbidden"), None
        )
        if cheat is not None:  # the whole submission scores 0: no need to run the rest
            f = SandboxError("forbidden", cheat.message, fatal=True)
            for s in a.scenarios:
                runs.setdefault(s.name, _failed_run(s, f))
            break
    return [runs[s.name] for s in a.scenarios if s.name in runs]


def _stand_in(reference: str) -> str:
    """A built-in law tracking the same kind of reference as the student's (joint or task):
    the Simulation then prepares the reference as it would for the student's law (the
    inverse-kinematics image of a Cartesian trajectory for a joint-space law)."""
    names = [c.name for c in controller_classes() if c.reference == reference]
    return "pd" if reference == "joint" and "pd" in names else names[0]


def _run_in_box(box: Sandbox, spec: ScenarioSpec, name: str, plots: bool) -> RunResult:
    t0 = time.perf_counter()
    sim = Simulation(spec.scenario, controller=_stand_in(box.info.get("reference", "joint")))
    box.begin_run()
    try:
        proxy = RemoteController(box, sim, name)
        sim.controller = proxy
        sim.reset()
    except SandboxError as f:
        run = _failed_run(spec, f, box.take_output())
        run.failure = {**f.to_dict(), "fatal": f.fatal}
        return run
    trace = sim.run()
    run = _finish_run(spec, sim, trace, t0, plots, name)
    run.output = box.take_output()
    f = proxy.failure
    if f is not None:
        run.status, run.message = "controller_error", f.message
        run.metrics["status"], run.metrics["message"] = run.status, run.message
        run.failure = {**f.to_dict(), "fatal": f.fatal}
    return run


# --------------------------------------------------------------------------- scoring


def _score(a: Assignment, runs: list[RunResult]) -> list[TestResult]:
    cheat = next((r for r in runs if r.failure and r.failure.get("kind") == "forbidden"), None)
    tests = []
    for run in runs:
        for c in a.criteria_for(run.scenario):
            t = _test(c, run, a)
            if cheat is not None:
                t.points, t.passed = 0.0, False
                t.message = f"0 points for the whole submission: it {cheat.message}"
            tests.append(t)
    return tests


def _test(c: Criterion, run: RunResult, a: Assignment) -> TestResult:
    units = run.metrics.get("error_units", "")
    t = TestResult(
        name=f"{run.scenario}: {c.name}",
        criterion=c.name,
        scenario=run.scenario,
        public=run.public,
        points=0.0,
        max_points=c.points,
        passed=False,
        threshold=c.threshold_text(units),
    )
    if run.status != "ok":
        t.message = f"the run did not finish ({run.status}): {run.message}"
        return t
    if c.check == "no_divergence":
        t.points, t.passed, t.message = c.points, True, "the run finished"
        return t
    if c.check == "torque_within_limits":
        ratio = run.torque_ratio
        t.value = ratio
        ok = ratio is not None and ratio <= 1.0 + 1e-9
        t.points, t.passed = (c.points, True) if ok else (0.0, False)
        t.message = (
            f"the largest commanded torque is {100 * ratio:.1f} % of its joint's limit"
            if ratio is not None
            else "no torque was recorded"
        )
        return t
    assert c.metric is not None
    value, note = metric_value(run.metrics, c.metric)
    t.value = value
    t.points = score_metric(c, value)
    t.passed = t.points >= c.points
    unit = METRICS.get(c.metric, "")
    unit = units if unit == "err" else unit
    if value is None:
        t.message = note
    else:
        unit_text = f" {unit}" if unit else ""
        note_text = f" ({note})" if note else ""
        t.message = f"{c.metric} = {value:.4g}{unit_text}{note_text}"
    return t


def _message(r: GradeResult) -> str:
    text = f"{r.score:g} / {r.max_score:g} points"
    failed = [run for run in r.runs if run.status != "ok" and run.public]
    if failed:
        text += f"; {failed[0].title}: {failed[0].message}"
    return text
