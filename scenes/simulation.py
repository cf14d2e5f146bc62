"""The one stepping loop: plant + controller + reference → a Trace.

Every consumer — tests, the CLI, the grader and each browser session — runs experiments through
:class:`Simulation`; nothing else advances time, so a number seen in the lab is the number a test
or a grade sees.

One control step (period T_c = 1 / control rate, a whole number of physics steps):

1. apply the scenario events that are due (payload changes, pushes) and queued live edits;
2. measure: q, q̇ (+ Gaussian noise), the plant's last q̈; optionally delayed by whole periods
   (a flexible-joint arm: q, q̇ are the link angles, state.q_motor/dq_motor the motors');
3. reference at t: joint (q_d, q̇_d, q̈_d) or task (X_d, Ẋ_d, Ẍ_d); a joint-space law on a task
   trajectory gets its inverse-kinematics image (scenes/ik.py);
4. τ_cmd = controller.torque(state, ref); the limits block gives the applied τ (ideal, clipped or
   optimized: the torque QP of controllers/saturation.py);
5. (V, V̇ bound) = controller.lyapunov(state, ref, truth) with the true plant;
6. record one row; hold τ (zero-order hold) over the physics steps, adding disturbances;
7. stop with a clear status on divergence (non-finite state, runaway velocity, MuJoCo's
   bad-acceleration warning) or a controller that raises / returns a bad torque. Nothing raises
   out of :meth:`Simulation.step`.
"""

from __future__ import annotations

import math
import traceback
from collections import deque
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from controllers import saturation
from controllers.base import Controller, Reference, State, Truth, joint_array, make_controller
from controllers.model import Payload
from scenes import ik, robots, trajectories
from scenes.scenario import Scenario
from scenes.trace import Trace

OK, FINISHED, DIVERGED, CONTROLLER_ERROR = "ok", "finished", "diverged", "controller_error"


class Simulation:
    """A running experiment: MuJoCo plant, the controller, the reference and a Trace.

    ``Simulation(scenario).run()`` gives the whole run; ``step()`` advances one control period
    (the lab calls it from its own thread). Live edits (``set_params``, ``set_payload_true`` ...)
    take effect at the next control step; from another thread, wrap them in ``call_soon``.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        controller: str | None = None,
        params: dict[str, Any] | None = None,
        robot: robots.Robot | None = None,
        max_samples: int | None = None,
    ) -> None:
        self.scenario = sc = scenario
        ph = sc.physics
        self.robot = robot or robots.build_robot(
            sc.robot,
            payload_true=sc.payload_true,
            payload_believed=sc.payload_believed,
            armature=ph.armature,
            damping=ph.damping,
            friction=ph.friction,
            gravity=ph.gravity,
            timestep=ph.dt,
            integrator=ph.integrator,
            link_mass_scale=sc.link_mass_scale,
            environment=sc.environment,
        )
        self.nv = nv = self.robot.nv
        self.m = self.robot.mj_model
        self.d = mujoco.MjData(self.m)
        self.n_sub = max(1, round(sc.control_period / ph.dt))
        self.control_dt = self.n_sub * ph.dt
        self.delay_steps = round(sc.control.delay / self.control_dt)
        self.B_damp = joint_array(ph.damping, nv, "damping")
        self.trajectory: trajectories.Trajectory | ik.JointFromTask = sc.trajectory
        self.max_samples = max_samples
        self.torque_mode = sc.limits.torque
        self.tau_limit = self.robot.effort_limit * sc.limits.scale
        self.torque_weighting = sc.limits.weighting  # Π of the "qp" mode
        name = controller or sc.controller.name
        values = dict(sc.controller.params) if controller is None else {}
        values.update(params or {})
        self.controller: Controller = make_controller(name, self.robot.nominal, values)
        if self.trajectory.space == "task" and self.controller.reference == "joint":
            # a joint-space law on a Cartesian reference: converted by inverse kinematics
            q_start = self.robot.q_home if sc.q0 is None else np.array(sc.q0)
            self.trajectory = ik.JointFromTask(
                sc.trajectory, self.robot.truth, q_start, check_until=sc.duration
            )
        self._calls: deque[Callable[[], None]] = deque()
        self.reset()

    # ------------------------------------------------------------------ setup
    def reset(self) -> None:
        """Back to t = 0: initial state, controller state, events, noise seed, empty trace."""
        sc, m, d, nv = self.scenario, self.m, self.d, self.nv
        mujoco.mj_resetData(m, d)
        q0 = np.array(sc.q0 if sc.q0 is not None else self.robot.q_home, dtype=float)
        dq0 = np.array(sc.dq0 if sc.dq0 is not None else np.zeros(nv), dtype=float)
        self._flex = self.robot.flexible  # flexible joints: the plant has a motor dof per joint
        if self._flex:  # links at q0, springs relaxed (motor angles = link angles)
            q0, dq0 = self.robot.plant_state(q0, dq0)
        d.qpos[:] = q0
        d.qvel[:] = dq0
        mujoco.mj_forward(m, d)
        self.rng = np.random.default_rng(sc.seed)
        self.controller.reset()
        self._events = list(sc.events)
        self._pushes: list[tuple[float, np.ndarray]] = []  # (t_end, τ)
        self._meas: deque[State] = deque(maxlen=self.delay_steps + 1)
        self.tau = np.zeros(nv)
        self._disturbed = sc.disturbance.type != "none"
        self._vmax2 = sc.physics.max_velocity**2
        self._badqacc = d.warning[mujoco.mjtWarning.mjWARN_BADQACC]
        self._joint_ref = self.trajectory.space == "joint"
        self._noisy = sc.noise.q_std > 0 or sc.noise.dq_std > 0
        self._shape = (nv,)
        self._sense = self.robot.sense  # interaction scenes: the force sensor, else None
        self._truth = Truth(self.robot.truth, d.qpos.copy(), d.qvel.copy(), self.B_damp)
        self._truth.stiffness = self.robot.stiffness
        self.status = OK
        self.message = ""
        self.k = 0
        space = self.trajectory.space
        self.trace = Trace(
            nv=nv,
            error_space=space,
            signal_names=self.controller.signal_names(),
            capacity=min(int(sc.duration / self.control_dt) + 2, self.max_samples or 10**9),
            max_samples=self.max_samples,
            dt=self.control_dt,
        )

    @property
    def t(self) -> float:
        return float(self.d.time)

    @property
    def running(self) -> bool:
        return self.status == OK

    # ------------------------------------------------------------------ live edits
    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` at the start of the next control step (thread-safe)."""
        self._calls.append(fn)

    def set_params(self, values: dict[str, Any]) -> None:
        """Change some controller parameters (validated; a bad value raises ParamError)."""
        self.controller.update_params(**values)

    def set_controller(self, name: str, params: dict[str, Any] | None = None) -> None:
        """Swap the controller (its state starts fresh); the trace starts again."""
        self.controller = make_controller(name, self.robot.nominal, params or {})
        self.controller.reset()

    def set_payload_true(self, payload: Payload) -> None:
        self.robot.set_plant_payload(payload)

    def set_payload_believed(self, payload: Payload) -> None:
        self.robot.set_believed_payload(payload)
        self.controller.set_model(self.robot.nominal)

    def set_environment(self, **values: float) -> None:
        """Interaction scenes: change what the robot touches (``stiffness=100.0`` ...) now."""
        self.robot.set_environment(**values)

    def push(self, torque: Any, duration: float = 0.05) -> None:
        """A disturbance impulse: ``torque`` (N·m per joint) for ``duration`` seconds from now."""
        self._pushes.append((self.t + duration, joint_array(torque, self.nv, "push")))

    # ------------------------------------------------------------------ the loop
    def reference(self, t: float) -> Reference:
        a, b, c = self.trajectory(t)
        if self.trajectory.space == "joint":
            return Reference(q_d=a, dq_d=b, ddq_d=c)
        return Reference(X_d=a, dX_d=b, ddX_d=c)

    def _apply_events(self, t: float) -> None:
        eps = 0.5 * self.m.opt.timestep
        while self._events and self._events[0].t <= t + eps:
            ev = self._events.pop(0)
            if ev.payload_true is not None:
                self.set_payload_true(ev.payload_true)
            if ev.payload_believed is not None:
                self.set_payload_believed(ev.payload_believed)
            if ev.push is not None:
                self.push(ev.push, ev.push_duration)

    def _disturbance(self, t: float) -> np.ndarray | None:
        dist = self.scenario.disturbance
        total = None
        if dist.type != "none" and dist.t_start <= t < dist.t_start + dist.duration:
            tau = joint_array(dist.torque, self.nv, "disturbance.torque")
            if dist.type == "sinusoid":
                tau = tau * math.sin(2 * math.pi * dist.frequency * (t - dist.t_start))
            total = tau
        if self._pushes:
            self._pushes = [(te, p) for te, p in self._pushes if te > t]
            for _, p in self._pushes:
                total = p if total is None else total + p
        return total

    def _fail(self, status: str, message: str) -> bool:
        self.status = status
        self.message = message
        self.trace.status, self.trace.message = status, message
        return False

    def step(self) -> bool:
        """Advance one control period. False when the run has ended (see ``status``)."""
        if self.status != OK:
            return False
        while self._calls:
            try:
                self._calls.popleft()()
            except Exception as ex:  # a bad live edit must not stop the run
                self.message = f"ignored a live change: {ex}"
        d, nv, t = self.d, self.nv, float(self.d.time)
        if self._events:
            self._apply_events(t)
        # measurement
        q, dq = d.qpos.copy(), d.qvel.copy()
        if self._flex:  # q, q̇: the link angles; the motor angles go to the state below
            q, dq, q_mot, dq_mot = self.robot.joint_state(q, dq)
        if self._noisy:
            noise = self.scenario.noise
            qm = q + self.rng.normal(0.0, noise.q_std, nv) if noise.q_std > 0 else q
            dqm = dq + self.rng.normal(0.0, noise.dq_std, nv) if noise.dq_std > 0 else dq
            state = State(t, qm, dqm, d.qacc.copy())
        else:
            state = State(t, q, dq, d.qacc.copy())
        if self._flex:
            self._measure_motors(state, q_mot, dq_mot, self._truth)
        sensed = None
        if self._sense is not None:  # the wrench at the end effector, and the scene's signals
            state.force, sensed = self._sense(d)
        if self.delay_steps:
            self._meas.append(state)
            state = self._meas[0]
        r0, r1, r2 = self.trajectory(t)
        joint_ref = self._joint_ref
        ref = Reference(r0, r1, r2) if joint_ref else Reference(X_d=r0, dX_d=r1, ddX_d=r2)
        truth = self._truth  # reused: the true state, for the certificate only
        truth.model, truth.q, truth.dq = self.robot.truth, q, dq
        # control law and its certificate
        ctrl = self.controller
        try:
            tau_cmd = ctrl.torque(state, ref)
            V, Vdot_bound = ctrl.lyapunov(state, ref, truth)
            signals = ctrl.signals()
            if sensed:
                signals = {**signals, **sensed}
        except Exception as ex:
            where = traceback.extract_tb(ex.__traceback__)[-1]
            return self._fail(
                CONTROLLER_ERROR,
                f"controller {ctrl.name!r} raised {type(ex).__name__}: {ex} "
                f"(at {where.filename.rsplit('/', 1)[-1]}:{where.lineno}, t = {t:.3f} s)",
            )
        if type(tau_cmd) is not np.ndarray or tau_cmd.shape != self._shape:
            tau_cmd = np.asarray(tau_cmd, dtype=float)
            if tau_cmd.shape != self._shape:
                return self._fail(
                    CONTROLLER_ERROR,
                    f"controller {ctrl.name!r} returned a torque of shape {tau_cmd.shape}; "
                    f"expected ({nv},)",
                )
        if not math.isfinite(tau_cmd @ tau_cmd):
            return self._fail(
                DIVERGED,
                f"controller {ctrl.name!r} returned a non-finite torque at t = {t:.3f} s "
                "(the state or the gains make the law blow up); reset and lower the gains",
            )
        if self.torque_mode == "clip":
            tau = np.clip(tau_cmd, -self.tau_limit, self.tau_limit)
        elif self.torque_mode == "qp":
            tau = self._optimize_torque(tau_cmd, state.q)
            if tau is None:
                return False
        else:
            tau = tau_cmd
        self.tau = tau
        if joint_ref:
            self.trace.append(t, q, dq, ref, None, None, tau_cmd, tau, V, Vdot_bound, signals)
        else:
            self._record(t, q, dq, ref, tau_cmd, tau, V, Vdot_bound, signals)
        # physics, the torque held (zero-order hold)
        m = self.m
        d.ctrl[:] = tau
        disturbed = self._disturbed or self._pushes
        for _ in range(self.n_sub):
            if disturbed:
                dist = self._disturbance(float(d.time))
                d.qfrc_applied[:] = 0.0
                if dist is not None:  # flexible joints: on the link side of each spring
                    d.qfrc_applied[list(self.robot.link_dofs) if self._flex else slice(None)] = dist
            mujoco.mj_step(m, d)
        self.k += 1
        # divergence: a cheap screen (NaN fails every comparison), the details only on failure
        v = d.qvel
        if not float(v @ v) <= self._vmax2 or self._badqacc.number > 0:
            return self._check_divergence()
        return True

    def _measure_motors(
        self, state: State, q_mot: np.ndarray, dq_mot: np.ndarray, truth: Truth
    ) -> None:
        """Flexible joints: the motor angles (with the same sensor noise) and the links' q̈."""
        d, noise = self.d, self.scenario.noise
        state.ddq = d.qacc[list(self.robot.link_dofs)] + d.qacc[list(self.robot.motor_dofs)]
        state.q_motor, state.dq_motor = q_mot, dq_mot
        if noise.q_std > 0:
            state.q_motor = q_mot + self.rng.normal(0.0, noise.q_std, self.nv)
        if noise.dq_std > 0:
            state.dq_motor = dq_mot + self.rng.normal(0.0, noise.dq_std, self.nv)
        truth.q_motor, truth.dq_motor = q_mot, dq_mot

    def _optimize_torque(self, tau_cmd: np.ndarray, q: np.ndarray) -> np.ndarray | None:
        """The "qp" limits mode (law 11): τ closest to τ_cmd in the Π norm within ±tau_limit.

        Π = M̂⁻ᵀM̂⁻¹ with the controller's nominal M̂ at the measured q ("inertia"), or I.
        None (the run ends with a controller error) if the solver fails.
        """
        lim = self.tau_limit
        M = self.robot.nominal.M(q) if self.torque_weighting == "inertia" else None
        try:
            return saturation.optimize_torque(tau_cmd, -lim, lim, self.torque_weighting, M)
        except ValueError as ex:
            self._fail(CONTROLLER_ERROR, f"torque optimization failed at t = {self.t:.3f} s: {ex}")
            return None

    def _check_divergence(self) -> bool:
        d = self.d
        vmax = self.scenario.physics.max_velocity
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return self._fail(
                DIVERGED,
                f"simulation diverged at t = {d.time:.3f} s: the state is no longer finite. "
                "Gains too high for the control rate, or an unstable law; reset with other gains.",
            )
        v = float(np.abs(d.qvel).max())
        if v > vmax:
            return self._fail(
                DIVERGED,
                f"simulation diverged at t = {d.time:.3f} s: a joint moves at {v:.3g} rad/s, "
                f"above the {vmax:g} rad/s limit (physics.max_velocity). Lower the gains or "
                "raise the control rate, then reset.",
            )
        if self._badqacc.number > 0:
            return self._fail(
                DIVERGED,
                f"simulation diverged at t = {d.time:.3f} s: MuJoCo reported a bad acceleration.",
            )
        return True

    def run(self, duration: float | None = None) -> Trace:
        """Step until ``duration`` (default: the scenario's) or until the run stops."""
        T = self.scenario.duration if duration is None else duration
        n = int(round(T / self.control_dt))
        for _ in range(n):
            if not self.step():
                break
        return self.finish()

    def finish(self) -> Trace:
        """End a run stepped by hand (the lab): record the final sample as ``run`` does."""
        if self.status == OK:
            # the final sample, at t = T
            self._record_final()
            self.trace.status = OK
        return self.trace

    def _record_final(self) -> None:
        """Record the state at the end of the last period (no new torque is applied)."""
        d, t = self.d, float(self.d.time)
        q, dq = d.qpos.copy(), d.qvel.copy()
        if self._flex:
            q, dq, q_mot, dq_mot = self.robot.joint_state(q, dq)
        ref = self.reference(t)
        state = State(t, q, dq, d.qacc.copy())
        truth = Truth(self.robot.truth, q, dq, self.B_damp, stiffness=self.robot.stiffness)
        if self._flex:
            self._measure_motors(state, q_mot, dq_mot, truth)
        sensed = None
        if self._sense is not None:
            state.force, sensed = self._sense(d)
        ctrl = self.controller
        try:
            V, bound = ctrl.lyapunov(state, ref, truth)
            signals = ctrl.signals()
            if sensed:
                signals = {**signals, **sensed}
        except Exception:
            V, bound, signals = math.nan, math.nan, {}
        self._record(t, q, dq, ref, self.tau, self.tau, V, bound, signals)

    def _record(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        ref: Reference,
        tau_cmd: np.ndarray,
        tau: np.ndarray,
        V: float,
        bound: float,
        signals: dict[str, float],
    ) -> None:
        """One trace row; the error is true (noise-free), in the reference's space."""
        if ref.q_d is not None:
            self.trace.append(
                t, q, dq, ref, q - ref.q_d, dq - ref.dq_d, tau_cmd, tau, V, bound, signals, None
            )
            return
        truth = self.robot.truth
        X, _ = truth.ee_pose(q)
        dX = truth.J(q)[:3] @ dq
        self.trace.append(
            t, q, dq, ref, X - ref.X_d, dX - ref.dX_d, tau_cmd, tau, V, bound, signals, X
        )


def run_scenario(
    scenario: Scenario, *, controller: str | None = None, params: dict[str, Any] | None = None
) -> Trace:
    """Run a scenario headless and return its trace."""
    return Simulation(scenario, controller=controller, params=params).run()
