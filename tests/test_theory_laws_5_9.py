"""The claims of control-laws.md laws 5–9, checked on the simulated MuJoCo plant.

Every run is a catalog scenario (``scenes/catalog/2x``, ``3x``: what a lecturer opens), or a
variant of one, through ``scenes.simulation.Simulation``: MuJoCo with the true payload, the
controller on Pinocchio with the believed one, physics dt = 1 ms (RK4), control every step.
V is always the controller's certificate evaluated with the true state, M and θ.

Tolerances. The theorems are about the continuous law; the simulation holds each torque
over the 1 ms period (zero-order hold) and the adaptive laws integrate θ̂ by explicit Euler.
Both errors are first order in dt, and two tests check that they halve with dt. The
ultimate bounds of laws 5 and 8 are theorems (inequalities), checked as such; each is paired
with the run that lacks the robust term and must end outside the same bound, so the bound
is not vacuous. Measured values are quoted next to each threshold.
"""

from __future__ import annotations

import functools
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from app.cli import main
from controllers.base import error_lyapunov_matrix, second_order_gains
from controllers.passivity_robust import uub_level, uub_radius
from controllers.robust import ultimate_bound_level, ultimate_bound_radius
from scenes.metrics import compute_metrics
from scenes.scenario import load_scenario, scenario_from_dict, scenario_to_dict
from scenes.simulation import Simulation

LATE = 2.0  # s: "ultimately" means the last LATE seconds of a run
DTS = (1e-3, 5e-4, 2.5e-4)  # s: physics (and control) periods of the convergence-in-dt checks


def _set(d: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


@functools.cache
def _run(name: str, controller: str | None, params: tuple, changes: tuple) -> Simulation:
    d = scenario_to_dict(load_scenario(name))
    if controller is not None:
        d["controller"] = {"name": controller, "params": {}}
    d["controller"]["params"].update(dict(params))
    for path, value in changes:
        _set(d, path, json.loads(value))
    sim = Simulation(scenario_from_dict(d, name=name))
    tr = sim.run()
    assert tr.status == "ok", tr.message
    return sim


def run(
    name: str, controller: str | None = None, changes: dict | None = None, **params
) -> Simulation:
    """A catalog scenario (optionally another controller, parameters, dotted field changes)."""
    ch = tuple(sorted((k, json.dumps(v)) for k, v in (changes or {}).items()))
    return _run(name, controller, tuple(sorted(params.items())), ch)


def x_norm(sim: Simulation) -> np.ndarray:
    tr = sim.trace
    return np.linalg.norm(np.hstack((tr.e, tr.de)), axis=1)


def late(sim: Simulation) -> np.ndarray:
    t = sim.trace.t
    return t >= t[-1] - LATE


def reversal_rate(sim: Simulation, start: float = 3.0) -> float:
    """Sign reversals of Δτ (|Δτ| > 1e-6 N·m both sides) per second, worst joint, after start."""
    tr = sim.trace
    tau = tr.tau[tr.t >= start]
    d = np.diff(tau, axis=0)
    big = (np.abs(d[1:]) > 1e-6) & (np.abs(d[:-1]) > 1e-6)
    flips = ((d[1:] * d[:-1] < 0) & big).sum(axis=0)
    return float(flips.max() / (tr.t[-1] - start))


def balance(sim: Simulation) -> tuple[np.ndarray, float]:
    """(V(t) − V(0) − ∫₀ᵗ bound, ∫|bound|): V̇ = bound in integrated form."""
    tr = sim.trace
    resid = tr.V - tr.V[0] - cumulative_trapezoid(tr.Vdot_bound, tr.t, initial=0.0)
    return resid, float(np.trapezoid(np.abs(tr.Vdot_bound), tr.t))


def step_excess(tr, bound: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """ΔV − ∫ bound dt over each control period (trapezoid): ≤ 0 wherever V̇ ≤ bound held."""
    return np.diff(tr.V) - 0.5 * (bound[1:] + bound[:-1]) * np.diff(tr.t)


def M_along(sim: Simulation) -> np.ndarray:
    """The true M(q) the arm went through (every 10th sample): (N, n, n)."""
    return np.array([sim.robot.truth.M(q) for q in sim.trace.q[::10]])


# --------------------------------------------------------------------------- law 5


@pytest.mark.parametrize("name", ["24_planar2_robust_id", "27_ur5_robust_id"])
def test_law5_x_ends_inside_the_predicted_ball_while_the_assumption_holds(name: str) -> None:
    sim = run(name)
    c, tr, n = sim.controller, sim.trace, sim.nv
    p = c.params
    P = error_lyapunov_matrix(*second_order_gains(p, n))
    lam = np.linalg.eigvalsh(P)
    ball = ultimate_bound_radius(P, np.eye(2 * n), p.rho, p.epsilon)
    assert ball == pytest.approx(np.sqrt(lam[-1] / lam[0]) * np.sqrt(p.rho * p.epsilon / 2))
    assert c.ball == pytest.approx(ball)
    level = ultimate_bound_level(P, np.eye(2 * n), p.rho, p.epsilon)
    s = tr.signals
    assert np.all(s["assumption_ok"] == 1.0)  # ‖η‖ ≤ ρ at every sample ...
    assert s["eta_norm"].max() <= p.rho  # ... (measured max 10.6 and 14.2 vs ρ = 14, 16)
    L = late(sim)
    assert x_norm(sim)[L].max() <= ball  # measured 0.015 and 0.028 vs 0.45 and 0.48
    assert tr.V[L].max() <= level
    # computed torque alone, same uncertainty, ends outside the ball (0.64 and 0.56)
    ct = run(name, "computed_torque", omega=p.omega, zeta=p.zeta)
    assert x_norm(ct)[late(ct)].max() > ball
    assert ct.trace.V[late(ct)].max() > level


@pytest.mark.parametrize("name", ["24_planar2_robust_id", "27_ur5_robust_id"])
def test_law5_Vdot_stays_below_the_bound_on_the_plant(name: str) -> None:
    """V̇ ≤ −xᵀQx + ρε/2 on MuJoCo, one control period at a time: no period's rise of V
    exceeds the integral of the bound (measured margin at least 6.4e-3 and 1.9e-3 per second,
    planar2 and UR5). The layer's term ρε/2 is not idle: against −xᵀQx alone 77 % and 100 %
    of the periods overshoot (inside the layer δa is too weak to beat every η)."""
    sim = run(name)
    tr = sim.trace
    assert np.all(tr.signals["assumption_ok"] == 1.0)
    assert step_excess(tr, tr.Vdot_bound).max() <= 0.0
    assert not tr.violations().any()
    without_layer = step_excess(tr, -(x_norm(sim) ** 2))
    assert np.mean(without_layer > 0.0) > 0.5


def test_law5_eps0_chatters_and_a_boundary_layer_does_not() -> None:
    smooth, chatter = run("24_planar2_robust_id"), run("25_planar2_robust_id_chattering")
    eps_c = smooth.controller.chatter_epsilon(smooth.control_dt)
    assert smooth.controller.params.epsilon > 2 * eps_c  # the layer is resolvable at 1 kHz
    thin = run("24_planar2_robust_id", epsilon=eps_c / 4)
    assert reversal_rate(smooth) < 3.0  # measured 0.3 per second: the reference's own turns
    assert reversal_rate(chatter) > 100.0  # measured ≈ 830 per second
    assert reversal_rate(thin) > 100.0  # a layer thinner than the sampling resolves: ≈ 870
    # all three track: chattering is the price, not instability
    for sim in (smooth, chatter, thin):
        assert x_norm(sim)[late(sim)].max() < 0.05
    # the same on the UR5 (catalog 27, ε = 0.001 > chatter_epsilon = 4.2e-4): measured 2 and
    # 490 reversals per second, both tracking (late ‖x‖ 0.023 with ε = 0)
    ur5, ur5_sharp = run("27_ur5_robust_id"), run("27_ur5_robust_id", epsilon=0.0)
    assert ur5.controller.params.epsilon > 2 * ur5.controller.chatter_epsilon(ur5.control_dt)
    assert reversal_rate(ur5) < 5.0
    assert reversal_rate(ur5_sharp) > 100.0
    assert x_norm(ur5_sharp)[late(ur5_sharp)].max() < 0.05


def test_law5_eps0_converges_only_as_the_control_period_shrinks() -> None:
    """ε = 0 promises V̇ ≤ −xᵀQx and x → 0, in continuous time. Sampled (catalog 25, control at
    every physics step) the held δa overshoots: that bound fails in 43 % of the 1 ms periods,
    and ‖x‖ chatters in a band set by the period: late max ‖x‖ 0.024, 0.013, 0.0062 at
    dt = 1, 0.5, 0.25 ms. Halving T halves it, so x → 0 as T → 0 (the guarantee's words)."""
    sims = [run("25_planar2_robust_id_chattering", changes={"physics.dt": dt}) for dt in DTS]
    tr = sims[0].trace
    assert sims[0].controller.params.epsilon == 0.0
    np.testing.assert_allclose(tr.Vdot_bound, -(x_norm(sims[0]) ** 2))
    assert np.mean(step_excess(tr, tr.Vdot_bound) > 0.0) > 0.2
    band = [x_norm(s)[late(s)].max() for s in sims]
    for coarse, fine in itertools.pairwise(band):
        assert 1.6 < coarse / fine < 2.6, band


def test_law5_the_monitor_flags_a_bound_that_is_too_small() -> None:
    sim = run("26_planar2_robust_id_rho_too_small")
    m = compute_metrics(sim.trace, sim.scenario)
    assert m["assumption_violated_fraction"] > 0.3  # measured 0.47
    assert m["eta_over_rho_max"] > 2.0  # ‖η‖ reaches 12.6 against ρ = 5
    # where the assumption fails the theorem promises nothing, and the ball is missed
    assert x_norm(sim)[late(sim)].max() > sim.controller.ball
    ok = compute_metrics(run("24_planar2_robust_id").trace, sim.scenario)
    assert ok["assumption_violated_fraction"] == 0.0 and ok["eta_over_rho_max"] < 1.0


def test_law5_eta_is_the_plants_acceleration_error() -> None:
    """The monitored ‖η‖ is MuJoCo's q̈ − a_q (the mean over the held period, O(dt) apart)."""
    sim = Simulation(load_scenario("24_planar2_robust_id"))
    worst = 0.0
    for _ in range(300):
        v0 = sim.d.qvel.copy()
        sim.step()
        a_q = sim.controller._a_q
        eta = (sim.d.qvel - v0) / sim.control_dt - a_q
        worst = max(worst, abs(np.linalg.norm(eta) - sim.controller.signals()["eta_norm"]))
    assert worst < 0.02  # rad/s², against ‖η‖ ≈ 5–10 (measured 0.004)


def test_law5_structured_rho_covers_the_uncertainty() -> None:
    params = {"rho_form": "structured", "alpha": 0.5, "gamma1": 2.0, "gamma2": 0.0}
    sim = run("24_planar2_robust_id", gamma3=6.0, **params)
    s, xn = sim.trace.signals, x_norm(sim)
    # (the final sample repeats the last control step's ρ)
    np.testing.assert_allclose(s["rho"][:-1], (2.0 * xn[:-1] + 6.0) / 0.5, rtol=1e-9)
    assert np.all(s["assumption_ok"] == 1.0)
    assert xn[late(sim)].max() < 0.05


# --------------------------------------------------------------------------- law 6


@pytest.mark.parametrize(
    ("name", "duration", "tol"),
    [("28_planar2_adaptive_id", 20.0, 5e-3), ("37_ur5_adaptive_id", 5.0, 3e-3)],
)
def test_law6_V_never_rises_with_the_exact_acceleration(
    name: str, duration: float, tol: float
) -> None:
    """V = xᵀPx + θ̃ᵀΓθ̃ (true θ): V(t) − V(0) ≤ ∫ −xᵀx dt, up to the first-order Euler error.

    The projection only ever lowers V (it is the nearest consistent θ̂ in V's metric), so the
    balance is one-sided: measured max rise above the integral 2.7e-3 V(0) (planar2) and
    9e-4 V(0) (UR5); the largest one-step rise of V is 1.4e-4 and 5e-5 of V(0).
    """
    sim = run(name, changes={"duration": duration})
    tr = sim.trace
    resid, _ = balance(sim)
    V0 = tr.V[0]
    assert resid.max() <= tol * V0
    assert np.diff(tr.V).max() <= 1e-3 * V0
    s = tr.signals
    assert np.all(s["assumption_ok"] == 1.0)  # only the adapted payload block is wrong
    proj = s["projection_active"][1:] > 0
    assert proj.any()  # the rod's tiny axial inertia needs it (planar2), the wrist too
    assert np.diff(tr.V)[proj].max() <= 1e-3 * V0  # and a projection never raises V
    assert tr.V[-1] < 0.7 * V0  # measured 0.17 (20 s) and 0.55 (5 s)


def test_law6_residual_is_first_order_in_dt() -> None:
    up = [
        balance(run("28_planar2_adaptive_id", changes={"duration": 5.0, "physics.dt": dt}))[0].max()
        for dt in (1e-3, 5e-4)
    ]
    assert 1.6 < up[0] / up[1] < 2.6  # measured 2.1


def test_law6_noisy_finite_difference_acceleration_degrades_the_estimate() -> None:
    """Differencing a noisy q̇ (0.005 rad/s at 1 kHz: ≈ 7 rad/s² of noise on q̈) lets θ̂ drift.

    Measured after 20 s, same sensor noise for both: error of θ̂ on the identifiable
    directions 1.57 (finite difference, growing from 0.57 at 4 s) vs 0.23 (exact, falling);
    V ends above its start (0.014 vs 0.011) instead of at 0.17 V(0).
    """
    fd = run("29_planar2_adaptive_id_noisy_acceleration")
    exact = run("29_planar2_adaptive_id_noisy_acceleration", acceleration="exact")
    e_fd = fd.trace.signals["theta_err_identifiable"]
    e_ex = exact.trace.signals["theta_err_identifiable"]
    assert e_fd[-1] > 3.0 * e_ex[-1]
    assert e_fd[-1] > e_fd[len(e_fd) // 5]  # drifting away, not converging
    assert e_ex[-1] < e_ex[len(e_ex) // 5]
    assert exact.trace.V[-1] < 0.5 * exact.trace.V[0]
    assert fd.trace.V[-1] > exact.trace.V[-1]


def test_law6_noisy_finite_difference_acceleration_breaks_the_ur5_run() -> None:
    """Catalog 37 (UR5) with 0.02 rad/s of velocity noise (≈ 20 rad/s² on a differenced q̈).

    Measured: with the plant's q̈ the same noise leaves the estimate converging (error on the
    identifiable directions 2.02 → 1.16, V ends at 0.56 V(0)); differencing the noisy q̇ drives
    θ̂ away (error 13.9) until the arm diverges at t = 6.6 s. At 0.005 rad/s the two runs end
    alike (1.11 vs 1.19): how much noise the scheme takes depends on γ and the arm.
    """
    noisy = {"noise": {"dq_std": 0.02}}
    sc = scenario_to_dict(load_scenario("37_ur5_adaptive_id"))
    sc.update(noisy)
    sc["controller"]["params"]["acceleration"] = "finite_difference"
    fd = Simulation(scenario_from_dict(sc)).run()
    exact = run("37_ur5_adaptive_id", changes=noisy)
    e_ex = exact.trace.signals["theta_err_identifiable"]
    assert exact.trace.V[-1] < 0.8 * exact.trace.V[0] and e_ex[-1] < 0.7 * e_ex[1]
    assert fd.status == "diverged", fd.message
    e_fd = fd.signals["theta_err_identifiable"]
    assert np.nanmax(e_fd) > 5.0 * e_ex[-1]
    assert np.nanmax(fd.V) > 10.0 * fd.V[0]


def test_law6_needs_the_projection_on_a_planar_arm() -> None:
    d = scenario_to_dict(load_scenario("28_planar2_adaptive_id"))
    d["controller"]["params"]["projection"] = False
    tr = Simulation(scenario_from_dict(d)).run(duration=2.0)
    assert tr.status == "controller_error"
    assert "not positive definite" in tr.message or "mass" in tr.message


# --------------------------------------------------------------------------- law 7


def exact_ur5() -> Simulation:
    """Scenario 23's motion under law 7 with the exact model, started 0.1 rad off."""
    sc = load_scenario("23_ur5_unknown_2kg_passivity_adaptive")
    q0 = [q + 0.1 for q in sc.q0]
    believed = {"mass": 2.0, "com": [0.0, 0.0, 0.05]}
    return run(
        "23_ur5_unknown_2kg_passivity_adaptive",
        "passivity",
        changes={"initial.q": q0, "payload.believed": believed, "duration": 4.0},
    )


def test_law7_Vdot_equals_the_bound_with_the_exact_model() -> None:
    """V(t) − V(0) = ∫(−eᵀΛKΛe − ėᵀKė) dt up to the hold: measured 1.4e-3 of ∫|bound| on both."""
    for sim in (run("30_planar2_passivity"), exact_ur5()):
        resid, scale = balance(sim)
        assert np.abs(resid).max() <= 5e-3 * scale
        assert sim.trace.V[-1] < 1e-3 * sim.trace.V[0]  # e, ė → 0
    # the equality is about the model: with the payload unknown it fails (measured 0.94)
    resid, scale = balance(run("31_planar2_passivity_wrong_payload"))
    assert np.abs(resid).max() > 0.3 * scale


def test_law7_residual_is_first_order_in_dt() -> None:
    dev = [
        np.abs(
            balance(run("30_planar2_passivity", changes={"physics.dt": dt, "duration": 3.0}))[0]
        ).max()
        for dt in (1e-3, 5e-4)
    ]
    assert 1.6 < dev[0] / dev[1] < 2.6


# --------------------------------------------------------------------------- law 8


def law8_bounds(sim: Simulation) -> tuple[float, float]:
    """(V*, ball) of law 8 from the inertia matrices the run went through."""
    c = sim.controller
    Ms = M_along(sim)
    cst = c.params.rho * c.params.epsilon / 4
    return uub_level(Ms, c._L, c._K, cst), uub_radius(Ms, Ms, c._L, c._K, cst)


def ur5_law8(**params: float) -> tuple[Simulation, Simulation]:
    name, ch = "23_ur5_unknown_2kg_passivity_adaptive", {"duration": 6.0}
    return run(name, "passivity_robust", changes=ch, **params), run(name, "passivity", changes=ch)


@pytest.mark.parametrize("robot", ["planar2", "ur5"])
def test_law8_ultimately_bounded_with_the_predicted_bound(robot: str) -> None:
    """V ends below V* (measured 0.015 vs 0.16 on planar2, 0.86 vs 2.3 on the UR5), while
    law 7 with the same wrong model ends above it (3.0, 4.0). On the UR5 the layer must be
    wide (ε = 10: the wrist's tiny inertia resolves no thinner one at 1 kHz, ε = 1 chatters).
    The ball on ‖x‖ holds too but says little: ‖x‖ mixes joints whose K differs 100-fold.
    """
    if robot == "planar2":
        sim, bare = run("32_planar2_passivity_robust"), run("31_planar2_passivity_wrong_payload")
    else:
        sim, bare = ur5_law8(rho=2.2, epsilon=10.0)
    s = sim.trace.signals
    assert np.all(s["assumption_ok"] == 1.0)
    assert s["theta_err_norm"].max() <= sim.controller.params.rho
    # the monitor is the real ‖θ0 − θ‖: the believed model's θ against the plant's
    true_err = np.linalg.norm(sim.robot.nominal.theta - sim.robot.truth.theta)
    assert true_err > 0.5  # kg, kg m, kg m²: a real mismatch (1.06 and 2.02)
    np.testing.assert_allclose(s["theta_err_norm"], true_err, rtol=1e-12)
    level, radius = law8_bounds(sim)
    L = late(sim)
    assert sim.trace.V[L].max() <= level
    assert x_norm(sim)[L].max() <= radius
    # V̇ ≤ −eᵀΛKΛe − ėᵀKė + ρε/4 in every control period (measured margin ≥ 0.23 and 1.7 W);
    # without the ρε/4 term 99 % and 100 % of the periods would overshoot
    tr, p = sim.trace, sim.controller.params
    assert step_excess(tr, tr.Vdot_bound).max() <= 0.0
    assert np.mean(step_excess(tr, tr.Vdot_bound - 0.25 * p.rho * p.epsilon) > 0.0) > 0.5
    # without the robust term the same motion ends above that level
    assert bare.trace.V[late(bare)].max() > level
    assert reversal_rate(sim) < 5.0


def test_law8_thin_layer_chatters_and_small_rho_is_flagged() -> None:
    short = {"duration": 5.0}
    thin = run("32_planar2_passivity_robust", changes=short, epsilon=0.01)
    assert reversal_rate(thin) > 100.0  # measured ≈ 820 per second
    assert reversal_rate(ur5_law8(rho=2.2, epsilon=1.0)[0]) > 100.0  # measured ≈ 940
    # ε = 0 sampled: no limit of zero error but a band that shrinks with the period
    # (late max ‖x‖ 0.031 and 0.017 at dt = 1 and 0.5 ms)
    band = [
        x_norm(s)[late(s)].max()
        for s in (
            run("32_planar2_passivity_robust", changes={**short, "physics.dt": dt}, epsilon=0.0)
            for dt in DTS[:2]
        )
    ]
    assert 1.5 < band[0] / band[1] < 2.6, band
    small = run("32_planar2_passivity_robust", changes=short, rho=0.3)
    m = compute_metrics(small.trace, small.scenario)
    assert m["assumption_violated_fraction"] == 1.0


# --------------------------------------------------------------------------- law 9


@pytest.mark.parametrize(
    ("name", "mass_tol"),
    [
        ("21_planar2_unknown_payload_passivity_adaptive", 0.025),
        ("23_ur5_unknown_2kg_passivity_adaptive", 0.05),
    ],
)
def test_law9_tracks_and_identifies_the_payload_mass_on_a_multisine(
    name: str, mass_tol: float
) -> None:
    """e → 0 with a wrong payload; m̂ → m (measured |m̂ − m| 0.010 and 0.007 kg at the end)."""
    sim = run(name)
    tr, s = sim.trace, sim.trace.signals
    e = np.abs(tr.e).max(axis=1)
    first = tr.t <= LATE
    assert e[late(sim)].max() < 0.2 * e[first].max()
    assert abs(s["payload_mass_hat"][-1] - s["payload_mass"][-1]) < mass_tol
    # V = ½rᵀMr + eᵀΛKe + ½θ̃ᵀΓθ̃ never rises (measured max step −4e-7 and −2e-7: always falls) ...
    assert np.diff(tr.V).max() <= 1e-6 * tr.V[0]
    # ... so θ̂ stays bounded: ½θ̃ᵀΓθ̃ ≤ V(0) for all t
    assert np.all(tr.V <= tr.V[0] * (1 + 1e-9))
    assert np.all(np.isfinite(s["theta_err_norm"]))
    assert s["excitation_min_eig"][-1] > 0.1  # persistently exciting
    assert np.all(np.abs(tr.tau).max(axis=0) <= sim.tau_limit)  # within the effort limits


def test_law9_a_set_point_does_not_identify_the_payload() -> None:
    """Upper arm vertical: the forearm's weight passes through the shoulder axis.

    The error goes to zero, but θ̂ stops learning once the arm holds still; the excitation
    level is zero and the mass estimate stays far off (measured 0.20 kg for the true 0.5).
    """
    sim = run("34_planar2_passivity_adaptive_setpoint")
    s = sim.trace.signals
    assert np.abs(sim.trace.e[-1]).max() < 1e-6
    assert abs(s["payload_mass_hat"][-1] - 0.5) > 0.2
    assert np.abs(s["excitation_min_eig"][late(sim)]).max() < 1e-9
    multisine = run("21_planar2_unknown_payload_passivity_adaptive").trace.signals
    assert s["theta_err_identifiable"][-1] > 2 * multisine["theta_err_identifiable"][-1]


def test_law9_a_set_point_on_the_ur5_identifies_less_than_the_multisine() -> None:
    """Catalog 23's UR5 moved to the multi-sine's centre posture in 1 s, then held there.

    e → 0 and V never rises; past the move the excitation level is zero, and θ̂ stops short
    on the identifiable directions (error 0.22, from 2.02) where the multi-sine gets to 0.07.
    Holding a posture still weighs the payload: at this one m̂ = 2.000 kg (statics give the
    mass, as on the planar arm in catalog 35), so the mass alone does not show the difference.
    """
    target = [0.0, -1.2, 1.6, -1.97, -1.57, 0.0]
    hold = {"trajectory": {"type": "quintic", "target": target, "duration": 1.0}}
    sim = run("23_ur5_unknown_2kg_passivity_adaptive", changes=hold)
    tr, s = sim.trace, sim.trace.signals
    assert np.abs(tr.e[-1]).max() < 1e-6
    assert np.diff(tr.V).max() <= 1e-6 * tr.V[0]
    assert np.abs(s["excitation_min_eig"][late(sim)]).max() < 1e-9
    ms = run("23_ur5_unknown_2kg_passivity_adaptive").trace.signals
    assert ms["excitation_min_eig"][-1] > 0.1
    assert s["theta_err_identifiable"][-1] > 2.0 * ms["theta_err_identifiable"][-1]
    assert abs(s["payload_mass_hat"][-1] - 2.0) < 0.01


def test_law9_one_posture_reveals_the_mass_but_not_the_centre_of_mass() -> None:
    """At a posture with the upper arm tilted, statics give m (not c): measured m̂ = 0.500."""
    s = run("35_planar2_passivity_adaptive_setpoint_mass").trace.signals
    assert abs(s["payload_mass_hat"][-1] - 0.5) < 0.01
    com_err = np.hypot(s["payload_com_hat_x"][-1] - 0.05, s["payload_com_hat_z"][-1])
    assert com_err > 0.3  # m (0.5) right, c far off: (−0.70, 0.44) m for (0.05, 0)
    assert (
        np.abs(
            s["excitation_min_eig"][late(run("35_planar2_passivity_adaptive_setpoint_mass"))]
        ).max()
        < 1e-9
    )


def test_law9_with_wrong_links_the_monitor_flags_payload_only_adaptation() -> None:
    """Links 20 % heavy in the model. Adapting the payload only: flagged, m̂ wrong (measured
    0.20 kg for 0.5), V rises at times, yet the tracking looks fine (late |e| 0.004 rad).
    Adapting every body: the assumption holds and V never rises."""
    short = {"duration": 8.0}
    part = run("36_planar2_adaptive_wrong_links_payload_only", changes=short)
    full = run("38_planar2_adaptive_wrong_links_all_bodies", changes=short)
    mp = compute_metrics(part.trace, part.scenario)
    mf = compute_metrics(full.trace, full.scenario)
    assert mp["assumption_violated_fraction"] == 1.0 and mf["assumption_violated_fraction"] == 0.0
    assert mp["payload_mass_error_final"] > 0.2
    dV = np.diff(part.trace.V)
    assert (dV > 1e-6 * part.trace.V[0]).sum() > 10  # the certificate is broken ...
    assert np.abs(part.trace.e[late(part)]).max() < 0.01  # ... though the tracking hides it
    assert np.diff(full.trace.V).max() <= 1e-6 * full.trace.V[0]
    assert np.abs(full.trace.e[late(full)]).max() < 0.01


# --------------------------------------------------------------------------- the lab's face


def test_computed_torque_vs_adaptive_with_an_unknown_payload() -> None:
    """Scenarios 20/21 and 22/23: the lecture's comparison holds (measured late max |e|)."""
    for ct, ad in (
        (
            "20_planar2_unknown_payload_computed_torque",
            "21_planar2_unknown_payload_passivity_adaptive",
        ),
        ("22_ur5_unknown_2kg_computed_torque", "23_ur5_unknown_2kg_passivity_adaptive"),
    ):
        e_ct = np.abs(run(ct).trace.e[late(run(ct))]).max()
        e_ad = np.abs(run(ad).trace.e[late(run(ad))]).max()
        assert e_ad < 0.2 * e_ct  # planar2 0.005 vs 0.15 rad, UR5 0.017 vs 0.11 rad


def test_motionlab_run_accepts_the_laws_and_their_parameters(tmp_path: Path) -> None:
    out = tmp_path / "run"
    rc = main(
        [
            "run",
            "21_planar2_unknown_payload_passivity_adaptive",
            "--set",
            "gamma=3",
            "--set",
            "adapt=all",
            "--set",
            "Lambda=4,6",
            "--duration",
            "0.5",
            "--no-plot",
            "--out",
            str(out),
        ]
    )
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 0 and m["status"] == "ok"
    for key in ("assumption_violated_fraction", "theta_error_final", "payload_mass_error_final"):
        assert m[key] is not None
    assert m["assumption_violated_fraction"] == 0.0  # adapting every body covers the payload
    rc = main(
        [
            "run",
            "24_planar2_robust_id",
            "--set",
            "epsilon=0",
            "--set",
            "rho_form=structured",
            "--duration",
            "0.3",
            "--no-plot",
            "--out",
            str(out),
        ]
    )
    assert rc == 0 and "eta_over_rho_max" in json.loads((out / "metrics.json").read_text())
    rc = main(["run", "24_planar2_robust_id", "--set", "rho_form=huge", "--out", str(out)])
    assert rc == 2  # bad input: the message names the choices
