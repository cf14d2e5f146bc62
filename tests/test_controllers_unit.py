"""Unit tests of the PD, PID, computed-torque and task-space laws (no simulator).

The nominal and true models are Pinocchio only: a UR5 from example-robot-data and a planar
two-link arm (1 m, 1 kg links in the x–z plane) built here, so the tests need no MuJoCo.
"""

from __future__ import annotations

import json

import example_robot_data as erd
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.base import (
    ControllerError,
    ParamError,
    Reference,
    State,
    Truth,
    UnknownControllerError,
    controller_names,
    get_controller_class,
    make_controller,
)
from controllers.model import Payload, RobotModel
from controllers.task_space import movable_rows

OURS = ("pd", "pd_gravity", "computed_torque", "task_space_id", "pid")


def planar2_pin() -> pin.Model:
    """Two revolute-y joints, links of 1 m and 1 kg (com at mid-link), ee at the tip."""
    m = pin.Model()
    inertia = pin.Inertia(1.0, np.array([0.5, 0.0, 0.0]), np.diag([1e-3, 1 / 12, 1 / 12]))
    j1 = m.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j1")
    m.appendBodyToJoint(j1, inertia, pin.SE3.Identity())
    j2 = m.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([1.0, 0, 0])), "j2")
    m.appendBodyToJoint(j2, inertia, pin.SE3.Identity())
    m.addFrame(pin.Frame("ee", j2, pin.SE3(np.eye(3), np.array([1.0, 0, 0])), pin.OP_FRAME))
    m.armature = np.array([0.01, 0.01])
    return m


@pytest.fixture(scope="module")
def ur5() -> RobotModel:
    return RobotModel(erd.load("ur5").model, "tool0")


@pytest.fixture(scope="module")
def planar2() -> RobotModel:
    return RobotModel(planar2_pin(), "ee")


def random_state(model: RobotModel, seed: int) -> tuple[State, Reference, Truth]:
    rng = np.random.default_rng(seed)
    n = model.nv
    q, dq = rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n)
    ref = Reference(
        q_d=rng.uniform(-1.5, 1.5, n), dq_d=rng.uniform(-1, 1, n), ddq_d=rng.uniform(-2, 2, n)
    )
    return State(0.0, q, dq, np.zeros(n)), ref, Truth(model, q, dq, np.zeros(n))


# --------------------------------------------------------------------------- registry, params


def test_registry_lists_the_laws_with_summaries_law_and_params() -> None:
    names = controller_names()
    for n in OURS:
        assert n in names
        d = get_controller_class(n).describe()
        assert d["name"] == n and d["summary"] and d["law"] and d["params"]
        for spec in d["params"].values():
            assert "default" in spec and "unit" in spec and "help" in spec
        json.loads(json.dumps(d))  # JSON-serialisable (bounds may hold Infinity)
    assert get_controller_class("pid").guarantee == ""
    assert get_controller_class("task_space_id").reference == "task"
    for n in ("pd", "pd_gravity", "computed_torque", "task_space_id"):
        assert get_controller_class(n).guarantee


def test_unknown_controller_lists_available() -> None:
    with pytest.raises(UnknownControllerError, match="available: .*computed_torque"):
        get_controller_class("computed_torgue")


@pytest.mark.parametrize("name", OURS)
def test_param_validation_messages(name: str, ur5: RobotModel) -> None:
    gain = "K_P"
    with pytest.raises(ParamError, match="outside the allowed range"):
        make_controller(name, ur5, {gain: -1.0})
    if name != "task_space_id":  # task-space gains are isotropic scalars
        with pytest.raises(ParamError, match="expected 1 or 6 numbers"):
            make_controller(name, ur5, {gain: [1.0, 2.0]})
    with pytest.raises(ParamError, match=r"valid: .*K_P.*K_D"):
        make_controller(name, ur5, {"Kp": 1.0})


def test_gain_form_omega_zeta_matches_raw(ur5: RobotModel) -> None:
    s, ref, _ = random_state(ur5, 1)
    w, z = np.array([3.0, 5, 8, 10, 12, 20]), np.array([0.5, 0.7, 1.0, 1.0, 1.2, 0.9])
    a = make_controller("computed_torque", ur5, {"omega": w.tolist(), "zeta": z.tolist()})
    b = make_controller(
        "computed_torque",
        ur5,
        {"gain_form": "raw", "K_P": (w**2).tolist(), "K_D": (2 * z * w).tolist()},
    )
    np.testing.assert_allclose(a.torque(s, ref), b.torque(s, ref), rtol=1e-12, atol=1e-9)
    ts_a = make_controller("task_space_id", ur5, {"omega": 7.0, "zeta": 0.8})
    ts_b = make_controller("task_space_id", ur5, {"gain_form": "raw", "K_P": 49.0, "K_D": 11.2})
    np.testing.assert_allclose(ts_a.torque(s, ref), ts_b.torque(s, ref), rtol=1e-12, atol=1e-9)


# --------------------------------------------------------------------------- PD laws


@pytest.mark.parametrize("name", ["pd", "pd_gravity"])
def test_pd_laws_torque_and_exact_Vdot(name: str, ur5: RobotModel) -> None:
    """τ is the stated law, and the reported V̇ bound is the exact V̇ when B = 0."""
    s, ref, truth = random_state(ur5, 2)
    truth_model = ur5.with_payload(Payload(mass=2.0))
    truth = Truth(truth_model, s.q, s.dq, np.zeros(6))
    c = make_controller(name, ur5, {"K_P": [100, 200, 150, 50, 20, 10], "K_D": 20.0})
    Kp = np.array([100, 200, 150, 50, 20, 10.0])
    tau = c.torque(s, ref)
    expected = -Kp * (s.q - ref.q_d) - 20.0 * s.dq + (ur5.g(s.q) if name == "pd_gravity" else 0)
    np.testing.assert_allclose(tau, expected, atol=1e-12)
    # V̇ along the true plant M q̈ + h = τ, by a central difference along (q̇, q̈, q̇_d).
    ddq = np.linalg.solve(truth_model.M(s.q), tau - truth_model.h(s.q, s.dq))
    eps = 1e-6

    def V_at(sign: float) -> float:
        q, dq = s.q + sign * eps * s.dq, s.dq + sign * eps * ddq
        r = Reference(q_d=ref.q_d + sign * eps * ref.dq_d, dq_d=ref.dq_d, ddq_d=ref.ddq_d)
        return c.lyapunov(s, r, Truth(truth_model, q, dq, np.zeros(6)))[0]

    Vdot = (V_at(1.0) - V_at(-1.0)) / (2 * eps)
    V, bound = c.lyapunov(s, ref, truth)
    assert V > 0
    assert bound == pytest.approx(Vdot, rel=1e-6, abs=1e-6)


def test_pd_rejects_a_task_reference(ur5: RobotModel) -> None:
    c = make_controller("pd", ur5)
    s, _, _ = random_state(ur5, 0)
    with pytest.raises(ControllerError, match="joint-space reference"):
        c.torque(s, Reference(X_d=np.zeros(3), dX_d=np.zeros(3), ddX_d=np.zeros(3)))


# --------------------------------------------------------------------------- computed torque


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), drop=st.booleans())
def test_computed_torque_exact_model_gives_a_q(seed: int, drop: bool) -> None:
    for model in (_UR5, _P2):
        s, ref, _ = random_state(model, seed)
        c = make_controller(
            "computed_torque", model, {"omega": 6.0, "zeta": 0.9, "drop_coriolis": drop}
        )
        tau = c.torque(s, ref)
        a_q = ref.ddq_d - 36.0 * (s.q - ref.q_d) - 10.8 * (s.dq - ref.dq_d)
        h = model.g(s.q) if drop else model.h(s.q, s.dq)
        np.testing.assert_allclose(
            np.linalg.solve(model.M(s.q), tau - h), a_q, rtol=1e-9, atol=1e-9
        )
        if not drop:
            assert not np.allclose(model.h(s.q, s.dq), model.g(s.q))  # the option matters


def test_computed_torque_V_and_bound(ur5: RobotModel) -> None:
    c = make_controller("computed_torque", ur5, {"omega": [4, 5, 6, 7, 8, 9], "zeta": 0.7})
    Kp, Kd = c._Kp, c._Kd
    n = 6
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(Kp), -np.diag(Kd)]])
    P = c._P
    np.testing.assert_allclose(A.T @ P + P @ A, -np.eye(2 * n), atol=1e-10)
    assert np.linalg.eigvalsh(P).min() > 0
    for seed in range(5):
        s, ref, truth = random_state(ur5, seed)
        V, bound = c.lyapunov(s, ref, truth)
        x = np.concatenate([s.q - ref.q_d, s.dq - ref.dq_d])
        assert V > 0 and V == pytest.approx(x @ P @ x)
        assert bound == pytest.approx(-x @ x)
        assert 2 * x @ P @ A @ x == pytest.approx(bound)  # V̇ along ẋ = A x
    s, ref, truth = random_state(ur5, 0)
    on = Reference(q_d=truth.q, dq_d=truth.dq, ddq_d=ref.ddq_d)
    assert c.lyapunov(s, on, truth) == (0.0, -0.0)


# --------------------------------------------------------------------------- task space


def test_movable_rows(ur5: RobotModel, planar2: RobotModel) -> None:
    assert movable_rows(ur5).tolist() == [0, 1, 2]
    assert movable_rows(planar2).tolist() == [0, 2]
    assert make_controller("task_space_id", planar2).task_axes == "xz"


@pytest.mark.parametrize("damping", [0.0, 1e-3])
def test_task_space_a_q_achieves_a_X(damping: float, ur5: RobotModel, planar2: RobotModel) -> None:
    """J a_q + J̇q̇ = a_X away from singularities.

    With J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ the residual is −λ²(JJᵀ + λ²I)⁻¹ r, r = a_X − J̇q̇ − J a_0:
    zero for λ = 0 (checked to 1e-9) and at most λ²/(σ_min² + λ²)‖r‖ otherwise.
    """
    rng = np.random.default_rng(3)
    for model, rows in ((ur5, [0, 1, 2]), (planar2, [0, 2])):
        c = make_controller(
            "task_space_id", model, {"omega": 5.0, "zeta": 1.0, "damping": damping, "K_null": 2.0}
        )
        checked = 0
        for _ in range(20):
            s, _, _ = random_state(model, int(rng.integers(1 << 30)))
            ref = Reference(
                X_d=rng.normal(0, 0.3, 3), dX_d=rng.normal(0, 0.3, 3), ddX_d=rng.normal(0, 1.0, 3)
            )
            tau = c.torque(s, ref)
            sig = c.signals()
            if sig["near_singular"]:
                continue
            checked += 1
            a_q = np.linalg.solve(model.M(s.q), tau - model.h(s.q, s.dq))
            J = model.J(s.q)[rows]
            X = model.ee_pose(s.q)[0][rows]
            Jdq = model.Jdot_dq(s.q, s.dq)[rows]
            a_X = ref.ddX_d[rows] - 25 * (X - ref.X_d[rows]) - 10 * (J @ s.dq - ref.dX_d[rows])
            r = a_X - Jdq + 2.0 * J @ s.dq
            lam2 = damping**2
            bound = lam2 / (sig["sigma_min"] ** 2 + lam2) * np.linalg.norm(r)
            err = np.linalg.norm(J @ a_q + Jdq - a_X)
            assert err <= bound + 1e-9 * (1 + np.linalg.norm(a_X))
            if damping:
                assert err > 0.1 * bound  # the damping's residual is really there
        assert checked >= 10


def test_task_space_null_space_damping_on_redundant_arm(ur5: RobotModel) -> None:
    """a_0 = −K_null q̇ acts only in the null space: the task acceleration is unchanged."""
    s, ref, _ = random_state(ur5, 5)
    tref = Reference(X_d=np.array([0.3, 0.2, 0.4]), dX_d=np.zeros(3), ddX_d=np.zeros(3))
    a = make_controller("task_space_id", ur5, {"K_null": 0.0, "damping": 0.0})
    b = make_controller("task_space_id", ur5, {"K_null": 5.0, "damping": 0.0})
    ta, tb = a.torque(s, tref), b.torque(s, tref)
    assert not np.allclose(ta, tb)
    J = ur5.J(s.q)[:3]
    Minv = np.linalg.inv(ur5.M(s.q))
    np.testing.assert_allclose(J @ Minv @ (ta - tb), 0.0, atol=1e-9)


def test_task_space_near_singularity(planar2: RobotModel) -> None:
    """Stretched arm (q2 = 0): σ_min = 0, flagged, damping raised, torque finite."""
    c = make_controller("task_space_id", planar2)
    s = State(0.0, np.array([0.3, 0.0]), np.zeros(2), np.zeros(2))
    ref = Reference(X_d=np.array([3.0, 0.0, 0.0]), dX_d=np.zeros(3), ddX_d=np.zeros(3))
    tau = c.torque(s, ref)
    sig = c.signals()
    assert np.isfinite(tau).all()
    assert sig["near_singular"] == 1.0 and sig["sigma_min"] < 1e-6
    assert sig["manipulability"] < 1e-6
    assert sig["damping"] == pytest.approx(np.hypot(1e-3, 0.05))
    assert set(c.signal_names()) == {"manipulability", "sigma_min", "near_singular", "damping"}
    s2 = State(0.0, np.array([0.3, 1.5]), np.zeros(2), np.zeros(2))
    c.torque(s2, ref)
    assert c.signals()["near_singular"] == 0.0
    # planar2 at q2: σ_min, manipulability sqrt(det JJᵀ) = l1 l2 |sin q2|
    assert c.signals()["manipulability"] == pytest.approx(abs(np.sin(1.5)), rel=1e-9)


def test_task_space_lyapunov_with_a_joint_reference(ur5: RobotModel) -> None:
    """A joint reference becomes X_d = fk(q_d), Ẋ_d = J q̇_d, Ẍ_d = J q̈_d + J̇q̇_d."""
    c = make_controller("task_space_id", ur5)
    s, ref, truth = random_state(ur5, 7)
    X_d = ur5.ee_pose(ref.q_d)[0]
    J_d = ur5.J(ref.q_d)[:3]
    tref = Reference(
        X_d=X_d, dX_d=J_d @ ref.dq_d, ddX_d=J_d @ ref.ddq_d + ur5.Jdot_dq(ref.q_d, ref.dq_d)[:3]
    )
    Vj, bj = c.lyapunov(s, ref, truth)
    Vt, bt = c.lyapunov(s, tref, truth)
    assert Vj > 0 and Vj == pytest.approx(Vt, rel=1e-12)
    assert bj == pytest.approx(bt, rel=1e-12)
    x = np.concatenate([ur5.ee_pose(s.q)[0] - X_d, ur5.J(s.q)[:3] @ s.dq - tref.dX_d])
    assert bj == pytest.approx(-x @ x)
    np.testing.assert_allclose(c.torque(s, ref), c.torque(s, tref), rtol=1e-12, atol=1e-9)
    on = Truth(ur5, ref.q_d, ref.dq_d, np.zeros(6))
    V0, b0 = c.lyapunov(s, ref, on)
    assert abs(V0) < 1e-20 and abs(b0) < 1e-20


# --------------------------------------------------------------------------- PID


def _run_pid(c, model: RobotModel, e: float, steps: int, dt: float = 1e-3) -> list[float]:
    q_d = np.zeros(model.nv)
    ref = Reference(q_d=q_d, dq_d=q_d, ddq_d=q_d)
    out = []
    for k in range(steps):
        c.torque(State(k * dt, q_d + e, q_d, q_d), ref)  # a stuck joint: constant error
        out.append(c.signals()["integral_torque"])
    return out


def test_pid_anti_windup_bounds_the_integral(planar2: RobotModel) -> None:
    raw = {"gain_form": "raw", "K_P": 20.0, "K_I": 100.0, "K_D": 1.0}
    limited = make_controller("pid", planar2, {**raw, "tau_max": 30.0})
    free = make_controller("pid", planar2, raw)
    a = _run_pid(limited, planar2, 1.0, 3000)
    b = _run_pid(free, planar2, 1.0, 3000)
    # |−K_P e − K_I z| may reach τ_max: |K_I z| ≤ τ_max + K_P |e| per joint
    assert max(a) <= np.sqrt(2) * (30.0 + 20.0) + 1e-9
    assert a[-1] == pytest.approx(a[1500])  # frozen, not growing
    assert limited.signals()["integral_frozen"] == 2.0
    assert b[-1] > 5 * max(a)  # without a limit the integral winds up linearly
    assert b[-1] == pytest.approx(np.sqrt(2) * 100.0 * 2.999, rel=1e-9)
    tau = limited.torque(
        State(3.0, np.ones(2), np.zeros(2), np.zeros(2)),
        Reference(q_d=np.zeros(2), dq_d=np.zeros(2), ddq_d=np.zeros(2)),
    )
    assert np.abs(tau).max() <= 30.0
    # when the error reverses, the integral unwinds at once (it was never wound up)
    limited.torque(
        State(3.001, -np.ones(2), np.zeros(2), np.zeros(2)),
        Reference(q_d=np.zeros(2), dq_d=np.zeros(2), ddq_d=np.zeros(2)),
    )
    assert limited.signals()["integral_frozen"] == 0.0


def test_pid_integrates_over_time_differences_and_resets(planar2: RobotModel) -> None:
    c = make_controller("pid", planar2, {"gain_form": "raw", "K_I": 10.0})
    q_d = np.zeros(2)
    ref = Reference(q_d=q_d, dq_d=q_d, ddq_d=q_d)
    for t in (0.0, 0.01, 0.03, 0.06):  # irregular control periods
        c.torque(State(t, q_d + 0.5, q_d, q_d), ref)
    assert c.signals()["integral_torque"] == pytest.approx(np.sqrt(2) * 10 * 0.5 * 0.06)
    c.reset()
    assert c.signals()["integral_torque"] == 0.0
    V, bound = c.lyapunov(State(0, q_d, q_d, q_d), ref, Truth(planar2, q_d, q_d, q_d))
    assert np.isnan(V) and np.isnan(bound)  # no certificate


def test_pid_omega_zeta_scales_by_nominal_inertia(planar2: RobotModel) -> None:
    c = make_controller("pid", planar2, {"omega": 10.0, "zeta": 1.0, "T_I": 0.5})
    m = np.diag(planar2.M(np.zeros(2)))
    np.testing.assert_allclose(c._Kp, 100 * m)
    np.testing.assert_allclose(c._Kd, 20 * m)
    np.testing.assert_allclose(c._Ki, 200 * m)
    g = make_controller("pid", planar2, {"gravity_ff": True})
    s = State(0.0, np.array([0.4, 0.3]), np.zeros(2), np.zeros(2))
    ref = Reference(q_d=s.q, dq_d=np.zeros(2), ddq_d=np.zeros(2))
    np.testing.assert_allclose(g.torque(s, ref), planar2.g(s.q), atol=1e-12)


# module-level models for the hypothesis test (fixtures cannot be used with @given)
_UR5 = RobotModel(erd.load("ur5").model, "tool0")
_P2 = RobotModel(planar2_pin(), "ee")
