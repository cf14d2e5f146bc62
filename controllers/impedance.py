"""Cartesian impedance control: a virtual spring and damper at the end effector."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import Controller, ControllerError, Reference, State, Truth, param, register

__all__ = ["CartesianImpedance", "CartesianImpedanceParams", "rotation_error"]

_GE0 = (0.0, float("inf"))


def rotation_error(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """φ = ½ vee(R R_dᵀ − R_d Rᵀ) = sin(θ) u for the rotation (θ, u) from R_d to R, world axes.

    The gradient of the rotational spring energy U = ½K_rot(3 − tr(R_dᵀR)): along any motion
    with angular velocity ω (world), U̇ = K_rot ωᵀφ.  # (3,)
    """
    S = R @ R_d.T
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


@dataclass(frozen=True)
class CartesianImpedanceParams:
    """Isotropic stiffness and damping of the tool's position and orientation."""

    K: float = param(
        1000.0,
        unit="N/m",
        help="stiffness of the virtual spring pulling the tool to X_d",
        slider=(0.0, 5000.0),
        bounds=_GE0,
    )
    D: float = param(
        100.0,
        unit="N·s/m",
        help="damping of the tool's velocity relative to Ẋ_d",
        slider=(0.0, 500.0),
        bounds=_GE0,
    )
    K_rot: float = param(
        50.0,
        unit="N·m/rad",
        help="stiffness holding the tool's orientation R_d (0: position only)",
        slider=(0.0, 300.0),
        bounds=_GE0,
    )
    D_rot: float = param(
        5.0,
        unit="N·m·s/rad",
        help="damping of the tool's angular velocity",
        slider=(0.0, 50.0),
        bounds=_GE0,
    )
    D_null: float = param(
        0.0,
        unit="N·m·s/rad",
        help="joint damping −D_null q̇ (redundant arms: damps the self-motion)",
        slider=(0.0, 20.0),
        bounds=_GE0,
    )


@register
class CartesianImpedance(Controller):
    """Cartesian impedance: the tool behaves as if held by a spring and a damper.

    Law:  W = [K(X_d − X) + D(Ẋ_d − Ẋ);  −K_rot φ + D_rot(ω_d − ω)],
          τ = J(q)ᵀ W − D_null q̇ + ĝ(q),

    X, Ẋ the tool position and velocity, ω its angular velocity (world axes), J the 6 × nv
    frame Jacobian (LOCAL_WORLD_ALIGNED), φ = ½vee(RR_dᵀ − R_dRᵀ) (:func:`rotation_error`).
    A task reference gives X_d, Ẋ_d; R_d is the orientation the tool had at the first step and
    ω_d = 0. A joint reference gives the whole pose: X_d, R_d = fk(q_d), [Ẋ_d; ω_d] = J(q_d)q̇_d.

    V = ½q̇ᵀM q̇ + ½K‖X_d − X‖² + ½K_rot(3 − tr(R_dᵀR))  (true M: the kinetic energy plus the
    energy of the virtual springs). Along the plant M q̈ + C q̇ + B q̇ + g = τ + JᵀW_c, W_c the
    wrench the environment applies (``State.force``, zero in free space), Ṁ − 2C skew gives

        V̇ = −ẊᵀDẊ − D_rot‖ω‖² − D_null‖q̇‖² − q̇ᵀBq̇ + q̇ᵀ(ĝ − g) + (Ẋ; ω)ᵀW_c
             + DẊᵀẊ_d + K(X_d − X)ᵀẊ_d + D_rot ωᵀω_d − K_rot φᵀω_d.

    ``lyapunov`` reports all of it but −q̇ᵀBq̇ ≤ 0 (an equality when B = 0). Claims: free space,
    exact ĝ, a set-point: V̇ = −ẊᵀDẊ − D_rot‖ω‖² − D_null‖q̇‖² ≤ 0 and the tool settles at
    (X_d, R_d) (LaSalle; J of full row rank). On a wall the term (Ẋ; ω)ᵀW_c is the power the
    contact exchanges: V is no longer a certificate of X_d. At rest, Jᵀ(W + W_c) = 0, so for
    a full-rank J the contact holds the spring exactly: W_c = −W, and the tool presses on the
    wall with the force K(X_d − X): K times the commanded penetration, less the little the
    wall gives way.
    """

    name = "cartesian_impedance"
    title = "Cartesian impedance"
    family = "Interaction"
    summary = "A virtual spring–damper between the tool and X_d, plus ĝ(q); for contact."
    law = "τ = Jᵀ[K(X_d − X) + D(Ẋ_d − Ẋ); −K_rot φ + D_rot(ω_d − ω)] − D_null q̇ + ĝ(q)"
    Params = CartesianImpedanceParams
    guarantee = (
        "Free space, exact ĝ, a set-point: V̇ = −ẊᵀDẊ − D_rot‖ω‖² − D_null‖q̇‖² ≤ 0 and the tool "
        "settles at X_d. In contact V̇ gains the contact power (Ẋ; ω)ᵀW_c; at rest the tool "
        "presses with K(X_d − X)."
    )
    reference = "task"

    def configure(self) -> None:
        self._sig = {"spring_force": 0.0, "contact_power": 0.0}

    def reset(self) -> None:
        self._R_hold: np.ndarray | None = None  # R_d for task references (set at the first step)

    def pose_reference(
        self, model_q: tuple[np.ndarray, np.ndarray], ref: Reference
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(X_d, Ẋ_d, R_d, ω_d) from a task or a joint reference; ``model_q`` = current (X, R)."""
        if ref.q_d is not None:
            m, q_d = self.model, ref.q_d
            dq_d = ref.dq_d if ref.dq_d is not None else np.zeros_like(q_d)
            X_d, R_d = m.ee_pose(q_d)
            tw = m.J(q_d) @ dq_d
            return X_d, tw[:3], R_d, tw[3:]
        if ref.X_d is None:
            raise ControllerError(f"{self.name}: the reference has neither q_d nor X_d")
        if self._R_hold is None:
            self._R_hold = model_q[1].copy()
        dX_d = ref.dX_d if ref.dX_d is not None else np.zeros(3)
        return ref.X_d, dX_d, self._R_hold, np.zeros(3)

    def torque(self, state: State, ref: Reference) -> np.ndarray:
        p, m, q, dq = self.params, self.model, state.q, state.dq
        X, R = m.ee_pose(q)
        X_d, dX_d, R_d, w_d = self.pose_reference((X, R), ref)
        J = m.J(q)  # (6, nv)
        tw = J @ dq  # (6,) [Ẋ; ω]
        F = p.K * (X_d - X) + p.D * (dX_d - tw[:3])
        Mr = -p.K_rot * rotation_error(R, R_d) + p.D_rot * (w_d - tw[3:])
        self._sig["spring_force"] = p.K * float(np.linalg.norm(X_d - X))
        return J.T @ np.concatenate([F, Mr]) - p.D_null * dq + m.g(q)

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        p, m, q, dq = self.params, truth.model, truth.q, truth.dq
        X, R = m.ee_pose(q)
        X_d, dX_d, R_d, w_d = self.pose_reference((X, R), ref)
        tw = m.J(q) @ dq
        v, w = tw[:3], tw[3:]
        dX, phi = X_d - X, rotation_error(R, R_d)
        V = m.kinetic_energy(q, dq) + 0.5 * p.K * (dX @ dX)
        V += 0.5 * p.K_rot * (3.0 - float(np.trace(R_d.T @ R)))
        bound = -p.D * (v @ v) - p.D_rot * (w @ w) - p.D_null * (dq @ dq)
        bound += p.D * (v @ dX_d) + p.K * (dX @ dX_d) + p.D_rot * (w @ w_d) - p.K_rot * (phi @ w_d)
        bound += dq @ (self.model.g(q) - m.g(q))
        power = float(tw @ state.force) if state.force is not None else 0.0
        self._sig["contact_power"] = power
        return float(V), float(bound + power)

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
