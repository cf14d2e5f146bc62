"""Experiments the lab opens: the scenario catalog, grouped, and a blank experiment per robot."""

from __future__ import annotations

import copy
import functools
from pathlib import Path
from typing import Any

from scenes.robots import ROBOTS, build_robot, get_robot_spec
from scenes.scenario import (
    ScenarioError,
    catalog_paths,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

# PD's default gains (K_D = 20 N·m·s/rad) are too stiff for the light links of these arms at
# 1 kHz (K_D T / M > 2 diverges): their blank experiment starts with computed torque.
BLANK_CONTROLLER = {"double_pendulum": "computed_torque", "panda": "computed_torque"}


def default_scenario_dict(robot: str) -> dict[str, Any]:
    """The blank experiment of a robot: PD + gravity compensation (computed torque for the light
    arms of BLANK_CONTROLLER), a quintic move of 0.4 rad per joint in 2 s, 20 s long."""
    spec = get_robot_spec(robot)
    target = [round(q + 0.4, 4) for q in spec.q_home]
    sc = scenario_from_dict(
        {
            "name": f"blank_{robot}",
            "title": f"{spec.title}: blank experiment",
            "group": "Blank",
            "robot": robot,
            "duration": 20.0,
            "trajectory": {"type": "quintic", "target": target, "duration": 2.0},
            "controller": {"name": BLANK_CONTROLLER.get(robot, "pd_gravity"), "params": {}},
        }
    )
    return scenario_to_dict(sc)


def _group_key(label: str) -> tuple[int, str]:
    """Sort "10. Sliding mode · ..." after "9. Multiple models · ...": by the group's number."""
    head = label.split(".", 1)[0]
    return (int(head) if head.isdigit() else 10**6, label)


@functools.lru_cache(maxsize=4)
def _presets(stamp: tuple[tuple[str, float], ...]) -> dict[str, dict[str, Any]]:
    found: list[tuple[str, dict[str, Any]]] = []
    for path, _ in stamp:
        try:
            sc = load_scenario(path)
        except (ScenarioError, ValueError):  # a broken catalog file must not break the lab
            continue
        found.append(
            (f"{sc.group or 'Catalog'} · {sc.title or Path(path).stem}", scenario_to_dict(sc))
        )
    out = dict(sorted(found, key=lambda kv: _group_key(kv[0])))
    for robot in ROBOTS:
        out[f"Blank · {get_robot_spec(robot).title}"] = default_scenario_dict(robot)
    return out


def presets() -> dict[str, dict[str, Any]]:
    """Menu label ("group · title") → scenario dict: the catalog sorted by group number, then a
    blank experiment per robot. Read again only when a catalog file changes."""
    stamp = tuple((str(p), p.stat().st_mtime) for p in catalog_paths())
    return copy.deepcopy(_presets(stamp))


def default_trajectory(space: str, robot: str) -> dict[str, Any]:
    """A reference of the given space for a robot (used when a controller needs the other one)."""
    if space == "task":
        return {
            "type": "cartesian_line",
            "target": _ee_home(robot, (0.1, 0.0, 0.1)),
            "duration": 2.0,
        }
    spec = get_robot_spec(robot)
    return {"type": "quintic", "target": [q + 0.4 for q in spec.q_home], "duration": 2.0}


def _ee_home(robot: str, offset: tuple[float, float, float]) -> list[float]:
    r = build_robot(robot)
    p, _ = r.truth.ee_pose(r.q_home)
    return [round(float(p[i] + offset[i]), 4) for i in range(3)]
