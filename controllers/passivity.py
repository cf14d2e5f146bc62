"""Passivity-based (Slotine–Li) control: known model and robust (control-laws.md laws 7, 8).

All three passivity laws (the adaptive one, law 9, is in ``passivity_adaptive.py``) share

    v = q̇_d − Λe,  a = q̈_d − Λė,  r = q̇ − v = ė + Λe,

a torque Y_sl(q, q̇, v, a) θ̂ + armature ∘ a − K r (= M̂ a + Ĉ v + ĝ − K r) and the function
V = ½rᵀM(q)r + eᵀΛKe, evaluated with the true M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from controllers.base import (
    Controller,
    Reference,
    State,
    Truth,
    joint_array,
    param,
    register,
)
from controllers.pd import joint_reference
from controllers.theta_estimate import SELECTIONS, ThetaMonitor, selected

__all__ = [
    "PassivityBased",
    "PassivityGains",
    "PassivityRobust",
    "PassivityRobustParams",
    "uub_level",
    "uub_radius",
]

Gain = float | tuple[float, ...]
_GE0 = (0.0, math.inf)


@dataclass(frozen=True)
class PassivityGains:
    """Λ (the sliding surface r = ė + Λe) and the damping K on r."""

    Lambda: Gain = param(
        5.0,
        unit="1/s",
        help="Λ: on r = 0 each joint's error decays as e^(−Λt)",
        slider=(0.5, 30.0),
        bounds=_GE0,
        per_joint=True,
    )
    gain_form: str = param(
        "per_inertia",
        help="per_inertia: K = k·M̂_ii at the neutral configuration; raw: K as given",
        choices=("per_inertia", "raw"),
    )
    k: Gain = param(
        10.0,
        unit="1/s",
        help="rate at which r decays, K = k·M̂_ii (gain_form = per_inertia)",
        slider=(0.5, 50.0),
        bounds=_GE0,
        per_joint=True,
    )
    K: Gain = param(
        20.0,
        unit="N·m·s/rad",
        help="damping on r (gain_form = raw)",
        slider=(0.0, 200.0),
        bounds=_GE0,
        per_joint=True,
    )


class PassivityBase(Controller):
    """The sliding variable, the gains and the shared V (laws 7, 8, 9)."""

    def configure(self) -> None:
        super().configure()  # cooperative: law 9 mixes in the adaptation
        p, n = self.params, self.nv
        self._L = joint_array(p.Lambda, n, "Lambda")  # (n,) 1/s
        if p.gain_form == "per_inertia":
            m = np.diag(self.model.M(pin.neutral(self.model.model))).copy()
            self._K = m * joint_array(p.k, n, "k")  # (n,) N·m·s/rad
        else:
            self._K = joint_array(p.K, n, "K")
        self._LK = self._L * self._K
        self._Q = np.concatenate((self._L * self._LK, self._K))  # V̇ = −xᵀdiag(Q)x

    def sliding(self, q: np.ndarray, dq: np.ndarray, ref: Reference) -> tuple[np.ndarray, ...]:
        """(e, ė, v, a, r) at (q, q̇)."""
        q_d, dq_d, ddq_d = joint_reference(self, ref)
        e, de = q - q_d, dq - dq_d
        return e, de, dq_d - self._L * e, ddq_d - self._L * de, de + self._L * e

    def passivity_V(self, ref: Reference, truth: Truth) -> tuple[float, float, np.ndarray]:
        """(½rᵀMr + eᵀΛKe with the true M, −eᵀΛKΛe − ėᵀKė, x)."""
        e, de, _, _, r = self.sliding(truth.q, truth.dq, ref)
        M = truth.model.M(truth.q)
        x = np.concatenate((e, de))
        V = 0.5 * float(r @ M @ r) + float(e @ (self._LK * e))
        return V, -float(x @ (self._Q * x)), x


@register
class PassivityBased(PassivityBase):
    """Slotine–Li passivity-based tracking with the nominal model.

    Law:  τ = M̂(q) a + Ĉ(q, q̇) v + ĝ(q) − K r,  v = q̇_d − Λe, a = q̈_d − Λė, r = ė + Λe.

    Exact model (and B = 0): M ṙ + C r + K r = 0. With V = ½rᵀM r + eᵀΛKe and the
    skew-symmetry of Ṁ − 2C,  V̇ = −rᵀK r + 2eᵀΛKė = −eᵀΛKΛe − ėᵀKė (Λ, K diagonal): the
    reported bound, an equality here. No inversion of M̂ and no q̈ are needed; the law does not
    cancel the dynamics, it keeps the energy-like structure. With a wrong model the equality
    fails by rᵀ(M̂ a + Ĉv + ĝ − M a − C v − g).
    """

    name = "passivity"
    title = "Passivity-based (Slotine–Li)"
    family = "Passivity-based"
    summary = "Shapes the energy instead of cancelling the dynamics; needs no M̂⁻¹ and no q̈."
    law = "τ = M̂ a + Ĉ(q, q̇) v + ĝ − K r,  v = q̇_d − Λe, a = q̈_d − Λė, r = ė + Λe"
    Params = PassivityGains
    guarantee = "Exact model: V = ½rᵀMr + eᵀΛKe has V̇ = −eᵀΛKΛe − ėᵀKė, so e, ė → 0 exponentially."

    def torque(self, state: State, ref: Reference) -> np.ndarray:
        _, _, v, a, r = self.sliding(state.q, state.dq, ref)
        m = self.model
        return m.M(state.q) @ a + m.C(state.q, state.dq) @ v + m.g(state.q) - self._K * r

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        V, bound, _ = self.passivity_V(ref, truth)
        return V, bound


@dataclass(frozen=True)
class PassivityRobustParams(PassivityGains):
    """The passivity gains, which parameters are uncertain, the bound ρ and the layer ε."""

    uncertain: str = param(
        "payload",
        help="payload: θ0 is wrong only in the payload's 10 parameters; all: in every body's",
        choices=SELECTIONS,
    )
    rho: float = param(
        1.0,
        help="assumed bound ρ ≥ ‖θ0 − θ‖ on the uncertain parameters (kg, kg m, kg m²)",
        slider=(0.0, 10.0),
        bounds=_GE0,
    )
    epsilon: float = param(
        0.1,
        unit="N·m",
        help="boundary layer ε on ‖Y_slᵀr‖ (0: the discontinuous law)",
        slider=(0.0, 2.0),
        bounds=_GE0,
        step=0.01,
    )


def _P(M: np.ndarray, Lambda: np.ndarray, K: np.ndarray) -> np.ndarray:
    """P(q) with V = xᵀP x: ½[Λ I]ᵀM[Λ I] + diag(ΛK, 0) for M (n, n) or a stack (N, n, n)."""
    n = Lambda.size
    S = np.hstack((np.diag(Lambda), np.eye(n)))  # (n, 2n)
    P = 0.5 * np.einsum("ai,...ab,bj->...ij", S, M, S)
    P[..., :n, :n] += np.diag(Lambda * K)
    return P


def _as_M(M: float | np.ndarray, n: int) -> np.ndarray:
    """A bound µ (µI) or inertia matrices (n, n) / (N, n, n), as a stack."""
    a = np.asarray(M, dtype=float)
    return (a * np.eye(n))[None] if a.ndim == 0 else a.reshape(-1, n, n)


def uub_level(M: float | np.ndarray, Lambda: np.ndarray, K: np.ndarray, c: float) -> float:
    """V* that V ends below when V̇ ≤ −xᵀQx + c, Q = diag(ΛKΛ, K) (law 8: c = ρε/4).

    ``M``: the inertia matrices the arm goes through (a stack), or a bound µ2 with M ≤ µ2 I.
    Wherever V > V* = c · max over M of λmax(Q^(−1/2) P(M) Q^(−1/2)), xᵀQx > c and so V̇ < 0:
    V ends below V*.
    """
    Qh = np.concatenate((Lambda * Lambda * K, K)) ** -0.5
    P = _P(_as_M(M, Lambda.size), Lambda, K)
    return c * float(np.linalg.eigvalsh(Qh[:, None] * P * Qh[None, :])[:, -1].max())


def uub_radius(
    M_low: float | np.ndarray,
    M_high: float | np.ndarray,
    Lambda: np.ndarray,
    K: np.ndarray,
    c: float,
) -> float:
    """The ball ‖x‖ ends in: sqrt(V*/p1), p1 = min λmin P(M) over ``M_low`` (µ1 or matrices)."""
    p1 = float(np.linalg.eigvalsh(_P(_as_M(M_low, Lambda.size), Lambda, K))[:, 0].min())
    return math.sqrt(uub_level(M_high, Lambda, K, c) / p1)


@register
class PassivityRobust(PassivityBase):
    """Passivity-based control with a fixed guess θ0 and a robust correction δθ.

    Law:  τ = Y_sl(q, q̇, v, a) θ̂ + armature ∘ a − K r,  θ̂ = θ0 + δθ,  z = Y_sᵀr,
          δθ = −ρ z/‖z‖ if ‖z‖ > ε, else −(ρ/ε) z, on the uncertain parameters (Y_s: their
          columns of Y_sl); θ0 is the nominal model's θ.

    Closed loop: M ṙ + C r + K r = Y_sl(θ̂ − θ). If ‖θ0 − θ‖ ≤ ρ on the uncertain parameters
    and θ0 is exact on the others, then V = ½rᵀMr + eᵀΛKe has
    V̇ ≤ −eᵀΛKΛe − ėᵀKė + zᵀ(θ0 − θ) + zᵀδθ ≤ −eᵀΛKΛe − ėᵀKė + ρε/4 (the reported bound;
    the last term vanishes for ε = 0): x is uniformly ultimately bounded, V ends below
    ``uub_level`` and ‖x‖ inside ``uub_radius``.

    Monitor: ``theta_err_norm`` = ‖θ0 − θ‖ (all parameters, true θ), ``rho``, and
    ``assumption_ok`` (1 while the uncertain part is within ρ and the rest exact).
    """

    name = "passivity_robust"
    title = "Passivity-based, robust"
    family = "Passivity-based"
    summary = "Slotine–Li with a parameter guess θ0 and a correction of size ρ ≥ ‖θ0 − θ‖."
    law = "τ = Y_sl(θ0 + δθ) − K r,  δθ = −ρ Y_slᵀr/‖Y_slᵀr‖ (outside ε), −(ρ/ε)Y_slᵀr (inside)"
    Params = PassivityRobustParams
    guarantee = (
        "While ‖θ0 − θ‖ ≤ ρ: V̇ ≤ −eᵀΛKΛe − ėᵀKė + ρε/4, so x = [e; ė] ends in a ball that "
        "shrinks with ρε (ε = 0: e → 0, with a chattering torque)."
    )

    def configure(self) -> None:
        super().configure()
        self._idx = selected(self.model, self.params.uncertain)
        self._rest = np.setdiff1d(np.arange(10 * self.model.nbodies), self._idx)
        self._theta0 = self.model.theta
        if getattr(self, "_monitor_of", None) is not self.model:
            self._monitor_of, self._monitor = self.model, ThetaMonitor(self.model)

    def reset(self) -> None:
        self._sig = dict.fromkeys(("theta_err_norm", "rho", "assumption_ok"), math.nan)
        self._sig["delta_theta_norm"] = math.nan

    def torque(self, state: State, ref: Reference) -> np.ndarray:
        _, _, v, a, r = self.sliding(state.q, state.dq, ref)
        Y = self.model.Y_sl(state.q, state.dq, v, a)  # (n, 10 nb)
        z = Y[:, self._idx].T @ r
        zn = math.sqrt(float(z @ z))
        rho, eps = self.params.rho, self.params.epsilon
        theta = self._theta0.copy()
        if zn > eps:
            theta[self._idx] -= (rho / zn) * z
        elif eps > 0.0:
            theta[self._idx] -= (rho / eps) * z
        self._sig["delta_theta_norm"] = float(np.linalg.norm(theta - self._theta0))
        return Y @ theta + self.model.armature * a - self._K * r

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        V, bound, _ = self.passivity_V(ref, truth)
        err = self._theta0 - self._monitor.theta_true(truth.model)
        s, rho = self._sig, self.params.rho
        s["theta_err_norm"] = float(np.linalg.norm(err))
        s["rho"] = rho
        inside = float(np.linalg.norm(err[self._idx])) <= rho
        exact_rest = not self._rest.size or float(np.abs(err[self._rest]).max()) <= 1e-9
        s["assumption_ok"] = float(inside and exact_rest)
        return V, bound + 0.25 * rho * self.params.epsilon

    def signals(self) -> dict[str, float]:
        return self._sig
