"""The claims of control-laws.md laws 10–14, checked on the simulated MuJoCo plant.

Every run goes through ``scenes.simulation.Simulation`` (MuJoCo plant with the true payload,
the controller on Pinocchio with the believed one), physics dt = 1 ms, RK4, control every
physics step unless a test says otherwise. Each claim is paired with a run that breaks its
assumption and must then fail the same check.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from scenes.scenario import load_scenario, scenario_from_dict
from scenes.simulation import Simulation
from scenes.trace import Trace


def simulate(spec: dict[str, Any], *, ok: bool = True) -> Simulation:
    sim = Simulation(scenario_from_dict(spec))
    tr = sim.run()
    if ok:
        assert tr.status == "ok", tr.message
    return sim


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def signal_matrix(tr: Trace, prefix: str, n: int) -> np.ndarray:
    return np.stack([tr.signals[f"{prefix}{i}"] for i in range(n)], axis=1)


# --------------------------------------------------------------------------- law 11: limits


def test_torque_optimization_recovers_most_of_the_ideal_step() -> None:
    """Catalog 44: a large step on planar2 with limits at 40 % of the effort limits.

    RMS ‖e‖ over the run: ideal < optimized (qp, Π = M⁻ᵀM⁻¹) < clipped. Measured: 0.433,
    0.609, 1.812 rad: the QP recovers (1.812 − 0.609)/(1.812 − 0.433) = 87 % of what
    clipping loses; the test asks for more than two thirds.
    """
    sc = load_scenario("44_planar2_torque_limits_qp")
    assert sc.limits.torque == "qp" and sc.limits.weighting == "inertia"
    out = {}
    for mode in ("none", "clip", "qp"):
        d = {"limits": {"torque": mode, "scale": sc.limits.scale}}
        tr = Simulation(sc.replace(**d)).run()
        assert tr.status == "ok", tr.message
        out[mode] = (rms(tr.e), float(np.abs(tr.tau).max(axis=0).max()), tr)
    ideal, clip, qp = out["none"][0], out["clip"][0], out["qp"][0]
    assert ideal < qp < clip, out
    assert (clip - qp) / (clip - ideal) > 2 / 3, (ideal, qp, clip)
    lim = 50.0 * sc.limits.scale  # planar2: 50 N·m per joint
    assert out["none"][1] > 3 * lim  # the ideal run needs far more torque than allowed
    for mode in ("clip", "qp"):
        assert out[mode][1] <= lim + 1e-9
    # clipping first sends joint 1 the wrong way (catalog 45: down to −0.42 rad, target
    # +1.5 rad from 0); the optimized run never does
    assert out["clip"][2].q[:, 0].min() < -0.3 and out["qp"][2].q[:, 0].min() >= -1e-9
    # identity weighting is plain clipping: the same run, bit for bit
    tr_id = Simulation(
        sc.replace(limits={"torque": "qp", "weighting": "identity", "scale": 0.4})
    ).run()
    assert np.array_equal(tr_id.tau, out["clip"][2].tau)


# --------------------------------------------------------------------------- law 13: sliding


Q0 = np.array([0.3, 0.6])
SWING = {  # starts at rest at Q0: e(0) = ė(0) = 0
    "type": "sinusoid",
    "amplitude": 0.4,
    "frequency": 0.5,
    "phase": float(np.pi / 2),
    "center": (Q0 - 0.4).tolist(),
}


def sliding_run(K: float, Phi: float, Lambda: float = 5.0, payload: float = 0.3) -> Trace:
    return simulate(
        {
            "robot": "planar2",
            "duration": 4.0,
            "initial": {"q": Q0.tolist()},
            "trajectory": SWING,
            "controller": {
                "name": "sliding_mode",
                "params": {"K": K, "Phi": Phi, "Lambda": Lambda},
            },
            "payload": {"true": {"mass": payload}, "believed": {"mass": 0.0}},
        }
    ).trace


def big_jumps(u: np.ndarray, K: float) -> int:
    """Control periods in which the switching torque jumps by more than K (of its 2K range)."""
    return int(np.count_nonzero(np.abs(np.diff(u, axis=0)) > K))


def test_sliding_mode_error_ends_within_the_layer_bound() -> None:
    """K > |d| (0.3 kg payload the model does not know): |e_i| ends below Φ/λ.

    Measured: max|d_i|/K = 0.80, final-second max |e| = (0.044, 0.021) rad against
    Φ/λ = 0.06. With K = 3 < |d| the same run ends far outside (0.73 rad).
    """
    K, Phi, lam = 15.0, 0.3, 5.0
    tr = sliding_run(K, Phi, lam)
    assert np.nanmax(tr.signals["d_over_K"]) < 1.0  # the assumption holds all along
    last = tr.t > tr.t[-1] - 1.0
    assert np.abs(tr.e[last]).max() < Phi / lam
    s = signal_matrix(tr, "s", 2)
    np.testing.assert_allclose(s[:-1], (tr.de + lam * tr.e)[:-1], atol=1e-12)  # s = ė + λe
    assert np.abs(s[last]).max() <= Phi  # inside the boundary layer
    assert not tr.violations().any()  # V̇ within the theorem's bound throughout
    weak = sliding_run(3.0, Phi, lam)
    assert np.nanmax(weak.signals["d_over_K"]) > 1.0
    assert np.abs(weak.e[weak.t > weak.t[-1] - 1.0]).max() > 3 * Phi / lam


def test_the_equivalent_control_cancels_the_model_error() -> None:
    """Holding a pose with a payload the model ignores, d = ĝ − g is constant: inside the layer
    the averaged switching term u_eq tends to −d, and s to Φd/K (−K s/Φ = −d in the layer)."""
    K, Phi = 15.0, 0.3
    tr = simulate(
        {
            "robot": "planar2",
            "duration": 3.0,
            "initial": {"q": Q0.tolist()},
            "trajectory": {"type": "setpoint", "target": Q0.tolist()},
            "controller": {"name": "sliding_mode", "params": {"K": K, "Phi": Phi}},
            "payload": {"true": {"mass": 0.3}},
        }
    ).trace
    u_eq, d, s = (signal_matrix(tr, k, 2)[-1] for k in ("u_eq", "d", "s"))
    assert np.abs(d).min() > 1.0  # a real model error (N·m)
    assert np.allclose(u_eq, -d, rtol=1e-3), (u_eq, d)
    assert np.allclose(s, Phi * d / K, rtol=1e-3), (s, d)


def test_sliding_mode_chatters_as_the_layer_vanishes() -> None:
    """Φ = 0 (sign(s)): the switching torque jumps by more than K in most periods; Φ = 0.3
    never does. Measured in the last second: 1401 jumps (Φ = 0) and 0 (Φ = 0.3). The
    sampled law chatters as soon as Φ < K T_c/M_ii (the docstring's discrete-time remark)."""
    K = 15.0
    smooth, sharp = sliding_run(K, 0.3), sliding_run(K, 0.0)
    last = smooth.t > 3.0
    u_smooth = signal_matrix(smooth, "u_sw", 2)[last]
    u_sharp = signal_matrix(sharp, "u_sw", 2)[sharp.t > 3.0]
    assert big_jumps(u_smooth, K) == 0
    assert big_jumps(u_sharp, K) > 500
    # a layer thinner than K T_c/M_22 (= 0.024 rad/s here) chatters too; 0.1 does not
    # (measured 1427 and 0 jumps)
    for Phi, chatters in ((0.01, True), (0.1, False)):
        tr = sliding_run(K, Phi)
        jumps = big_jumps(signal_matrix(tr, "u_sw", 2)[tr.t > 3.0], K)
        assert (jumps > 500) if chatters else (jumps == 0), (Phi, jumps)
    # the torque itself chatters: its total variation is many times larger
    tv = [np.abs(np.diff(tr.tau[tr.t > 3.0], axis=0)).sum() for tr in (smooth, sharp)]
    assert tv[1] > 20 * tv[0], tv


@pytest.mark.parametrize("Phi", [0.3])
def test_sliding_mode_with_exact_model_tracks_closely(Phi: float) -> None:
    tr = sliding_run(15.0, Phi, payload=0.0)
    assert np.nanmax(tr.signals["d_over_K"]) == 0.0
    assert np.abs(tr.e).max() < 1e-3


# --------------------------------------------------------------------------- law 10: Cartesian


def settle(tr: Trace, tol: float) -> float:
    from scenes.metrics import settling_time

    ts = settling_time(tr.t, tr.e_norm, tol)
    assert ts is not None, f"never settled within {tol} (final {tr.e_norm[-1]:.3g})"
    return ts


@pytest.mark.parametrize(
    "scheme,ratio",
    [("transpose_jacobian", 1.6), ("inverse_jacobian", 1.3)],
)
def test_the_same_cartesian_step_settles_differently_at_two_configurations(
    scheme: str, ratio: float
) -> None:
    """A 5 cm step of the hand along x (catalog 40 and 41), from the elbow at 1.6 rad and at
    0.8 rad. Measured settling times to 1 mm: transpose 0.292 s vs 0.600 s, inverse 0.571 s vs
    0.857 s; the manipulability at the start is 1.00 vs 0.72."""
    bent = load_scenario("40_planar2_transpose_jacobian")
    stretched = load_scenario("41_planar2_transpose_jacobian_stretched")
    gains = {"transpose_jacobian": {}, "inverse_jacobian": {"K_P": 100.0, "K_D": 20.0}}[scheme]
    ctrl = {"name": scheme, "params": gains}
    runs = [Simulation(sc.replace(controller=ctrl)).run() for sc in (bent, stretched)]
    ts = [settle(tr, 1e-3) for tr in runs]
    assert ts[1] > ratio * ts[0], ts
    w = [tr.signals["manipulability"][0] for tr in runs]
    assert w[0] > w[1]


def test_transpose_jacobian_set_point_certificate() -> None:
    """Exact ĝ, set-point: V = ½q̇ᵀMq̇ + ½δXᵀK_PδX never rises (measured at most 3e-7 V(0): the hold),
    V(t) − V(0) matches ∫ −ẊᵀK_DẊ, and the hand reaches X_d."""
    from scipy.integrate import cumulative_trapezoid

    tr = Simulation(load_scenario("40_planar2_transpose_jacobian")).run()
    V = tr.V
    assert np.diff(V).max() <= 1e-6 * V[0]
    assert not tr.violations().any()
    drift = np.abs(V - V[0] - cumulative_trapezoid(tr.Vdot_bound, tr.t, initial=0.0)).max()
    assert drift < 0.02 * V[0], drift  # measured 1.05 % of V(0): the zero-order hold
    assert tr.e_norm[-1] < 1e-6


def test_transpose_jacobian_offset_with_a_wrong_payload() -> None:
    """With a 0.5 kg payload the model ignores the hand stops where JᵀK_PδX = g − ĝ (the
    Cartesian spring carries the unmodelled weight); the offset follows from the final q."""
    sc = load_scenario("40_planar2_transpose_jacobian").replace(
        payload={"true": {"mass": 0.5}, "believed": {"mass": 0.0}}, duration=4.0
    )
    sim = Simulation(sc)
    tr = sim.run()
    q = tr.q[-1]
    truth, nominal = sim.robot.truth, sim.robot.nominal
    J = truth.J(q)[[0, 2]]
    dX = -tr.e[-1][[0, 2]]  # X_d − X
    K_P = sc.controller.params["K_P"]
    assert np.linalg.norm(dX) > 1e-2  # a real offset (m)
    assert np.allclose(J.T @ (K_P * dX), truth.g(q) - nominal.g(q), atol=1e-6)


def test_cartesian_schemes_follow_a_cartesian_circle() -> None:
    """Catalog 39: a 10 cm circle at 0.5 Hz in the plane of planar2, ramped in over 0.5 s.

    Transpose: the hand lags by 3.7 mm at most after 2 s; V is no longer monotone (it rises
    in 56 % of the periods: the moving target feeds energy in), and the reported bound with
    its Ẋ_d terms is V̇: V(t) − V(0) = ∫bound up to the zero-order hold (measured 0.63 % of
    ∫|bound|, 2.6e-3 J at dt = 1 ms and 1.3e-3 J at 0.5 ms), while the set-point bound
    −ẊᵀK_DẊ misses by the whole ∫|bound|. Inverse: no velocity feed-forward, its joint damping
    brakes the hand, which lags by 6.8 cm; it reports no V.
    """
    from scipy.integrate import cumulative_trapezoid

    sc = load_scenario("39_planar2_transpose_jacobian_circle")
    assert sc.trajectory.to_dict()["type"] == "cartesian_circle"

    def drift(tr: Trace, bound: np.ndarray) -> float:
        return float(np.abs(tr.V - tr.V[0] - cumulative_trapezoid(bound, tr.t, initial=0)).max())

    sim = Simulation(sc)
    tr = sim.run()
    assert tr.status == "ok" and tr.error_space == "task"
    late = tr.t > 2.0
    assert tr.e_norm[late].max() < 0.006
    assert np.mean(np.diff(tr.V) > 0) > 0.3
    scale = float(np.trapezoid(np.abs(tr.Vdot_bound), tr.t))
    assert drift(tr, tr.Vdot_bound) < 0.02 * scale
    m, K_D = sim.robot.truth, sc.controller.params["K_D"]
    Xdot = np.array([(m.J(q) @ dq)[[0, 2]] for q, dq in zip(tr.q, tr.dq, strict=True)])
    assert drift(tr, -K_D * (Xdot**2).sum(axis=1)) > 0.5 * scale
    fine = Simulation(sc.replace(physics={"dt": 5e-4})).run()
    assert drift(fine, fine.Vdot_bound) == pytest.approx(drift(tr, tr.Vdot_bound) / 2, rel=0.1)
    inv = Simulation(sc.replace(controller={"name": "inverse_jacobian", "params": {}})).run()
    assert inv.status == "ok" and np.isnan(inv.V).all()
    assert inv.e_norm[inv.t > 2.0].max() > 5 * tr.e_norm[late].max()


@pytest.mark.parametrize("scheme", ["transpose_jacobian", "inverse_jacobian"])
def test_pose_control_reaches_the_pose_on_ur5(scheme: str) -> None:
    """Catalog 43: position and log-map orientation error both go to zero; only the
    transpose scheme reports a V (non-increasing), the inverse one reports none."""
    import pinocchio as pin

    sc = load_scenario("43_ur5_transpose_jacobian_pose")
    if scheme == "inverse_jacobian":
        ctrl = {"name": scheme, "params": {"task": "pose", "K_P": 200.0, "K_D": 30.0}}
        sc = sc.replace(controller=ctrl)
    sim = Simulation(sc)
    tr = sim.run()
    m = sim.robot.truth
    p, R = m.ee_pose(tr.q[-1])
    p_d, R_d = m.ee_pose(np.asarray(sc.trajectory.target))
    assert np.linalg.norm(p - p_d) < 1e-5 and np.linalg.norm(pin.log3(R_d @ R.T)) < 1e-5
    if scheme == "transpose_jacobian":
        assert np.diff(tr.V).max() <= 1e-6 * tr.V[0]
        # V(0) at rest is the two springs' energy, with the gains as the schema names them
        p0, R0 = m.ee_pose(tr.q[0])
        kp = sc.controller.params
        phi = pin.log3(R_d @ R0.T)
        assert np.linalg.norm(phi) > 0.1  # rad: the orientation term matters
        spring = 0.5 * kp["K_P"] * np.sum((p_d - p0) ** 2) + 0.5 * kp["K_P_rot"] * phi @ phi
        assert tr.V[0] == pytest.approx(spring, rel=1e-9)
        # and its bound is the dampers' power, −K_D‖Ẋ‖² − K_D_rot‖ω‖² (set-point, exact ĝ)
        tw = np.array([m.J(q) @ dq for q, dq in zip(tr.q[::50], tr.dq[::50], strict=True)])
        damp = -kp["K_D"] * np.sum(tw[:, :3] ** 2, axis=1) - kp["K_D_rot"] * np.sum(
            tw[:, 3:] ** 2, axis=1
        )
        assert np.abs(tw[:, 3:]).max() > 0.1  # rad/s: the tool turns
        np.testing.assert_allclose(tr.Vdot_bound[::50], damp, rtol=1e-9, atol=1e-12)
    else:
        assert np.isnan(tr.V).all() and np.isnan(tr.Vdot_bound).all()


def test_a_cartesian_circle_tracked_in_joint_space_through_ik() -> None:
    """Catalog 47: computed torque on the IK-converted circle: the tool follows the circle
    (after the start) to 0.1 mm, with its orientation held."""
    sc = load_scenario("47_ur5_circle_by_ik_computed_torque")
    sim = Simulation(sc)
    tr = sim.run()
    assert tr.status == "ok" and tr.error_space == "joint"
    m = sim.robot.truth
    late = tr.t > 1.0
    X = np.array([m.ee_pose(q)[0] for q in tr.q[late]])
    X_d = np.array([sc.trajectory(t)[0] for t in tr.t[late]])
    assert np.abs(X - X_d).max() < 1e-4
    R0 = m.ee_pose(tr.q[0])[1]
    assert np.abs(m.ee_pose(tr.q[-1])[1] - R0).max() < 1e-3


# --------------------------------------------------------------------------- law 12: models


def switch_times(tr: Trace) -> np.ndarray:
    a = tr.signals["active"]
    return tr.t[1:][np.diff(a) != 0]


def test_the_active_model_settles_on_the_true_payload_and_switches_after_a_pickup() -> None:
    """Catalog 48: hypotheses 0, 1, 2 kg; the hand carries 1 kg, then 2 kg from t = 2 s.

    Measured: the 1 kg model takes over at 0.11 s and drives until the pickup; the 2 kg model
    takes over at 2.82 s and keeps driving; two switches in all. The right model's filtered
    prediction error is 0.02 N·m against 0.65 N·m for the wrong ones."""
    tr = Simulation(load_scenario("48_planar2_multiple_model_pickup")).run()
    assert tr.status == "ok", tr.message
    t, a = tr.t, tr.signals["active"]
    for j in range(3):  # every index and identification error is in the trace
        assert np.isfinite(tr.signals[f"J{j}"][1:]).all() and f"e_id{j}" in tr.signals
    assert np.isnan(tr.signals["J3"]).all()  # the unused fourth slot
    # the logged index is J_j = γe_j² + β∫₀ᵗe_j² (forgetting 0; the control period sums the
    # integral), with γ and β as the scenario sets them (the final sample repeats a step)
    par = load_scenario("48_planar2_multiple_model_pickup").controller.params
    assert par.get("forgetting", 0.0) == 0.0
    dt = np.diff(t)[:-1]
    for j in range(3):
        e_j = tr.signals[f"e_id{j}"][1:-1]
        J_j = par["gamma"] * e_j**2 + par["beta"] * np.cumsum(dt * e_j**2)
        np.testing.assert_allclose(tr.signals[f"J{j}"][1:-1], J_j, rtol=1e-9)
    before = (t > 0.5) & (t < 2.0)
    assert np.all(a[before] == 1) and np.all(tr.signals["active_mass"][before] == 1.0)
    sw = switch_times(tr)
    assert sw.size == 2 and sw[0] < 0.5 and 2.0 < sw[1] < 3.5, sw
    assert np.all(a[t > sw[1]] == 2)
    e = {j: tr.signals[f"e_id{j}"][before] for j in range(3)}
    assert e[1].max() < 0.1 * min(e[0].min(), e[2].min())
    # while the wrong model drives after the pickup the error grows; then it shrinks again
    e_norm = tr.e_norm
    gap = (t > 2.0) & (t < sw[1])
    assert e_norm[gap].max() > 10 * e_norm[(t > 1.5) & (t < 2.0)].max()
    assert e_norm[t > sw[1] + 0.8].max() < 0.1 * e_norm[gap].max()
    # the guarantee: with the right model active, V (the active law's) obeys its bound; while a
    # wrong one drives it need not. Measured: no violation in either right-model stretch (past
    # the switch instant), 100 % and 87 % of the periods violated before each switch
    v = tr.violations()
    for lo, hi in ((sw[0] + 0.01, 1.995), (sw[1] + 0.01, t[-1])):  # (the pickup is at 2 s)
        assert not v[(t > lo) & (t < hi)].any(), (lo, hi)
    for lo, hi in ((0.0, sw[0]), (2.0, sw[1])):
        assert v[(t > lo) & (t < hi)].mean() > 0.5, (lo, hi)


def test_hysteresis_prevents_chattering_between_models() -> None:
    """With velocity noise, h = 0 and no dwell time switch many times; the defaults twice."""
    sc = load_scenario("48_planar2_multiple_model_pickup").replace(noise={"dq_std": 0.01})
    calm = Simulation(sc).run()
    params = {**sc.controller.params, "hysteresis": 0.0, "dwell": 0.0}
    jumpy = Simulation(sc.replace(controller={"name": "multiple_model", "params": params})).run()
    assert switch_times(calm).size == 2
    assert switch_times(jumpy).size >= 6


# --------------------------------------------------------------------------- law 14: flexible


def motor_angles(tr: Trace, n: int = 2) -> np.ndarray:
    return signal_matrix(tr, "q_motor", n)


def test_motor_side_pd_brings_links_and_motors_to_the_target() -> None:
    """Catalog 51 (gravity off): q1 = q2 = q_d in steady state; V only falls, and V(t) − V(0)
    matches ∫ −q̇2ᵀK_D q̇2 (measured drift 0.3 % of V(0): the zero-order hold)."""
    from scipy.integrate import cumulative_trapezoid

    sc = load_scenario("51_planar2_flexible_motor_pd")
    tr = Simulation(sc).run()
    assert tr.status == "ok", tr.message
    q_d = np.asarray(sc.trajectory.target)
    q1, q2 = tr.q[-1], motor_angles(tr)[-1]
    assert np.abs(q1 - q_d).max() < 2e-4 and np.abs(q2 - q_d).max() < 2e-4
    assert np.abs(tr.q[0] - q_d).max() > 0.5  # it did move
    V = tr.V
    assert np.diff(V).max() <= 1e-5 * V[0]
    drift = np.abs(V - V[0] - cumulative_trapezoid(tr.Vdot_bound, tr.t, initial=0.0)).max()
    assert drift < 0.01 * V[0], drift
    twist = signal_matrix(tr, "twist", 2)
    assert np.abs(twist).max() > 0.05 and np.abs(twist[-1]).max() < 5e-4  # the springs worked


def test_link_side_pd_is_unstable_with_the_growth_rate_of_the_linearization() -> None:
    """Catalog 52: the gains of 51 fed back from the link angles. Linearized about q_d
    (g = 0) the loop has an eigenvalue with real part σ = 27.5 1/s, while the motor-side
    loop's eigenvalues all lie in the left half plane; the simulated error envelope grows at
    27.2 1/s (measured), and a longer run diverges."""
    from scipy.ndimage import maximum_filter1d

    sc = load_scenario("52_planar2_flexible_link_pd")
    sim = Simulation(sc)
    tr = sim.run()
    r, p = sim.robot, sc.controller.params
    q_d = np.asarray(sc.trajectory.target)
    Kp, Kd, J, K = p["K_P"], p["K_D"], r.truth.armature, r.stiffness
    Dinv = np.linalg.inv(r.truth.M(q_d) - np.diag(J))
    Z, I = np.zeros((2, 2)), np.eye(2)

    def loop(link: bool) -> np.ndarray:  # x = [q1, q2, q̇1, q̇2] about (q_d, q_d)
        motor_rows = (
            [np.diag((K - Kp) / J), -np.diag(K / J), -np.diag(Kd / J), Z]
            if link
            else [np.diag(K / J), -np.diag((K + Kp) / J), Z, -np.diag(Kd / J)]
        )
        A = np.block([[Z, Z, I, Z], [Z, Z, Z, I], [-Dinv * K, Dinv * K, Z, Z], motor_rows])
        return np.linalg.eigvals(A)

    sigma = loop(link=True).real.max()
    assert sigma > 10.0 and loop(link=False).real.max() < 0.0
    t, en = tr.t, tr.e_norm
    period = int(2 * np.pi / np.abs(loop(True).imag).max() / sim.control_dt)
    env = maximum_filter1d(en, size=period, origin=0)
    w = (t > 0.1) & (t < t[-1] - 0.06)
    rate = np.polyfit(t[w], np.log(env[w]), 1)[0]
    assert rate == pytest.approx(sigma, rel=0.1), (rate, sigma)
    assert en[-1] > 50 * en[0]
    longer = Simulation(sc.replace(duration=1.0)).run()
    assert longer.status == "diverged"
    motor = Simulation(load_scenario("51_planar2_flexible_motor_pd").replace(duration=1.0)).run()
    assert motor.status == "ok"


def test_motor_side_pd_with_gravity_rests_where_the_springs_carry_the_links() -> None:
    """Catalog 53: at rest K(q1 − q2) = −g(q1) (the springs hold the links) and
    K_P(q_d − q2) = g(q1) (the controller's spring holds the springs): both checked at the
    final state, which is far from q_d (the residual ringing decays through the springs)."""
    sc = load_scenario("53_planar2_flexible_gravity")
    sim = Simulation(sc)
    tr = sim.run()
    q1, q2 = tr.q[-1], motor_angles(tr)[-1]
    g = sim.robot.truth.g(q1)
    K, Kp = sim.robot.stiffness, sc.controller.params["K_P"]
    q_d = np.asarray(sc.trajectory.target)
    assert np.abs(q1 - q_d).max() > 0.1
    # measured residuals at 6 s: 0.021 and 0.007 N·m (the links still ring a little), of 18 N·m
    assert np.allclose(K * (q1 - q2), -g, atol=0.05)
    assert np.allclose(Kp * (q_d - q2), g, atol=0.05)


# --------------------------------------------------------------------------- the CLI


@pytest.mark.parametrize(
    "scenario,args,status",
    [
        ("49_planar2_sliding_mode", ["--set", "Phi=0.1", "--set", "K=20,10"], "ok"),
        ("48_planar2_multiple_model_pickup", ["--set", "hysteresis=0", "--set", "models=2"], "ok"),
        ("40_planar2_transpose_jacobian", ["--controller", "inverse_jacobian"], "ok"),
        ("51_planar2_flexible_motor_pd", ["--set", "K_P=150,120"], "ok"),
        ("51_planar2_flexible_motor_pd", ["--set", "feedback=link"], "diverged"),
    ],
)
def test_motionlab_run_takes_the_laws_by_name_and_parameter(
    scenario: str, args: list[str], status: str, tmp_path
) -> None:
    import json

    from app.cli import main

    rc = main(["run", scenario, *args, "--duration", "0.3", "--out", str(tmp_path), "--no-plot"])
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == status and rc == (0 if status == "ok" else 1), m["message"]


def test_flexible_plant_runs_with_noise_delay_pushes_and_limits() -> None:
    """The loop's plumbing for a flexible arm: the motor angles get the same sensor noise,
    pushes act on the link side of the springs, delay and torque limits work as for a rigid
    arm."""
    sc = load_scenario("51_planar2_flexible_motor_pd").replace(
        duration=0.5,
        noise={"q_std": 1e-3},
        control={"rate": 500.0, "delay": 0.004},
        limits={"torque": "qp", "scale": 0.2},
        events=[{"t": 0.1, "push": [5.0, 0.0], "push_duration": 0.05}],
    )
    sim = Simulation(sc)
    tr = sim.run()
    assert tr.status == "ok", tr.message
    assert np.abs(tr.tau).max() <= 10.0 + 1e-9  # 0.2 × 50 N·m
    quiet = Simulation(sc.replace(events=[])).run()
    after = tr.t > 0.15
    assert np.abs(tr.q[after] - quiet.q[after]).max() > 1e-3  # the push moved the links
    # the motor angles in the trace are the true ones; the controller saw noisy ones
    q_mot = motor_angles(tr)
    assert np.abs(q_mot[0] - np.asarray(sc.q0)).max() < 1e-12
    base = load_scenario("51_planar2_flexible_motor_pd").replace(duration=0.01)
    clean = Simulation(base).run()
    noisy = Simulation(base.replace(noise={"q_std": 1e-3})).run()
    du = np.abs(noisy.tau_cmd[0] - clean.tau_cmd[0])  # u = −K_P(q2 − q_d) − K_D q̇2 at t = 0
    assert 1e-3 < du.max() < 100.0 * 5e-3  # K_P × (a few σ)
