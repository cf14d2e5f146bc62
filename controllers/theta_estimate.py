"""What the adaptive and robust laws (control-laws.md 6, 8, 9) share about θ and θ̂.

* which inertial parameters a law treats as unknown: the payload's 10 (``"payload"``: the
  block of θ of the joint that carries the end-effector frame, where the payload merges) or
  every body's (``"all"``);
* (the metric of the adaptation and its projection are in ``pseudo_inertia.py``);
* the monitors the lab shows next to the law: θ̂ against the true θ (‖θ̂ − θ‖, the payload
  mass and centre of mass it implies) and the excitation level: the smallest eigenvalue of
  ∫ Y_sᵀY_s dt over a sliding window, taken on the directions of θ the arm can identify at
  all (a planar arm never sees a payload's I_xx: that direction is left out, else the level
  would be zero for every trajectory).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from controllers.model import Payload, RobotModel

__all__ = [
    "SELECTIONS",
    "ExcitationWindow",
    "ThetaMonitor",
    "identifiable_basis",
    "selected",
]

SELECTIONS = ("payload", "all")
_BLOCKS = 10  # the excitation window is a ring of this many partial integrals


def selected(model: RobotModel, which: str) -> np.ndarray:
    """Indices into θ of the parameters a law treats as unknown ("payload" or "all").

    Always a contiguous run of whole bodies (the laws index θ with the matching slice).
    """
    if which == "payload":
        s = model.payload_slice
        return np.arange(s.start, s.stop)
    if which == "all":
        return np.arange(10 * model.nbodies)
    raise ValueError(f"unknown parameter selection {which!r}; expected one of {SELECTIONS}")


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
