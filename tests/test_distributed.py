"""Sweeps, Monte-Carlo studies and class grading: a local process pool or a Dask cluster
(``dask.distributed.LocalCluster`` here) give the same results as running one by one."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from app.classgrade import grade_on_dask, load_class
from app.cli import main as cli_main
from app.distributed import Failed, run_map
from app.grading import GainsSubmission, grade, grade_many, load_assignment
from app.sweep import MAX_RUNS, SweepError, parse_axis, plan, run_point, sweep
from scenes.scenario import load_scenario, scenario_to_dict

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "scenes" / "catalog" / "04_planar2_computed_torque_swing.toml"
A1 = ROOT / "static" / "assignments" / "01_computed_torque_payload.toml"


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as lc,
        Client(lc) as client,
    ):
        yield client


@pytest.fixture(scope="module")
def scenario():
    d = scenario_to_dict(load_scenario(SC))
    d["duration"] = 1.0  # short runs: the test is about distribution, not the physics
    return d


def _boom(x: int) -> int:
    if x == 2:
        raise RuntimeError("job 2 fails on purpose")
    return x * x


# --------------------------------------------------------------------------- parsing


def test_vary_specs_grid_list_and_distributions(scenario):
    a = parse_axis("payload.mass=0:5:11", scenario)
    assert a.path == ("payload", "true", "mass") and len(a.values) == 11
    assert a.values[0] == 0.0 and a.values[-1] == 5.0 and math.isclose(a.values[1], 0.5)
    assert parse_axis("omega=5,10,20", scenario).path == ("controller", "params", "omega")
    assert parse_axis("physics.friction=0.1", scenario).values == (0.1,)
    assert parse_axis("noise.q_std=U(0,0.002)", scenario).dist == ("uniform", 0.0, 0.002)
    assert parse_axis("payload.believed.mass=N(1,0.1)", scenario).dist == ("normal", 1.0, 0.1)


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("K_Q=1,2", "its parameters: gain_form, omega"),
        ("omega", "KEY=VALUES"),
        ("omega=1:2:x", "not a number"),
        ("omega=nan,1", "finite"),
        ("omega=U(3,1)", "a < b"),
        ("omega=1:2:0.5", "whole number"),
        ("controller.name=1", "cannot be swept"),
    ],
)
def test_bad_vary_specs_say_what_is_expected(scenario, spec, says):
    with pytest.raises(SweepError, match=says):
        parse_axis(spec, scenario)


def test_absurd_sweeps_are_refused_before_anything_runs(scenario):
    axes = [parse_axis("omega=1:100:1000", scenario), parse_axis("payload.mass=0:5:1000", scenario)]
    with pytest.raises(SweepError, match=f"1,000,000 runs; at most {MAX_RUNS:,}"):
        plan(scenario, axes)
    with pytest.raises(SweepError, match="Monte-Carlo axis"):
        plan(scenario, [parse_axis("omega=5", scenario)], samples=3)
    with pytest.raises(SweepError, match="payload"):  # a point the scenario rejects
        plan(scenario, [parse_axis("payload.mass=-1,1", scenario)])


def test_plan_sets_each_value_where_the_scenario_keeps_it(scenario):
    axes = [parse_axis("payload.mass=0,1,2", scenario), parse_axis("omega=5,20", scenario)]
    runs = plan(scenario, axes)
    assert len(runs) == 6
    for values, d in runs:
        assert d["payload"]["true"]["mass"] == values["payload.mass"]
        assert d["controller"]["params"]["omega"] == values["omega"]


def test_monte_carlo_draws_are_seeded_and_within_bounds(scenario):
    axes = [
        parse_axis("payload.mass=0,1", scenario),
        parse_axis("noise.q_std=U(0,0.002)", scenario),
    ]
    a = plan(scenario, axes, samples=5, seed=3)
    b = plan(scenario, axes, samples=5, seed=3)
    assert len(a) == 10 and [v for v, _ in a] == [v for v, _ in b]
    draws = [v["noise.q_std"] for v, _ in a]
    assert all(0 <= x < 0.002 for x in draws) and len(set(draws)) == 10


# --------------------------------------------------------------------------- running


def test_run_map_keeps_order_and_reports_a_failing_job(cluster):
    for kw in ({"workers": 2}, {"scheduler": cluster}):
        out = run_map(_boom, [0, 1, 2, 3], **kw)
        assert out[:2] == [0, 1] and out[3] == 9
        assert isinstance(out[2], Failed) and "job 2 fails on purpose" in out[2].message


def test_a_sweep_on_dask_equals_the_pool_and_single_runs(cluster, scenario):
    axes = [parse_axis("payload.mass=0,2", scenario), parse_axis("omega=5,20", scenario)]
    pool = sweep(scenario, axes, workers=2)
    dask = sweep(scenario, axes, scheduler=cluster)
    assert pool == dask
    one = run_point(plan(scenario, axes)[3][1])
    assert pool[3]["rms_error"] == one["rms_error"] and pool[3]["status"] == "ok"
    # the physics the sweep shows: a heavier unknown payload, a larger error; more ω, less
    err = {(r["payload.mass"], r["omega"]): r["rms_error"] for r in pool}
    assert err[(2.0, 5.0)] > err[(0.0, 5.0)] and err[(2.0, 20.0)] < err[(2.0, 5.0)]


def test_sweep_command_writes_table_plot_and_summary(tmp_path, capsys):
    out = tmp_path / "sw"
    code = cli_main(
        [
            "sweep", str(SC), "--vary", "payload.mass=0:2:3", "--vary", "noise.q_std=U(0,0.001)",
            "--samples", "2", "--workers", "2", "--out", str(out), "--metric", "rms_error",
        ]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 6 and {"payload.mass", "noise.q_std", "rms_error", "status"} <= set(rows[0])
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    summ = json.loads((out / "summary.json").read_text())
    assert summ["runs"] == 6 and summ["rms_error"]["min"] <= summ["rms_error"]["max"]
    assert cli_main(["sweep", str(SC), "--vary", "omega=1", "--metric", "speed"]) == 2
    assert "expected one of rms_error" in capsys.readouterr().err


# --------------------------------------------------------------------------- grading a class


def test_grading_a_class_on_dask_equals_the_pool(cluster):
    a = load_assignment(A1)
    subs = [GainsSubmission({"omega": w}, id=f"s{i}") for i, w in enumerate((80.0, 10.0))]
    subs.append(GainsSubmission({"K_P": 1.0}, id="invalid"))
    on_dask = grade_on_dask(a, subs, cluster)
    local = grade_many(a, subs, workers=2)
    assert [r.id for r in on_dask] == ["s0", "s1", "invalid"]
    assert [(r.status, r.score) for r in on_dask] == [(r.status, r.score) for r in local]
    assert on_dask[0].score == grade(a, subs[0], plots=False).score == 18.0


def test_grade_class_command_reads_a_folder(tmp_path, capsys):
    folder = tmp_path / "class"
    folder.mkdir()
    (folder / "ada.toml").write_text("[params]\nomega = 80.0\n")
    (folder / "bob.json").write_text('{"params": {"omega": 10.0}}')
    (folder / "eve.toml").write_text("omega = [not toml\n")
    subs, bad = load_class(folder)
    assert [s.id for s in subs] == ["ada", "bob"] and bad[0][0] == "eve"
    out = tmp_path / "grades"
    assert cli_main(["grade-class", str(A1), str(folder), "--workers", "2", "--out", str(out)]) == 0
    rows = {r["id"]: r for r in csv.DictReader((out / "grades.csv").open())}
    assert float(rows["ada"]["score"]) == 18.0 and rows["eve"]["status"] == "invalid"
    assert json.loads((out / "results" / "bob.json").read_text())["status"] == "graded"
    assert cli_main(["grade-class", str(A1), str(tmp_path / "nowhere")]) == 2
    assert "expected a folder" in capsys.readouterr().err
