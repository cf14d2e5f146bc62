"""Trajectory conversion: a Cartesian reference turned into a joint one by inverse kinematics.

When a joint-space controller must track a Cartesian line or circle, the simulation wraps the
task trajectory in :class:`JointFromTask`: at each t

* q_d solves fk(q_d) = X_d(t) on the task rows (Newton steps q ← q + J⁺(X_d − fk(q)),
  started from the previous solution, so the branch of the start configuration is kept);
* q̇_d = J⁺ Ẋ_d;
* q̈_d = d/dt(J⁺Ẋ_d) = J⁺(Ẍ_d − J̇ q̇_d) + (I − J⁺J) J̇ᵀ(JJᵀ)⁻¹ Ẋ_d,

J the Jacobian of the task rows at q_d and J⁺ = Jᵀ(JJᵀ)⁻¹ its pseudo-inverse (the minimum-
norm joint velocity). The last term is zero for a square J; for a redundant arm it makes q̈_d
the exact derivative of q̇_d (tests check both against finite differences).

Task rows: the position rows the arm can move; when the arm has joints to spare
(nv ≥ position rows + orientation rows), the orientation is held at the start one too, so a
six-joint arm gets a unique, square problem.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from controllers.cartesian import pose_error, task_rows
from controllers.model import RobotModel
from scenes.trajectories import Trajectory, TrajectoryError

__all__ = ["IKError", "JointFromTask"]


class IKError(TrajectoryError):
    """The Cartesian reference cannot be followed by the arm (out of reach, a singularity)."""


class JointFromTask:
    """A joint-space reference (q_d, q̇_d, q̈_d) from a task-space trajectory, by IK.

    ``model`` gives the kinematics (the true and the nominal models share it), ``q0`` the
    start configuration (its branch is followed). Calls are meant for increasing t, as the
    simulation makes them; a call at an earlier t starts again from q0.

    ``check_until`` (s): the path is solved every 10 ms on [0, check_until] (at most the
    first minute) when the object is made, so an unreachable or singular reference is an
    :class:`IKError` before a run starts, naming the time. Should IK still fail later in a
    run, the reference holds the last reached configuration at rest (``held_since`` says
    from when) instead of stopping the simulation loop.
    """

    space: ClassVar[str] = "joint"
    kind: ClassVar[str] = "ik"
    tol: ClassVar[float] = 1e-12  # m (and rad): Newton stops below this residual
    max_iter: ClassVar[int] = 50
    min_ratio: ClassVar[float] = 1e-6  # σ_min/σ_max below this: a singularity, refused
    check_step: ClassVar[float] = 0.01  # s, the path is solved at this spacing up front
    max_checks: ClassVar[int] = 6000  # at most the first minute is checked

    def __init__(
        self, task: Trajectory, model: RobotModel, q0: np.ndarray, check_until: float = 0.0
    ) -> None:
        if task.space != "task":
            raise IKError(f"ik: expected a task-space trajectory, got a {task.space}-space one")
        self.task = task
        self.model = model
        self.q0 = np.array(q0, dtype=float)
        if self.q0.shape != (model.nv,):
            raise IKError(f"ik: q0 must have shape ({model.nv},), found {self.q0.shape}")
        pos = task_rows(model, "position")
        pose = task_rows(model, "pose")
        self.rows = pose if model.nv >= pose.size else pos
        self.R0 = model.ee_pose(self.q0)[1]
        self._q = self.q0.copy()
        self._t = -math.inf
        self._dim = model.nv
        self.held_since: float | None = None  # t of a failure after the checked window
        n = min(int(check_until / self.check_step), self.max_checks)
        for t in np.linspace(0.0, n * self.check_step, n + 1) if n > 0 else ():
            self.solve(float(t), task(float(t))[0])  # raises IKError: before the run starts
        self._q, self._t = self.q0.copy(), -math.inf

    @property
    def dim(self) -> int:
        return self._dim

    def to_dict(self) -> dict[str, Any]:
        return self.task.to_dict()

    def _error(self, q: np.ndarray, X_d: np.ndarray) -> np.ndarray:
        p, R = self.model.ee_pose(q)
        return pose_error(X_d, self.R0, p, R)[self.rows]

    def _pinv(self, J: np.ndarray, t: float) -> np.ndarray:
        U, sv, Vt = np.linalg.svd(J, full_matrices=False)
        if sv[-1] < self.min_ratio * sv[0]:
            raise IKError(
                f"ik: the Cartesian reference passes through a singular configuration at "
                f"t = {t:.3f} s (σ_min/σ_max = {sv[-1] / sv[0]:.2g}); move it away from the "
                "workspace boundary"
            )
        return (Vt.T / sv) @ U.T

    def solve(self, t: float, X_d: np.ndarray) -> np.ndarray:
        """q_d with fk(q_d) = X_d on the task rows, by Newton from the last solution."""
        q = self._q if t >= self._t else self.q0
        m = self.model
        for _ in range(self.max_iter):
            err = self._error(q, X_d)
            if float(np.abs(err).max()) < self.tol:
                break
            J = m.J(q)[self.rows]
            q = pin.integrate(m.model, q, self._pinv(J, t) @ err)
        else:
            raise IKError(
                f"ik: no joint configuration reaches X_d = {np.round(X_d, 4).tolist()} at "
                f"t = {t:.3f} s (residual {float(np.abs(err).max()):.2g} m); the Cartesian "
                "reference leaves the arm's workspace"
            )
        self._q, self._t = q, t
        return q

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        X_d, dX_d, ddX_d = self.task(t)
        try:
            q = self.solve(t, X_d)
            J = self.model.J(q)[self.rows]  # (k, n)
            J_pinv = self._pinv(J, t)
        except IKError:
            if self.held_since is None:
                self.held_since = t
            z = np.zeros(self._dim)
            return self._q.copy(), z, z.copy()
        m, r = self.model, self.rows
        v = np.zeros(6)  # task velocity and acceleration on the 6 rows (orientation held)
        a = np.zeros(6)
        v[:3], a[:3] = dX_d, ddX_d
        v, a = v[r], a[r]
        dq = J_pinv @ v
        pin.computeJointJacobiansTimeVariation(m.model, m.data, q, dq)
        Jdot = pin.getFrameJacobianTimeVariation(
            m.model, m.data, m.ee_frame_id, pin.LOCAL_WORLD_ALIGNED
        )[r]  # (k, n)
        ddq = J_pinv @ (a - Jdot @ dq)
        if J.shape[0] < J.shape[1]:  # redundant: the null-space part of d/dt J⁺
            y = np.linalg.solve(J @ J.T, v)
            ddq += (np.eye(J.shape[1]) - J_pinv @ J) @ (Jdot.T @ y)
        return q.copy(), dq, ddq
