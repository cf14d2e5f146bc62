"""Unit tests of laws 10–14 and the torque-limit block (no simulation run: models and numpy)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import saturation
from controllers.base import (
    ParamError,
    Reference,
    State,
    Truth,
    get_controller_class,
    make_controller,
)
from controllers.model import Payload, RobotModel
from controllers.saturation import (
    SaturationError,
    clip_torque,
    dual_torque,
    optimize_torque,
    qp_torque,
    weighting_matrix,
)
from scenes.robots import build_robot

# --------------------------------------------------------------------------- law 11: the QP


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + 0.2 * np.eye(n)


def _kkt_residual(tau, tau0, Pi, lo, hi) -> float:
    """Largest violation of the KKT conditions of min (τ−τ0)ᵀΠ(τ−τ0), lo ≤ τ ≤ hi."""
    grad = Pi @ (tau - tau0)  # = −(λ_max − λ_min)/2 at the optimum
    at_lo, at_hi = tau <= lo + 1e-9, tau >= hi - 1e-9
    free = ~(at_lo | at_hi)
    worst = float(np.abs(grad[free]).max()) if free.any() else 0.0
    worst = max(worst, float(np.maximum(-grad[at_lo], 0).max()) if at_lo.any() else 0.0)
    worst = max(worst, float(np.maximum(grad[at_hi], 0).max()) if at_hi.any() else 0.0)
    return max(worst, float(np.maximum(lo - tau, 0).max()), float(np.maximum(tau - hi, 0).max()))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4))
def test_qp_solver_matches_our_dual_solution(seed: int, n: int) -> None:
    """DAQP (through qpsolvers) and our projected Gauss–Seidel on the dual agree."""
    rng = np.random.default_rng(seed)
    M = _spd(rng, n)
    Pi, Pi_inv = weighting_matrix("inertia", M)
    assert np.allclose(Pi @ Pi_inv, np.eye(n), atol=1e-8)
    hi = rng.uniform(0.5, 3.0, n)
    lo = -rng.uniform(0.5, 3.0, n)
    tau0 = rng.normal(0, 4.0, n)
    tau_qp = qp_torque(tau0, Pi, lo, hi)
    tau_dual, lam = dual_torque(tau0, Pi_inv, lo, hi)
    assert np.all(lam >= 0.0)
    scale = 1.0 + np.abs(tau0).max()
    assert np.allclose(tau_qp, tau_dual, atol=1e-6 * scale), (tau_qp, tau_dual)
    assert _kkt_residual(tau_dual, tau0, Pi, lo, hi) < 1e-6 * scale * np.abs(Pi).max()
    # complementary slackness: a multiplier is positive only on an active limit
    N_tau = np.concatenate([tau_dual - hi, lo - tau_dual])
    assert np.all(np.abs(lam * N_tau) < 1e-6 * scale**2)


def test_small_case_by_hand() -> None:
    """Π = diag(1, 4), limits ±1: separable, so the optimum is the clip; the dual says λ."""
    Pi = np.diag([1.0, 4.0])
    lo, hi = -np.ones(2), np.ones(2)
    tau0 = np.array([3.0, -0.5])
    tau, lam = dual_torque(tau0, np.linalg.inv(Pi), lo, hi)
    assert np.allclose(tau, [1.0, -0.5]) and np.allclose(qp_torque(tau0, Pi, lo, hi), tau)
    # τ* = τ0 − Π⁻¹(λ_max − λ_min): λ_max,1 = Π11 (τ0,1 − 1) = 2, all others 0
    assert np.allclose(lam, [2.0, 0.0, 0.0, 0.0])


def test_coupled_case_differs_from_clipping() -> None:
    """With a coupled Π the optimum moves the unsaturated joint too (clipping would not)."""
    M = np.array([[2.0, 0.9], [0.9, 0.5]])
    Pi, Pi_inv = weighting_matrix("inertia", M)
    lo, hi = -np.ones(2), np.ones(2)
    tau0 = np.array([3.0, 0.2])
    tau = qp_torque(tau0, Pi, lo, hi)
    assert tau[0] == pytest.approx(1.0)
    assert abs(tau[1] - 0.2) > 0.1  # coupled: joint 2 changes
    a, a0, a_clip = (np.linalg.solve(M, x) for x in (tau, tau0, clip_torque(tau0, lo, hi)))
    # the optimum is the feasible acceleration closest to a0 (Q = I): closer than clipping's
    assert np.linalg.norm(a - a0) < np.linalg.norm(a_clip - a0)
    assert np.allclose(tau, dual_torque(tau0, Pi_inv, lo, hi)[0], atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6))
def test_identity_weighting_is_clipping(seed: int, n: int) -> None:
    """Π = I separates joint by joint: the solver's optimum is exactly the clipped τ0."""
    rng = np.random.default_rng(seed)
    lim = rng.uniform(0.5, 2.0, n)
    tau0 = rng.normal(0, 3.0, n)
    I = np.eye(n)
    assert np.allclose(qp_torque(tau0, I, -lim, lim), clip_torque(tau0, -lim, lim), atol=1e-9)
    assert np.array_equal(optimize_torque(tau0, -lim, lim, "identity"), np.clip(tau0, -lim, lim))


def test_inside_the_limits_nothing_changes() -> None:
    M = np.diag([1.0, 2.0])
    tau0 = np.array([0.3, -0.2])
    assert optimize_torque(tau0, -np.ones(2), np.ones(2), "inertia", M) is tau0


def test_bad_inputs_name_what_was_expected() -> None:
    with pytest.raises(SaturationError, match="weighting: expected one of inertia, identity"):
        weighting_matrix("diag", np.eye(2))
    with pytest.raises(SaturationError, match="needs M"):
        optimize_torque(np.array([5.0, 0.0]), -np.ones(2), np.ones(2), "inertia", None)
    with pytest.raises(SaturationError, match="finite u_min < u_max"):
        dual_torque(np.zeros(2), np.eye(2), np.ones(2), -np.ones(2))
    with pytest.raises(SaturationError, match=r"shape \(2,\)"):
        dual_torque(np.zeros(2), np.eye(2), -np.ones(3), np.ones(3))


def test_qp_fits_the_control_period() -> None:
    """The per-step QP (Π from M̂, DAQP) costs far less than a 1 ms control period.

    Measured on the 2-core machine: ~45 µs (2 joints) and ~50 µs (7 joints) per saturated
    step including Π = M⁻ᵀM⁻¹; the bound allows 10x for a loaded CI machine.
    """
    rng = np.random.default_rng(1)
    for n in (2, 7):
        M = _spd(rng, n)
        lim = np.ones(n)
        taus = rng.normal(0, 5.0, (300, n))
        optimize_torque(taus[0], -lim, lim, "inertia", M)  # warm up
        t0 = time.perf_counter()
        for tau0 in taus:
            optimize_torque(tau0, -lim, lim, "inertia", M)
        per_step = (time.perf_counter() - t0) / len(taus)
        assert per_step < 5e-4, f"{n} joints: {per_step * 1e6:.0f} µs per QP"
    assert saturation.QP_SOLVER == "daqp"


# --------------------------------------------------------------------------- helpers


OURS = ("sliding_mode",)


def planar2(payload: float = 0.0) -> RobotModel:
    return build_robot("planar2").truth.with_payload(Payload(mass=payload))


def state_ref(n: int, seed: int) -> tuple[State, Reference]:
    rng = np.random.default_rng(seed)
    q, dq = rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n)
    ref = Reference(q_d=rng.uniform(-1, 1, n), dq_d=rng.uniform(-1, 1, n), ddq_d=rng.normal(size=n))
    return State(0.0, q, dq, np.zeros(n)), ref


@pytest.mark.parametrize("name", OURS)
def test_registered_with_schema_law_and_guarantee(name: str) -> None:
    d = get_controller_class(name).describe()
    assert d["summary"] and d["law"] and d["params"] and d["guarantee"]
    for spec in d["params"].values():
        assert spec["unit"] is not None and spec["help"]


# --------------------------------------------------------------------------- law 13


def test_sat_is_linear_inside_the_layer_and_sign_outside() -> None:
    from controllers.sliding_mode import sat

    s = np.array([-2.0, -0.05, 0.0, 0.05, 2.0])
    assert np.allclose(sat(s, 0.1), [-1, -0.5, 0, 0.5, 1])
    assert np.array_equal(sat(s, 0.0), np.sign(s))


def test_sliding_mode_torque_is_the_law() -> None:
    """τ = M̂a + Ĉv + ĝ − K sat(s/Φ) with s = ė + λe, v = q̇_d − λe, a = q̈_d − λė."""
    m = planar2()
    c = make_controller("sliding_mode", m, {"K": [7.0, 3.0], "Phi": 0.2, "Lambda": 4.0})
    for seed in range(5):
        st_, ref = state_ref(2, seed)
        e, de = st_.q - ref.q_d, st_.dq - ref.dq_d
        s, v, a = de + 4 * e, ref.dq_d - 4 * e, ref.ddq_d - 4 * de
        want = m.M(st_.q) @ a + m.C(st_.q, st_.dq) @ v + m.g(st_.q)
        want -= np.array([7.0, 3.0]) * np.clip(s / 0.2, -1, 1)
        assert np.allclose(c.torque(st_, ref), want, atol=1e-12)


def test_sliding_mode_certificate_with_exact_and_wrong_models() -> None:
    """V = ½sᵀMs; the bound −sᵀK sat + Σ|s_i||d_i| is ≥ the exact V̇ = −sᵀK sat + sᵀd."""
    true = planar2(0.5)
    for believed, zero_d in ((true, True), (planar2(0.0), False)):
        c = make_controller("sliding_mode", believed, {"K": 20.0, "Phi": 0.1})
        st_, ref = state_ref(2, 3)
        c.torque(st_, ref)
        truth = Truth(true, st_.q, st_.dq, np.zeros(2))
        V, bound = c.lyapunov(st_, ref, truth)
        s, d = c.model_error(truth, ref)
        assert V == pytest.approx(0.5 * s @ true.M(st_.q) @ s)
        exact = -s @ (20.0 * np.clip(s / 0.1, -1, 1)) + s @ d
        assert bound >= exact - 1e-12
        assert (np.abs(d).max() < 1e-12) == zero_d
        sig = c.signals()
        assert set(sig) == set(c.signal_names()) and "d_over_K" in sig


def test_sliding_mode_rejects_bad_gains() -> None:
    with pytest.raises(ParamError, match="'Phi'.*outside the allowed range"):
        make_controller("sliding_mode", planar2(), {"Phi": -0.1})
    with pytest.raises(ParamError, match="expected 1 or 2 numbers"):
        make_controller("sliding_mode", planar2(), {"K": [1.0, 2.0, 3.0]})
