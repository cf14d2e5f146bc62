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
    never does. Measured in the last second: 1401 jumps (Φ = 0) and 0 (Φ = 0.3)."""
    K = 15.0
    smooth, sharp = sliding_run(K, 0.3), sliding_run(K, 0.0)
    last = smooth.t > 3.0
    u_smooth = signal_matrix(smooth, "u_sw", 2)[last]
    u_sharp = signal_matrix(sharp, "u_sw", 2)[sharp.t > 3.0]
    assert big_jumps(u_smooth, K) == 0
    assert big_jumps(u_sharp, K) > 500
    # the torque itself chatters: its total variation is many times larger
    tv = [np.abs(np.diff(tr.tau[tr.t > 3.0], axis=0)).sum() for tr in (smooth, sharp)]
    assert tv[1] > 20 * tv[0], tv


@pytest.mark.parametrize("Phi", [0.3])
def test_sliding_mode_with_exact_model_tracks_closely(Phi: float) -> None:
    tr = sliding_run(15.0, Phi, payload=0.0)
    assert np.nanmax(tr.signals["d_over_K"]) == 0.0
    assert np.abs(tr.e).max() < 1e-3
