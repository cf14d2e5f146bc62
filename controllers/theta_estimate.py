"""What the adaptive and robust laws (control-laws.md 6, 8, 9) share about θ and θ̂.

* which inertial parameters a law treats as unknown: the payload's 10 (``"payload"``: the
  block of θ of the joint that carries the end-effector frame, where the payload merges) or
  every body's (``"all"``);
* the metric of the adaptation, Γ = W/γ: per body, θ̃ᵀWθ̃ = ‖J_ℓ(θ̃)‖²_F with J_ℓ the
  body's pseudo-inertia matrix in the length unit ℓ (:class:`PseudoInertiaMetric`). The set
  of physically consistent bodies is {J ⪰ 0}, convex, and in this metric the nearest
  consistent estimate is found by clipping J's eigenvalues, so the projection that keeps θ̂
  plausible (and M̂ invertible) never moves θ̂ away from the true θ: it cannot raise V;
* the monitors the lab shows next to the law: θ̂ against the true θ (‖θ̂ − θ‖, the payload
  mass and centre of mass it implies) and the excitation level: the smallest eigenvalue of
  ∫ Y_sᵀY_s dt over a sliding window, taken on the directions of θ the arm can identify at
  all (a planar arm never sees a payload's I_xx: that direction is left out, else the level
  would be zero for every trajectory).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from controllers.model import Payload, RobotModel

__all__ = [
    "SELECTIONS",
    "ExcitationWindow",
    "PseudoInertiaMetric",
    "ThetaMonitor",
    "identifiable_basis",
    "selected",
]

SELECTIONS = ("payload", "all")
_BLOCKS = 10  # the excitation window is a ring of this many partial integrals


def selected(model: RobotModel, which: str) -> np.ndarray:
    """Indices into θ of the parameters a law treats as unknown ("payload" or "all")."""
    if which == "payload":
        s = model.payload_slice
        return np.arange(s.start, s.stop)
    if which == "all":
        return np.arange(10 * model.nbodies)
    raise ValueError(f"unknown parameter selection {which!r}; expected one of {SELECTIONS}")


class PseudoInertiaMetric:
    """The pseudo-inertia J_ℓ of a body and the metric and projection it defines.

    For a body with mass m, first moment h = m c and rotational inertia I about the joint
    origin, Σ = ½tr(I)𝟙 − I is the second moment ∫ρ p pᵀ dV and

        J_ℓ = [[Σ/ℓ², h/ℓ], [hᵀ/ℓ, m]]  (4 × 4, kg),

    linear and one-to-one in θ_b. A density exists for θ_b exactly when J_ℓ ⪰ 0 (m > 0, I
    about the com positive and obeying the triangle inequality follow). ‖J_ℓ(θ_b)‖²_F =
    θ_bᵀWθ_b; ℓ sets the relative weight of mass (1), first moments (2/ℓ²) and second
    moments (1/ℓ⁴), so the rates of θ̂̇ = −γW⁻¹(…) are γ for the mass, about γℓ²/2 for m c
    and γℓ⁴ for Σ.
    """

    def __init__(self, length: float) -> None:
        self.length = float(length)
        basis = np.eye(10)
        L = np.stack([self.to_J(b[None])[0].reshape(-1) for b in basis], axis=1)  # (16, 10)
        self.W = L.T @ L  # (10, 10), symmetric positive definite
        self.W_inv = np.linalg.inv(self.W)

    def norm2(self, T: np.ndarray) -> float:
        """Σ over rows of ‖J_ℓ(θ_b)‖²_F = θ_bᵀWθ_b (rows (nb, 10))."""
        return float(np.sum((T @ self.W) * T))

    def to_J(self, T: np.ndarray) -> np.ndarray:
        """Rows θ_b (nb, 10) → J_ℓ (nb, 4, 4)."""
        ell = self.length
        I = T[:, [4, 5, 7, 5, 6, 8, 7, 8, 9]].reshape(-1, 3, 3)
        tr = I[:, 0, 0] + I[:, 1, 1] + I[:, 2, 2]
        J = np.zeros((T.shape[0], 4, 4))
        J[:, :3, :3] = (0.5 * tr[:, None, None] * np.eye(3) - I) / ell**2
        J[:, :3, 3] = J[:, 3, :3] = T[:, 1:4] / ell
        J[:, 3, 3] = T[:, 0]
        return J

    def from_J(self, J: np.ndarray) -> np.ndarray:
        """J_ℓ (nb, 4, 4) → rows θ_b (nb, 10)."""
        ell = self.length
        S = ell**2 * J[:, :3, :3]
        I = (S[:, 0, 0] + S[:, 1, 1] + S[:, 2, 2])[:, None, None] * np.eye(3) - S
        T = np.empty((J.shape[0], 10))
        T[:, 0] = J[:, 3, 3]
        T[:, 1:4] = ell * J[:, :3, 3]
        T[:, 4:] = I[:, [0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]]
        return T

    def consistent(self, T: np.ndarray, floor: float) -> bool:
        """Whether every row has J_ℓ − floor·𝟙 ≻ 0, by a Cholesky factorization.

        Plain floats (it runs every control step; for a few bodies this is several times
        cheaper than an eigenvalue call), and Cholesky rather than leading minors: it stays
        reliable when J has eigenvalues near the floor, which the projection leaves behind.
        """
        il, il2 = 1.0 / self.length, 1.0 / self.length**2
        sqrt = math.sqrt
        for m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz in T.tolist():
            half = 0.5 * (ixx + iyy + izz)
            # J − floor·𝟙 = L Lᵀ, unrolled (rows/columns: x, y, z, mass)
            a = (half - ixx) * il2 - floor
            if not a > 0.0:
                return False
            l00 = sqrt(a)
            l10, l20, l30 = -ixy * il2 / l00, -ixz * il2 / l00, hx * il / l00
            a = (half - iyy) * il2 - floor - l10 * l10
            if not a > 0.0:
                return False
            l11 = sqrt(a)
            l21 = (-iyz * il2 - l20 * l10) / l11
            l31 = (hy * il - l30 * l10) / l11
            a = (half - izz) * il2 - floor - l20 * l20 - l21 * l21
            if not a > 0.0:
                return False
            l32 = (hz * il - l30 * l20 - l31 * l21) / sqrt(a)
            if not m - floor - l30 * l30 - l31 * l31 - l32 * l32 > 0.0:
                return False
        return True

    def project(self, T: np.ndarray, floor: float) -> tuple[np.ndarray, bool]:
        """Nearest rows (in W) with J_ℓ ⪰ floor·𝟙 when some J_ℓ dips below floor/2.

        The eigenvalues below the floor are raised to it; the half-floor trigger keeps a
        body that was just projected (eigenvalues at the floor, up to round-off) from being
        projected again every step. Returns (rows, changed).
        """
        if self.consistent(T, 0.5 * floor):
            return T, False
        lam, U = np.linalg.eigh(self.to_J(T))
        low = lam[:, 0] < 0.5 * floor
        if not low.any():
            return T, False
        out = T.copy()
        Jc = np.einsum("bij,bj,bkj->bik", U[low], np.maximum(lam[low], floor), U[low])
        out[low] = self.from_J(Jc)
        return out, True


def identifiable_basis(model: RobotModel, idx: np.ndarray, seed: int = 0) -> np.ndarray:
    """Orthonormal basis (len(idx), r) of the directions of θ[idx] that change the torque.

    The range of Σ YᵀY over random states (q uniform on ±π, q̇ and q̈ standard normal): a
    direction outside it leaves Y θ unchanged at every state, so no trajectory identifies it.
    """
    rng = np.random.default_rng(seed)
    G = np.zeros((idx.size, idx.size))
    for _ in range(max(40, 2 * idx.size)):
        Y = model.Y(rng.uniform(-np.pi, np.pi, model.nv), *rng.normal(size=(2, model.nv)))
        Ys = Y[:, idx]
        G += Ys.T @ Ys
    lam, U = np.linalg.eigh(G)
    return U[:, lam > 1e-9 * lam[-1]]


class ExcitationWindow:
    """λ_min of ∫_{t−T}^{t} U ᵀY_sᵀY_s U dt, updated each time a tenth of T has passed.

    Before a whole window has passed the integral runs from 0 (so the level only grows at
    first). The value is NaN until the first tenth of the window is complete.
    """

    def __init__(self, basis: np.ndarray, window: float) -> None:
        self.U = basis  # (p, r)
        self.block_T = window / _BLOCKS
        self.reset()

    def reset(self) -> None:
        r = self.U.shape[1]
        self._blocks: deque[np.ndarray] = deque(maxlen=_BLOCKS)
        self._G = np.zeros((r, r))
        self._t_block = 0.0
        self.level = float("nan")

    def add(self, Ys: np.ndarray, dt: float) -> None:
        """Accumulate Y_s (nv, p) held for dt seconds."""
        YU = Ys @ self.U  # (nv, r)
        self._G += dt * (YU.T @ YU)
        self._t_block += dt
        if self._t_block >= self.block_T - 1e-12:
            self._blocks.append(self._G)
            self._G = np.zeros_like(self._G)
            self._t_block = 0.0
            G = np.sum(self._blocks, axis=0)  # (r, r)
            self.level = float(np.linalg.eigvalsh(G)[0]) if G.size else float("nan")


class ThetaMonitor:
    """θ̂ against the true θ: the signals an adaptive law reports for the lab and metrics.

    ``payload_mass_hat`` and ``payload_com_hat_*`` are the payload implied by θ̂: the block of
    the carrying joint minus that block of the nominal model without payload (links at the
    model's ``link_mass_scale``), its centre of mass expressed in the end-effector frame
    (as ``Payload.com``); NaN while the implied mass is below 1e-6 kg.
    """

    NAMES = (
        "theta_err_norm",
        "payload_mass_hat",
        "payload_mass",
        "payload_com_hat_x",
        "payload_com_hat_y",
        "payload_com_hat_z",
        "payload_com_x",
        "payload_com_y",
        "payload_com_z",
    )

    def __init__(self, model: RobotModel) -> None:
        self.slice = model.payload_slice
        self.links = model.with_payload(Payload()).theta[self.slice]  # (10,)
        frame = model.model.frames[model.ee_frame_id].placement  # ee frame in its joint
        self._R, self._p = frame.rotation.copy(), frame.translation.copy()
        self._truth: RobotModel | None = None
        self._theta_true = np.zeros(0)
        self.values = dict.fromkeys(self.NAMES, float("nan"))

    def theta_true(self, truth: RobotModel) -> np.ndarray:
        """θ of the true plant (cached until the simulation swaps the truth model)."""
        if truth is not self._truth:
            self._truth, self._theta_true = truth, truth.theta
        return self._theta_true

    def update(self, theta_hat: np.ndarray, truth: RobotModel) -> np.ndarray:
        """Refresh the signals; returns θ̂ − θ (full vector)."""
        err = theta_hat - self.theta_true(truth)
        v = self.values
        v["theta_err_norm"] = float(np.linalg.norm(err))
        p = theta_hat[self.slice] - self.links
        m = float(p[0])
        v["payload_mass_hat"] = m
        com = self._R.T @ (p[1:4] / m - self._p) if abs(m) > 1e-6 else np.full(3, np.nan)
        pay = truth.payload
        v["payload_mass"] = pay.mass
        for k, axis in enumerate("xyz"):
            v[f"payload_com_hat_{axis}"] = float(com[k])
            v[f"payload_com_{axis}"] = pay.com[k] if pay.mass > 0 else float("nan")
        return err
