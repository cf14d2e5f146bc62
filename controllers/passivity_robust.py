"""Passivity-based robust control (Slotine–Li with a parameter bound, control-laws.md law 8)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import Reference, State, Truth, param, register
from controllers.passivity import PassivityBase, PassivityGains
from controllers.theta_estimate import SELECTIONS, ThetaMonitor, selected

__all__ = ["PassivityRobust", "PassivityRobustParams", "uub_level", "uub_radius"]

_GE0 = (0.0, math.inf)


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
        1.0,
        unit="N·m",
        help="boundary layer ε on ‖Y_slᵀr‖ (0: the discontinuous law; too thin chatters)",
        slider=(0.01, 20.0),
        bounds=_GE0,
        log=True,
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
    ``uub_level`` and ‖x‖ inside ``uub_radius``. Sampled at period T, ε = 0 (or a layer too
    thin for T) chatters, and ‖x‖ stays in a band that shrinks with T instead of going to 0.

    Monitor: ``theta_err_norm`` = ‖θ0 − θ‖ (all parameters, true θ), ``rho``, and
    ``assumption_ok`` (1 while the uncertain part is within ρ, the rest exact and the plant
    has no joint damping, which the model lacks).
    """

    name = "passivity_robust"
    title = "Passivity-based, robust"
    family = "Passivity-based"
    summary = "Slotine–Li with a parameter guess θ0 and a correction of size ρ ≥ ‖θ0 − θ‖."
    law = "τ = Y_sl(θ0 + δθ) − K r,  δθ = −ρ Y_slᵀr/‖Y_slᵀr‖ (outside ε), −(ρ/ε)Y_slᵀr (inside)"
    Params = PassivityRobustParams
    guarantee = (
        "While ‖θ0 − θ‖ ≤ ρ: V̇ ≤ −eᵀΛKΛe − ėᵀKė + ρε/4, so x = [e; ė] ends in a ball that "
        "shrinks with ρε (ε = 0: e → 0 in continuous time; sampled, the torque chatters and "
        "the error stays in a band that shrinks with the control period)."
    )

    def configure(self) -> None:
        super().configure()
        self._idx = selected(self.model, self.params.uncertain)
        self._cols = slice(int(self._idx[0]), int(self._idx[-1]) + 1)  # contiguous block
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
        z = Y[:, self._cols].T @ r
        zn = math.sqrt(float(z @ z))
        rho, eps = self.params.rho, self.params.epsilon
        theta = self._theta0.copy()
        if zn > eps:
            theta[self._cols] -= (rho / zn) * z
        elif eps > 0.0:
            theta[self._cols] -= (rho / eps) * z
        self._sig["delta_theta_norm"] = float(np.linalg.norm(theta - self._theta0))
        return Y @ theta + self.model.armature * a - self._K * r

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        V, bound, _ = self.passivity_V(ref, truth)
        err = self._theta0 - self._monitor.theta_true(truth.model)
        s, rho = self._sig, self.params.rho
        s["theta_err_norm"] = float(np.linalg.norm(err))
        s["rho"] = rho
        inside = float(np.linalg.norm(err[self._cols])) <= rho
        exact_rest = not self._rest.size or float(np.abs(err[self._rest]).max()) <= 1e-9
        s["assumption_ok"] = float(inside and exact_rest and not np.any(truth.B_damp))
        return V, bound + 0.25 * rho * self.params.epsilon

    def signals(self) -> dict[str, float]:
        return self._sig
