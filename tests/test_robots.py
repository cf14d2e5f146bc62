"""The catalog: MuJoCo plant against the Pinocchio model built from the same URDF (real MuJoCo)."""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from controllers.model import Payload
from scenes.robots import (
    INTEGRATORS,
    ROBOTS,
    BuildError,
    Robot,
    UnknownIntegratorError,
    UnknownRobotError,
    build_robot,
    get_robot_spec,
    robot_names,
)

PAYLOAD = Payload(mass=2.0, com=(0.05, -0.03, 0.08), inertia=(0.004, 0.006, 0.008))
OTHER = Payload(mass=0.7, com=(-0.02, 0.06, 0.03), inertia=(0.002, 0.001, 0.0025))
N_STATES = 20


def make(name: str, payload: Payload = PAYLOAD, **kwargs) -> Robot:
    nv = len(get_robot_spec(name).q_home)
    kwargs.setdefault("armature", np.linspace(0.02, 0.1, nv))
    return build_robot(name, payload_true=payload, payload_believed=payload, **kwargs)


def plant(
    robot: Robot, q: np.ndarray, dq: np.ndarray
) -> tuple[np.ndarray, np.ndarray, mujoco.MjData]:
    """MuJoCo's M (mj_fullM) and qfrc_bias (C q̇ + g) at (q, q̇)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    d.qvel[:] = dq
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M, d.qfrc_bias.copy(), d


def max_rel_error(robot: Robot, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    eM = eh = 0.0
    for _ in range(N_STATES):
        q = rng.uniform(-math.pi, math.pi, robot.nv)
        dq = rng.normal(scale=2.0, size=robot.nv)
        M, bias, _ = plant(robot, q, dq)
        M_pin, h_pin = robot.truth.M(q), robot.truth.h(q, dq)
        eM = max(eM, np.abs(M - M_pin).max() / np.abs(M_pin).max())
        # the slider has h ≡ 0 (no Coriolis, gravity across the rail): there, relative to the
        # torque of a unit acceleration, max|M|·1
        scale = max(np.abs(h_pin).max(), np.abs(M_pin).max() if not h_pin.any() else 0.0)
        eh = max(eh, np.abs(bias - h_pin).max() / scale)
    return eM, eh


# --- catalog --------------------------------------------------------------------------------


def test_catalog_names_and_specs() -> None:
    assert robot_names() == [
        "planar2",
        "pendulum",
        "double_pendulum",
        "ur5",
        "panda",
        "rp_arm",
        "slider",
    ]
    for name in robot_names():
        spec = get_robot_spec(name)
        assert spec is ROBOTS[name] and spec.name == name
        assert spec.title and spec.description and "\n" not in spec.description


def test_unknown_robot_lists_the_names() -> None:
    with pytest.raises(UnknownRobotError) as info:
        get_robot_spec("ur55")
    assert str(info.value) == (
        "unknown robot 'ur55'; the catalog has: planar2, pendulum, double_pendulum, ur5, panda, "
        "rp_arm, slider; "
        "interaction scenes: two_mass, ur5_wall; flexible joints: planar2_flexible"
    )
    with pytest.raises(UnknownRobotError, match="the catalog has: planar2"):
        build_robot("nope")


def test_bad_integrator_lists_the_names() -> None:
    with pytest.raises(UnknownIntegratorError) as info:
        build_robot("planar2", integrator="rk4")
    assert str(info.value) == (
        "unknown integrator 'rk4'; choose one of: RK4, Euler, implicitfast, implicit"
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"armature": [0.1, 0.2, 0.3]}, r"armature must be a scalar or shape \(2,\), found shape"),
        ({"damping": -1.0}, "damping must be finite and >= 0 for each joint"),
        ({"friction": math.nan}, "friction must be finite and >= 0"),
        ({"timestep": 0.0}, "timestep must be a finite number > 0 s, found 0.0"),
    ],
)
def test_bad_build_options(kwargs: dict, message: str) -> None:
    with pytest.raises(BuildError, match=message):
        build_robot("planar2", **kwargs)


@pytest.mark.parametrize("name", robot_names())
def test_robot_fields(name: str) -> None:
    robot = build_robot(name, damping=0.3, friction=0.05, armature=0.01, timestep=0.002)
    spec, m = robot.spec, robot.mj_model
    assert robot.nv == m.nv == m.nu == len(robot.joint_names) == robot.truth.nv
    assert robot.q_home.shape == robot.effort_limit.shape == (robot.nv,)
    assert np.all(robot.effort_limit > 0)
    # effort limits come from the URDF unless the spec documents its own
    urdf = ET.fromstring(robot.urdf)
    efforts = {
        j.get("name"): j.find("limit").get("effort")  # type: ignore[union-attr]
        for j in urdf.iter("joint")
        if j.get("type") in ("revolute", "prismatic")
    }
    for name_j, limit in zip(robot.joint_names, robot.effort_limit, strict=True):
        if spec.effort_limit is None:
            assert float(efforts[name_j] or "nan") == limit
    # MuJoCo dof order is Pinocchio's v order, with a motor per joint in the same order
    for i, joint in enumerate(robot.joint_names):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
        assert m.jnt_dofadr[jid] == robot.truth.model.idx_vs[i + 1] == i
        assert m.actuator_trnid[i, 0] == jid
    assert np.all(m.actuator_gear[:, 0] == 1.0)
    assert not m.actuator_ctrllimited.any() and not m.actuator_forcelimited.any()
    assert not m.jnt_limited.any() and not m.jnt_actfrclimited.any()
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()  # pure rigid-body dynamics
    assert m.body(robot.payload_body).name == "payload"
    assert m.body_parentid[robot.payload_body] == m.body(spec.ee_frame).id
    assert np.all(m.dof_damping == 0.3) and np.all(m.dof_frictionloss == 0.05)
    assert np.all(m.dof_armature == 0.01) and np.all(robot.truth.model.armature == 0.01)
    assert np.all(robot.nominal.model.armature == 0.01)
    assert m.opt.timestep == 0.002 and m.opt.integrator == INTEGRATORS["RK4"]
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0 and m.nlight >= 1
    assert "package://" not in robot.urdf


@pytest.mark.parametrize("name", robot_names())
def test_q_home_is_not_singular(name: str) -> None:
    robot = build_robot(name)
    J = robot.truth.J(robot.q_home)
    J = J if robot.nv >= 6 else J[:3]  # planar arms: the position rows
    sigma = np.linalg.svd(J, compute_uv=False)
    assert sigma.min() > 0.05 * sigma.max()  # measured ≥ 0.09 for every catalog robot


def test_panda_fingers_are_fixed() -> None:
    robot = build_robot("panda")
    assert robot.nv == 7 and all("finger" not in j for j in robot.joint_names)
    # the fingers' mass is carried by joint 7
    assert robot.truth.theta[-10] > 0.73 + 0.015 + 0.015 - 1e-12


def test_build_is_fast_once_cached() -> None:
    for name in robot_names():
        build_robot(name)  # parse and compile once per name (cached)
    t0 = time.perf_counter()
    for name in robot_names():
        build_robot(name, payload_true=PAYLOAD, armature=0.05)
    assert (time.perf_counter() - t0) / len(ROBOTS) < 0.05  # measured ~0.5-2 ms each


def test_integrators_and_gravity() -> None:
    for name, value in INTEGRATORS.items():
        assert build_robot("pendulum", integrator=name).mj_model.opt.integrator == value
    robot = make("planar2", gravity=False)
    q, dq = np.array([0.4, -0.9]), np.array([1.0, -2.0])
    _, bias, _ = plant(robot, q, dq)
    assert np.array_equal(robot.truth.g(q), np.zeros(2)) and np.all(robot.nominal.g(q) == 0)
    assert np.allclose(bias, robot.truth.C(q, dq) @ dq, rtol=1e-12, atol=1e-14)


def test_the_collision_pass_is_skipped_only_where_nothing_can_collide() -> None:
    contact = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    for name in robot_names():
        m = build_robot(name).mj_model
        can_touch = bool(m.npair or m.nflex or m.geom_contype.any() or m.geom_conaffinity.any())
        assert bool(m.opt.disableflags & contact) == (not can_touch), name
    assert build_robot("ur5").mj_model.opt.disableflags & contact  # the bare arm: drawn only
    assert not build_robot("ur5_wall").mj_model.opt.disableflags & contact  # the wall collides
    # the skipped pass changes nothing: the same torques give the same motion, bit for bit
    # (friction on, so MuJoCo's constraint solver has rows to solve)
    m = build_robot("ur5", friction=0.5, damping=0.1).mj_model
    assert m.opt.disableflags & contact
    runs = []
    for flags in (m.opt.disableflags, m.opt.disableflags & ~contact):
        m.opt.disableflags = flags
        d = mujoco.MjData(m)
        rng = np.random.default_rng(3)
        for _ in range(1500):
            d.ctrl[:] = rng.normal(size=m.nu) * 30.0
            mujoco.mj_step(m, d)
        runs.append((d.qpos.copy(), d.qvel.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


# --- MuJoCo plant == Pinocchio truth ----------------------------------------------------------


@pytest.mark.parametrize("name", robot_names())
def test_plant_matches_truth_model(name: str) -> None:
    robot = make(name)
    eM, eh = max_rel_error(robot)
    assert eM < 1e-9 and eh < 1e-9, f"{name}: M {eM:.1e}, Cq̇+g {eh:.1e}"
    assert np.array_equal(robot.truth.theta, robot.nominal.theta)
    # change the plant's payload at run time: MuJoCo and truth follow, nominal does not
    robot.set_plant_payload(OTHER)
    assert robot.truth.payload == OTHER and robot.nominal.payload == PAYLOAD
    eM, eh = max_rel_error(robot, seed=1)
    assert eM < 1e-9 and eh < 1e-9, f"{name} after set_plant_payload: M {eM:.1e}, h {eh:.1e}"
    robot.set_plant_payload(Payload())
    eM, eh = max_rel_error(robot, seed=2)
    assert eM < 1e-9 and eh < 1e-9
    m = robot.mj_model
    assert math.isclose(m.body_subtreemass[0], float(np.sum(m.body_mass)), rel_tol=1e-12)


def test_payload_mismatch_shows_and_set_believed_payload_fixes_it() -> None:
    robot = build_robot("ur5", payload_true=PAYLOAD)
    q = robot.q_home
    assert np.abs(robot.truth.g(q) - robot.nominal.g(q)).max() > 1.0  # 2 kg is felt
    robot.set_believed_payload(PAYLOAD)
    assert np.allclose(robot.truth.g(q), robot.nominal.g(q), rtol=1e-14, atol=1e-13)
    robot = build_robot("ur5", link_mass_scale=1.2)
    assert np.allclose(robot.nominal.theta, 1.2 * robot.truth.theta, rtol=1e-14)
    robot.set_believed_payload(PAYLOAD)
    assert robot.nominal.link_mass_scale == 1.2


@pytest.mark.parametrize("name", robot_names())
def test_payload_body_pose_is_the_ee_frame(name: str) -> None:
    robot = make(name)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-math.pi, math.pi, robot.nv)
        _, _, d = plant(robot, q, np.zeros(robot.nv))
        p, R = robot.truth.ee_pose(q)
        b = robot.payload_body
        assert np.allclose(d.xpos[b], p, rtol=0, atol=1e-12)
        assert np.allclose(d.xmat[b].reshape(3, 3), R, rtol=0, atol=1e-12)
        assert np.allclose(d.xipos[b], p + R @ np.array(PAYLOAD.com), rtol=0, atol=1e-12)


# --- passivity of the plant ---------------------------------------------------------------------


def energy_residual(name: str, dt: float, T: float = 0.5) -> tuple[float, float]:
    """|H(T) − H(0) − ∫q̇ᵀτ dt| and Σ|τ·Δq| for a RK4 run of the plant under random τ(t).

    τ is held over each step (zero-order hold, as the simulation applies it), so the work
    of a step is exactly τ·(q_{k+1} − q_k): the residual is MuJoCo's integration error alone.
    """
    robot = make(name, timestep=dt, integrator="RK4", damping=0.0, friction=0.0)
    m = robot.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    d.qpos[:] = robot.q_home
    d.qvel[:] = rng.normal(size=robot.nv)
    truth = robot.truth

    def H() -> float:
        return truth.kinetic_energy(d.qpos, d.qvel) + truth.potential_energy(d.qpos)

    H0, work, scale = H(), 0.0, 0.0
    hold = round(0.01 / dt)  # a new random torque every 10 ms
    tau = np.zeros(robot.nv)
    for k in range(round(T / dt)):
        if k % hold == 0:
            tau = rng.uniform(-0.3, 0.3, robot.nv) * robot.effort_limit
        d.ctrl[:] = tau
        q0 = d.qpos.copy()
        mujoco.mj_step(m, d)
        dw = float(tau @ (d.qpos - q0))
        work += dw
        scale += abs(dw)
    return abs(H() - H0 - work), scale


@pytest.mark.parametrize("name", robot_names())
def test_plant_is_passive(name: str) -> None:
    """Ḣ = q̇ᵀτ with B = 0: H(T) − H(0) = ∫q̇ᵀτ dt up to RK4's O(dt⁴) error.

    Tolerance: measured residuals are 1e-12 … 3e-9 of Σ|τ·Δq| at dt = 1 ms; we allow 1e-6,
    and check that halving dt divides the residual by ≥ 8 (RK4: 16), which a wrong model
    (e.g. an energy that leaves out the rotor inertia) would not do.
    """
    err1, scale = energy_residual(name, 1e-3)
    err2, _ = energy_residual(name, 5e-4)
    assert err1 <= 1e-6 * scale, f"{name}: residual {err1:.2e} of {scale:.2e}"
    if err1 > 1e-11 * scale:  # above round-off: the residual must be integration error
        assert err1 / max(err2, 1e-300) >= 8.0, f"{name}: {err1:.2e} → {err2:.2e}"


# --- closed forms -------------------------------------------------------------------------------


def test_planar2_is_the_textbook_arm() -> None:
    """M, C, g of the two-link planar elbow arm (angles from the horizontal, CCW positive)."""
    robot = build_robot("planar2")
    m1 = m2 = l1 = 1.0
    lc1 = lc2 = 0.5
    I1 = I2 = m1 * l1**2 / 12
    g0 = 9.81
    rng = np.random.default_rng(5)
    for _ in range(N_STATES):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.normal(size=2)
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
        m12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
        m22 = m2 * lc2**2 + I2
        h = -m2 * l1 * lc2 * s2
        C = np.array([[h * dq[1], h * (dq[0] + dq[1])], [-h * dq[0], 0.0]])
        g = g0 * np.array(
            [
                (m1 * lc1 + m2 * l1) * math.cos(q[0]) + m2 * lc2 * math.cos(q[0] + q[1]),
                m2 * lc2 * math.cos(q[0] + q[1]),
            ]
        )
        assert np.allclose(robot.truth.M(q), [[m11, m12], [m12, m22]], rtol=0, atol=1e-14)
        assert np.allclose(robot.truth.C(q, dq), C, rtol=0, atol=1e-14)
        assert np.allclose(robot.truth.g(q), g, rtol=0, atol=1e-13)
        p, _ = robot.truth.ee_pose(q)
        tip = [math.cos(q[0]) + math.cos(q[0] + q[1]), 0.0, math.sin(q[0]) + math.sin(q[0] + q[1])]
        assert np.allclose(p, tip, rtol=0, atol=1e-14)


def test_rp_arm_is_the_textbook_rp_arm_and_its_inertia_is_unbounded() -> None:
    """Problem 9-9's RP arm: M, C, g in closed form (rail: 1 kg rod, I about its centre 1/12;
    block: 1 kg at d = q2 on the rail, I_b = 1/600 about its centre), and M11 = I_r + I_b + m2 d²
    grows without bound along the prismatic joint (no constant μ2 ≥ M(q) exists)."""
    robot = build_robot("rp_arm")
    m1, m2, l1, g0 = 1.0, 1.0, 1.0, 9.81
    I_r = m1 * l1**2 / 3  # the rail about the shoulder
    I_b = m2 * 0.1**2 / 6  # a 0.1 m cube about its centre
    rng = np.random.default_rng(9)
    for _ in range(N_STATES):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 1.5)])
        dq = rng.normal(size=2)
        d = q[1]
        M = np.array([[I_r + I_b + m2 * d * d, 0.0], [0.0, m2]])
        C = np.array([[m2 * d * dq[1], m2 * d * dq[0]], [-m2 * d * dq[0], 0.0]])
        g = g0 * np.array([(m1 * l1 / 2 + m2 * d) * math.cos(q[0]), m2 * math.sin(q[0])])
        assert np.allclose(robot.truth.M(q), M, rtol=0, atol=1e-13)
        assert np.allclose(robot.truth.C(q, dq), C, rtol=0, atol=1e-13)
        assert np.allclose(robot.truth.g(q), g, rtol=0, atol=1e-13)
    M11 = [robot.truth.M(np.array([0.0, d]))[0, 0] for d in (1.0, 10.0, 100.0)]
    assert M11[2] > 90 * M11[1] > 900 * M11[0] / 10  # quadratic in d: no upper bound


def test_slider_is_one_mass() -> None:
    robot = build_robot("slider", damping=2.0)
    for x in (-0.3, 0.0, 0.4):
        qa = np.array([x])
        assert robot.truth.M(qa)[0, 0] == pytest.approx(10.0, rel=1e-14)
        assert abs(robot.truth.g(qa)[0]) < 1e-14  # the rail is horizontal
    assert robot.mj_model.dof_damping[0] == 2.0


def test_pendulum_closed_form() -> None:
    robot = build_robot("pendulum", armature=0.2)
    for q in (-1.0, 0.0, 0.5, 2.0):
        qa = np.array([q])
        assert math.isclose(robot.truth.M(qa)[0, 0], 1 / 4 + 1 / 12 + 0.2, rel_tol=1e-14)
        assert math.isclose(robot.truth.g(qa)[0], 9.81 * 0.5 * math.cos(q), abs_tol=1e-14)
