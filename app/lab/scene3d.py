"""The arm in 3-D: Pinocchio's visual model of the robot's URDF, drawn with viser.

The meshes come from ``pin.buildGeomFromUrdfString`` (coal reads STL and COLLADA through
assimp), the same URDF the plant and the controllers read, so the picture is the plant's
kinematics. Each joint is a viser frame nested in its parent's, holding its links' meshes; an
update sets only the moving joints' frame rotations (the "lean updater": one small message per
joint instead of a full forward-kinematics pass over every link).

An :class:`ArmView` draws one arm: the plant (colours from the URDF), the reference ghost
(translucent, at q_d) or a compared controller's arm (another colour). :class:`Trail` keeps the
end-effector path; :class:`PayloadMarks` draws the true payload (solid) and the believed one
(wire frame) at the flange, their size growing with the mass.
"""

from __future__ import annotations

import functools
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import trimesh
import viser
from viser._messages import SceneNodeUpdateMessage, SetOrientationMessage

from scenes.robots import build_robot

Color = tuple[int, int, int]


@dataclass(frozen=True)
class Part:
    """One visual mesh, its vertices in its parent joint's frame."""

    joint: int  # Pinocchio joint index (0: the fixed base)
    vertices: np.ndarray  # (N, 3) float32, m
    faces: np.ndarray  # (F, 3) uint32
    color: Color


@dataclass(frozen=True)
class ArmGeometry:
    """What the scene needs of a robot: joint tree, meshes, end-effector frame."""

    robot: str
    model: pin.Model  # payload-free kinematic model (for the display's forward kinematics)
    parents: tuple[int, ...]  # parent joint of each joint (index 0: universe)
    offsets: tuple[tuple[float, float, float], ...]  # joint placement translation, m
    prismatic: tuple[bool, ...]
    visual: tuple[Part, ...]
    collision: tuple[Part, ...]
    ee_joint: int
    ee_placement: pin.SE3  # ee frame in its joint's frame
    floor_z: float
    reach: float  # m, distance from the base to the farthest joint or the ee at home


def _mesh_of(geom: object) -> trimesh.Trimesh | None:
    """A triangle mesh of a coal geometry (mesh, cylinder, sphere, box, capsule)."""
    kind = type(geom).__name__
    if hasattr(geom, "num_tris"):
        V = np.array(geom.vertices(), dtype=np.float64)  # type: ignore[attr-defined]
        n = int(geom.num_tris)
        F = np.empty((n, 3), dtype=np.uint32)
        for i in range(n):
            t = geom.tri_indices(i)  # type: ignore[attr-defined]
            F[i] = (t[0], t[1], t[2])
        return trimesh.Trimesh(V, F, process=False)
    if kind == "Cylinder":
        return trimesh.creation.cylinder(radius=geom.radius, height=2 * geom.halfLength)  # type: ignore[attr-defined]
    if kind == "Capsule":
        return trimesh.creation.capsule(height=2 * geom.halfLength, radius=geom.radius)  # type: ignore[attr-defined]
    if kind == "Sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=geom.radius)  # type: ignore[attr-defined]
    if kind == "Box":
        return trimesh.creation.box(extents=2 * np.array(geom.halfSide))  # type: ignore[attr-defined]
    return None


def _parts(model: pin.Model, urdf: str, kind: pin.GeometryType) -> tuple[Part, ...]:
    gm = pin.buildGeomFromUrdfString(model, urdf, kind)
    out = []
    for go in gm.geometryObjects:
        mesh = _mesh_of(go.geometry)
        if mesh is None:
            continue
        M = go.placement
        V = np.asarray(mesh.vertices) * np.asarray(go.meshScale) @ M.rotation.T + M.translation
        rgb = np.clip(np.asarray(go.meshColor[:3]) * 255.0, 0, 255)
        out.append(
            Part(
                joint=int(go.parentJoint),
                vertices=V.astype(np.float32),
                faces=np.asarray(mesh.faces, dtype=np.uint32),
                color=(int(rgb[0]), int(rgb[1]), int(rgb[2])),
            )
        )
    return tuple(out)


_GEOMETRY_LOCK = threading.Lock()


def arm_geometry(robot: str) -> ArmGeometry:
    """The display geometry of a catalog robot, loaded once per process (~0.2 s): tabs that
    open the same robot at once ("follow me", a class starting a preset) wait for one load
    instead of each doing it (measured: 7 tabs loading in parallel held each tab's rebuild,
    and so its notice, for > 1 s)."""
    with _GEOMETRY_LOCK:
        return _arm_geometry(robot)


@functools.cache
def _arm_geometry(robot: str) -> ArmGeometry:
    r = build_robot(robot)
    model = pin.buildModelFromXML(r.urdf)
    data = model.createData()
    pin.forwardKinematics(model, data, r.q_home)
    fid = model.getFrameId(r.spec.ee_frame)
    pin.updateFramePlacements(model, data)
    base = data.oMi[0].translation
    pts = [data.oMi[i].translation for i in range(1, model.njoints)] + [data.oMf[fid].translation]
    reach = max(float(np.linalg.norm(p - base)) for p in pts)
    frame = model.frames[fid]
    return ArmGeometry(
        robot=robot,
        model=model,
        parents=tuple(int(p) for p in model.parents),
        offsets=tuple(
            tuple(float(x) for x in model.jointPlacements[i].translation)  # type: ignore[misc]
            for i in range(model.njoints)
        ),
        prismatic=tuple("P" in model.joints[i].shortname() for i in range(model.njoints)),
        visual=_parts(model, r.urdf, pin.GeometryType.VISUAL),
        collision=_parts(model, r.urdf, pin.GeometryType.COLLISION),
        ee_joint=int(frame.parentJoint),
        ee_placement=frame.placement.copy(),
        floor_z=r.spec.floor_z,
        reach=max(reach, 0.3),
    )


def wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = pin.Quaternion(R).coeffs()
    return np.array((w, x, y, z))


class JointRotations:
    """The joint frames' rotations (w, x, y, z) of a chain of one-dof joints, all at once from
    q: a revolute joint's frame turns by its angle about a fixed axis after its placement,
    quaternion p ⊗ (cos(θ/2), a sin(θ/2)); a prismatic joint's keeps its placement's. A handful
    of numpy operations for the whole arm instead of Pinocchio's frames joint by joint (the
    arm's update was 176 µs of CPU a frame for a UR5, the frame's largest part after the plots;
    static/docs/cluster.md). ``of(model)`` checks the rule against Pinocchio at random
    configurations and gives None for a model it does not fit (then the view asks Pinocchio)."""

    def __init__(self, model: pin.Model) -> None:
        n = model.njoints - 1
        self.idx = np.array([model.joints[i].idx_q for i in range(1, n + 1)])
        self.turns = np.array(["P" not in model.joints[i].shortname() for i in range(1, n + 1)])
        data = model.createData()
        q = pin.neutral(model)
        pin.forwardKinematics(model, data, q)
        place = [data.liMi[i].rotation.copy() for i in range(1, n + 1)]
        axes = np.zeros((n, 3))
        for k in range(n):
            if self.turns[k]:
                q1 = q.copy()
                q1[self.idx[k]] += 1.0  # one radian: the axis is the log of the turn
                pin.forwardKinematics(model, data, q1)
                axes[k] = pin.log3(place[k].T @ data.liMi[k + 1].rotation)
        p = np.array([wxyz(R) for R in place])
        pw, pv = p[:, 0], p[:, 1:]
        self.pw, self.pv = pw, pv
        self.pa = np.einsum("ij,ij->i", pv, axes)  # p_v · a
        self.B = pw[:, None] * axes + np.cross(pv, axes)  # p_w a + p_v × a

    @classmethod
    def of(cls, model: pin.Model) -> JointRotations | None:
        joints = [model.joints[i] for i in range(1, model.njoints)]
        if not joints or any(j.nq != 1 or j.nv != 1 for j in joints):
            return None
        rot = cls(model)
        data = model.createData()
        rng = np.random.default_rng(0)
        for _ in range(8):
            q = pin.randomConfiguration(
                model, -np.pi * np.ones(model.nq), np.pi * np.ones(model.nq)
            )
            q = np.clip(q + rng.normal(0.0, 0.1, model.nq), -4.0, 4.0)
            pin.forwardKinematics(model, data, q)
            for i, got in enumerate(rot(q), start=1):
                want = data.liMi[i].rotation
                if not np.allclose(pin.Quaternion(*got).matrix(), want, atol=1e-9):
                    return None
        return rot

    def __call__(self, q: np.ndarray) -> list[tuple[float, float, float, float]]:
        h = np.where(self.turns, 0.5 * np.asarray(q)[self.idx], 0.0)
        c, s = np.cos(h), np.sin(h)
        w = self.pw * c - self.pa * s
        v = self.B * s[:, None] + self.pv * c[:, None]
        return [(a, b, cc, d) for a, (b, cc, d) in zip(w.tolist(), v.tolist(), strict=True)]


class ArmView:
    """One drawn arm under ``root`` in a viser scene; ``update(q)`` moves it."""

    def __init__(
        self,
        scene: viser.SceneApi,
        geom: ArmGeometry,
        root: str,
        *,
        color: Color | None = None,
        opacity: float | None = None,
        collision: bool = False,
    ) -> None:
        self.geom = geom
        self.data = geom.model.createData()
        self._queue = scene._queue_scene_message
        self.root = scene.add_frame(root, show_axes=False)
        self.paths = [root]
        self.frames: list[viser.FrameHandle] = [self.root]
        for i in range(1, geom.model.njoints):
            path = f"{self.paths[geom.parents[i]]}/j{i}"
            self.paths.append(path)
            self.frames.append(scene.add_frame(path, show_axes=False, position=geom.offsets[i]))
        parts = geom.collision if collision else geom.visual
        for k, part in enumerate(parts):
            scene.add_mesh_simple(
                f"{self.paths[part.joint]}/m{k}",
                part.vertices,
                part.faces,
                color=color or part.color,
                opacity=opacity,
                cast_shadow=opacity is None,
                receive_shadow=opacity is None,
            )
        ee = geom.ee_placement
        self.ee_path = f"{self.paths[geom.ee_joint]}/ee"
        self.ee_frame = scene.add_frame(
            self.ee_path, show_axes=False, position=ee.translation, wxyz=wxyz(ee.rotation)
        )
        self.q: np.ndarray | None = None
        self._rot = JointRotations.of(geom.model)
        self._slides = [i for i in range(1, geom.model.njoints) if geom.prismatic[i]]

    def update(self, q: np.ndarray) -> None:
        """Set the joint frames for configuration q (only the moving joints' rotations; nothing
        is sent when q has not changed)."""
        if self.q is not None and np.array_equal(self.q, q):
            return
        m, d = self.geom.model, self.data
        pin.forwardKinematics(m, d, q)  # (the end effector's position reads it)
        queue = self._queue
        rot = self._rot
        if rot is not None:  # every joint's rotation at once, from q
            paths = self.paths
            for i, wxyz_i in enumerate(rot(q), start=1):
                queue(SetOrientationMessage(paths[i], wxyz_i))
            for i in self._slides:
                self.frames[i].position = d.liMi[i].translation
            self.q = np.array(q, dtype=float)
            return
        for i in range(1, m.njoints):
            M = d.liMi[i]
            x, y, z, w = pin.Quaternion(M.rotation).coeffs()
            # One SetOrientationMessage per joint, queued as the frame handle's setter would,
            # without its per-call validation (viser 1.1.1 internals; tests check the picture).
            queue(SetOrientationMessage(self.paths[i], (float(w), float(x), float(y), float(z))))
            if self.geom.prismatic[i]:
                self.frames[i].position = M.translation
        self.q = np.array(q, dtype=float)

    def ee_position(self) -> np.ndarray:
        """World position of the end effector for the last ``update`` (forward kinematics)."""
        d = self.data
        return (d.oMi[self.geom.ee_joint] * self.geom.ee_placement).translation.copy()

    @property
    def visible(self) -> bool:
        return bool(self.root.visible)

    @visible.setter
    def visible(self, v: bool) -> None:
        if self.root.visible != v:
            self.root.visible = v


class Trail:
    """The last ``n`` positions of a point, drawn as line segments.

    Sent as the arm's joints are (see :meth:`ArmView.update`): the new segments are queued as
    one scene-node update without viser's per-assignment validation (it copied and cast the
    whole array twice: 5 % of a 10-tab worker's time, py-spy, static/docs/cluster.md)."""

    def __init__(
        self, scene: viser.SceneApi, name: str, color: Color, n: int = 90, width: float = 0.008
    ):
        self.points: deque[np.ndarray] = deque(maxlen=n)
        self.handle = scene.add_line_segments(
            name, np.zeros((1, 2, 3), dtype=np.float32), color, thickness=width
        )
        self._queue = scene._queue_scene_message
        self.sent = 0  # updates sent
        self._dirty = False  # points added since the last update sent

    def add(self, p: np.ndarray, send: bool = True) -> None:
        """Append a point (unless it is the last one again); draw the trail now only when
        ``send`` and it changed since it was last drawn (the display thins updates)."""
        if not self.points or float(np.sum((self.points[-1] - p) ** 2)) >= 1e-10:
            self.points.append(np.asarray(p, dtype=np.float32))
            self._dirty = True
        if send and self._dirty and len(self.points) >= 2:
            P = np.array(self.points, dtype=np.float32)
            self._send(np.stack([P[:-1], P[1:]], axis=1))
            self._dirty = False

    def _send(self, segments: np.ndarray) -> None:
        impl = self.handle._impl  # viser 1.1.1 internals (pinned), as ArmView.update
        if impl.removed:
            return
        impl.props.points = segments  # a fresh array: nothing else holds it
        self._queue(SceneNodeUpdateMessage(impl.name, {"points": segments}))
        self.sent += 1

    def clear(self) -> None:
        self.points.clear()
        self._dirty = False
        self.handle.points = np.zeros((1, 2, 3), dtype=np.float32)


def payload_radius(mass: float) -> float:
    """Radius of the drawn payload sphere, m: grows with the cube root of the mass."""
    return 0.02 + 0.04 * float(mass) ** (1.0 / 3.0)


class PayloadMarks:
    """True payload (solid) and believed payload (wire frame) at the end-effector frame."""

    def __init__(self, scene: viser.SceneApi, ee_path: str):
        self.scene = scene
        self.ee_path = ee_path
        self.shown: dict[str, tuple[float, tuple[float, ...]]] = {}

    def set(self, which: str, mass: float, com: tuple[float, ...]) -> None:
        key = (round(float(mass), 4), tuple(round(float(c), 4) for c in com))
        if self.shown.get(which) == key:
            return
        self.shown[which] = key
        name = f"{self.ee_path}/payload_{which}"
        if mass <= 0.0:
            self.scene.remove_by_name(name)
            return
        solid = which == "true"
        x, y, z = (float(c) for c in com)
        self.scene.add_icosphere(
            name,
            radius=payload_radius(mass),
            color=(80, 80, 80) if solid else (86, 180, 233),
            wireframe=not solid,
            position=(x, y, z),
            subdivisions=2,
        )
