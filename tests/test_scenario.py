"""Scenario files: the catalog loads, round-trips, and bad input names the field."""

from __future__ import annotations

import math

import pytest

from scenes.scenario import (
    ScenarioError,
    catalog_names,
    catalog_paths,
    dumps_scenario,
    load_scenario,
    loads_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

BASE = {
    "robot": "planar2",
    "duration": 1.0,
    "trajectory": {"type": "setpoint", "target": [0.5, 0.2]},
    "controller": {"name": "pd", "params": {"K_P": 50}},
}


def with_(**kw: object) -> dict:
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in BASE.items()}
    d.update(kw)
    return d


def test_catalog_is_numbered_and_loads() -> None:
    names = catalog_names()
    assert "01_ur5_pd_gravity" in names
    for p in catalog_paths():
        assert p.stem[:2].isdigit() and p.stem[2] == "_", p.name
        sc = load_scenario(p)
        assert sc.name == p.stem
        assert sc.title and sc.description and sc.group, f"{p.name} needs title/description/group"


def test_catalog_covers_every_robot_and_foundation_controller() -> None:
    scs = [load_scenario(p) for p in catalog_paths()]
    robots = {s.robot for s in scs}
    assert {"planar2", "pendulum", "double_pendulum", "ur5", "panda"} <= robots
    ctrls = {s.controller.name for s in scs}
    assert {"pd", "pd_gravity", "computed_torque", "task_space_id", "pid"} <= ctrls


def test_catalog_has_a_scenario_for_every_registered_law_and_robot() -> None:
    """Every registered controller and every robot (arms, flexible arms, interaction scenes)
    has a catalog scenario, so each appears in the lab's presets and runs in the CLI test."""
    from controllers.base import controller_names
    from scenes.robots import flexible_names, robot_names, scene_names

    scs = [load_scenario(p) for p in catalog_paths()]
    assert set(controller_names()) <= {s.controller.name for s in scs}
    assert set(robot_names() + flexible_names() + scene_names()) <= {s.robot for s in scs}


def test_a_planar2_scenario_swings_through_large_angles() -> None:
    """The issue asks for planar2 moves through large angles: 04 turns a joint by > 90°."""
    from scenes.simulation import Simulation

    sc = load_scenario("scenes/catalog/04_planar2_computed_torque_swing.toml")
    trace = Simulation(sc).run()
    assert trace.status == "ok"
    swing = trace.q.max(axis=0) - trace.q.min(axis=0)
    assert swing.max() > math.pi / 2, swing


@pytest.mark.parametrize("path", catalog_paths(), ids=lambda p: p.stem)
def test_round_trip_through_toml(path) -> None:
    sc = load_scenario(path)
    again = loads_scenario(dumps_scenario(sc), name=sc.name)
    assert scenario_to_dict(again) == scenario_to_dict(sc)


def test_catalog_name_without_path() -> None:
    assert load_scenario("01_ur5_pd_gravity").robot == "ur5"


def test_replace_validates() -> None:
    sc = scenario_from_dict(BASE)
    assert sc.replace(duration=2.0).duration == 2.0
    with pytest.raises(ScenarioError, match="'duration'"):
        sc.replace(duration=-1.0)


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        (with_(robot="ur6"), r"scenario field 'robot'.*ur5"),
        (with_(duration=0), r"'duration'.*> 0"),
        (with_(duration="long"), r"'duration': got 'long', expected a number"),
        (with_(physics={"dt": -0.001}), r"'physics.dt'.*>= 1e-05"),
        (with_(physics={"integrator": "leapfrog"}), r"'physics.integrator'.*RK4, Euler"),
        (with_(physics={"damping": [0.1, 0.2, 0.3]}), r"'physics.damping'.*1 or 2 numbers"),
        (with_(physics={"gravity": "yes"}), r"'physics.gravity'.*true or false"),
        (with_(physics={"dtt": 0.001}), r"unknown scenario field.*'physics.dtt'.*allowed here"),
        (with_(colour="red"), r"unknown scenario field.*'colour'"),
        (with_(control={"rate": 300.0}), r"'control.rate'.*whole number of physics steps"),
        (with_(control={"delay": 0.0015, "rate": 1000.0}), r"'control.delay'.*whole number"),
        (with_(duration=3000.0, physics={"dt": 1e-5}), r"physics steps; at most"),
        (with_(limits={"torque": "soft"}), r"'limits.torque'.*none, clip"),
        (with_(payload={"true": {"mass": -1.0}}), r"'payload.true.mass'.*>= 0"),
        (with_(payload={"true": {"mass": math.nan}}), r"'payload.true.mass'.*finite"),
        (with_(payload={"believed": {"com": [0, 0]}}), r"'payload.believed.com'.*3 numbers"),
        (with_(initial={"q": [0.1]}), r"'initial.q'.*list of 2 numbers"),
        (with_(trajectory={"type": "spiral"}), r"'trajectory'.*unknown type 'spiral'.*quintic"),
        (with_(trajectory={"type": "quintic", "target": [1, 2]}), r"'trajectory'.*duration"),
        (with_(controller={"name": "lqr"}), r"'controller.name'.*unknown controller 'lqr'.*pd"),
        (
            with_(controller={"name": "pd", "params": {"K_P": -5}}),
            r"'controller.params'.*K_P.*outside the allowed range",
        ),
        (
            with_(controller={"name": "pd", "params": {"Kp": 5}}),
            r"'controller.params'.*unknown parameter.*'Kp'.*valid: K_P, K_D",
        ),
        (with_(events=[{"t": 1.0, "push": [1, 2, 3]}]), r"'events\[0\].push'"),
        (with_(events={"t": 1.0}), r"'events'.*array of tables"),
        (with_(noise={"q_std": -0.1}), r"'noise.q_std'"),
    ],
)
def test_bad_input_names_the_field(data: dict, pattern: str) -> None:
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(data)


def test_malformed_toml_and_missing_file() -> None:
    with pytest.raises(ScenarioError, match="not valid TOML"):
        loads_scenario("robot = ")
    with pytest.raises(ScenarioError, match="no scenario file.*01_ur5_pd_gravity"):
        load_scenario("nope/none.toml")


def test_events_are_sorted_and_task_trajectory_starts_at_the_hand() -> None:
    sc = scenario_from_dict(
        with_(events=[{"t": 2.0, "push": 1.0}, {"t": 0.5, "payload_true": {"mass": 1.0}}])
    )
    assert [e.t for e in sc.events] == [0.5, 2.0]
    assert sc.events[1].push == (1.0, 1.0)
    sc = scenario_from_dict(
        with_(
            trajectory={"type": "cartesian_line", "target": [1.0, 0.0, 1.0], "duration": 1.0},
            controller={"name": "task_space_id"},
            initial={"q": [0.1, 0.2]},
        )
    )
    X0 = sc.trajectory(0.0)[0]
    assert X0 == pytest.approx([math.cos(0.1) + math.cos(0.3), 0.0, math.sin(0.1) + math.sin(0.3)])
