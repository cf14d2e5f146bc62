"""Issue 8, part 3: Cartesian impedance control of the UR5, in free space and on a wall."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.spatial.transform as sst

from controllers.base import Reference
from controllers.impedance import rotation_error
from scenes.linearize import robot_port
from scenes.robots import BuildError, build_robot
from scenes.scenario import ScenarioError, load_scenario, scenario_from_dict
from scenes.simulation import Simulation

DELTA = 0.02  # m, commanded penetration of the wall scenarios: ball face 0.22 m, X_d z = 0.20 m
K = 1000.0  # N/m, the scenarios' impedance stiffness


def run(name: str, **changes: object):  # type: ignore[no-untyped-def]
    sc = load_scenario(name)
    sim = Simulation(sc.replace(**changes) if changes else sc)
    return sim, sim.run()


def settle_in_contact(robot, q: np.ndarray, z: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """q with the tool at (x, y) of q and height z, the orientation of q (Newton on the pose)."""
    X0, R0 = robot.truth.ee_pose(q)
    q = q.copy()
    for _ in range(30):
        X, R = robot.truth.ee_pose(q)
        err = np.concatenate([np.array([X0[0], X0[1], z]) - X, -rotation_error(R, R0)])
        q = q + np.linalg.solve(robot.truth.J(q), err)
    return q


# --------------------------------------------------------------------------- the law's math


def test_rotation_error_is_the_gradient_of_the_rotational_spring() -> None:
    """U = ½K(3 − tr(R_dᵀR)) along Ṙ = [ω]R: U̇ = K ωᵀφ (finite difference)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        R_d = sst.Rotation.random(random_state=rng).as_matrix()
        R = sst.Rotation.random(random_state=rng).as_matrix()
        w = rng.normal(size=3)
        h = 1e-6
        turn = [sst.Rotation.from_rotvec(s * h * w).as_matrix() for s in (-1, 1)]
        U = [0.5 * (3 - np.trace(R_d.T @ T @ R)) for T in turn]
        assert (U[1] - U[0]) / (2 * h) == pytest.approx(w @ rotation_error(R, R_d), abs=1e-8)
    # small rotation about u by θ: φ = sin θ u
    u = np.array([0.0, 0.6, 0.8])
    R = sst.Rotation.from_rotvec(0.3 * u).as_matrix()
    assert np.allclose(rotation_error(R, np.eye(3)), np.sin(0.3) * u, atol=1e-14)


# --------------------------------------------------------------------------- free space


def test_free_space_setpoint_converges_and_V_decreases() -> None:
    sim, tr = run("63_ur5_impedance_free_space")
    assert tr.status == "ok"
    assert np.linalg.norm(tr.e[-1]) < 1e-5  # the tool reached X_d (m)
    assert np.linalg.norm(tr.dq[-1]) < 1e-4
    X, R = sim.robot.truth.ee_pose(tr.q[-1])
    R0 = sim.robot.truth.ee_pose(sim.robot.q_home)[1]
    assert np.linalg.norm(rotation_error(R, R0)) < 1e-5  # and kept the initial orientation
    assert np.all(tr.Vdot_bound <= 1e-12)  # −ẊᵀDẊ − D_rot‖ω‖²: never positive
    # V only falls, up to the zero-order hold's residue (measured ≤ 3e-8 J on a 2.65 J start)
    assert np.all(np.diff(tr.V) <= 1e-7 * tr.V[0]) and tr.V[-1] < 1e-6 * tr.V[0]
    assert not tr.violations().any()
    assert np.all(tr.signals["contact_force"] == 0.0)  # it never touched the wall


def test_lyapunov_bound_is_the_exact_vdot_on_a_moving_pose_with_a_wrong_payload() -> None:
    """A joint sinusoid moves X_d, R_d and ω_d; a 1 kg payload the law ignores makes ĝ ≠ g.
    The reported bound (every term of V̇ but −q̇ᵀBq̇, here B = 0) is V̇: the numerical V̇
    differs from it only by the zero-order hold, an O(dt) residue that halves with dt."""
    errors = []
    for dt in (0.0005, 0.00025):
        sc = scenario_from_dict(
            {
                "robot": "ur5",
                "duration": 1.0,
                "physics": {"dt": dt},
                "trajectory": {"type": "sinusoid", "amplitude": 0.2, "frequency": 0.7},
                "payload": {"true": {"mass": 1.0}},
                "controller": {"name": "cartesian_impedance", "params": {"D_null": 2.0}},
            }
        )
        tr = Simulation(sc).run()
        assert tr.status == "ok"
        inner = slice(10, -10)
        scale = np.abs(tr.Vdot_bound[inner]).max()
        assert scale > 10.0  # W: the moving terms are not small
        errors.append(np.abs(tr.Vdot[inner] - tr.Vdot_bound[inner]).max() / scale)
    assert errors[0] < 0.01  # measured 0.51 %
    assert errors[1] == pytest.approx(errors[0] / 2, rel=0.1)  # first order in dt


def test_linearized_impedance_port_is_passive() -> None:
    """About a free-space rest point, exact ĝ: the tool's port passes ±90° in every direction,
    and the linear model stays stable on springs from 10 N/m to 10⁷ N/m."""
    robot = build_robot("ur5_wall")
    sim = Simulation(load_scenario("63_ur5_impedance_free_space"))
    X = robot.truth.ee_pose(robot.q_home)[0]
    ref = Reference(X_d=X, dX_d=np.zeros(3), ddX_d=np.zeros(3))
    w = np.logspace(-2, 3, 1500)
    for n in ((0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 1, 1)):
        port = robot_port(robot, sim.controller, ref, direction=n)
        assert port.is_passive(w), n
        assert all(port.coupled(k).is_stable() for k in np.logspace(1, 7, 25)), n


# --------------------------------------------------------------------------- on a wall


def test_sensor_wrench_is_the_generalized_contact_force() -> None:
    robot = build_robot("ur5_wall")
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = settle_in_contact(robot, robot.q_home, 0.22 - 0.001)  # 1 mm into the wall
    W, sig = robot.sense(d)  # type: ignore[misc]
    assert d.ncon == 1 and sig["penetration"] == pytest.approx(0.001, abs=1e-9)
    assert W[2] > 0 and sig["contact_force"] == pytest.approx(W[2], rel=1e-9)  # pushes up
    J = robot.truth.J(d.qpos)
    assert np.allclose(J.T @ W, d.qfrc_constraint, rtol=1e-9, atol=1e-9)


def test_contact_force_is_K_times_the_commanded_penetration() -> None:
    """Rigid wall (2·10⁵ N/m): F = K(δ − p) exactly at rest, within 1 % of K δ (p ≈ 0.1 mm)."""
    sim, tr = run("64_ur5_impedance_rigid_wall")
    assert tr.status == "ok"
    F, p = tr.signals["contact_force"][-1], tr.signals["penetration"][-1]
    assert F == pytest.approx(K * DELTA, rel=0.01)
    assert F == pytest.approx(K * (DELTA - p), rel=1e-3)
    assert F == pytest.approx(2e5 * p, rel=1e-3)  # the wall's stiffness in N/m
    # the whole contact wrench holds the spring: W_c = −K(X_d − X) (friction takes the rest)
    W, _ = sim.robot.sense(sim.d)  # type: ignore[misc]
    assert np.allclose(W[:3], -K * (tr.X_d[-1] - tr.X[-1]), atol=0.02)
    # stiffness is live: doubling K doubles the push
    sim.set_params({"K": 2 * K})
    sim.run(2.0)
    F2 = sim.trace.signals["contact_force"][-1]
    assert F2 == pytest.approx(2 * K * DELTA, rel=0.01)


def test_compliant_wall_and_robot_act_as_springs_in_series() -> None:
    """k_w = 5000 N/m: F = K k_w/(K + k_w) δ = 16.67 N, p = F/k_w = 3.33 mm; also 10 cm away."""
    k_w = 5000.0
    series = K * k_w / (K + k_w) * DELTA
    for target in ([0.61, 0.11, 0.20], [0.52, 0.02, 0.20]):
        traj = {"type": "cartesian_line", "target": target, "duration": 1.5}
        _, tr = run("65_ur5_impedance_compliant_wall", trajectory=traj)
        F, p = tr.signals["contact_force"][-1], tr.signals["penetration"][-1]
        assert F == pytest.approx(series, rel=2e-3), target
        assert p == pytest.approx(series / k_w, rel=2e-3), target


@pytest.mark.parametrize("name", ["64_ur5_impedance_rigid_wall", "65_ur5_impedance_compliant_wall"])
def test_contact_power_closes_the_energy_balance(name: str) -> None:
    """On the wall V̇ = (free-space terms) + (Ẋ; ω)ᵀW_c: ΔV over the run equals ∫ bound dt,
    which carries the measured contact power; without that term the balance is off by the
    energy the contact exchanged (a few mJ, of either sign: MuJoCo's soft contact is not
    exactly passive)."""
    _, tr = run(name)
    exchanged = np.trapezoid(tr.signals["contact_power"], tr.t)
    dV = tr.V[-1] - tr.V[0]
    total = np.trapezoid(tr.Vdot_bound, tr.t)
    assert abs(exchanged) > 1e-3  # J
    assert dV == pytest.approx(total, abs=0.05 * abs(exchanged))  # measured: 0.4 %, 1.5 %
    assert abs(dV - (total - exchanged)) > 0.9 * abs(exchanged)
    assert tr.violations().mean() < 0.005  # only where V̇ crosses zero (zero-order hold)


def test_wall_environment_is_validated() -> None:
    base = {"robot": "ur5_wall", "duration": 0.1, "controller": {"name": "cartesian_impedance"}}
    base["trajectory"] = {"type": "cartesian_setpoint", "target": [0.6, 0.1, 0.25]}
    with pytest.raises(ScenarioError, match="environment.position does not apply to a wall"):
        scenario_from_dict({**base, "environment": {"position": 0.1}})
    with pytest.raises(ScenarioError, match=r"environment\.stiffness: expected a number in \[10"):
        scenario_from_dict({**base, "environment": {"stiffness": 0.0}})
    with pytest.raises(BuildError, match="ur5_wall: environment.damping: expected a number"):
        build_robot("ur5_wall", environment={"damping": -1.0})
    assert scenario_from_dict(base).environment.stiffness is None  # the scene default
    assert build_robot("ur5_wall").environment.stiffness == 2e5  # type: ignore[union-attr]
