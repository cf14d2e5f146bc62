"""The metric of the adaptive laws (6, 9) and the projection that keeps θ̂ physical.

Γ = W/γ: per body, θ̃ᵀWθ̃ = ‖J_ℓ(θ̃)‖²_F with J_ℓ the body's pseudo-inertia matrix in the
length unit ℓ. The set of physically consistent bodies is {J ⪰ 0}, convex, and in this
metric the nearest consistent estimate is found by clipping J's eigenvalues. So the
projection that keeps θ̂ plausible (and M̂ invertible) never moves θ̂ away from a true θ
that is itself consistent: it cannot raise the θ̃ part of V.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PseudoInertiaMetric"]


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
