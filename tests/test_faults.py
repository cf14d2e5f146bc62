"""Bad input from anywhere is refused with a message that says what was expected, and nothing
crashes: random scenarios and parameter values (hypothesis), and absurd sizes (a 10⁹-step run
asked of the scenario parser, the CLI and the lab; sweeps and load tests of 10⁶)."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.cli import main as cli_main
from app.lab.edits import LabError
from app.lab.presets import default_scenario_dict
from app.lab.session import LabSession
from controllers.base import ParamError, controller_classes, param_specs, params_from_dict
from scenes.scenario import MAX_PHYSICS_STEPS, Scenario, ScenarioError, scenario_from_dict
from scenes.simulation import Simulation

SETTINGS = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(-1e3, 1e3), max_size=7),
)
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**9), 10**9))


FIELDS = [
    ("robot",),
    ("duration",),
    ("seed",),
    ("physics", "dt"),
    ("physics", "integrator"),
    ("physics", "friction"),
    ("physics", "damping"),
    ("physics", "typo"),
    ("trajectory", "type"),
    ("trajectory", "target"),
    ("trajectory", "duration"),
    ("payload", "true", "mass"),
    ("payload", "believed", "com"),
    ("noise", "q_std"),
    ("control", "rate"),
    ("control", "delay"),
    ("limits", "torque"),
    ("limits", "scale"),
    ("disturbance", "type"),
    ("events",),
]
plausible = st.one_of(
    st.floats(0.0, 3.0),
    st.integers(0, 5),
    st.sampled_from(["planar2", "pendulum", "RK4", "Euler", "clip", "qp", "quintic", "sinusoid"]),
    st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=3),
    st.just([{"t": 0.5, "push": [1.0, 1.0]}]),
)


@st.composite
def scenarios(draw: Any) -> dict[str, Any]:
    """A valid scenario with 0-3 random changes, plausible or junk, anywhere in it."""
    d = default_scenario_dict(draw(st.sampled_from(["planar2", "pendulum", "double_pendulum"])))
    d["duration"] = 0.5
    name = draw(st.sampled_from(sorted(c.name for c in controller_classes())))
    d["controller"] = {"name": name, "params": {}}
    for _ in range(draw(st.integers(0, 3))):
        path = draw(st.sampled_from(FIELDS))
        value = draw(st.one_of(plausible, junk))
        t = d
        for k in path[:-1]:
            t = t.setdefault(k, {}) if isinstance(t.get(k, {}), dict) else {}
        t[path[-1]] = value
    return d


@SETTINGS
@given(scenarios())
def test_the_scenario_parser_accepts_or_names_the_field(d):
    """Any dict: a Scenario that runs (ok, diverged or a controller error: the run returns),
    or a ScenarioError whose message names a field — never another exception."""
    try:
        sc = scenario_from_dict(d)
    except ScenarioError as ex:
        assert str(ex) and ("'" in str(ex) or "field" in str(ex)), str(ex)
        return
    assert isinstance(sc, Scenario)
    assert math.isfinite(sc.duration) and sc.duration > 0
    assert sc.duration / sc.physics.dt <= MAX_PHYSICS_STEPS
    trace = Simulation(sc.replace(duration=min(sc.duration, 0.3))).run()  # and it runs
    assert trace.status in ("ok", "diverged", "controller_error")


@st.composite
def controller_params(draw: Any) -> tuple[Any, dict[str, Any]]:
    cls = draw(st.sampled_from(sorted(controller_classes(), key=lambda c: c.name)))
    specs = param_specs(cls.Params)
    values: dict[str, Any] = {}
    names = list(specs) or ["bogus"]  # a law without parameters: any name is unknown
    for key in draw(st.lists(st.sampled_from(names), max_size=3, unique=True)):
        if key not in specs:
            values[key] = draw(junk)
            continue
        spec = specs[key]
        if spec.choices:
            values[key] = draw(st.one_of(st.sampled_from(spec.choices), junk))
        else:
            lo, hi = spec.slider
            values[key] = draw(st.one_of(st.floats(lo, hi), junk))
    return cls, values


@SETTINGS
@given(controller_params())
def test_controllers_take_any_values_or_refuse_them_and_never_raise_in_a_run(case):
    """Random values for every controller's parameters: a ParamError with the name, or a run
    that ends ok, diverged or with a controller error — but returns (never raises)."""
    cls, values = case
    robot = "planar2"
    sc0 = default_scenario_dict(robot)
    if cls.reference == "task":
        from app.lab.presets import default_trajectory

        sc0["trajectory"] = default_trajectory("task", robot)
    try:
        params_from_dict(cls.Params, values, 2)
    except ParamError as ex:
        assert any(k in str(ex) for k in values), str(ex)
        return
    sc0["duration"] = 0.05
    sc0["controller"] = {"name": cls.name, "params": values}
    try:
        sc = scenario_from_dict(sc0)
    except ScenarioError as ex:  # a law that needs what planar2 cannot give, said so
        assert str(ex)
        return
    trace = Simulation(sc).run()
    assert trace.status in ("ok", "diverged", "controller_error"), trace.status
    if trace.status != "ok":
        assert trace.message


# --------------------------------------------------------------------------- absurd sizes


def billion_steps() -> dict[str, Any]:
    d = default_scenario_dict("planar2")
    d["duration"] = 3600.0
    d["physics"]["dt"] = 3.6e-6  # 10⁹ steps
    return d


def test_a_billion_step_run_is_refused_by_the_parser():
    d = billion_steps()
    d["physics"]["dt"] = 1e-5
    d["duration"] = 3600.0  # 3.6·10⁸ steps
    with pytest.raises(ScenarioError, match=r"physics steps; at most 1e\+07"):
        scenario_from_dict(d)
    with pytest.raises(ScenarioError, match="physics.dt"):  # below the smallest step
        scenario_from_dict(billion_steps())
    d = default_scenario_dict("planar2")
    d["duration"] = 1e6
    with pytest.raises(ScenarioError, match="duration"):
        scenario_from_dict(d)


def test_a_billion_step_run_is_refused_by_the_cli_and_the_lab(tmp_path, capsys):
    import tomli_w

    d = default_scenario_dict("planar2")
    d["duration"] = 3600.0
    d["physics"]["dt"] = 1e-5
    f = tmp_path / "huge.toml"
    f.write_text(tomli_w.dumps(d))
    assert cli_main(["run", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "physics steps" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ScenarioError, match="physics steps"):
        LabSession._validated({"scenario": d})
    s = LabSession(start=False)
    with pytest.raises((LabError, ScenarioError), match="duration"):
        s.set_duration(1e9)
    assert s.scenario["duration"] == 20.0  # unchanged


def test_absurd_sweeps_and_load_tests_are_refused(capsys):
    sc = "scenes/catalog/04_planar2_computed_torque_swing.toml"
    assert (
        cli_main(["sweep", sc, "--vary", "omega=1:100:1000", "--vary", "payload.mass=0:5:1000"])
        == 2
    )
    assert "1,000,000 runs" in capsys.readouterr().err
    assert cli_main(["loadtest", "http://127.0.0.1:9/lab/", "--students", "1000000"]) == 2
    assert "--students" in capsys.readouterr().err
