"""Adaptive inverse dynamics (control-laws.md law 6)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from controllers.base import (
    Controller,
    Reference,
    State,
    Truth,
    error_lyapunov_matrix,
    param,
    register,
    second_order_gains,
)
from controllers.inverse_dynamics import ComputedTorqueParams
from controllers.model import RobotModel
from controllers.pd import joint_reference
from controllers.theta_estimate import (
    SELECTIONS,
    ExcitationWindow,
    PseudoInertiaMetric,
    ThetaMonitor,
    identifiable_basis,
    selected,
)

__all__ = ["AdaptationParams", "AdaptiveID", "AdaptiveIDParams"]

_GE0 = (0.0, math.inf)


@dataclass(frozen=True)
class AdaptationParams:
    """What is adapted, how fast (Γ = W/γ), the projection and the excitation window."""

    adapt: str = param(
        "payload",
        help="payload: the 10 parameters of the body carrying the payload; all: every body's",
        choices=SELECTIONS,
    )
    gamma: float = param(
        1.0,
        help="adaptation rate γ (Γ⁻¹ = γW⁻¹): the rate of the mass estimate",
        slider=(0.01, 100.0),
        bounds=(1e-6, 1e6),
        log=True,
    )
    length: float = param(
        0.5,
        unit="m",
        help="length ℓ of the metric: first moments adapt at ≈ γℓ²/2, inertias at ≈ γℓ⁴",
        slider=(0.05, 2.0),
        bounds=(1e-3, 100.0),
    )
    projection: bool = param(
        True, help="keep every body physically consistent (pseudo-inertia J ⪰ floor)"
    )
    floor: float = param(
        1e-8,
        unit="kg",
        help="smallest eigenvalue of J the projection allows (far below any real body's)",
        bounds=(1e-15, 1.0),
        log=True,
    )
    excitation_window: float = param(
        2.0, unit="s", help="window T of the excitation level λmin ∫YᵀY dt", bounds=(1e-3, 1e3)
    )


@dataclass(frozen=True)
class AdaptiveIDParams(AdaptationParams, ComputedTorqueParams):
    """Computed-torque gains, the adaptation, and where q̈ comes from."""

    acceleration: str = param(
        "exact",
        help="exact: the plant's q̈; finite_difference: (q̇_k − q̇_k−1)/T of the measured q̇",
        choices=("exact", "finite_difference"),
    )


class AdaptiveBase(Controller):
    """θ̂ as controller state, its projection and its monitors (laws 6 and 9)."""

    theta_in_model: ClassVar[bool] = True  # the law evaluates M̂(θ̂) ... (law 6), or only Y θ̂

    def configure(self) -> None:
        super().configure()  # cooperative: law 9 mixes in the passivity gains
        p = self.params
        self._idx = selected(self.model, p.adapt)  # adapted entries of θ, whole bodies
        self._bodies = np.unique(self._idx // 10)  # (nb_a,) adapted bodies
        self._rest = np.setdiff1d(np.arange(10 * self.model.nbodies), self._idx)
        self._metric = PseudoInertiaMetric(p.length)
        key = (self.model, p.adapt, p.excitation_window)
        if getattr(self, "_built", None) != key:  # keep the monitors across gain edits
            self._built = key
            basis = identifiable_basis(self.model, self._idx)
            self._excite = ExcitationWindow(basis, p.excitation_window)
            self._monitor = ThetaMonitor(self.model)
            self._est = self.model.with_payload(self.model.payload)  # holds θ̂ (law 6)

    def set_model(self, model: RobotModel) -> None:
        """The believed payload changed: θ̂ starts again from the new model's θ."""
        super().set_model(model)
        self.reset()

    def reset(self) -> None:
        self.theta_hat = self.model.theta  # (10 nb,) the estimate starts at the nominal θ
        self._est.set_theta(self.theta_hat)
        self._t_prev = math.nan
        self._projected = 0.0
        self._excite.reset()
        names = (*ThetaMonitor.NAMES, "theta_err_identifiable", "excitation_min_eig")
        self._sig = dict.fromkeys(names, math.nan)
        self._sig.update(projection_active=0.0, assumption_ok=math.nan)

    def _step_theta(self, grad: np.ndarray, dt: float) -> None:
        """θ̂ ← θ̂ − dt·γ W⁻¹ grad on the adapted bodies, then the projection (if on).

        ``grad`` is the (10·nb_a,) gradient (Y_sᵀ M̂⁻¹w for law 6, Y_slᵀ r for law 9). The
        projection clips the eigenvalues of each adapted body's J_ℓ at ``floor``: the
        nearest consistent θ̂ in the metric W, so it never increases ‖θ̂ − θ‖_W for a true θ
        that is itself consistent. A law that evaluates M̂(θ̂) writes θ̂ into its model,
        which refuses (ThetaError, naming the body) a non-physical θ̂ when the projection is
        off.
        """
        p = self.params
        rows = self.theta_hat.reshape(-1, 10)
        step = (grad.reshape(-1, 10) @ self._metric.W_inv) * (dt * p.gamma)
        rows[self._bodies] -= step
        self._projected = 0.0
        if p.projection:
            fixed, changed = self._metric.project(rows[self._bodies], p.floor)
            if changed:
                rows[self._bodies] = fixed
                self._projected = 1.0
        if self.theta_in_model:
            self._est.set_theta(self.theta_hat)

    def excite(self, q_d: np.ndarray, dq_d: np.ndarray, ddq_d: np.ndarray, dt: float) -> None:
        """Add the reference's regressor Y(q_d, q̇_d, q̈_d) (adapted columns) for dt seconds.

        Persistent excitation is a property of the reference (control-laws.md law 9), so the
        level is computed from it, free of sensor noise and of the law's own error.
        """
        self._excite.add(self.model.Y(q_d, dq_d, ddq_d)[:, self._idx], dt)

    def _theta_energy(self, truth: Truth) -> float:
        """½θ̃ᵀΓθ̃ = ‖J_ℓ(θ̃)‖²_F/(2γ) over the adapted bodies (true θ); updates signals."""
        err = self._monitor.update(self.theta_hat, truth.model)
        s = self._sig
        s.update(self._monitor.values)
        s["excitation_min_eig"] = self._excite.level
        s["theta_err_identifiable"] = float(np.linalg.norm(err[self._idx] @ self._excite.U))
        s["projection_active"] = self._projected
        # the proof needs the parameters that are not adapted to be exact
        rest = err[self._rest]
        s["assumption_ok"] = 1.0 if not rest.size or np.abs(rest).max() <= 1e-9 else 0.0
        return self._metric.norm2(err.reshape(-1, 10)[self._bodies]) / (2.0 * self.params.gamma)

    def signals(self) -> dict[str, float]:
        return self._sig


@register
class AdaptiveID(AdaptiveBase):
    """Computed torque on the estimate θ̂, with θ̂ adapted from the tracking error.

    Law:  τ = M̂(q; θ̂) a_q + Ĉ(q, q̇; θ̂) q̇ + ĝ(q; θ̂),  a_q = q̈_d − K_P e − K_D ė,
          θ̂̇ = −Γ⁻¹ φᵀ B_eᵀP x,  φ = M̂(q; θ̂)⁻¹ Y(q, q̇, q̈).

    Closed loop: ẋ = A x + B_e φ θ̃ (θ̃ = θ̂ − θ). With V = xᵀPx + θ̃ᵀΓθ̃ the update makes
    V̇ = −xᵀQx ≤ 0 exactly (Q = I; the reported bound), so x → 0 and θ̂ stays bounded;
    θ̂ → θ only under persistent excitation. The law needs q̈: ``acceleration = exact`` uses
    the plant's, ``finite_difference`` differences the measured q̇ (sensor noise divided by
    T, the control period: the weak point of this scheme).

    Discrete time: at each control step θ̂ is first moved with the previous period's data
    (its q, q̇, x, M̂, and the q̈ measured over that period: explicit Euler), then τ uses it.
    With ``projection`` θ̂ is pulled back to physically plausible values (M̂ stays
    invertible); the V̇ equality is for steps where the projection is idle
    (signal ``projection_active``). V is evaluated with the true x and the true θ.
    """

    name = "adaptive_id"
    title = "Adaptive inverse dynamics"
    family = "Robust and adaptive"
    summary = "Computed torque whose model θ̂ learns from the tracking error (needs q̈)."
    law = "τ = M̂(θ̂) a_q + Ĉ(θ̂)q̇ + ĝ(θ̂),  θ̂̇ = −Γ⁻¹ φᵀB_eᵀPx,  φ = M̂⁻¹Y(q, q̇, q̈)"
    Params = AdaptiveIDParams
    guarantee = (
        "V = xᵀPx + θ̃ᵀΓθ̃ has V̇ = −xᵀQx ≤ 0 (exact q̈, only adapted parameters wrong): "
        "x → 0 and θ̂ bounded; θ̂ → θ needs persistent excitation."
    )

    def configure(self) -> None:
        super().configure()
        p, n = self.params, self.nv
        self._Kp, self._Kd = second_order_gains(p, n)
        self._P = error_lyapunov_matrix(self._Kp, self._Kd)  # (2n, 2n), Q = I
        self._PB = self._P[n:].copy()  # (n, 2n): w = B_eᵀP x
        self._zero = np.zeros(n)

    def reset(self) -> None:
        super().reset()
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # q, q̇, M̂⁻¹w

    def torque(self, state: State, ref: Reference) -> np.ndarray:
        q_d, dq_d, ddq_d = joint_reference(self, ref)
        q, dq = state.q, state.dq
        dt = state.t - self._t_prev
        if self._prev is not None and dt > 0.0:
            q0, dq0, y0 = self._prev
            ddq = state.ddq if self.params.acceleration == "exact" else (dq - dq0) / dt
            Ys = self.model.Y(q0, dq0, ddq)[:, self._idx]  # Y does not depend on θ
            self._step_theta(Ys.T @ y0, dt)  # θ̂̇ = −Γ⁻¹ YᵀM̂⁻¹ w
            self.excite(q_d, dq_d, ddq_d, dt)
        self._t_prev = state.t
        e, de = q - q_d, dq - dq_d
        a_q = ddq_d - self._Kp * e - self._Kd * de
        tau = self._est.inverse_dynamics(q, self._zero if self.params.drop_coriolis else dq, a_q)
        w = self._PB @ np.concatenate((e, de))
        self._prev = (q, dq, np.linalg.solve(self._est.M(q), w))
        return tau

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        q_d, dq_d, _ = joint_reference(self, ref)
        x = np.concatenate((truth.q - q_d, truth.dq - dq_d))
        V = float(x @ self._P @ x) + 2.0 * self._theta_energy(truth)  # xᵀPx + θ̃ᵀΓθ̃
        return V, -float(x @ x)
