"""Unit tests of laws 5–9 (robust, adaptive, passivity-based) on Pinocchio models only.

The theorems are checked here in their continuous-time form, at random states: the closed
loop's q̈ comes from the *true* model's forward dynamics, the estimate's rate from the
controller's own update, and V̇ from the chain rule (Ṁ by central differences along q̇).
So "V̇ = −xᵀQx" below is an identity of the implementation (signs, P, the metric Γ, φ, Y_sl),
not of a simulation. ``tests/test_theory_laws_5_9.py`` checks the same claims on MuJoCo.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pinocchio as pin
import pytest

from controllers.adaptive import AdaptiveID
from controllers.base import (
    ParamError,
    Reference,
    State,
    Truth,
    error_lyapunov_matrix,
    get_controller_class,
    make_controller,
    second_order_gains,
)
from controllers.model import Payload, RobotModel
from controllers.passivity import PassivityBased
from controllers.passivity_adaptive import PassivityAdaptive
from controllers.passivity_robust import PassivityRobust, uub_level, uub_radius
from controllers.pseudo_inertia import PseudoInertiaMetric
from controllers.robust import RobustID, ultimate_bound_level, ultimate_bound_radius
from controllers.theta_estimate import (
    ExcitationWindow,
    ThetaMonitor,
    identifiable_basis,
    selected,
)
from scenes.robots import build_robot

OURS = ("robust_id", "adaptive_id", "passivity", "passivity_robust", "passivity_adaptive")
TRUE = Payload(0.8, (0.03, -0.02, 0.06), (0.002, 0.003, 0.004))


@pytest.fixture(scope="module", params=["planar2", "ur5"])
def robot(request: pytest.FixtureRequest):
    """(nominal without payload, true model with TRUE, a third model with 1.5 × TRUE)."""
    r = build_robot(request.param, armature=0.02)
    nominal = r.nominal
    heavier = Payload(1.5 * TRUE.mass, TRUE.com, tuple(1.5 * i for i in TRUE.inertia))
    return nominal, nominal.with_payload(TRUE), nominal.with_payload(heavier)


def random_case(model: RobotModel, seed: int):
    rng = np.random.default_rng(seed)
    n = model.nv
    q, dq = rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n)
    ref = Reference(
        q_d=q + rng.uniform(-0.3, 0.3, n),
        dq_d=dq + rng.uniform(-0.5, 0.5, n),
        ddq_d=rng.uniform(-2, 2, n),
    )
    return q, dq, ref


def forward(truth: RobotModel, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """q̈ of the true arm (B = 0) under τ."""
    return np.linalg.solve(truth.M(q), tau - truth.h(q, dq))


def Mdot(truth: RobotModel, q: np.ndarray, dq: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (truth.M(q + h * dq) - truth.M(q - h * dq)) / (2 * h)


def xvec(q, dq, ref):
    return np.concatenate((q - ref.q_d, dq - ref.dq_d))


# --------------------------------------------------------------------------- registry


def test_registered_with_schema_law_guarantee_and_json() -> None:
    for name in OURS:
        d = get_controller_class(name).describe()
        assert d["summary"] and d["law"] and d["guarantee"] and d["params"]
        assert d["family"] in ("Robust", "Adaptive", "Passivity-based")
        json.loads(json.dumps(d))


@pytest.mark.parametrize(
    ("name", "values", "message"),
    [
        ("robust_id", {"rho_form": "big"}, "expected one of constant, structured"),
        ("robust_id", {"alpha": 1.0}, "outside the allowed range [0, 0.999]"),
        ("robust_id", {"epsilon": -0.1}, "'epsilon': -0.1 is outside the allowed range"),
        ("adaptive_id", {"acceleration": "guess"}, "expected one of exact, finite_difference"),
        ("adaptive_id", {"adapt": "links"}, "expected one of payload, all"),
        ("passivity_adaptive", {"gamma": 0.0}, "'gamma': 0 is outside the allowed range"),
        ("passivity", {"Lambda": [1.0, 2.0, 3.0]}, "expected 1 or 2 numbers (one per joint)"),
        ("passivity_robust", {"uncertain": "none"}, "expected one of payload, all"),
    ],
)
def test_bad_parameters_name_what_is_expected(name: str, values: dict, message: str) -> None:
    model = build_robot("planar2").nominal
    with pytest.raises(ParamError, match=re.escape(message)):
        make_controller(name, model, values)


# --------------------------------------------------------------------------- law 5


def test_law5_torque_is_computed_torque_plus_the_robust_term(robot) -> None:
    nominal, _, _ = robot
    for eps in (0.0, 0.05, 1e3):
        c = RobustID(nominal, {"omega": 4.0, "rho": 3.0, "epsilon": eps})
        q, dq, ref = random_case(nominal, 1)
        tau = c.torque(State(0.0, q, dq, 0 * q), ref)
        Kp, Kd = second_order_gains(c.params, nominal.nv)
        P = error_lyapunov_matrix(Kp, Kd)
        x = xvec(q, dq, ref)
        w = P[nominal.nv :] @ x
        wn = np.linalg.norm(w)
        da = -3.0 * w / wn if wn > eps else -3.0 * w / eps
        a_q = ref.ddq_d - Kp * x[: nominal.nv] - Kd * x[nominal.nv :] + da
        np.testing.assert_allclose(tau, nominal.inverse_dynamics(q, dq, a_q), atol=1e-9)
        assert c.signals()["delta_a_norm"] == pytest.approx(min(3.0, 3.0 * wn / max(eps, 1e-300)))


def test_law5_structured_rho_is_the_formula() -> None:
    model = build_robot("planar2").nominal
    c = RobustID(model, {"rho_form": "structured", "alpha": 0.5, "gamma1": 2, "gamma2": 3})
    assert c.rho_of(0.4) == pytest.approx((2 * 0.4 + 3 * 0.16 + 5.0) / 0.5)
    assert math.isnan(c.ball)  # no ball is claimed for a state-dependent ρ


def test_law5_eta_is_the_true_acceleration_error_and_Vdot_obeys_the_bound(robot) -> None:
    """η = q̈ − a_q with the true dynamics; V̇ = −xᵀx + 2wᵀ(δa + η) ≤ bound when ‖η‖ ≤ ρ."""
    nominal, truth, heavier = robot
    n = nominal.nv
    c = RobustID(nominal, {"omega": 5.0, "rho": 1e3, "epsilon": 0.05})
    P = error_lyapunov_matrix(*second_order_gains(c.params, n))
    for seed in range(5):
        q, dq, ref = random_case(nominal, seed)
        state = State(0.0, q, dq, 0 * q)
        tau = c.torque(state, ref)
        V, bound = c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
        ddq = forward(truth, q, dq, tau)
        a_q = c._a_q
        eta = ddq - a_q
        # the closed form E a_q + M⁻¹(ĥ − h)
        M = truth.M(q)
        E = np.linalg.solve(M, nominal.M(q)) - np.eye(n)
        closed = E @ a_q + np.linalg.solve(M, nominal.h(q, dq) - truth.h(q, dq))
        np.testing.assert_allclose(eta, closed, atol=1e-9 * max(1, np.abs(closed).max()))
        assert c.signals()["eta_norm"] == pytest.approx(np.linalg.norm(eta), rel=1e-9)
        assert c.signals()["assumption_ok"] == 1.0  # ρ = 1000 covers it
        x = xvec(q, dq, ref)
        xdot = np.concatenate((x[n:], ddq - ref.ddq_d))
        Vdot = 2 * x @ P @ xdot
        assert V == pytest.approx(x @ P @ x)
        assert Vdot <= bound + 1e-9 * abs(bound)
        # the truth alone changes η (and the monitor); V is xᵀPx, no model in it
        c.lyapunov(state, ref, Truth(heavier, q, dq, np.zeros(n)))
        assert not np.isclose(c.signals()["eta_norm"], np.linalg.norm(eta))


def test_law5_ultimate_bound_closed_forms() -> None:
    P = np.diag([4.0, 1.0])
    assert ultimate_bound_level(P, np.eye(2), 2.0, 0.5) == pytest.approx(4.0 * 2.0 * 0.5 / 2)
    assert ultimate_bound_radius(P, np.eye(2), 2.0, 0.5) == pytest.approx(
        math.sqrt(4.0) * math.sqrt(2.0 * 0.5 / 2)
    )


def test_law5_chatter_epsilon_is_rho_lambda_T_over_2() -> None:
    c = RobustID(build_robot("planar2").nominal, {"omega": 5.0, "rho": 14.0})
    p22 = (1 + 2 / (2 * 25)) / (2 * 10)  # scalar Lyapunov equation, K_P = 25, K_D = 10
    assert c.chatter_epsilon(1e-3) == pytest.approx(14.0 * p22 * 1e-3 / 2, rel=1e-9)


# --------------------------------------------------------------------------- law 6


def law6_step(c: AdaptiveID, truth: RobotModel, q, dq, ref) -> tuple[np.ndarray, ...]:
    """τ and θ̂ at t = 0 and the estimate's rate θ̂̇ for the true q̈ (two calls, dt = 1e-6)."""
    tau = c.torque(State(0.0, q, dq, 0 * q), ref)
    ddq = forward(truth, q, dq, tau)
    th0 = c.theta_hat.copy()
    dt = 1e-6
    c.torque(State(dt, q, dq, ddq), ref)  # the update uses the previous period's data
    return tau, th0, (c.theta_hat - th0) / dt


@pytest.mark.parametrize("adapt", ["payload", "all"])
def test_law6_Vdot_is_minus_xQx_exactly(robot, adapt: str) -> None:
    """V = xᵀPx + θ̃ᵀΓθ̃ (true θ) has V̇ = −xᵀx along the true arm (control-laws.md law 6)."""
    nominal, truth, _ = robot
    n = nominal.nv
    for seed in range(3):
        c = AdaptiveID(nominal, {"omega": 6.0, "gamma": 3.0, "adapt": adapt, "projection": False})
        q, dq, ref = random_case(nominal, seed)
        tau, th0, rate = law6_step(c, truth, q, dq, ref)
        ddq = forward(truth, q, dq, tau)
        P = error_lyapunov_matrix(*second_order_gains(c.params, n))
        x = xvec(q, dq, ref)
        xdot = np.concatenate((x[n:], ddq - ref.ddq_d))
        err = (th0 - truth.theta).reshape(-1, 10)
        W = PseudoInertiaMetric(c.params.length).W
        Vdot = 2 * x @ P @ xdot + 2 * np.sum((err @ W) * rate.reshape(-1, 10)) / c.params.gamma
        assert Vdot == pytest.approx(-x @ x, rel=1e-5, abs=1e-9)
        # only the adapted bodies move
        moved = np.nonzero(np.abs(rate) > 0)[0]
        assert set(moved) <= set(selected(nominal, adapt))


def test_law6_with_the_true_theta_is_computed_torque(robot) -> None:
    nominal, truth, _ = robot
    c = AdaptiveID(truth, {"omega": 6.0})  # believes the truth: θ̂ = θ
    q, dq, ref = random_case(truth, 4)
    tau = c.torque(State(0.0, q, dq, 0 * q), ref)
    ct = make_controller("computed_torque", truth, {"omega": 6.0})
    np.testing.assert_allclose(tau, ct.torque(State(0.0, q, dq, 0 * q), ref), atol=1e-10)


def test_law6_finite_difference_uses_the_measured_velocity(robot) -> None:
    nominal, truth, _ = robot
    a = AdaptiveID(nominal, {"acceleration": "finite_difference", "gamma": 5.0})
    b = AdaptiveID(nominal, {"acceleration": "exact", "gamma": 5.0})
    q, dq, ref = random_case(nominal, 2)
    dq1 = dq + 0.01
    for c in (a, b):
        c.torque(State(0.0, q, dq, 0 * q), ref)
    a.torque(State(0.01, q, dq1, np.full(nominal.nv, 123.0)), ref)  # ddq ignored
    b.torque(State(0.01, q, dq1, (dq1 - dq) / 0.01), ref)  # the same q̈, given
    np.testing.assert_allclose(a.theta_hat, b.theta_hat, rtol=0, atol=1e-12)


def test_law6_without_projection_refuses_a_nonphysical_estimate() -> None:
    model = build_robot("planar2").nominal
    c = AdaptiveID(model, {"projection": False, "gamma": 1e5})
    q, dq, ref = random_case(model, 0)
    c.torque(State(0.0, q, dq, 0 * q), ref)
    with pytest.raises(ValueError, match="project"):
        c.torque(State(0.01, q, dq, np.full(2, 50.0)), ref)


def test_law6_V_uses_the_true_theta_and_state(robot) -> None:
    nominal, truth, heavier = robot
    n = nominal.nv
    c = AdaptiveID(nominal, {"omega": 6.0, "gamma": 3.0})
    q, dq, ref = random_case(nominal, 3)
    noisy = State(0.0, q + 0.01, dq, 0 * q)  # the law sees noise; V uses the true q
    c.torque(noisy, ref)
    P = error_lyapunov_matrix(*second_order_gains(c.params, n))
    x = xvec(q, dq, ref)
    m = PseudoInertiaMetric(c.params.length)
    for tm in (truth, heavier):
        V, bound = c.lyapunov(noisy, ref, Truth(tm, q, dq, np.zeros(n)))
        err = (c.theta_hat - tm.theta).reshape(-1, 10)[np.unique(c._idx // 10)]
        assert V == pytest.approx(x @ P @ x + m.norm2(err) / c.params.gamma)
        assert bound == pytest.approx(-x @ x)


def test_the_adaptive_and_robust_monitors_flag_unmodelled_damping(robot) -> None:
    nominal, truth, _ = robot
    n = nominal.nv
    q, dq, ref = random_case(nominal, 0)
    state = State(0.0, q, dq, 0 * q)
    for c in (
        AdaptiveID(nominal, {"adapt": "all"}),
        PassivityAdaptive(nominal, {"adapt": "all"}),
        PassivityRobust(nominal, {"rho": 100.0}),
    ):
        c.torque(state, ref)
        c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
        assert c.signals()["assumption_ok"] == 1.0
        c.lyapunov(state, ref, Truth(truth, q, dq, np.full(n, 0.1)))
        assert c.signals()["assumption_ok"] == 0.0


def test_law8_V_uses_the_true_M(robot) -> None:
    nominal, truth, heavier = robot
    n = nominal.nv
    c = PassivityRobust(nominal, {"rho": 1.0})
    q, dq, ref = random_case(nominal, 2)
    state = State(0.0, q, dq, 0 * q)
    c.torque(state, ref)
    e, r = q - ref.q_d, dq - ref.dq_d + c._L * (q - ref.q_d)
    for tm in (truth, heavier):
        V, _ = c.lyapunov(state, ref, Truth(tm, q, dq, np.zeros(n)))
        assert V == pytest.approx(0.5 * r @ tm.M(q) @ r + e @ (c._L * c._K * e))
        assert c.signals()["theta_err_norm"] == pytest.approx(
            np.linalg.norm(nominal.theta - tm.theta)
        )


# --------------------------------------------------------------------------- laws 7, 8, 9


def passivity_Vdot(c, truth: RobotModel, q, dq, ref, tau) -> tuple[float, float]:
    """(V̇ of ½rᵀMr + eᵀΛKe along the true arm, −eᵀΛKΛe − ėᵀKė)."""
    L, K = c._L, c._K
    ddq = forward(truth, q, dq, tau)
    e, de = q - ref.q_d, dq - ref.dq_d
    r = de + L * e
    rdot = ddq - ref.ddq_d + L * de
    M = truth.M(q)
    Vdot = r @ M @ rdot + 0.5 * r @ Mdot(truth, q, dq) @ r + 2 * e @ (L * K * de)
    return float(Vdot), float(-e @ (L * K * L * e) - de @ (K * de))


def test_law7_Vdot_is_the_bound_with_the_exact_model(robot) -> None:
    _, truth, heavier = robot
    n = truth.nv
    for form in ("per_inertia", "raw"):
        c = PassivityBased(truth, {"Lambda": 3.0, "gain_form": form, "K": 7.0})
        for seed in range(3):
            q, dq, ref = random_case(truth, seed)
            state = State(0.0, q, dq, 0 * q)
            tau = c.torque(state, ref)
            Vdot, bound = passivity_Vdot(c, truth, q, dq, ref, tau)
            assert Vdot == pytest.approx(bound, rel=1e-6, abs=1e-9)
            V, b = c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
            assert b == pytest.approx(bound)
            e, r = q - ref.q_d, dq - ref.dq_d + 3.0 * (q - ref.q_d)
            assert V == pytest.approx(0.5 * r @ truth.M(q) @ r + e @ (3.0 * c._K * e))
            # V uses the true M: another truth, another V
            V2, _ = c.lyapunov(state, ref, Truth(heavier, q, dq, np.zeros(n)))
            assert V2 == pytest.approx(0.5 * r @ heavier.M(q) @ r + e @ (3.0 * c._K * e))
            assert V2 != pytest.approx(V)


def test_law7_per_inertia_gain_is_k_times_the_neutral_inertia(robot) -> None:
    nominal, _, _ = robot
    c = PassivityBased(nominal, {"k": 4.0})
    M0 = nominal.M(pin.neutral(nominal.model))
    np.testing.assert_allclose(c._K, 4.0 * np.diag(M0))


def test_law8_with_rho_zero_is_law7_and_obeys_the_bound(robot) -> None:
    nominal, truth, _ = robot
    n = nominal.nv
    q, dq, ref = random_case(nominal, 5)
    state = State(0.0, q, dq, 0 * q)
    a = PassivityRobust(nominal, {"rho": 0.0}).torque(state, ref)
    b = PassivityBased(nominal).torque(state, ref)
    np.testing.assert_allclose(a, b, atol=1e-9)
    err = np.linalg.norm(nominal.theta - truth.theta)
    for uncertain in ("payload", "all"):
        for eps in (0.0, 0.3, 100.0):
            c = PassivityRobust(
                nominal, {"rho": 1.01 * err, "epsilon": eps, "uncertain": uncertain}
            )
            for seed in range(3):
                q, dq, ref = random_case(nominal, seed)
                state = State(0.0, q, dq, 0 * q)
                tau = c.torque(state, ref)
                Vdot, _ = passivity_Vdot(c, truth, q, dq, ref, tau)
                _, bound = c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
                assert Vdot <= bound + 1e-9
                s = c.signals()
                assert s["theta_err_norm"] == pytest.approx(err)
                assert s["assumption_ok"] == 1.0  # only the payload is wrong here
    c = PassivityRobust(nominal, {"rho": 0.5 * err})
    c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
    assert c.signals()["assumption_ok"] == 0.0


def test_law8_uub_closed_forms() -> None:
    L, K = np.array([2.0]), np.array([3.0])
    # n = 1, µ1 = µ2 = 1: P = [[½·4 + 6, 1], [1, ½]], Q = diag(12, 3)
    P = np.array([[8.0, 1.0], [1.0, 0.5]])
    Qh = np.diag([12.0**-0.5, 3.0**-0.5])
    level = 0.7 * np.linalg.eigvalsh(Qh @ P @ Qh)[-1]
    assert uub_level(1.0, L, K, 0.7) == pytest.approx(level)
    assert uub_radius(1.0, 1.0, L, K, 0.7) == pytest.approx(
        math.sqrt(level / np.linalg.eigvalsh(P)[0])
    )


@pytest.mark.parametrize("adapt", ["payload", "all"])
def test_law9_Vdot_is_the_bound_exactly(robot, adapt: str) -> None:
    """V = ½rᵀMr + eᵀΛKe + ½θ̃ᵀΓθ̃ (true M, θ) has V̇ = −eᵀΛKΛe − ėᵀKė (law 9)."""
    nominal, truth, heavier = robot
    n = nominal.nv
    for seed in range(3):
        c = PassivityAdaptive(nominal, {"gamma": 2.0, "adapt": adapt, "projection": False})
        q, dq, ref = random_case(nominal, seed)
        tau = c.torque(State(0.0, q, dq, 0 * q), ref)  # first call: no update
        th0 = c.theta_hat.copy()
        dt = 1e-7
        tau1 = c.torque(State(dt, q, dq, 0 * q), ref)  # θ̂ moved by dt θ̂̇, τ with it
        rate = (c.theta_hat - th0) / dt
        Vdot, bound = passivity_Vdot(c, truth, q, dq, ref, tau)
        err = (th0 - truth.theta).reshape(-1, 10)
        W = PseudoInertiaMetric(c.params.length).W
        Vdot += np.sum((err @ W) * rate.reshape(-1, 10)) / c.params.gamma
        assert Vdot == pytest.approx(bound, rel=1e-5, abs=1e-8)
        assert np.abs(tau1 - tau).max() < 1e-4  # a dt step moves τ by O(dt)
        # V with the true θ: another truth, another V (θ̂ and the state unchanged)
        state = State(dt, q, dq, 0 * q)
        V1, _ = c.lyapunov(state, ref, Truth(truth, q, dq, np.zeros(n)))
        V2, _ = c.lyapunov(state, ref, Truth(heavier, q, dq, np.zeros(n)))
        e = q - ref.q_d
        r = dq - ref.dq_d + c._L * e
        for V, tm in ((V1, truth), (V2, heavier)):
            th = (c.theta_hat - tm.theta).reshape(-1, 10)
            J = PseudoInertiaMetric(c.params.length).to_J(th[np.unique(c._idx // 10)])
            expect = 0.5 * r @ tm.M(q) @ r + e @ (c._L * c._K * e) + np.sum(J * J) / 4.0
            assert V == pytest.approx(expect)


def test_law9_torque_is_slotine_li_with_the_estimate(robot) -> None:
    nominal, truth, _ = robot
    c = PassivityAdaptive(truth)  # θ̂(0) = θ: the law is law 7 with the exact model
    q, dq, ref = random_case(truth, 6)
    state = State(0.0, q, dq, 0 * q)
    np.testing.assert_allclose(
        c.torque(state, ref), PassivityBased(truth).torque(state, ref), atol=1e-9
    )


def test_a_new_believed_payload_restarts_the_estimate(robot) -> None:
    nominal, truth, _ = robot
    c = PassivityAdaptive(nominal, {"gamma": 5.0})
    q, dq, ref = random_case(nominal, 1)
    c.torque(State(0.0, q, dq, 0 * q), ref)
    c.torque(State(0.01, q, dq, 0 * q), ref)
    assert not np.allclose(c.theta_hat, nominal.theta)
    c.update_params(gamma=2.0)  # a gain edit keeps θ̂
    assert not np.allclose(c.theta_hat, nominal.theta)
    c.set_model(truth)
    np.testing.assert_array_equal(c.theta_hat, truth.theta)


# --------------------------------------------------------------------------- θ machinery


def test_pseudo_inertia_round_trip_metric_and_consistency(robot) -> None:
    _, truth, _ = robot
    rng = np.random.default_rng(0)
    for ell in (0.3, 1.0):
        m = PseudoInertiaMetric(ell)
        T = truth.theta.reshape(-1, 10)
        np.testing.assert_allclose(m.from_J(m.to_J(T)), T, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(m.to_J(T))[:, 0] > 0)  # real bodies: J ≻ 0
        assert m.consistent(T, 1e-9)
        x = rng.normal(size=10)
        assert x @ m.W @ x == pytest.approx(np.sum(m.to_J(x[None]) ** 2))
        for _ in range(200):
            R = rng.normal(size=(2, 10)) * 0.3
            R[:, 0] = np.abs(R[:, 0]) + 0.05
            R[:, [4, 6, 9]] += 0.4
            lam = np.linalg.eigvalsh(m.to_J(R))[:, 0].min()
            if abs(lam - 1e-3) > 1e-12:
                assert m.consistent(R, 1e-3) == (lam > 1e-3)
        # near-singular J (two eigenvalues at 1e-8 next to O(1) ones) is still judged right
        lam, U = np.linalg.eigh(m.to_J(T))
        lam[:, :2] = 1e-8
        near = m.from_J(np.einsum("bij,bj,bkj->bik", U, lam, U))
        assert m.consistent(near, 0.99e-8) and not m.consistent(near, 1.01e-8)


def test_projection_is_nonexpansive_towards_any_consistent_theta(robot) -> None:
    """The eigenvalue clip is the W-nearest consistent θ: ‖P(θ̂) − θ‖_W ≤ ‖θ̂ − θ‖_W."""
    _, truth, _ = robot
    m = PseudoInertiaMetric(0.5)
    rng = np.random.default_rng(1)
    T = truth.theta.reshape(-1, 10)
    for _ in range(50):
        bad = T + rng.normal(size=T.shape) * 0.5
        fixed, changed = m.project(bad, 1e-8)
        assert m.consistent(fixed, 0.99e-8)
        assert not m.project(fixed, 1e-8)[1]  # projected once, left alone after
        d0 = np.einsum("bi,ij,bj->", bad - T, m.W, bad - T)
        d1 = np.einsum("bi,ij,bj->", fixed - T, m.W, fixed - T)
        assert d1 <= d0 + 1e-12
        if not changed:
            np.testing.assert_array_equal(fixed, bad)
    same, changed = m.project(T, 1e-9)
    assert not changed and same is T


def test_identifiable_directions() -> None:
    planar = build_robot("planar2").nominal
    ur5 = build_robot("ur5").nominal
    # a planar arm about y sees m, m c_x, m c_z and I_yy of a body, nothing else
    assert identifiable_basis(planar, selected(planar, "payload")).shape == (10, 4)
    assert identifiable_basis(ur5, selected(ur5, "payload")).shape == (10, 10)
    assert identifiable_basis(planar, selected(planar, "all")).shape[1] == 6


def test_a_planar_arm_cannot_separate_the_payload_mass_from_the_links() -> None:
    """Adapting every body of planar2, the payload-mass direction is not identifiable: it
    lies partly outside the span of Yᵀ (m₂ enters only with link 1's I and m c)."""
    m = build_robot("planar2").nominal
    idx = selected(m, "all")
    U = identifiable_basis(m, idx)
    e_mass = np.zeros(idx.size)
    e_mass[m.payload_slice.start] = 1.0
    assert np.linalg.norm(e_mass - U @ (U.T @ e_mass)) > 0.1
    # with the links known (payload only), the mass is identifiable
    idx = selected(m, "payload")
    U = identifiable_basis(m, idx)
    e_mass = np.eye(10)[0]
    assert np.linalg.norm(e_mass - U @ (U.T @ e_mass)) < 1e-9


def test_excitation_window_integrates_over_the_last_T() -> None:
    U = np.eye(2)
    w = ExcitationWindow(U, window=1.0)
    Y = np.array([[1.0, 0.0], [0.0, 2.0]])
    for _ in range(50):  # 0.5 s of Y
        w.add(Y, 0.01)
    assert w.level == pytest.approx(0.5, rel=1e-9)  # λmin of 0.5·diag(1, 4)
    for _ in range(100):  # 1 s of zeros: the window forgets
        w.add(np.zeros((2, 2)), 0.01)
    assert w.level == pytest.approx(0.0, abs=1e-12)
    w.reset()
    assert math.isnan(w.level)


def test_monitor_reads_the_payload_from_theta(robot) -> None:
    nominal, truth, _ = robot
    mon = ThetaMonitor(nominal)
    err = mon.update(truth.theta, truth)
    np.testing.assert_allclose(err, 0.0, atol=1e-15)
    v = mon.values
    assert v["payload_mass_hat"] == pytest.approx(TRUE.mass)
    hat = [v[f"payload_com_hat_{a}"] for a in "xyz"]
    np.testing.assert_allclose(hat, TRUE.com, atol=1e-12)  # in the ee frame, as Payload.com
    assert [v[f"payload_com_{a}"] for a in "xyz"] == list(TRUE.com)
    assert v["theta_err_norm"] == 0.0
