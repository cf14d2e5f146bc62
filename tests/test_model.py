"""RobotModel against the four properties of control-laws.md, closed forms and finite differences.

The Pinocchio models come from the robot catalog (scenes.robots), with a 2 kg off-centre
payload and non-zero armature so every term is exercised.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from controllers.model import (
    PAYLOAD_DEFAULT_RADIUS,
    Payload,
    PayloadError,
    RobotModel,
    ThetaError,
    UnknownFrameError,
    project_theta,
)
from scenes.robots import build_robot, robot_names

PAYLOAD = Payload(mass=2.0, com=(0.05, -0.03, 0.08), inertia=(0.004, 0.006, 0.008))
N_STATES = 20


@pytest.fixture(scope="module", params=robot_names())
def model(request: pytest.FixtureRequest) -> RobotModel:
    nv = len(build_robot(request.param).joint_names)
    armature = np.linspace(0.02, 0.1, nv)
    return build_robot(request.param, payload_believed=PAYLOAD, armature=armature).nominal


def states(rm: RobotModel, n: int = N_STATES, seed: int = 0):
    """n random (q, dq, ddq, v, a): joint angles over ±π, rates and accelerations ~N(0, 1)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (
            rng.uniform(-math.pi, math.pi, rm.nv),
            *(rng.normal(size=rm.nv) for _ in range(4)),
        )


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """Max abs difference relative to the larger of the two (floor 1)."""
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), np.max(np.abs(b)), 1.0))


# --- Payload --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mass": -1.0}, "Payload.mass must be finite and >= 0 kg, found -1.0"),
        ({"mass": math.nan}, "Payload.mass must be finite and >= 0 kg, found nan"),
        ({"mass": "heavy"}, "Payload.mass must be a number in kg, found 'heavy'"),
        ({"mass": 1.0, "com": (0.0, math.nan, 0.0)}, "Payload.com must be finite"),
        ({"mass": 1.0, "com": (0.0, 0.0)}, "Payload.com must be 3 numbers (shape (3,))"),
        ({"mass": 1.0, "inertia": (-1e-3, 1e-3, 1e-3)}, "Payload.inertia must be >= 0"),
        ({"mass": 1.0, "inertia": (1e-3, 1e-3, 5e-3)}, "triangle inequality"),
        ({"mass": 0.0, "inertia": (1e-3, 1e-3, 1e-3)}, "must be zero when Payload.mass is 0"),
    ],
)
def test_bad_payload_is_refused_with_a_message(kwargs: dict, message: str) -> None:
    with pytest.raises(PayloadError) as info:
        Payload(**kwargs)
    assert message in str(info.value)
    assert isinstance(info.value, ValueError)


def test_payload_without_inertia_is_a_small_sphere() -> None:
    p = Payload(mass=2.0, com=[0.1, 0, 0])  # type: ignore[arg-type]  # any 3 numbers
    i = 0.4 * 2.0 * PAYLOAD_DEFAULT_RADIUS**2
    assert p.inertia == (i, i, i)
    assert p.com == (0.1, 0.0, 0.0)
    assert Payload().inertia == (0.0, 0.0, 0.0)


def test_unknown_ee_frame_lists_frames() -> None:
    base = build_robot("planar2").truth.model
    with pytest.raises(UnknownFrameError, match=r"'tip' is not in model .*available frames: .*ee"):
        RobotModel(base, "tip")


# --- fresh arrays ---------------------------------------------------------------------


def test_results_are_fresh_arrays(model: RobotModel) -> None:
    """No result aliases a pin.Data buffer: a later call must not change an earlier result."""
    (q1, dq1, ddq1, v1, a1), (q2, dq2, ddq2, v2, a2) = states(model, 2)
    calls = {
        "M": lambda q, dq, ddq, v, a: model.M(q),
        "C": lambda q, dq, ddq, v, a: model.C(q, dq),
        "g": lambda q, dq, ddq, v, a: model.g(q),
        "h": lambda q, dq, ddq, v, a: model.h(q, dq),
        "inverse_dynamics": lambda q, dq, ddq, v, a: model.inverse_dynamics(q, dq, ddq),
        "Y": lambda q, dq, ddq, v, a: model.Y(q, dq, ddq),
        "Y_sl": lambda q, dq, ddq, v, a: model.Y_sl(q, dq, v, a),
        "J": lambda q, dq, ddq, v, a: model.J(q),
        "Jdot_dq": lambda q, dq, ddq, v, a: model.Jdot_dq(q, dq),
        "ee_pose[0]": lambda q, dq, ddq, v, a: model.ee_pose(q)[0],
        "ee_pose[1]": lambda q, dq, ddq, v, a: model.ee_pose(q)[1],
    }
    for name, f in calls.items():
        first = f(q1, dq1, ddq1, v1, a1)
        kept = first.copy()
        f(q2, dq2, ddq2, v2, a2)
        assert np.array_equal(first, kept), f"{name} returned a view that a later call changed"


# --- 1. M symmetric positive definite with bounds -----------------------------------------


def test_M_is_spd_with_bounds(model: RobotModel) -> None:
    eig = []
    for q, *_ in states(model, 50):
        M = model.M(q)
        assert np.array_equal(M, M.T)
        eig.append(np.linalg.eigvalsh(M))
    mu1, mu2 = np.min(eig), np.max(eig)
    # µ1 I <= M(q) <= µ2 I; the armature alone puts µ1 above min(armature) for revolute arms.
    assert 0.0 < mu1 <= mu2 < np.inf
    assert mu1 >= model.armature.min() * (1 - 1e-12)


def test_inverse_dynamics_is_M_ddq_plus_h(model: RobotModel) -> None:
    for q, dq, ddq, _, _ in states(model):
        tau = model.inverse_dynamics(q, dq, ddq)
        assert rel(tau, model.M(q) @ ddq + model.h(q, dq)) < 1e-12
        assert rel(model.h(q, dq), model.C(q, dq) @ dq + model.g(q)) < 1e-12


# --- 2. Mdot - 2C skew-symmetric ------------------------------------------------------------


def test_Mdot_minus_2C_is_skew(model: RobotModel) -> None:
    rng = np.random.default_rng(1)
    eps = 1e-6
    for q, dq, *_ in states(model):
        Mdot = (model.M(q + eps * dq) - model.M(q - eps * dq)) / (2 * eps)  # along q̇
        N = Mdot - 2 * model.C(q, dq)
        # truncation O(eps²) relative to Ṁ; round-off ~1e-16 |M| / eps (|M| includes rotors)
        tol = (
            1e-8 * (np.abs(Mdot).max() + np.abs(model.C(q, dq)).max())
            + 1e-9 * np.abs(model.M(q)).max()
        )
        for xi in rng.normal(size=(5, model.nv)):
            assert abs(xi @ N @ xi) <= tol * (xi @ xi)
        assert np.abs(N + N.T).max() <= tol  # equivalently Ṁ = C + Cᵀ


# --- 3. passivity (energy) --------------------------------------------------------------------


def test_energy_gradients(model: RobotModel) -> None:
    """T = ½ q̇ᵀMq̇ with the armature, and ∂P/∂q = g (central differences)."""
    eps = 1e-6
    for q, dq, *_ in states(model, 5):
        assert math.isclose(model.kinetic_energy(q, dq), 0.5 * dq @ model.M(q) @ dq, rel_tol=1e-12)
        E = np.eye(model.nv)
        dP = [model.potential_energy(q + eps * e) - model.potential_energy(q - eps * e) for e in E]
        assert rel(np.array(dP) / (2 * eps), model.g(q)) < 1e-7


# --- 4. linearity in the parameters ------------------------------------------------------------


def test_Y_theta_is_inverse_dynamics(model: RobotModel) -> None:
    theta = model.theta
    assert theta.shape == (10 * model.nbodies,)
    for q, dq, ddq, _, _ in states(model):
        Y = model.Y(q, dq, ddq)
        assert Y.shape == (model.nv, 10 * model.nbodies)
        tau = model.inverse_dynamics(q, dq, ddq)
        assert rel(Y @ theta + model.armature * ddq, tau) < 1e-12


def test_Y_sl_is_slotine_li(model: RobotModel) -> None:
    """Y_sl θ + armature a = M a + C(q, q̇) v + g with C from pin.computeCoriolisMatrix."""
    theta = model.theta
    R = model.Y
    zero = np.zeros(model.nv)
    for q, dq, _, v, a in states(model):
        C = pin.computeCoriolisMatrix(model.model, model.model.createData(), q, dq)
        Y_sl = model.Y_sl(q, dq, v, a)
        expect = model.M(q) @ a + C @ v + model.g(q)
        assert rel(Y_sl @ theta + model.armature * a, expect) < 1e-12
        # control-laws.md's five-term form of the same identity
        five = R(q, zero, a) + 0.5 * (R(q, dq + v, zero) - R(q, dq, zero) - R(q, v, zero))
        five += 0.5 * R(q, zero, zero)
        assert rel(Y_sl, five) < 1e-12


def test_Y_sl_reduces_to_Y_when_v_is_dq(model: RobotModel) -> None:
    for q, dq, ddq, _, _ in states(model, 5):
        assert rel(model.Y_sl(q, dq, dq, ddq), model.Y(q, dq, ddq)) < 1e-12


# --- parameters ---------------------------------------------------------------------------------


def test_theta_round_trip(model: RobotModel) -> None:
    theta = model.theta
    copy = model.with_payload(model.payload)
    copy.set_theta(theta)
    assert np.allclose(copy.theta, theta, rtol=0, atol=1e-14)
    q, dq, ddq, _, _ = next(states(model))
    assert rel(copy.inverse_dynamics(q, dq, ddq), model.inverse_dynamics(q, dq, ddq)) < 1e-13


def test_set_theta_carries_the_payload(model: RobotModel) -> None:
    """A payload-free model given θ of the model with payload has its dynamics."""
    bare = model.with_payload(Payload())
    bare.set_theta(model.theta)
    for q, dq, *_ in states(model, 5):
        assert rel(bare.M(q), model.M(q)) < 1e-13
        assert rel(bare.h(q, dq), model.h(q, dq)) < 1e-13


def test_set_theta_rejects_non_physical(model: RobotModel) -> None:
    theta = model.theta
    joint = model.model.names[2 if model.nbodies > 1 else 1]
    k = 10 if model.nbodies > 1 else 0
    bad = theta.copy()
    bad[k] = -0.5
    with pytest.raises(ThetaError, match=rf"joint '{joint}' has mass -0.5 kg; it must be > 0"):
        model.set_theta(bad)
    bad = theta.copy()
    bad[k + 4] = -1.0  # I_xx about the origin: not positive definite about the com
    with pytest.raises(ThetaError, match=rf"joint '{joint}' .* not positive definite"):
        model.set_theta(bad)
    bad = theta.copy()
    bad[3] = math.nan
    with pytest.raises(ThetaError, match="finite"):
        model.set_theta(bad)
    with pytest.raises(ThetaError, match=r"shape \(\d+,\) \(10 per body\), found \(3,\)"):
        model.set_theta(np.ones(3))
    assert np.array_equal(model.theta, theta)  # nothing was written


def test_project_theta(model: RobotModel) -> None:
    theta = model.theta
    assert np.allclose(project_theta(theta, 1e-3), theta, rtol=0, atol=1e-15)
    bad = theta.copy()
    bad[0] = -2.0  # mass
    bad[4:10] = [-1.0, 0.5, 0.1, 0.0, 0.0, 0.2]  # inertia nowhere near PSD
    fixed = project_theta(bad, 0.01)
    assert fixed[0] == 0.01
    assert np.array_equal(fixed[1:4], bad[1:4])  # first moment kept
    assert np.array_equal(fixed[10:], theta[10:])  # other bodies untouched
    other = model.with_payload(model.payload)
    other.set_theta(fixed)  # accepted: mass >= floor, inertia about the com PD
    with pytest.raises(ThetaError, match="mass_floor must be finite and > 0"):
        project_theta(theta, 0.0)


def test_theta_payload_embedding(model: RobotModel) -> None:
    bare = model.with_payload(Payload())
    embedded = bare.theta
    embedded[model.payload_slice] += model.theta_payload
    assert np.allclose(model.theta, embedded, rtol=0, atol=1e-14)
    assert model.payload_slice.stop - model.payload_slice.start == 10
    assert model.theta_payload[0] == PAYLOAD.mass
    # the payload's com, seen from the carrying joint, is the ee frame's placement of it
    placement = model.model.frames[model.ee_frame_id].placement
    com = placement.act(np.array(PAYLOAD.com))
    assert np.allclose(model.theta_payload[1:4], PAYLOAD.mass * com, rtol=0, atol=1e-14)
    assert np.array_equal(bare.theta_payload, np.zeros(10))


def test_link_mass_scale(model: RobotModel) -> None:
    bare = model.with_payload(Payload())
    scaled = RobotModel(bare.model, model.ee_frame, Payload(), link_mass_scale=1.5)
    assert np.allclose(scaled.theta, 1.5 * bare.theta, rtol=1e-14, atol=0)
    with_payload = RobotModel(bare.model, model.ee_frame, PAYLOAD, link_mass_scale=1.5)
    expect = 1.5 * bare.theta
    expect[with_payload.payload_slice] += with_payload.theta_payload  # the payload unscaled
    assert np.allclose(with_payload.theta, expect, rtol=1e-14, atol=1e-15)
    assert with_payload.with_payload(Payload()).link_mass_scale == 1.5
    arm = np.diag(model.armature)
    for q, *_ in states(model, 5):
        assert rel(scaled.M(q) - arm, 1.5 * (bare.M(q) - arm)) < 1e-13  # rotors unscaled
        assert rel(scaled.g(q), 1.5 * bare.g(q)) < 1e-13
    with pytest.raises(ValueError, match="link_mass_scale must be finite and > 0"):
        RobotModel(bare.model, model.ee_frame, link_mass_scale=0.0)


# --- kinematics ---------------------------------------------------------------------------------


def test_J_and_Jdot_dq_against_finite_differences(model: RobotModel) -> None:
    eps = 1e-6
    for q, dq, *_ in states(model):
        J = model.J(q)
        assert J.shape == (6, model.nv)
        p_plus, R_plus = model.ee_pose(q + eps * dq)
        p_minus, R_minus = model.ee_pose(q - eps * dq)
        assert rel((p_plus - p_minus) / (2 * eps), J[:3] @ dq) < 1e-8
        omega = pin.log3(R_plus @ R_minus.T) / (2 * eps)  # world-frame angular velocity
        assert rel(omega, J[3:] @ dq) < 1e-8
        Jdot_dq_fd = (model.J(q + eps * dq) - model.J(q - eps * dq)) @ dq / (2 * eps)
        assert rel(model.Jdot_dq(q, dq), Jdot_dq_fd) < 1e-7


# --- layering -----------------------------------------------------------------------------------


def test_controllers_model_imports_no_simulator_or_ui() -> None:
    code = (
        "import sys, controllers.model; "
        "bad = [m for m in ('mujoco', 'viser', 'fastapi') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, f"controllers.model pulled in {out.stdout} {out.stderr}"
