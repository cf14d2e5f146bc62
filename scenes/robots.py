"""Robot catalog: one URDF → the MuJoCo plant and the matching Pinocchio models.

Both engines read the *same* URDF text, so the plant (MuJoCo, with the true payload) and
the controller's model (Pinocchio, with the believed payload) agree to round-off when they
are told the same thing: M and C q̇ + g to ~1e-14 (tests/test_robots.py).

The plant is pure rigid-body dynamics: a ``<motor>`` per arm joint (gear 1, no ctrl
limit: the simulation applies effort limits itself), joint limits off, arm geoms that
collide with nothing, and the payload a MuJoCo body of its own on the end-effector body
(``compiler.fusestatic = False``), editable at run time without a recompile.

Parsing a URDF and compiling the MuJoCo model take ~10–30 ms, so both are done once per
robot name and cached; :func:`build_robot` copies the compiled model and sets the options
(armature, damping, friction, gravity, timestep, integrator, payload), all of which are
run-time fields of ``mjModel``.
"""

from __future__ import annotations

import copy
import functools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin

from controllers.model import Payload, RobotModel
from scenes import interaction

__all__ = [
    "INTEGRATORS",
    "ROBOTS",
    "FLEXIBLE",
    "SCENES",
    "BuildError",
    "Robot",
    "RobotSpec",
    "UnknownIntegratorError",
    "UnknownRobotError",
    "build_robot",
    "flexible_names",
    "get_robot_spec",
    "robot_names",
    "scene_names",
]

ASSETS = Path(__file__).resolve().parent / "assets"
GRAVITY = 9.81  # m/s², along −z, the same in MuJoCo and Pinocchio

INTEGRATORS: dict[str, mujoco.mjtIntegrator] = {
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}


class UnknownRobotError(ValueError):
    """The robot name is not in the catalog; the message lists the names."""


class UnknownIntegratorError(ValueError):
    """The integrator name is not one MuJoCo offers here; the message lists them."""


class BuildError(ValueError):
    """A build option has the wrong shape or value; the message says what is expected."""


@dataclass(frozen=True)
class RobotSpec:
    """One catalog entry: where the URDF is and what the lab needs to know about it."""

    name: str
    title: str
    description: str  # one line
    urdf: (
        str  # "assets/<file>" (shipped here) or "<package folder>/urdf/<file>" (example-robot-data)
    )
    ee_frame: str  # URDF link whose frame is the end effector (payloads attach there)
    q_home: tuple[float, ...]  # rad, a non-singular configuration to start from
    # N·m per joint; None = the URDF's effort limits (used only when the URDF has none or 0)
    effort_limit: tuple[float, ...] | None = None
    fixed_joints: tuple[str, ...] = ()  # URDF joints rewritten to "fixed" (e.g. fingers)
    # (parent link, xyz) of an ee link to add to the URDF, for files without a tip frame
    add_ee_link: tuple[str, tuple[float, float, float]] | None = None
    floor_z: float = 0.0  # m, height of the floor plane (below the reach of hanging arms)
    # an interaction scene (scenes/interaction/: springs, walls, the force sensor); None: an arm
    interaction: Any = None
    # a flexible-joint arm (law 14): (spring stiffness K in N·m/rad, rotor inertia J in kg m²),
    # the same for every joint; None: rigid joints
    flexible: tuple[float, float] | None = None


ROBOTS: dict[str, RobotSpec] = {
    spec.name: spec
    for spec in (
        RobotSpec(
            name="planar2",
            title="Planar two-link arm",
            description="The textbook elbow arm: two 1 m, 1 kg rods in a vertical plane.",
            urdf="assets/planar2.urdf",
            ee_frame="ee",
            q_home=(0.3, 0.6),
            floor_z=-2.2,
        ),
        RobotSpec(
            name="pendulum",
            title="Pendulum",
            description="One 1 m, 1 kg rod about a horizontal axis: the one-joint case.",
            urdf="assets/pendulum.urdf",
            ee_frame="ee",
            q_home=(0.3,),
            floor_z=-1.2,
        ),
        RobotSpec(
            name="double_pendulum",
            title="Double pendulum",
            description="example-robot-data's small two-link pendulum (0.27 kg + 0.33 kg).",
            urdf="double_pendulum_description/urdf/double_pendulum.urdf",
            ee_frame="ee",
            q_home=(0.3, 0.6),
            # The URDF says effort="0": 5 N·m is ~6x the largest gravity torque (~0.8 N·m).
            effort_limit=(5.0, 5.0),
            # No tip frame in the file: link 2's mesh reaches z ≈ 0.22 m, its com is at 0.1 m.
            add_ee_link=("link2", (0.0, 0.0, 0.2)),
            floor_z=-0.5,
        ),
        RobotSpec(
            name="ur5",
            title="UR5",
            description="Universal Robots UR5: six-joint industrial arm, 0.85 m reach.",
            urdf="ur_description/urdf/ur5_robot.urdf",
            ee_frame="tool0",
            q_home=(0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
        ),
        RobotSpec(
            name="panda",
            title="Franka Panda",
            description="Franka Emika Panda: seven-joint redundant arm, fingers held fixed.",
            urdf="panda_description/urdf/panda.urdf",
            ee_frame="panda_hand_tcp",
            q_home=(0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4),
            fixed_joints=("panda_finger_joint1", "panda_finger_joint2"),
        ),
        RobotSpec(
            name="rp_arm",
            title="RP arm (revolute + prismatic)",
            description="A 1 m rail turned at the shoulder, a 1 kg block sliding along it.",
            urdf="assets/rp_arm.urdf",
            ee_frame="ee",
            q_home=(0.3, 0.8),
            floor_z=-1.8,
        ),
        RobotSpec(
            name="slider",
            title="Single mass on a rail",
            description="A 10 kg block on one prismatic joint: the single-mass PI example.",
            urdf="assets/slider.urdf",
            ee_frame="ee",
            q_home=(0.0,),
            floor_z=-0.3,
        ),
    )
}


# Interaction scenes: a robot plus what it touches and a force sensor (scenes/interaction/).
# Kept apart from ROBOTS, the rigid-body arms whose properties tests/test_robots.py certifies.
SCENES: dict[str, RobotSpec] = {s.name: s for s in interaction.scene_specs(RobotSpec)}


# Flexible-joint arms (control-laws.md law 14): each joint is a motor hinge (rotor inertia J,
# driven by the actuator) and, on the same axis, a link hinge with a spring K. The plant has
# 2 nv dofs, the controller sees nv link angles and nv motor angles (State.q, State.q_motor).
# Kept apart from ROBOTS, whose rigid-body properties tests/test_robots.py certifies.
FLEXIBLE: dict[str, RobotSpec] = {
    spec.name: spec
    for spec in (
        RobotSpec(
            name="planar2_flexible",
            title="Planar two-link arm, flexible joints",
            description="planar2 with a spring (100 N·m/rad) between each motor and its link.",
            urdf="assets/planar2.urdf",
            ee_frame="ee",
            q_home=(0.3, 0.6),
            floor_z=-2.2,
            flexible=(100.0, 0.1),
        ),
    )
}


def flexible_names() -> list[str]:
    """The flexible-joint arms' names (they work wherever a robot name does)."""
    return list(FLEXIBLE)


def robot_names() -> list[str]:
    """The catalog's robot names, in catalog order."""
    return list(ROBOTS)


def scene_names() -> list[str]:
    """The interaction scenes' names (they work wherever a robot name does)."""
    return list(SCENES)


def get_robot_spec(name: str) -> RobotSpec:
    """The catalog entry ``name`` (an arm, an interaction scene or a flexible-joint arm)."""
    try:
        for table in (ROBOTS, SCENES):
            if name in table:
                return table[name]
        return FLEXIBLE[name]
    except (KeyError, TypeError):
        raise UnknownRobotError(
            f"unknown robot {name!r}; the catalog has: {', '.join(ROBOTS)}; "
            f"interaction scenes: {', '.join(SCENES)}; flexible joints: {', '.join(FLEXIBLE)}"
        ) from None


# --- URDF ----------------------------------------------------------------------------


@functools.cache
def _erd_robots_dir() -> Path:
    """The installed example-robot-data ``share/example-robot-data/robots`` folder."""
    import example_robot_data

    return Path(example_robot_data.getModelPath("ur_description")).resolve()


def _urdf_text(spec: RobotSpec) -> str:
    """The URDF the engines read: package:// URIs resolved, the spec's edits applied.

    Rewritten through ElementTree (comments and the XML declaration are dropped).
    """
    if spec.urdf.startswith("assets/"):
        text = (ASSETS / spec.urdf.removeprefix("assets/")).read_text()
    else:
        root = _erd_robots_dir()
        text = (root / spec.urdf).read_text()
        text = text.replace("package://example-robot-data/robots/", f"{root}/")
    if "package://" in text:
        raise BuildError(f"{spec.urdf}: a package:// URI is left that MuJoCo cannot read")
    robot = ET.fromstring(text)
    joints = {j.get("name"): j for j in robot.iter("joint") if j.get("type")}
    for joint in joints.values():
        # lower == upper (e.g. the double pendulum's 0, 0) means "no limits" in these files;
        # write ±2π so that MuJoCo does not warn and Pinocchio samples a sensible range.
        limit = joint.find("limit")
        if joint.get("type") == "revolute" and limit is not None:
            if float(limit.get("lower", 0)) == float(limit.get("upper", 0)):
                limit.set("lower", repr(-2 * math.pi))
                limit.set("upper", repr(2 * math.pi))
    for name in spec.fixed_joints:
        joint = joints[name]
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller"):
            for child in joint.findall(tag):
                joint.remove(child)
    if spec.add_ee_link:
        parent, xyz = spec.add_ee_link
        ET.SubElement(robot, "link", name=spec.ee_frame)
        joint = ET.SubElement(robot, "joint", name=f"{spec.ee_frame}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=spec.ee_frame)
        ET.SubElement(joint, "origin", xyz=" ".join(map(str, xyz)), rpy="0 0 0")
    if spec.interaction is not None:
        spec.interaction.edit_urdf(robot, spec.ee_frame)
    return ET.tostring(robot, encoding="unicode")


@dataclass(frozen=True)
class _Base:
    """What is parsed and compiled once per robot name (never modified afterwards)."""

    urdf: str
    pin_model: pin.Model  # payload-free, armature 0, gravity on
    mj_model: mujoco.MjModel  # payload body of mass 0, armature/damping/friction 0
    joint_names: tuple[str, ...]
    dof_of_joint: tuple[int, ...]  # MuJoCo dof address of each Pinocchio joint
    payload_body: int
    effort_limit: np.ndarray
    motor_dofs: tuple[int, ...] = ()  # flexible joints: MuJoCo dof of each joint's motor hinge


@functools.cache
def _base(name: str) -> _Base:
    spec = get_robot_spec(name)
    urdf = _urdf_text(spec)
    model = pin.buildModelFromXML(urdf)
    if model.nq != model.nv:
        raise BuildError(f"{name}: only revolute/prismatic arms are supported (nq != nv)")
    joint_names = tuple(model.names[1:])
    if len(spec.q_home) != model.nv:
        raise BuildError(f"{name}: q_home must have {model.nv} entries, found {len(spec.q_home)}")
    if not model.existFrame(spec.ee_frame):
        raise BuildError(f"{name}: ee frame {spec.ee_frame!r} is not in the URDF")

    effort = np.array(model.effortLimit, dtype=float)
    if spec.effort_limit is not None:
        effort = np.array(spec.effort_limit, dtype=float)
    if effort.shape != (model.nv,) or np.any(effort <= 0.0):
        raise BuildError(f"{name}: effort limits must be > 0 for each joint, found {effort}")

    mj_spec = mujoco.MjSpec.from_string(urdf)
    mj_spec.compiler.fusestatic = False  # keep fixed links (and the payload) as bodies
    mj_spec.compiler.discardvisual = False  # else the non-colliding geoms below are dropped
    # Inertia only from the URDF's <inertial> tags, as Pinocchio reads them.
    mj_spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    for joint in mj_spec.joints:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.armature = joint.frictionloss = 0.0
        joint.damping = np.zeros(3)  # MuJoCo 4: [linear, quadratic, cubic] coefficients
    for geom in mj_spec.geoms:
        geom.contype = geom.conaffinity = 0
    motor_of = {j: j for j in joint_names}  # the joint each actuator drives
    if spec.flexible is not None:  # a motor hinge on the link hinge's axis; the link one springs
        stiffness, rotor = spec.flexible
        for joint_name in joint_names:
            link = mj_spec.joint(joint_name)
            link.stiffness = np.array([stiffness, 0.0, 0.0])  # MuJoCo 4: linear coefficient
            motor_of[joint_name] = f"{joint_name}_motor"
            link.parent.add_joint(
                name=motor_of[joint_name],
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=link.axis,
                pos=link.pos,
                armature=rotor,  # set again by build_robot; here it keeps M regular
                limited=mujoco.mjtLimited.mjLIMITED_FALSE,
                actfrclimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            )
    for joint_name in joint_names:
        mj_spec.add_actuator(
            name=joint_name,
            target=motor_of[joint_name],
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
            forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )  # defaults: gear 1, gain 1, no bias: a motor
    ee_body = mj_spec.body(spec.ee_frame)
    if ee_body is None:
        raise BuildError(f"{name}: MuJoCo made no body of the ee link {spec.ee_frame!r}")
    payload = ee_body.add_body(name="payload", explicitinertial=True, mass=0.0)
    payload.add_site(name="payload_frame", size=[0.01, 0.01, 0.01])
    world = mj_spec.worldbody
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        pos=[0.0, 0.0, spec.floor_z],
        rgba=[0.85, 0.85, 0.85, 1.0],
        contype=0,
        conaffinity=0,
    )
    world.add_light(name="key", pos=[1.0, -2.0, 4.0], dir=[-0.2, 0.4, -1.0])
    world.add_light(name="fill", pos=[-2.0, 2.0, 3.0], dir=[0.5, -0.5, -1.0], diffuse=[0.3] * 3)
    if spec.interaction is not None:
        spec.interaction.edit_spec(mj_spec, spec.ee_frame)
    mj_model = mj_spec.compile()
    payload_body = payload.id
    # The payload's com and orientation change at run time: let MuJoCo never assume the
    # inertial frame coincides with the body frame.
    mj_model.body_sameframe[payload_body] = 0

    if spec.flexible is not None:
        return _flexible_base(name, urdf, model, mj_model, joint_names, payload.id, effort)
    dof_of_joint = []
    for i, joint_name in enumerate(joint_names, start=1):
        jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
        if jid < 0:
            raise BuildError(f"{name}: joint {joint_name!r} is missing from the MuJoCo model")
        dof_of_joint.append(int(mj_model.jnt_dofadr[jid]))
        if dof_of_joint[-1] != model.idx_vs[i]:
            raise BuildError(
                f"{name}: MuJoCo's dof order differs from Pinocchio's v order at {joint_name!r}"
            )
    if mj_model.nv != model.nv or mj_model.nu != model.nv:
        raise BuildError(f"{name}: MuJoCo has nv={mj_model.nv}, Pinocchio nv={model.nv}")
    return _Base(urdf, model, mj_model, joint_names, tuple(dof_of_joint), payload_body, effort)


def _flexible_base(
    name: str,
    urdf: str,
    model: pin.Model,
    mj_model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    payload_body: int,
    effort: np.ndarray,
) -> _Base:
    """The dof map of a flexible-joint plant: per joint a link (spring) and a motor hinge."""
    links: list[int] = []
    motors: list[int] = []
    for joint_name in joint_names:
        for jname, out in ((joint_name, links), (f"{joint_name}_motor", motors)):
            jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, jname)
            if jid < 0:
                raise BuildError(f"{name}: joint {jname!r} is missing from the MuJoCo model")
            out.append(int(mj_model.jnt_dofadr[jid]))
    if mj_model.nv != 2 * model.nv or mj_model.nu != model.nv:
        raise BuildError(
            f"{name}: a flexible arm needs 2 MuJoCo dofs and 1 motor per joint, found "
            f"nv={mj_model.nv}, nu={mj_model.nu} for {model.nv} joints"
        )
    return _Base(
        urdf, model, mj_model, joint_names, tuple(links), payload_body, effort, tuple(motors)
    )


# --- the robot -------------------------------------------------------------------------


@dataclass
class Robot:
    """A built robot: the MuJoCo plant and the two Pinocchio models that go with it.

    ``truth`` has the plant's payload (the simulation evaluates V and the true η with it);
    ``nominal`` has the believed payload and ``link_mass_scale`` (the controller's M̂, Ĉ, ĝ).
    """

    spec: RobotSpec
    urdf: str  # the URDF text both engines read (package paths resolved, spec edits made)
    mj_model: mujoco.MjModel  # the plant
    truth: RobotModel  # Pinocchio, true payload
    nominal: RobotModel  # Pinocchio, believed payload (+ link_mass_scale)
    joint_names: list[str]
    nv: int
    effort_limit: np.ndarray  # (nv,) N·m
    q_home: np.ndarray  # (nv,) rad
    payload_body: int  # MuJoCo body id of the payload
    armature: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (nv,) kg m²
    damping: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (nv,) N·m·s/rad: B_damp
    friction: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (nv,) N·m (frictionloss)
    # interaction scenes only: the resolved environment, and the force sensor (see
    # scenes/interaction/): sense(d) -> (wrench on the ee (6,), scene signals)
    environment: interaction.Environment | None = None
    sense: interaction.Sensor | None = None
    # flexible-joint arms only: MuJoCo dofs of the link (spring) and motor hinges, and K (nv,)
    link_dofs: tuple[int, ...] = ()
    motor_dofs: tuple[int, ...] = ()
    stiffness: np.ndarray | None = None

    @property
    def flexible(self) -> bool:
        return bool(self.motor_dofs)

    def joint_state(
        self, qpos: np.ndarray, qvel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Flexible arm: (q, q̇) of the links and (q_motor, q̇_motor) from the plant's state.

        The link hinge turns relative to the motor hinge: link angle = motor + spring angle.
        """
        m, k = list(self.motor_dofs), list(self.link_dofs)
        q_m, dq_m = qpos[m], qvel[m]
        return q_m + qpos[k], dq_m + qvel[k], q_m, dq_m

    def plant_state(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flexible arm: the plant's (qpos, qvel) with links at (q, q̇) and the springs relaxed."""
        nq = self.mj_model.nq
        qpos, qvel = np.zeros(nq), np.zeros(nq)
        qpos[list(self.motor_dofs)] = q
        qvel[list(self.motor_dofs)] = dq
        return qpos, qvel

    def set_environment(self, **values: float) -> None:
        """Change the environment now (e.g. ``stiffness=100.0``); keeps the other fields."""
        scene = self.spec.interaction
        if scene is None:
            raise BuildError(
                f"{self.spec.name} has no environment; interaction scenes: {', '.join(SCENES)}"
            )
        env = scene.resolve({**interaction.environment_values(self.environment), **values})
        scene.configure(self.mj_model, env)
        self.environment = env

    def set_plant_payload(self, payload: Payload) -> None:
        """Change the plant's payload now (no recompile) and keep ``truth`` in step."""
        if not isinstance(payload, Payload):
            raise TypeError(f"payload must be a Payload, found {type(payload).__name__}")
        m, b = self.mj_model, self.payload_body
        delta = payload.mass - float(m.body_mass[b])
        m.body_mass[b] = payload.mass
        m.body_ipos[b] = payload.com
        m.body_iquat[b] = (1.0, 0.0, 0.0, 0.0)
        m.body_inertia[b] = payload.inertia
        while True:  # keep the subtree masses (com of subtrees) consistent
            m.body_subtreemass[b] += delta
            if b == 0:
                break
            b = int(m.body_parentid[b])
        self.truth = self.truth.with_payload(payload)

    def set_believed_payload(self, payload: Payload) -> None:
        """Rebuild ``nominal`` with another believed payload (same link_mass_scale)."""
        self.nominal = self.nominal.with_payload(payload)

    def set_link_mass_scale(self, scale: float) -> None:
        """Rebuild ``nominal`` with every link inertia scaled by ``scale`` (same believed
        payload); the plant and ``truth`` keep the URDF's links."""
        self.nominal = self.nominal.with_link_mass_scale(scale)


def _can_touch(m: mujoco.MjModel) -> bool:
    """Whether any contact can ever arise in ``m``: a geom that collides (contype or
    conaffinity set), an explicit contact pair, or a flex. The bare arms have none (their
    geoms are drawn, not collided); an interaction scene's wall and tool ball collide. With none,
    MuJoCo's collision pass finds nothing but still runs at every RK4 stage (≈ 2.5 µs of a
    13 µs UR5 step, measured), and disabling it leaves the trajectory identical bit for bit."""
    return bool(m.npair or m.nflex or np.any(m.geom_contype) or np.any(m.geom_conaffinity))


def _per_joint(name: str, value: float | Sequence[float] | np.ndarray, nv: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(nv, float(a))
    if a.shape != (nv,):
        raise BuildError(f"{name} must be a scalar or shape ({nv},), found shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise BuildError(f"{name} must be finite and >= 0 for each joint, found {a}")
    return a


def build_robot(
    name: str,
    *,
    payload_true: Payload = Payload(),  # noqa: B008 (frozen, immutable default)
    payload_believed: Payload = Payload(),  # noqa: B008
    armature: float | Sequence[float] | np.ndarray = 0.0,
    damping: float | Sequence[float] | np.ndarray = 0.0,
    friction: float | Sequence[float] | np.ndarray = 0.0,
    gravity: bool = True,
    timestep: float = 0.001,
    integrator: str = "RK4",
    link_mass_scale: float = 1.0,
    environment: interaction.Environment | dict[str, Any] | None = None,
) -> Robot:
    """Build a catalog robot: MuJoCo plant + Pinocchio truth and nominal models.

    armature (kg m²), damping (N·m·s/rad) and friction (N·m, MuJoCo ``frictionloss``) are a
    scalar or one value per joint; they are set on the MuJoCo joints, and the armature on
    both Pinocchio models too (it is part of M). The controller models ignore damping and
    friction. ``gravity`` switches g = 9.81 m/s² along −z in both engines. ``environment``
    (interaction scenes only) overrides the scene's default environment.
    """
    spec = get_robot_spec(name)
    if integrator not in INTEGRATORS:
        raise UnknownIntegratorError(
            f"unknown integrator {integrator!r}; choose one of: {', '.join(INTEGRATORS)}"
        )
    if not (isinstance(timestep, int | float) and math.isfinite(timestep) and timestep > 0):
        raise BuildError(f"timestep must be a finite number > 0 s, found {timestep!r}")
    base = _base(name)
    nv = base.pin_model.nv
    armature_v = _per_joint("armature", armature, nv)
    damping_v = _per_joint("damping", damping, nv)
    friction_v = _per_joint("friction", friction, nv)

    mj_model = copy.copy(base.mj_model)
    dofs = list(base.dof_of_joint)
    if spec.flexible is not None:  # the rotor inertia, damping and friction sit on the motors
        dofs = list(base.motor_dofs)
        armature_v = armature_v + spec.flexible[1]
    mj_model.dof_armature[dofs] = armature_v
    mj_model.dof_damping[dofs] = damping_v
    mj_model.dof_frictionloss[dofs] = friction_v
    mj_model.opt.timestep = timestep
    mj_model.opt.integrator = INTEGRATORS[integrator]
    mj_model.opt.gravity = (0.0, 0.0, -GRAVITY if gravity else 0.0)
    if not _can_touch(mj_model):  # nothing can collide: skip the collision pass
        mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT

    model = base.pin_model.copy()
    model.armature = armature_v.copy()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY if gravity else 0.0, 0, 0, 0]))
    truth = RobotModel(model, spec.ee_frame)
    robot = Robot(
        spec=spec,
        urdf=base.urdf,
        mj_model=mj_model,
        truth=truth,
        nominal=RobotModel(model, spec.ee_frame, payload_believed, link_mass_scale),
        joint_names=list(base.joint_names),
        nv=nv,
        effort_limit=base.effort_limit.copy(),
        q_home=np.array(spec.q_home, dtype=float),
        payload_body=base.payload_body,
        armature=armature_v,
        damping=damping_v,
        friction=friction_v,
    )
    if spec.flexible is not None:
        robot.link_dofs, robot.motor_dofs = base.dof_of_joint, base.motor_dofs
        robot.stiffness = np.full(nv, spec.flexible[0])
    robot.set_plant_payload(payload_true)
    scene = spec.interaction
    if scene is not None:
        try:
            robot.environment = scene.resolve(environment)
        except interaction.InteractionError as ex:
            raise BuildError(f"{name}: {ex}") from None
        scene.configure(mj_model, robot.environment)
        robot.sense = scene.sensor(mj_model, spec.ee_frame)
    elif any(v is not None for v in interaction.environment_values(environment).values()):
        raise BuildError(
            f"{name} has no environment to set; interaction scenes: {', '.join(SCENES)}"
        )
    return robot


@functools.cache
def joint_units(name: str) -> tuple[str, str]:
    """(joint error unit, joint effort unit) of a catalog robot: rad and N·m for revolute
    joints, m and N for prismatic ones (the two-mass scene), both when they are mixed."""
    model = build_robot(name).truth.model
    prismatic = ["P" in model.joints[i].shortname() for i in range(1, model.njoints)]
    if all(prismatic):
        return "m", "N"
    if any(prismatic):
        return "rad or m", "N·m or N"
    return "rad", "N·m"
