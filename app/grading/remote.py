"""A stand-in controller that forwards each step to the student's controller in the sandbox.

The parent's :class:`scenes.simulation.Simulation` runs the plant, the reference, the limits,
the events and the trace as for any controller; :class:`RemoteController` sits where the law
would, and one round trip per control step carries the measured state, the reference and the
true state to the child and brings back τ, V, the V̇ bound and the signals. ``lyapunov`` and
``signals`` then return what that round trip brought (the Simulation calls them right after
``torque``); the last sample of a run asks for the certificate alone.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from app.grading.sandbox import Sandbox, SandboxError
from controllers.base import Controller, Reference, State, Truth, joint_array
from controllers.model import Payload, RobotModel
from scenes.simulation import Simulation


def _payload(p: Payload) -> dict[str, Any]:
    return {"mass": p.mass, "com": list(p.com), "inertia": list(p.inertia)}


def _environment(sc: Any) -> dict[str, Any]:
    env = getattr(sc, "environment", None)
    if env is None:
        return {}
    return {k: v for k, v in dataclasses.asdict(env).items() if v is not None}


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
                "environment": _environment(sc),
                "space": space,
                "cpu_seconds": box.limits.cpu_seconds,
            }
        )
        names = reply.get("signals", [])
        self._signal_names = tuple(str(n) for n in names) if isinstance(names, list) else ()
        self._req = np.empty(2 + 5 * nv + 3 * self._m + 6 + 4 * nv)
        self._n = 0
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

    def _pack(self, state: State, ref: Reference, truth: Truth) -> None:
        """[flags, t, q, q̇, q̈, r, ṙ, r̈, q_true, q̇_true], then as the flags say: the measured
        wrench (1: 6 numbers), the measured motor angles and velocities (2), the true ones (4)."""
        x, nv, m = self._req, self.nv, self._m
        x[1] = state.t
        x[2 : 2 + nv], x[2 + nv : 2 + 2 * nv] = state.q, state.dq
        x[2 + 2 * nv : 2 + 3 * nv] = state.ddq
        k = 2 + 3 * nv
        joint = ref.q_d is not None
        refs = (ref.q_d, ref.dq_d, ref.ddq_d) if joint else (ref.X_d, ref.dX_d, ref.ddX_d)
        for i, r in enumerate(refs):
            x[k + i * m : k + (i + 1) * m] = 0.0 if r is None else r
        k += 3 * m
        x[k : k + nv], x[k + nv : k + 2 * nv], k = truth.q, truth.dq, k + 2 * nv
        flags = 0
        if state.force is not None:
            flags |= 1
            x[k : k + 6], k = state.force, k + 6
        if state.q_motor is not None and state.dq_motor is not None:
            flags |= 2
            x[k : k + nv], x[k + nv : k + 2 * nv], k = state.q_motor, state.dq_motor, k + 2 * nv
        if truth.q_motor is not None and truth.dq_motor is not None:
            flags |= 4
            x[k : k + nv], x[k + nv : k + 2 * nv], k = truth.q_motor, truth.dq_motor, k + 2 * nv
        x[0] = flags
        self._n = k

    def _exchange(self, lyapunov_only: bool) -> np.ndarray:
        if self.sim.robot.truth is not self._truth_model:  # a payload_true event happened
            self._truth_model = self.sim.robot.truth
            self._call({"op": "set_truth", "payload": _payload(self._truth_model.payload)})
        try:
            out = self.box.step(self._req[: self._n], lyapunov_only=lyapunov_only)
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
        # The Simulation fills its Truth (true q, q̇, motor angles) before it asks for the
        # torque, and passes that same object to lyapunov() right after: send it now.
        self._pack(state, ref, self.sim._truth)
        out = self._exchange(lyapunov_only=False)
        self._fresh = True
        return out[: self.nv].copy()

    def lyapunov(self, state: State, ref: Reference, truth: Truth) -> tuple[float, float]:
        if not self._fresh:  # the last sample: no torque was asked for
            self._pack(state, ref, truth)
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
