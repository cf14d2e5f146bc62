"""Interaction scenes: a robot plus what it touches, and the sensor that measures the force.

Two scenes (registered in :mod:`scenes.robots` as ``SCENES``, next to the arm catalog):

* ``two_mass`` — the textbook's 1-D robot with one structural resonance: joints x1 (the
  actuated mass) and x2 (the end mass), a spring k = 100 N/m with a damper b3 = 1 N·s/m
  between them (a MuJoCo fixed tendon on x1 − x2), dampers b1, b2 to ground (the joints'
  ``physics.damping``), and the environment: a spring k_e (+ damper b_e) from the end mass to
  ground, a second fixed tendon on x2 with rest length ``position``. ``environment.stiffness
  = 0`` is the robot in isolation.
* ``ur5_wall`` — the UR5 with a 2 cm ball on its flange and a flat wall (a slab whose face is
  horizontal) below the tool; the ball and the wall are the only geoms that collide. The
  wall's softness is MuJoCo's contact time constant ``environment.timeconst`` (small: rigid).

**The force sensor** (``Robot.sense``, called by the simulation every control step) returns
the wrench the environment applies to the robot at its end-effector frame, world axes, moment
about the frame origin, ``[F_x, F_y, F_z, M_x, M_y, M_z]``; the controller finds it in
``State.force``. How each scene measures it:

* two_mass: the environment tendon's force, −k_e(x2 − position) − b_e ẋ2, read from MuJoCo's
  tendon length and velocity (the same spring MuJoCo applies in ``qfrc_passive``);
* wall (:mod:`scenes.wall`): ``mujoco.mj_contactForce`` of every ball–wall contact, turned
  from the contact frame into world axes (the contact normal points from geom1 to geom2; the
  force acts on geom2), summed, with the moment of each force about the flange origin.

Both also report scene signals for the trace: ``contact_force`` (N, the push along the contact
normal, ≥ 0 for the wall) and ``penetration`` (m: spring compression x2 − position; for the
wall, how deep the ball sinks, from MuJoCo's contact distance).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import mujoco
import numpy as np

__all__ = [
    "ENVIRONMENT_FIELDS",
    "Environment",
    "InteractionError",
    "Scene",
    "Sensor",
    "SpringEnvironment",
    "environment_values",
    "object_id",
    "scene_specs",
]

Sensor = Callable[[mujoco.MjData], tuple[np.ndarray, dict[str, float]]]


class InteractionError(ValueError):
    """An environment setting that does not exist for this scene or is out of range."""


@dataclass(frozen=True)
class Environment:
    """What the robot touches. None: the scene's default (see the scene's ``defaults``)."""

    stiffness: float | None = None  # N/m: the environment spring (two_mass: 0 = in isolation)
    damping: float | None = None  # N·s/m, the damper in parallel with it
    position: float | None = None  # m, where the two_mass environment spring is relaxed (x2)


ENVIRONMENT_FIELDS = tuple(f.name for f in fields(Environment))


def environment_values(env: Environment | Mapping[str, Any] | None) -> dict[str, Any]:
    """Plain {field: value} of an Environment, a mapping or None (empty)."""
    if env is None:
        return {}
    if isinstance(env, Mapping):
        return dict(env)
    return {k: getattr(env, k) for k in ENVIRONMENT_FIELDS}


class Scene:
    """Shared plumbing: which environment fields apply, validation, defaults."""

    kind: str = ""
    defaults = Environment()
    limits: dict[str, tuple[float, float]] = {}  # allowed range of each field that applies
    port_direction: tuple[float, float, float] = (0.0, 0.0, 1.0)  # world axis of the contact

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(k for k in ENVIRONMENT_FIELDS if getattr(self.defaults, k) is not None)

    def resolve(self, env: Environment | Mapping[str, Any] | None) -> Environment:
        """The scene's defaults overridden by the given values; errors name the field."""
        changes = {}
        for k, v in environment_values(env).items():
            if v is None:
                continue
            if k not in self.fields:
                raise InteractionError(
                    f"environment.{k} does not apply to a {self.kind} scene; "
                    f"it has: {', '.join(self.fields)}"
                )
            lo, hi = self.limits[k]
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise InteractionError(
                    f"environment.{k}: expected a number in [{lo:g}, {hi:g}], got {v!r}"
                )
            changes[k] = float(v)
        return replace(self.defaults, **changes)

    def edit_urdf(self, robot: ET.Element, ee_frame: str) -> None:
        """Add pictures (visual geometry) of the environment to the URDF both engines read."""

    def edit_spec(self, spec: mujoco.MjSpec, ee_frame: str) -> None:
        """Add what MuJoCo simulates but the rigid-body model does not know (before compile)."""

    def configure(self, m: mujoco.MjModel, env: Environment) -> None:
        """Write the (resolved) environment into run-time fields of the compiled model."""

    def detach(self, m: mujoco.MjModel) -> None:
        """Take the environment out of a (copied) model: the robot alone, for its port."""

    def sensor(self, m: mujoco.MjModel, ee_frame: str) -> Sensor:
        raise NotImplementedError


def object_id(m: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(m, kind, name)
    if i < 0:
        raise InteractionError(f"the scene's MuJoCo model has no {kind.name[6:].lower()} {name!r}")
    return int(i)


# --------------------------------------------------------------------------- two masses


@dataclass(frozen=True)
class SpringEnvironment(Scene):
    """The two-mass chain's inner spring k ∥ b3 and an environment spring k_e ∥ b_e on x2."""

    k: float = 100.0  # N/m, spring between the masses
    b3: float = 1.0  # N·s/m, damper across that spring
    kind = "spring"
    defaults = Environment(stiffness=0.0, damping=0.0, position=0.0)
    limits = {"stiffness": (0.0, 1e7), "damping": (0.0, 1e5), "position": (-10.0, 10.0)}
    port_direction = (1.0, 0.0, 0.0)

    def edit_spec(self, spec: mujoco.MjSpec, ee_frame: str) -> None:
        inner = spec.add_tendon(name="inner_spring", stiffness=[self.k, 0, 0])
        inner.damping = [self.b3, 0, 0]
        inner.springlength = [0.0, 0.0]  # length x1 − x2: relaxed when both sit at rest
        inner.wrap_joint("x1", 1.0)
        inner.wrap_joint("x2", -1.0)
        env = spec.add_tendon(name="environment")
        env.springlength = [0.0, 0.0]
        env.wrap_joint("x2", 1.0)

    def configure(self, m: mujoco.MjModel, env: Environment) -> None:
        t = object_id(m, mujoco.mjtObj.mjOBJ_TENDON, "environment")
        m.tendon_stiffness[t] = env.stiffness
        m.tendon_damping[t] = env.damping
        m.tendon_lengthspring[t] = (env.position, env.position)

    def detach(self, m: mujoco.MjModel) -> None:
        t = object_id(m, mujoco.mjtObj.mjOBJ_TENDON, "environment")
        m.tendon_stiffness[t] = m.tendon_damping[t] = 0.0

    def sensor(self, m: mujoco.MjModel, ee_frame: str) -> Sensor:
        t = object_id(m, mujoco.mjtObj.mjOBJ_TENDON, "environment")
        j = object_id(m, mujoco.mjtObj.mjOBJ_JOINT, "x2")
        qa, va = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])

        def sense(d: mujoco.MjData) -> tuple[np.ndarray, dict[str, float]]:
            # the tendon's length is x2 (coefficient 1), read from the current state (MuJoCo's
            # ten_length is computed at the start of the last physics step: 1 step old)
            x = float(d.qpos[qa]) - float(m.tendon_lengthspring[t, 0])
            f = -float(m.tendon_stiffness[t]) * x - float(m.tendon_damping[t]) * float(d.qvel[va])
            w = np.zeros(6)
            w[0] = f  # along +x on the end mass; the line of action passes through the frame
            return w, {"contact_force": -f, "penetration": x}

        return sense


# --------------------------------------------------------------------------- the specs


def scene_specs(spec_cls: type) -> list[Any]:
    """The interaction scenes as robot-catalog entries (``spec_cls`` is robots.RobotSpec)."""
    from scenes.wall import Wall  # (scenes.wall builds on this module)

    return [
        spec_cls(
            name="two_mass",
            title="Two masses and a spring (1-D)",
            description="Actuated mass, spring, end mass, environment spring: the text's "
            "coupled-stability example.",
            urdf="assets/two_mass.urdf",
            ee_frame="ee",
            q_home=(0.0, 0.0),
            effort_limit=(1000.0, 1000.0),
            interaction=SpringEnvironment(),
        ),
        spec_cls(
            name="ur5_wall",
            title="UR5 and a wall",
            description="The UR5 with a ball on its flange above a flat wall 3 cm below the "
            "tool: contact through MuJoCo.",
            urdf="ur_description/urdf/ur5_robot.urdf",
            ee_frame="tool0",
            q_home=(0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
            interaction=Wall(surface_z=0.2, center=(0.61, 0.11)),
        ),
    ]
