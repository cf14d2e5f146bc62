"""The claims of control-laws.md laws 1–4, checked on the simulated MuJoCo plant.

Every run goes through ``scenes.simulation.Simulation`` (MuJoCo plant with the true payload,
controller on Pinocchio with the believed one), physics dt = 1 ms, RK4, control every step.

Tolerances come from the one approximation the simulation makes: the torque is computed at
t_k and *held* over the period dt (zero-order hold), while the theorems are about the
continuous law. Over one period the held torque differs from the continuous one by
O(dt · d/dt τ), so

* the error of computed torque / task-space ID differs from expm(A t) x(0) by about
  (dt/2)·‖ȧ‖/K_P for the held outer-loop acceleration a: for a step that is ~ ω dt ‖e(0)‖
  (ω dt ‖ė(0)‖/ω for an initial velocity error), plus dt ‖x⃛_d‖/K_P for a moving reference
  (its jerk, held over a period). The tests allow ω dt (‖e(0)‖∞ + ‖ė(0)‖∞/ω) + dt ‖x⃛_d‖∞/K_P
  (K_P = ω²), 3–5 times the observed residual and 30–1000 times below the error of the
  mismatched runs; a convergence test checks that the residual is first order in dt (the
  hold, not the law);
* for those laws V(t) − V(0) matches ∫ −xᵀQx dt to a fraction ~ ω dt/4 of ∫|xᵀQx| (the hold
  delays a by dt/2 on average); allowed: 2 ω dt (observed 0.25–0.8 of that);
* for PD the held spring adds the power ½ dt q̇ᵀK_P q̇, a fraction K_P dt/(2 K_D) of the
  damper's −q̇ᵀK_D q̇: V(t) − V(0) matches ∫ V̇-bound to that fraction of ∫|bound| (allowed:
  twice it), and V may rise by tiny amounts near turning points, where the held damper
  briefly feeds energy in (observed ≤ 2e-6 V(0), allowed 1e-5 V(0)).

Every claim is paired with a run that breaks its assumption (payload mismatch, gravity,
dropped Coriolis term) and must then measurably fail the same check.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from scipy.integrate import cumulative_trapezoid

from scenes.scenario import scenario_from_dict
from scenes.simulation import Simulation

DT = 1e-3
OMEGA = 10.0  # rad/s, ζ = 1: K_P = 100, K_D = 20 for computed torque and task-space ID
ID_ENERGY_TOL = 2 * OMEGA * DT  # V(t) − V(0) vs ∫ bound, as a fraction of ∫|bound| (see above)
UR5_HOME = np.array([0.0, -1.2, 1.6, -1.97, -1.57, 0.0])
START = {"planar2": np.array([0.3, 0.6]), "double_pendulum": np.array([0.3, 0.6]), "ur5": UR5_HOME}


def simulate(
    robot: str,
    controller: str,
    params: dict[str, Any],
    trajectory: dict[str, Any],
    *,
    duration: float = 1.5,
    gravity: bool = True,
    payload_true: float = 0.0,
    payload_believed: float = 0.0,
    dt: float = DT,
) -> Simulation:
    sc = scenario_from_dict(
        {
            "robot": robot,
            "duration": duration,
            "initial": {"q": START[robot].tolist()},
            "trajectory": trajectory,
            "physics": {"gravity": gravity, "dt": dt, "integrator": "RK4"},
            "controller": {"name": controller, "params": params},
            "payload": {"true": {"mass": payload_true}, "believed": {"mass": payload_believed}},
        }
    )
    sim = Simulation(sc)
    tr = sim.run()
    assert tr.status == "ok", tr.message
    return sim


def setpoint(q_d: np.ndarray) -> dict[str, Any]:
    return {"type": "setpoint", "target": np.asarray(q_d, dtype=float).tolist()}


def second_order_response(t: np.ndarray, x0: np.ndarray, Kp: float, Kd: float) -> np.ndarray:
    """e(t_k) of ẋ = A x, A = [[0, I], [−K_P, −K_D]], on the uniform grid t: (N, n)."""
    n = x0.size // 2
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Kp * np.eye(n), -Kd * np.eye(n)]])
    h = t[1] - t[0]
    assert np.allclose(np.diff(t), h)
    Phi = scipy.linalg.expm(A * h)  # expm(A t_k) = Phi^k
    out = np.empty((t.size, n))
    x = x0.copy()
    for k in range(t.size):
        out[k] = x[:n]
        x = Phi @ x
    return out


def zoh_tolerance(t: np.ndarray, x0: np.ndarray, dd_ref: np.ndarray, omega: float) -> float:
    """ω dt (‖e(0)‖∞ + ‖ė(0)‖∞/ω) + dt ‖x⃛_d‖∞/ω²: the size of the hold's O(dt) effect."""
    n = x0.size // 2
    jerk = np.abs(np.gradient(dd_ref, t, axis=0)).max()
    size = np.abs(x0[:n]).max() + np.abs(x0[n:]).max() / omega
    return omega * DT * size + DT * jerk / omega**2


def energy_balance(sim: Simulation) -> tuple[float, float]:
    """(max_t |V(t) − V(0) − ∫₀ᵗ bound|, ∫|bound|): V̇ ≈ bound in integrated form."""
    tr = sim.trace
    integral = cumulative_trapezoid(tr.Vdot_bound, tr.t, initial=0.0)
    scale = np.trapezoid(np.abs(tr.Vdot_bound), tr.t)
    return float(np.abs(tr.V - tr.V[0] - integral).max()), float(scale)


def assert_V_non_increasing(sim: Simulation) -> None:
    V = sim.trace.V
    assert np.all(np.diff(V) <= 1e-5 * V[0]), f"V rose by {np.diff(V).max():.3g} (V0 = {V[0]:.3g})"


def offset_root(sim: Simulation, Kp: np.ndarray, q_d: np.ndarray, compensated: bool) -> np.ndarray:
    """q* with K_P(q_d − q*) = g(q*) (PD) or g(q*) − ĝ(q*) (PD + ĝ), by fsolve."""
    g, g_hat = sim.robot.truth.g, sim.robot.nominal.g

    def f(q: np.ndarray) -> np.ndarray:
        return Kp * (q_d - q) - g(q) + (g_hat(q) if compensated else 0.0)

    q_star, _, ok, msg = scipy.optimize.fsolve(f, q_d, xtol=1e-13, full_output=True)
    assert ok == 1, msg
    return q_star


# --------------------------------------------------------------------------- law 1: PD


@pytest.mark.parametrize("robot", ["planar2", "ur5"])
def test_law1_pd_without_gravity_converges_and_V_decreases(robot: str) -> None:
    q_d = START[robot] + np.array([0.2, -0.4] if robot == "planar2" else [0.1] * 6)
    Kp, Kd = 100.0, 20.0
    sim = simulate(robot, "pd", {"K_P": Kp, "K_D": Kd}, setpoint(q_d), duration=5.0, gravity=False)
    tr = sim.trace
    assert np.abs(tr.e[-1]).max() < 1e-6  # e → 0 (LaSalle)
    assert_V_non_increasing(sim)
    dev, scale = energy_balance(sim)  # V̇ = −q̇ᵀK_D q̇ (B = 0)
    assert dev <= 2 * (Kp * DT / (2 * Kd)) * scale


@pytest.mark.parametrize(
    "robot,gains",
    [
        ("planar2", [(100.0, 20.0), (400.0, 40.0)]),
        ("double_pendulum", [(2.0, 0.2), (8.0, 0.2)]),  # tiny inertia: small K_D
        (
            "ur5",  # light wrist: its K_D must stay small against dt / M_ii
            [
                ([300, 300, 300, 50, 50, 50], [40, 40, 40, 5, 5, 5]),
                ([900, 900, 900, 150, 150, 150], [60, 60, 60, 5, 5, 5]),
            ],
        ),
    ],
)
def test_law1_pd_with_gravity_settles_at_the_root_and_offset_shrinks(
    robot: str, gains: list[tuple[Any, Any]]
) -> None:
    q_d = START[robot] + np.array([0.2, -0.4] if robot != "ur5" else [0.1] * 6)
    offsets = []
    for Kp, Kd in gains:
        sim = simulate(robot, "pd", {"K_P": Kp, "K_D": Kd}, setpoint(q_d), duration=5.0)
        q_star = offset_root(sim, np.broadcast_to(np.asarray(Kp, float), q_d.shape), q_d, False)
        q_f = sim.trace.q[-1]
        np.testing.assert_allclose(q_f, q_star, atol=1e-6)  # K_P(q_d − q*) = g(q*)
        offsets.append(np.linalg.norm(q_f - q_d))
        assert offsets[-1] > 1e-2  # gravity really leaves an offset
        # V is no certificate here: V̇ = −q̇ᵀK_D q̇ − q̇ᵀg; the balance still holds
        dev, scale = energy_balance(sim)
        assert dev <= 2 * (np.max(Kp) * DT / (2 * np.min(Kd))) * scale + 1e-9
    assert offsets[1] < 0.6 * offsets[0]  # stiffer K_P, smaller offset


# --------------------------------------------------------------------------- law 2: PD + ĝ


@pytest.mark.parametrize("robot,mass", [("planar2", 0.5), ("ur5", 2.0)])
def test_law2_pd_gravity_exact_model_converges(robot: str, mass: float) -> None:
    q_d = START[robot] + np.array([0.2, -0.4] if robot == "planar2" else [0.1] * 6)
    Kp, Kd = 100.0, 20.0
    sim = simulate(
        robot,
        "pd_gravity",
        {"K_P": Kp, "K_D": Kd},
        setpoint(q_d),
        duration=6.0,
        payload_true=mass,
        payload_believed=mass,
    )
    assert np.abs(sim.trace.e[-1]).max() < 1e-5
    assert_V_non_increasing(sim)
    dev, scale = energy_balance(sim)  # V̇ = −q̇ᵀK_D q̇ exactly when ĝ = g
    assert dev <= 2 * (Kp * DT / (2 * Kd)) * scale


@pytest.mark.parametrize("robot,mass", [("planar2", 0.5), ("ur5", 2.0)])
def test_law2_pd_gravity_payload_mismatch_offset_is_the_root(robot: str, mass: float) -> None:
    q_d = START[robot] + np.array([0.2, -0.4] if robot == "planar2" else [0.1] * 6)
    Kp = np.full(q_d.size, 100.0)
    sim = simulate(
        robot,
        "pd_gravity",
        {"K_P": 100.0, "K_D": 20.0},
        setpoint(q_d),
        duration=8.0,
        payload_true=mass,
        payload_believed=0.0,
    )
    q_f = sim.trace.q[-1]
    q_star = offset_root(sim, Kp, q_d, True)  # K_P(q_d − q*) = g(q*) − ĝ(q*)
    np.testing.assert_allclose(q_f, q_star, atol=1e-6)
    assert np.linalg.norm(q_f - q_d) > 1e-2  # the mismatch leaves an offset ...
    q_pd = offset_root(sim, Kp, q_d, False)  # ... that is not the uncompensated one
    assert np.linalg.norm(q_f - q_pd) > 1e-2


# --------------------------------------------------------------------------- law 3: computed torque


def ct_run(robot: str, trajectory: dict[str, Any], **kw: Any) -> tuple[Simulation, float, float]:
    """A computed-torque run: (sim, max |e − expm response|, tolerance)."""
    params = {"omega": OMEGA, "zeta": 1.0, **kw.pop("params", {})}
    sim = simulate(robot, "computed_torque", params, trajectory, **kw)
    tr = sim.trace
    x0 = np.concatenate([tr.e[0], tr.de[0]])
    e_pred = second_order_response(tr.t, x0, OMEGA**2, 2 * OMEGA)
    return sim, float(np.abs(tr.e - e_pred).max()), zoh_tolerance(tr.t, x0, tr.ddq_d, OMEGA)


@pytest.mark.parametrize("robot", ["planar2", "double_pendulum", "ur5"])
def test_law3_computed_torque_exact_model_is_the_linear_response(robot: str) -> None:
    q_d = START[robot] + 0.1  # a small step on every joint
    sim, err, tol = ct_run(robot, setpoint(q_d))
    assert err <= tol, f"|e − expm(At)x0| = {err:.3g} > {tol:.3g}"
    assert_V_non_increasing(sim)
    dev, scale = energy_balance(sim)  # V̇ = −xᵀQx
    assert dev <= ID_ENERGY_TOL * scale
    # with the model wrong by a payload, the same checks fail by far
    bad, err_bad, _ = ct_run(robot, setpoint(q_d), payload_true=0.5 if robot != "ur5" else 2.0)
    assert err_bad > 10 * tol
    dev_bad, scale_bad = energy_balance(bad)
    assert dev_bad > 10 * (ID_ENERGY_TOL * scale_bad)


def test_law3_residual_is_first_order_in_dt() -> None:
    """The residual against expm comes from the hold: dt / 5 gives it / 5 (not the law)."""
    q_d = START["planar2"] + 0.1
    _, err_1, _ = ct_run("planar2", setpoint(q_d))
    _, err_5, _ = ct_run("planar2", setpoint(q_d), dt=DT / 5)
    assert 4.0 < err_1 / err_5 < 6.0


def test_law3_tracking_error_does_not_depend_on_the_trajectory_ur5() -> None:
    """Exact model: a fast quintic from an offset start still gives the linear response;
    leaving out Ĉq̇ (a teaching option) breaks it on the same motion."""
    traj = {
        "type": "quintic",
        "start": (UR5_HOME + 0.05).tolist(),
        "target": (UR5_HOME + [0.8, -0.6, 0.8, 0.8, 0.8, 0.8]).tolist(),
        "duration": 0.8,
    }
    _, err, tol = ct_run("ur5", traj)
    assert err <= tol
    _, err_drop, _ = ct_run("ur5", traj, params={"drop_coriolis": True})
    assert err_drop > 10 * tol


# --------------------------------------------------------------------------- law 4: task space


def task_error(sim: Simulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e_X, ė_X, Ẍ_d) on the controller's task rows, from the trace (true kinematics)."""
    tr, m = sim.trace, sim.robot.truth
    rows = sim.controller._rows
    if tr.error_space == "task":
        return tr.e[:, rows], tr.de[:, rows], tr.ddX_d[:, rows]
    X = np.array([m.ee_pose(q)[0] for q in tr.q])
    X_d = np.array([m.ee_pose(q)[0] for q in tr.q_d])
    dX = np.array([m.J(q)[:3] @ dq for q, dq in zip(tr.q, tr.dq, strict=True)])
    dX_d = np.array([m.J(q)[:3] @ dq for q, dq in zip(tr.q_d, tr.dq_d, strict=True)])
    return (X - X_d)[:, rows], (dX - dX_d)[:, rows], np.zeros((len(tr.t), rows.size))


def ts_run(robot: str, trajectory: dict[str, Any], **kw: Any) -> tuple[Simulation, float, float]:
    sim = simulate(robot, "task_space_id", {"omega": OMEGA, "zeta": 1.0}, trajectory, **kw)
    e, de, dd_ref = task_error(sim)
    x0 = np.concatenate([e[0], de[0]])
    e_pred = second_order_response(sim.trace.t, x0, OMEGA**2, 2 * OMEGA)
    return sim, float(np.abs(e - e_pred).max()), zoh_tolerance(sim.trace.t, x0, dd_ref, OMEGA)


def _X_home(robot: str) -> np.ndarray:
    from scenes import robots

    r = robots.build_robot(robot)
    return r.truth.ee_pose(START[robot])[0]


@pytest.mark.parametrize(
    "robot,kind",
    [
        ("planar2", "cartesian_setpoint"),  # task rows x, z
        ("double_pendulum", "cartesian_setpoint"),  # task rows y, z
        ("planar2", "joint_setpoint"),  # a joint reference, turned into X_d = fk(q_d)
        ("ur5", "cartesian_setpoint"),  # redundant: 3 rows, 6 joints, null-space damping
        ("ur5", "cartesian_circle"),  # moving reference, starting at rest off its velocity
    ],
)
def test_law4_task_space_error_is_the_linear_response(robot: str, kind: str) -> None:
    X0 = _X_home(robot)
    if kind == "cartesian_setpoint":
        traj: dict[str, Any] = {"type": kind, "target": (X0 + [0.03, 0.02, -0.03]).tolist()}
    elif kind == "joint_setpoint":
        traj = setpoint(START[robot] + 0.1)
    else:
        traj = {"type": kind, "radius": 0.1, "frequency": 0.5, "normal": [1.0, 0.0, 0.0]}
    sim, err, tol = ts_run(robot, traj)
    assert np.nanmax(sim.trace.signals["near_singular"]) == 0.0  # the claim's assumption
    assert err <= tol, f"|e_X − expm(At)x0| = {err:.3g} > {tol:.3g}"
    dev, scale = energy_balance(sim)  # V̇ = −x_XᵀQ x_X
    assert dev <= ID_ENERGY_TOL * scale
    if kind == "cartesian_setpoint":
        assert_V_non_increasing(sim)
        bad, err_bad, _ = ts_run(robot, traj, payload_true=0.2 if robot != "ur5" else 1.0)
        assert err_bad > 10 * tol
