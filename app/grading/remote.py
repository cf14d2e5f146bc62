"""A stand-in controller that forwards each step to the student's controller in the sandbox.

The parent's :class:`scenes.simulation.Simulation` runs the plant, the reference, the limits,
the events and the trace as for any controller; :class:`RemoteController` sits where the law
would, and one round trip per control step carries the measured state, the reference and the
true state to the child and brings back τ, V, the V̇ bound and the signals. ``lyapunov`` and
``signals`` then return what that round trip brought (the Simulation calls them right after
``torque``); the last sample of a run asks for the certificate alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.grading.sandbox import Sandbox, SandboxError
from controllers.base import Controller, Reference, State, Truth, joint_array
from controllers.model import Payload, RobotModel
from scenes.simulation import Simulation


def _payload(p: Payload) -> dict[str, Any]:
    return {"mass": p.mass, "com": list(p.com), "inertia": list(p.inertia)}


class RemoteController(Controller):
    """Controller interface in front of a :class:`Sandbox` (one scenario run)."""

    def __init__(self, box: Sandbox, sim: Simulation, name: str) -> None:
        # Not Controller.__init__: the parameters live in the child (the student's defaults).
        self.box, self.sim = box, sim
        self.name = name  # type: ignore[misc]  (shown in the Simulation's messages)
        self.model = sim.robot.nominal
        self.nv = nv = sim.nv
        self.failure: SandboxError | None = None
        sc = sim.scenario
        space = sim.trajectory.space
        self._m = nv if space == "joint" else 3
        reply = self._call(
            {
                "op": "setup",
                "robot": sc.robot,
                "payload_true": _payload(sim.robot.truth.payload),
                "payload_believed": _payload(sim.robot.nominal.payload),
                "armature": joint_array(sc.physics.armature, nv, "armature").tolist(),
                "gravity": sc.physics.gravity,
                "link_mass_scale": sc.link_mass_scale,
                "B_damp": sim.B_damp.tolist(),
                "space": space,
                "cpu_seconds": box.limits.cpu_seconds,
            }
        )
        names = reply.get("signals", [])
        self._signal_names = tuple(str(n) for n in names) if isinstance(names, list) else ()
        self._req = np.empty(1 + 5 * nv + 3 * self._m)
        self._truth_model = sim.robot.truth
        self._V, self._bound = math.nan, math.nan
        self._signals: dict[str, float] = dict.fromkeys(self._signal_names, math.nan)
        self._fresh = False

    # -- forwarding ----------------------------------------------------------------------
    def _call(self, msg: dict[str, Any]) -> dict[str, Any]:
        try:
            return self.box.control(msg)
        except SandboxError as ex:
            self.failure = self.failure or ex
            raise

    def _pack(self, state: State, ref: Reference, q_true: np.ndarray, dq_true: np.ndarray) -> None:
        x, nv, m = self._req, self.nv, self._m
        x[0] = state.t
        x[1 : 1 + nv], x[1 + nv : 1 + 2 * nv], x[1 + 2 * nv : 1 + 3 * nv] = (
            state.q,
            state.dq,
            state.ddq,
        )
        k = 1 + 3 * nv
        refs = (
            (ref.q_d, ref.dq_d, ref.ddq_d)
            if ref.q_d is not None
            else (ref.X_d, ref.dX_d, ref.ddX_d)
        )
        for i, r in enumerate(refs):
            x[k + i * m : k + (i + 1) * m] = 0.0 if r is None else r
        k += 3 * m
        x[k : k + nv], x[k + nv : k + 2 * nv] = q_true, dq_true

    def _exchange(self, lyapunov_only: bool) -> np.ndarray:
        if self.sim.robot.truth is not self._truth_model:  # a payload_true event happened
            self._truth_model = self.sim.robot.truth
            self._call({"op": "set_truth", "payload": _payload(self._truth_model.payload)})
        try:
            out = self.box.step(self._req, lyapunov_only=lyapunov_only)
        except SandboxError as ex:
            self.failure = self.failure or ex
            raise
        nv, k = self.nv, len(self._signal_names)
        want = (0 if lyapunov_only else nv) + 2 + k
        if out.size != want:
            self.failure = SandboxError(
                "protocol", f"a reply of {out.size} numbers, expected {want}", fatal=True
            )
            raise self.failure
        head = 0 if lyapunov_only else nv
        self._V, self._bound = float(out[head]), float(out[head + 1])
        for i, name in enumerate(self._signal_names):
            self._signals[name] = float(out[head + 2 + i])
        return out

    # -- the Controller interface --------------------------------------------------------
    def torque(self, state: State, ref: Reference) -> np.ndarray:
        d = self.sim.d
        self._pack(state, ref, d.qpos, d.qvel)
        out = self._exchange(lyapunov_only=False)
        self._fresh = True
        return out[: self.nv].copy()

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        if not self._fresh:  # the last sample: no torque was asked for
            self._pack(state, ref, truth.q, truth.dq)
            self._exchange(lyapunov_only=True)
        self._fresh = False
        return self._V, self._bound

    def signals(self) -> dict[str, float]:
        return self._signals

    def signal_names(self) -> tuple[str, ...]:
        return self._signal_names

    def reset(self) -> None:
        self._call({"op": "reset"})

    def set_model(self, model: RobotModel) -> None:
        self.model = model
        self._call({"op": "set_model", "payload": _payload(model.payload)})

    def set_params(self, params: Any) -> None:
        raise NotImplementedError("a submitted controller keeps its own parameters")
