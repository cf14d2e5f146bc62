"""Gradescope's and PrairieLearn's results.json, checked against the fields their documentation
lists (a small schema each, written from the docs):

* Gradescope, "Autograder Specifications", output format:
  https://gradescope-autograders.readthedocs.io/en/latest/specs/
* PrairieLearn, "External grading", grading results:
  https://prairielearn.readthedocs.io/en/latest/externalGrading/
"""

from __future__ import annotations

import base64
import dataclasses
import json
import subprocess
import sys
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest

from app.grading import GainsSubmission, grade, load_assignment
from app.grading.cli import FORMATS as CLI_FORMATS
from app.grading.formats import FORMATS, PL_MAX_BYTES, to_gradescope, to_prairielearn, write_results

ROOT = Path(__file__).resolve().parents[1]
A1 = ROOT / "static" / "assignments" / "01_computed_torque_payload.toml"

VISIBILITY = {"hidden", "after_due_date", "after_published", "visible"}
TEXT_FORMATS = {"text", "html", "simple_format", "md", "ansi"}
NUMBER = (int, float)

GRADESCOPE_TOP = {
    "score": NUMBER,
    "execution_time": (int,),
    "output": (str,),
    "output_format": (str,),
    "test_output_format": (str,),
    "test_name_format": (str,),
    "visibility": (str,),
    "stdout_visibility": (str,),
    "extra_data": (dict,),
    "tests": (list,),
    "leaderboard": (list,),
}
GRADESCOPE_TEST = {
    "score": NUMBER,
    "max_score": NUMBER,
    "status": (str,),
    "name": (str,),
    "name_format": (str,),
    "number": (str,),
    "output": (str,),
    "output_format": (str,),
    "tags": (list,),
    "visibility": (str,),
    "extra_data": (dict,),
}
PL_TOP = {
    "gradable": (bool,),
    "score": NUMBER,
    "message": (str,),
    "output": (str,),
    "format_errors": (str, list),
    "tests": (list,),
    "images": (list,),
}
PL_TEST = {
    "name": (str,),
    "description": (str,),
    "points": NUMBER,
    "max_points": NUMBER,
    "message": (str,),
    "output": (str,),
    "images": (list,),
}


def _check(obj: dict[str, Any], schema: dict[str, tuple[type, ...]], where: str) -> None:
    assert isinstance(obj, dict), where
    unknown = set(obj) - set(schema)
    assert not unknown, f"{where}: fields the format does not document: {unknown}"
    for k, v in obj.items():
        types = schema[k]
        ok = isinstance(v, types) and (bool in types or not isinstance(v, bool))
        assert ok, f"{where}.{k}: {v!r} is not {types}"


def check_gradescope(d: dict[str, Any]) -> None:
    _check(d, GRADESCOPE_TOP, "results")
    assert "score" in d or all("score" in t for t in d["tests"]), "a score is required"
    assert d.get("visibility", "visible") in VISIBILITY
    assert d.get("stdout_visibility", "visible") in VISIBILITY
    assert d.get("output_format", "text") in TEXT_FORMATS
    for i, t in enumerate(d.get("tests", [])):
        _check(t, GRADESCOPE_TEST, f"tests[{i}]")
        assert t.get("visibility", "visible") in VISIBILITY
        assert t.get("status", "passed") in {"passed", "failed"}
        assert t.get("output_format", "text") in TEXT_FORMATS
        assert all(isinstance(x, str) for x in t.get("tags", []))
    json.dumps(d, allow_nan=False)


def check_prairielearn(d: dict[str, Any]) -> None:
    _check(d, PL_TOP, "results")
    if d.get("gradable", True):
        assert 0.0 <= d["score"] <= 1.0, "score must be in [0, 1]"
    for i, t in enumerate(d.get("tests", [])):
        _check(t, PL_TEST, f"tests[{i}]")
    for img in d.get("images", []):
        assert set(img) <= {"label", "url"} and img["url"].startswith("data:image/png;base64,")
        assert base64.b64decode(img["url"].split(",", 1)[1]).startswith(b"\x89PNG")
    assert len(json.dumps(d, allow_nan=False)) <= PL_MAX_BYTES


@pytest.fixture(scope="module")
def a1():
    return load_assignment(A1)


@pytest.fixture(scope="module")
def graded(a1):
    return grade(a1, GainsSubmission({"omega": 40.0}))  # partial credit, with plots


def test_gradescope_results_follow_the_spec(a1, graded) -> None:
    d = to_gradescope(a1, graded)
    check_gradescope(d)
    assert d["score"] == pytest.approx(graded.score) and 0 < d["score"] < 18
    scored = [t for t in d["tests"] if t["max_score"] > 0]
    assert sum(t["max_score"] for t in scored) == 18.0
    assert sum(t["score"] for t in d["tests"]) == pytest.approx(d["score"])
    public = [t for t in scored if "public" in t["tags"]]
    hidden = [t for t in scored if "hidden" in t["tags"]]
    assert {t["visibility"] for t in public} == {"visible"} and "needs: " in public[0]["output"]
    # hidden: the score is visible now, the feedback only after the due date
    assert {t["visibility"] for t in hidden} == {"visible"}
    assert all("needs:" not in t["output"] for t in hidden)
    details = [t for t in d["tests"] if t["name"].endswith("(details)")]
    assert len(details) == len(hidden)
    assert {t["visibility"] for t in details} == {"after_due_date"}
    assert all(t["max_score"] == 0 and "needs: " in t["output"] for t in details)


def test_gradescope_visibility_mapping(a1, graded) -> None:
    none_then_full = dataclasses.replace(
        a1, before_deadline=dataclasses.replace(a1.before_deadline, hidden="none")
    )
    d = to_gradescope(none_then_full, graded)
    check_gradescope(d)
    hidden = [t for t in d["tests"] if "hidden" in t["tags"]]
    assert {t["visibility"] for t in hidden} == {"after_due_date"}
    never = dataclasses.replace(
        none_then_full, after_deadline=dataclasses.replace(a1.after_deadline, hidden="none")
    )
    hidden = [t for t in to_gradescope(never, graded)["tests"] if "hidden" in t["tags"]]
    assert {t["visibility"] for t in hidden} == {"after_published"}


def test_prairielearn_results_follow_the_spec(a1, graded) -> None:
    before = to_prairielearn(a1, graded, a1.deadline - timedelta(days=1))
    check_prairielearn(before)
    assert before["gradable"] is True
    assert before["score"] == pytest.approx(graded.score / 18.0)
    assert [i["label"] for i in before["images"]] == ["Quintic swing, 2 kg unknown payload"]
    hidden = [t for t in before["tests"] if t["name"].startswith("heavy")]
    assert hidden and all(t["description"] == "" for t in hidden)  # score level: no feedback
    after = to_prairielearn(a1, graded, a1.deadline + timedelta(days=1))
    check_prairielearn(after)
    assert len(after["images"]) == 2 and all(t["description"] for t in after["tests"])


def test_prairielearn_stays_under_one_megabyte(a1, graded) -> None:
    big = dataclasses.replace(graded, runs=[dataclasses.replace(r) for r in graded.runs])
    for r in big.runs:
        r.plot_png = graded.runs[0].plot_png + b"\0" * 600_000  # two plots of ~0.7 MB
    d = to_prairielearn(a1, big, a1.deadline + timedelta(days=1))
    check_prairielearn(d)
    assert len(d["images"]) < 2 and "1 MB limit" in d["message"]


def test_not_gradable_submissions(a1) -> None:
    bad = grade(a1, GainsSubmission({"K_P": 1.0}))
    pl = to_prairielearn(a1, bad)
    check_prairielearn(pl)
    assert pl["gradable"] is False and "not yours to set" in pl["format_errors"][0]
    gs = to_gradescope(a1, bad)
    check_gradescope(gs)
    assert gs["score"] == 0 and gs["tests"][0]["status"] == "failed"


def test_writers_and_the_cli(tmp_path: Path, a1, graded) -> None:
    assert CLI_FORMATS == FORMATS
    for fmt in FORMATS:
        path = write_results(a1, graded, fmt, tmp_path / fmt)
        data = json.loads(path.read_text())
        {"gradescope": check_gradescope, "prairielearn": check_prairielearn}.get(fmt, dict)(data)
    assert (tmp_path / "json" / "plot_swing.png").read_bytes() == graded.run("swing").plot_png
    assert (tmp_path / "gradescope" / "plot_heavy.png").exists()
    with pytest.raises(ValueError, match="unknown results format 'csv'; choose one of json"):
        write_results(a1, graded, "csv", tmp_path)
    sub = tmp_path / "student"
    sub.mkdir()
    (sub / "gains.toml").write_text("[params]\nomega = 80.0\n")
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "grade", str(A1), str(sub), "--format", "prairielearn",
         "--out", str(tmp_path / "cli"), "--no-plots", "--now", "2027-03-01T00:00:00Z"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "cli" / "results.json").read_text())
    check_prairielearn(data)
    assert data["score"] == 1.0 and len(data["tests"]) == 8  # after the deadline: all shown
