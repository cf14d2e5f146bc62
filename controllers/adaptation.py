"""What the adaptive laws 6 and 9 share: θ̂ as controller state, its update and monitors.

The estimate covers whole bodies: the payload's (the body of the joint that carries the
end-effector frame) or every body's. It moves by θ̂̇ = −Γ⁻¹(…) with Γ = W/γ, the
pseudo-inertia metric of ``pseudo_inertia.py``, and is projected back onto physically
consistent bodies when it leaves them. The law-specific part (which gradient, which V) is in
``adaptive.py`` (law 6) and ``passivity_adaptive.py`` (law 9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from controllers.base import Controller, Truth, param
from controllers.model import RobotModel
from controllers.pseudo_inertia import PseudoInertiaMetric
from controllers.theta_estimate import (
    SELECTIONS,
    ExcitationWindow,
    ThetaMonitor,
    identifiable_basis,
    selected,
)

__all__ = ["AdaptationParams", "AdaptiveBase"]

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
        2.0,
        unit="s",
        help="window T of the excitation level λmin ∫YᵀY dt",
        slider=(0.5, 20.0),
        bounds=(1e-3, 1e3),
    )


class AdaptiveBase(Controller):
    """θ̂ as controller state, its projection and its monitors (laws 6 and 9).

    Signals: θ̂ against the true θ (``theta_err_norm``, ``theta_err_identifiable``, the payload
    mass and centre of mass θ̂ implies next to the true ones, see ``ThetaMonitor``), the
    excitation level ``excitation_min_eig`` of the reference, ``projection_active`` and
    ``assumption_ok``: 1 while the plant is inside the law's model class (the parameters not
    adapted are exact and the plant has no joint damping, which the model lacks).
    """

    theta_in_model: ClassVar[bool] = True  # the law evaluates M̂(θ̂) ... (law 6), or only Y θ̂

    def configure(self) -> None:
        super().configure()  # cooperative: law 9 mixes in the passivity gains
        p = self.params
        self._idx = selected(self.model, p.adapt)  # adapted entries of θ, whole bodies
        self._cols = slice(int(self._idx[0]), int(self._idx[-1]) + 1)  # the same, contiguous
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
        rows = self.theta_hat.reshape(-1, 10)[self._cols.start // 10 : self._cols.stop // 10]
        rows -= (grad.reshape(-1, 10) @ self._metric.W_inv) * (dt * p.gamma)  # a view: θ̂ moves
        self._projected = 0.0
        if p.projection:
            fixed, changed = self._metric.project(rows, p.floor)
            if changed:
                rows[:] = fixed
                self._projected = 1.0
        if self.theta_in_model:
            self._est.set_theta(self.theta_hat)

    def excite(self, q_d: np.ndarray, dq_d: np.ndarray, ddq_d: np.ndarray, dt: float) -> None:
        """Add the reference's regressor Y(q_d, q̇_d, q̈_d) (adapted columns) for dt seconds.

        Persistent excitation is a property of the reference (control-laws.md law 9), so the
        level is computed from it, free of sensor noise and of the law's own error.
        """
        self._excite.add(self.model.Y(q_d, dq_d, ddq_d)[:, self._cols], dt)

    def _theta_energy(self, truth: Truth) -> float:
        """½θ̃ᵀΓθ̃ = ‖J_ℓ(θ̃)‖²_F/(2γ) over the adapted bodies (true θ); updates signals."""
        err = self._monitor.update(self.theta_hat, truth.model)
        s = self._sig
        s.update(self._monitor.values)
        s["excitation_min_eig"] = self._excite.level
        s["theta_err_identifiable"] = float(np.linalg.norm(err[self._cols] @ self._excite.U))
        s["projection_active"] = self._projected
        # the proof needs the plant inside the model class: the parameters that are not
        # adapted exact, and no joint damping (the model has none)
        rest = err[self._rest]
        exact = not rest.size or float(np.abs(rest).max()) <= 1e-9
        s["assumption_ok"] = float(exact and not np.any(truth.B_damp))
        return self._metric.norm2(err.reshape(-1, 10)[self._bodies]) / (2.0 * self.params.gamma)

    def signals(self) -> dict[str, float]:
        return self._sig
