"""One lab session per browser tab: its state, its Simulation(s) and the thread that steps them.

The session owns an editable *lab state* (the scenario as plain data, the compared controller,
the run speed) and builds :class:`scenes.simulation.Simulation` objects from it: the browser runs
the same loop as ``motionlab run``. Edits arrive from GUI callbacks on any thread; each is
validated at once (a bad value raises and changes nothing) and queued; the session thread applies
the queue right before its next control step, so a change takes effect at the next step. The time
from the edit to its use is recorded (``edit_latencies``).

Edits of the physics (payloads, friction, link-mass error, limits, rate, noise, trajectory,
gains, the controller) act on the running simulation; a change of robot or scenario, or a
trajectory in the other space, rebuilds it from the state (t = 0).

The thread paces the simulation at a speed of ¼×, 1×, 2× real time or as fast as it can, and
calls ``view.frame(session)`` at the display rate. A diverged run stops with its message; a
reset rebuilds everything from the state. ``close()`` ends the thread and drops the
simulations (the server calls it when the tab closes).
"""

from __future__ import annotations

import copy
import functools
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from controllers.base import get_controller_class, params_from_dict
from controllers.model import Payload, RobotModel
from scenes.robots import ROBOTS, build_robot, get_robot_spec
from scenes.scenario import (
    TORQUE_LIMIT_MODES,
    Scenario,
    ScenarioError,
    catalog_paths,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from scenes.simulation import Simulation
from scenes.trajectories import TRAJECTORIES, from_dict

SPEEDS: dict[str, float] = {"¼×": 0.25, "1×": 1.0, "2×": 2.0, "max": math.inf}
MAX_SAMPLES = 20_000  # rolling trace per simulation (20 s at 1 kHz)
MAX_LAB_DURATION = 600.0  # s
STATE_VERSION = 1


class LabError(ValueError):
    """A lab edit that cannot be applied; the message says what is allowed."""


class View(Protocol):
    """What the session needs from its display (the viser tab, or nothing in tests)."""

    def rebuild(self, session: LabSession) -> None: ...  # robot/controllers/state changed
    def frame(self, session: LabSession) -> None: ...  # a display frame


# --------------------------------------------------------------------------- presets


# PD's default gains (K_D = 20 N·m·s/rad) are too stiff for the light links of these arms at
# 1 kHz (K_D T / M > 2 diverges): their blank experiment starts with computed torque.
BLANK_CONTROLLER = {"double_pendulum": "computed_torque", "panda": "computed_torque"}


def default_scenario_dict(robot: str) -> dict[str, Any]:
    """The blank experiment of a robot: PD + gravity compensation (computed torque for the light
    arms of BLANK_CONTROLLER), a quintic move of 0.4 rad per joint in 2 s, 20 s long."""
    spec = get_robot_spec(robot)
    target = [round(q + 0.4, 4) for q in spec.q_home]
    sc = scenario_from_dict(
        {
            "name": f"blank_{robot}",
            "title": f"{spec.title}: blank experiment",
            "group": "Blank",
            "robot": robot,
            "duration": 20.0,
            "trajectory": {"type": "quintic", "target": target, "duration": 2.0},
            "controller": {"name": BLANK_CONTROLLER.get(robot, "pd_gravity"), "params": {}},
        }
    )
    return scenario_to_dict(sc)


def _group_key(label: str) -> tuple[int, str]:
    """Sort "10. Sliding mode · ..." after "9. Multiple models · ...": by the group's number."""
    head = label.split(".", 1)[0]
    return (int(head) if head.isdigit() else 10**6, label)


@functools.lru_cache(maxsize=4)
def _presets(stamp: tuple[tuple[str, float], ...]) -> dict[str, dict[str, Any]]:
    found: list[tuple[str, dict[str, Any]]] = []
    for path, _ in stamp:
        try:
            sc = load_scenario(path)
        except (ScenarioError, ValueError):  # a broken catalog file must not break the lab
            continue
        found.append(
            (f"{sc.group or 'Catalog'} · {sc.title or Path(path).stem}", scenario_to_dict(sc))
        )
    out = dict(sorted(found, key=lambda kv: _group_key(kv[0])))
    for robot in ROBOTS:
        out[f"Blank · {get_robot_spec(robot).title}"] = default_scenario_dict(robot)
    return out


def presets() -> dict[str, dict[str, Any]]:
    """Menu label ("group · title") → scenario dict: the catalog sorted by group number, then a
    blank experiment per robot. Read again only when a catalog file changes."""
    stamp = tuple((str(p), p.stat().st_mtime) for p in catalog_paths())
    return copy.deepcopy(_presets(stamp))


def default_trajectory(space: str, robot: str) -> dict[str, Any]:
    """A reference of the given space for a robot (used when a controller needs the other one)."""
    if space == "task":
        return {
            "type": "cartesian_line",
            "target": _ee_home(robot, (0.1, 0.0, 0.1)),
            "duration": 2.0,
        }
    spec = get_robot_spec(robot)
    return {"type": "quintic", "target": [q + 0.4 for q in spec.q_home], "duration": 2.0}


def _ee_home(robot: str, offset: tuple[float, float, float]) -> list[float]:
    r = build_robot(robot)
    p, _ = r.truth.ee_pose(r.q_home)
    return [round(float(p[i] + offset[i]), 4) for i in range(3)]


# --------------------------------------------------------------------------- the session


class LabSession:
    """The lab state of one tab and the thread that runs it.

    ``state`` (a plain dict, the content of a share code)::

        {"v": 1, "scenario": {...scenario_to_dict...}, "compare": None | {"name", "params"},
         "speed": "1×"}
    """

    def __init__(
        self,
        state: dict[str, Any] | None = None,
        *,
        view: View | None = None,
        display_hz: float = 30.0,
        max_samples: int = MAX_SAMPLES,
        start: bool = True,
    ) -> None:
        self.view = view
        self.display_hz = display_hz
        self.max_samples = max_samples
        self._lock = threading.RLock()
        self._edits: deque[tuple[float, str, Callable[[], None]]] = deque()
        self._wake = threading.Event()
        self._closed = False
        self.paused = False
        self._step_requests = 0
        self.notice = ""  # last message for the student (a bad edit, a rebuild ...)
        self.edit_latencies: deque[float] = deque(maxlen=200)  # s, edit → applied
        self.last_edit: dict[str, Any] = {}
        self.rtf = 0.0  # achieved real-time factor (sim time / wall time)
        self.frames = 0
        self.steps = 0
        self._shown_status = ""
        self._received_wall = 0.0
        self.state = self._validated(state or {"scenario": default_scenario_dict("planar2")})
        self.sim: Simulation
        self.sim_b: Simulation | None = None
        self._build()
        self._thread: threading.Thread | None = None
        if start:
            self.start()

    def start(self) -> None:
        """Start the session thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="lab-session", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------------ state
    @staticmethod
    def _validated(state: dict[str, Any]) -> dict[str, Any]:
        """A deep copy of a lab state, checked (a bad one raises ScenarioError/LabError)."""
        if not isinstance(state, dict) or not isinstance(state.get("scenario"), dict):
            raise LabError("a lab state is a dict with a 'scenario' table")
        st = copy.deepcopy(state)
        sc = scenario_from_dict(st["scenario"])
        st["scenario"] = scenario_to_dict(sc)
        st["v"] = STATE_VERSION
        speed = st.get("speed", "1×")
        if speed not in SPEEDS:
            raise LabError(f"speed: expected one of {', '.join(SPEEDS)}, got {speed!r}")
        st["speed"] = speed
        cmp = st.get("compare")
        if cmp is not None:
            if not isinstance(cmp, dict) or "name" not in cmp:
                raise LabError("compare: expected null or {'name': ..., 'params': {...}}")
            cls = get_controller_class(cmp["name"])
            cmp["params"] = dict(cmp.get("params") or {})
            params_from_dict(cls.Params, cmp["params"], _nv(sc.robot))
        st["compare"] = cmp
        return st

    def snapshot(self) -> dict[str, Any]:
        """A copy of the current lab state (what a share code stores)."""
        with self._lock:
            return copy.deepcopy(self.state)

    @property
    def scenario(self) -> dict[str, Any]:
        return self.state["scenario"]

    @property
    def robot_name(self) -> str:
        return str(self.scenario["robot"])

    @property
    def nv(self) -> int:
        return self.sim.nv

    def controller_choice(self, slot: str) -> dict[str, Any]:
        """{"name", "params"} of controller "a" (the scenario's) or "b" (the compared one)."""
        if slot == "a":
            return self.scenario["controller"]
        if slot == "b" and self.state["compare"] is not None:
            return self.state["compare"]
        raise LabError(f"no controller in slot {slot!r} (compare mode is off)")

    # ------------------------------------------------------------------ building
    def _scenario_obj(self) -> Scenario:
        return scenario_from_dict(self.scenario, name=self.scenario.get("name", "lab"))

    def _build(self) -> None:
        """(Re)build the simulations from the state: t = 0, empty traces."""
        sc = self._scenario_obj()
        self.sim = Simulation(sc, max_samples=self.max_samples)
        cmp = self.state["compare"]
        self.sim_b = None
        if cmp is not None:
            self.sim_b = Simulation(
                sc, controller=cmp["name"], params=cmp["params"], max_samples=self.max_samples
            )
        self.finished = False
        self._rtf_mark = self._rtf_win = (time.perf_counter(), 0.0)
        self.rtf = 0.0

    def sims(self) -> list[Simulation]:
        return [self.sim] if self.sim_b is None else [self.sim, self.sim_b]

    # ------------------------------------------------------------------ edits
    def _enqueue(self, label: str, fn: Callable[[], None]) -> None:
        self._edits.append((time.perf_counter(), label, fn))
        self._received_wall = time.time()
        self._wake.set()

    def _apply_edits(self) -> bool:
        changed = False
        while self._edits:
            t_event, label, fn = self._edits.popleft()
            try:
                fn()
            except Exception as ex:  # an edit that fails here must not stop the session
                self.notice = f"could not apply {label}: {ex}"
            latency = time.perf_counter() - t_event
            self.edit_latencies.append(latency)
            self.last_edit = {
                "label": label,
                "latency": latency,  # s, queued → applied before a control step
                "received_wall": self._received_wall,  # time.time() when the edit arrived
                "applied_wall": time.time(),
            }
            changed = True
        return changed

    def _rebuild_later(self, label: str) -> None:
        def fn() -> None:
            self._build()
            if self.view is not None:
                self.view.rebuild(self)

        self._enqueue(label, fn)

    def edit_scenario(
        self,
        label: str,
        change: Callable[[dict[str, Any]], None],
        live: Callable[[Simulation], None] | None,
    ) -> None:
        """Change the scenario dict with ``change`` (validated); apply ``live`` to each running
        simulation at its next step, or rebuild when ``live`` is None."""
        with self._lock:
            new = copy.deepcopy(self.scenario)
            change(new)
            checked = scenario_to_dict(scenario_from_dict(new))  # raises ScenarioError
            self.state["scenario"] = checked
            if live is None:
                self._rebuild_later(label)
                return

            def fn() -> None:
                for sim in self.sims():
                    live(sim)

            self._enqueue(label, fn)

    # -- the controller --------------------------------------------------------------
    def set_param(self, slot: str, name: str, value: Any) -> None:
        """Change one controller parameter (validated against the schema)."""
        with self._lock:
            choice = self.controller_choice(slot)
            cls = get_controller_class(choice["name"])
            values = dict(choice["params"])
            values[name] = list(value) if isinstance(value, tuple) else value
            params_from_dict(cls.Params, values, self.nv)  # raises ParamError
            choice["params"] = values

            def fn() -> None:
                sim = self.sim if slot == "a" else self.sim_b
                if sim is not None and sim.controller.name == choice["name"]:
                    sim.set_params({name: value})

            self._enqueue(f"{slot}.{name}", fn)

    def set_controller(self, slot: str, name: str) -> None:
        """Switch a controller (default parameters). A law tracking the other reference space
        gets a default trajectory of its space and the run restarts."""
        with self._lock:
            cls = get_controller_class(name)
            space = TRAJECTORIES[self.scenario["trajectory"]["type"]].space
            if slot == "a":
                self.scenario["controller"] = {"name": name, "params": {}}
            else:
                if self.state["compare"] is None:
                    raise LabError("turn compare mode on before choosing its controller")
                self.state["compare"] = {"name": name, "params": {}}
            if cls.reference != space:
                self.scenario["trajectory"] = default_trajectory(cls.reference, self.robot_name)
                self.notice = (
                    f"{cls.title or name} tracks a {cls.reference}-space reference: the "
                    "trajectory was replaced by a default one and the run restarted"
                )
                self._rebuild_later(f"{slot}.controller")
                return

            def fn() -> None:
                sim = self.sim if slot == "a" else self.sim_b
                if sim is not None:
                    sim.set_controller(name, {})
                if self.view is not None:
                    self.view.rebuild(self)

            self._enqueue(f"{slot}.controller", fn)

    def set_compare(self, name: str | None) -> None:
        """Compare mode on (a second controller on the same scenario) or off; restarts."""
        with self._lock:
            if name is None:
                self.state["compare"] = None
            else:
                get_controller_class(name)
                self.state["compare"] = {"name": name, "params": {}}
            self._rebuild_later("compare")

    # -- the plant and the model -------------------------------------------------------
    def set_payload(self, which: str, mass: float, com: tuple[float, float, float]) -> None:
        """The plant's true payload (``which="true"``) or the one the controllers believe."""
        if which not in ("true", "believed"):
            raise LabError(f"payload: expected 'true' or 'believed', got {which!r}")
        inertia = tuple(self.scenario["payload"][which].get("inertia", (0.0, 0.0, 0.0)))
        payload = Payload(mass=float(mass), com=tuple(float(c) for c in com), inertia=inertia)

        def change(d: dict[str, Any]) -> None:
            d["payload"][which] = {
                "mass": payload.mass,
                "com": list(payload.com),
                "inertia": list(payload.inertia),
            }

        def live(sim: Simulation) -> None:
            if which == "true":
                sim.set_payload_true(payload)
            else:
                sim.set_payload_believed(payload)

        self.edit_scenario(f"payload.{which}", change, live)

    def set_link_mass_scale(self, scale: float) -> None:
        """The controllers' model of the links: every link inertia scaled by ``scale``."""

        def change(d: dict[str, Any]) -> None:
            d.setdefault("model", {})["link_mass_scale"] = float(scale)

        def live(sim: Simulation) -> None:
            sim.robot.nominal = nominal_model(sim, float(scale))
            sim.controller.set_model(sim.robot.nominal)

        self.edit_scenario("model.link_mass_scale", change, live)

    def set_friction(self, friction: float) -> None:
        """Coulomb friction in every plant joint, N·m (the controllers do not model it)."""

        def change(d: dict[str, Any]) -> None:
            d["physics"]["friction"] = float(friction)

        def live(sim: Simulation) -> None:
            sim.m.dof_frictionloss[: sim.nv] = float(friction)
            sim.robot.friction = np.full(sim.nv, float(friction))

        self.edit_scenario("physics.friction", change, live)

    def set_limits(self, mode: str, scale: float) -> None:
        if mode not in TORQUE_LIMIT_MODES:
            raise LabError(f"torque limits: expected one of {', '.join(TORQUE_LIMIT_MODES)}")

        def change(d: dict[str, Any]) -> None:
            d["limits"] = {"torque": mode, "scale": float(scale)}

        def live(sim: Simulation) -> None:
            sim.torque_mode = mode
            sim.tau_limit = sim.robot.effort_limit * float(scale)

        self.edit_scenario("limits", change, live)

    def set_rate(self, rate: float | None) -> None:
        """Control rate in Hz (None: every physics step); the torque is held in between."""

        def change(d: dict[str, Any]) -> None:
            d["control"]["rate"] = rate
            if rate is None:
                d["control"].pop("rate")
            d["control"]["delay"] = 0.0

        def live(sim: Simulation) -> None:
            dt = sim.m.opt.timestep
            sim.n_sub = max(1, round((dt if rate is None else 1.0 / rate) / dt))
            sim.control_dt = sim.n_sub * dt
            sim.delay_steps = 0
            sim.scenario = self._scenario_obj()

        self.edit_scenario("control.rate", change, live)

    def set_noise(self, q_std: float, dq_std: float) -> None:
        def change(d: dict[str, Any]) -> None:
            d["noise"] = {"q_std": float(q_std), "dq_std": float(dq_std)}

        def live(sim: Simulation) -> None:
            sim.scenario = self._scenario_obj()

        self.edit_scenario("noise", change, live)

    def set_duration(self, duration: float) -> None:
        if not 0.0 < duration <= MAX_LAB_DURATION:
            raise LabError(f"duration: expected a number in (0, {MAX_LAB_DURATION:g}] s")

        def change(d: dict[str, Any]) -> None:
            d["duration"] = float(duration)

        def live(sim: Simulation) -> None:
            if self.finished and not self._at_end(self.sim):
                self.finished = False

        self.edit_scenario("duration", change, live)

    def set_trajectory(self, traj: dict[str, Any]) -> None:
        """A new reference. Same space: it starts now from where the reference is (polynomial
        moves get t0 = now); the other space: the run restarts."""
        if not isinstance(traj, dict) or traj.get("type") not in TRAJECTORIES:
            raise LabError(f"trajectory: expected a type among {', '.join(TRAJECTORIES)}")
        old_space = TRAJECTORIES[self.scenario["trajectory"]["type"]].space
        cls = TRAJECTORIES[traj["type"]]

        def change(d: dict[str, Any]) -> None:
            d["trajectory"] = dict(traj)

        if cls.space != old_space:
            self.edit_scenario("trajectory", change, None)
            return

        def live(sim: Simulation) -> None:
            t = sim.t
            start = sim.reference(t).q_d if cls.space == "joint" else sim.reference(t).X_d
            d = dict(traj)
            names = {f for f in cls.__dataclass_fields__}
            if "t0" in names and "t0" not in d:
                d["t0"] = t
            if "t_step" in names and "t_step" not in d:
                d["t_step"] = t
            sim.trajectory = from_dict(d, sim.nv if cls.space == "joint" else 3, np.asarray(start))

        self.edit_scenario("trajectory", change, live)

    def push(self, fraction: float = 0.3, duration: float = 0.1) -> None:
        """A disturbance impulse: ``fraction`` of each joint's effort limit for ``duration`` s."""

        def fn() -> None:
            for sim in self.sims():
                sim.push(fraction * sim.robot.effort_limit, duration)

        self._enqueue("push", fn)

    # -- presets, robots and share codes ---------------------------------------------------
    def load_scenario_dict(self, scenario: dict[str, Any]) -> None:
        """Open another experiment (a preset): keeps compare mode and speed; restarts."""
        with self._lock:
            sc = scenario_to_dict(scenario_from_dict(scenario))
            self.state["scenario"] = sc
            cmp = self.state["compare"]
            if cmp is not None:
                cmp["params"] = {}
            self._rebuild_later("scenario")

    def set_robot(self, robot: str) -> None:
        """Another robot: its blank experiment with the current controller (default gains;
        too stiff a law diverges with its message, and Reset with other gains recovers)."""
        get_robot_spec(robot)
        sc = default_scenario_dict(robot)
        name = self.scenario["controller"]["name"]
        cls = get_controller_class(name)
        sc["controller"] = {"name": name, "params": {}}
        if cls.reference == "task":
            sc["trajectory"] = default_trajectory("task", robot)
        self.load_scenario_dict(sc)

    def load_state(self, state: dict[str, Any]) -> None:
        """Replace the whole lab state (a share code); validated first; restarts."""
        st = self._validated(state)
        with self._lock:
            self.state = st
            self._rebuild_later("state")

    # ------------------------------------------------------------------ run control
    def pause(self) -> None:
        self.paused = True
        self._wake.set()

    def resume(self) -> None:
        with self._lock:
            if self.finished:
                self.notice = "the run has finished: reset to run it again"
            self.paused = False
            self._rtf_mark = (time.perf_counter(), self.sim.t)
            self._wake.set()

    def step_once(self) -> None:
        """One control period (pauses the run)."""
        self.paused = True
        self._step_requests += 1
        self._wake.set()

    def reset(self) -> None:
        """Back to t = 0 with the current state (also after a divergence)."""
        self._rebuild_later("reset")

    def set_speed(self, speed: str) -> None:
        if speed not in SPEEDS:
            raise LabError(f"speed: expected one of {', '.join(SPEEDS)}, got {speed!r}")
        with self._lock:
            self.state["speed"] = speed
            self._rtf_mark = (time.perf_counter(), self.sim.t)

    @property
    def status(self) -> str:
        """ "running", "paused", "finished", or the simulation's failure status."""
        if self.sim.status != "ok":
            return self.sim.status
        if self.finished:
            return "finished"
        return "paused" if self.paused else "running"

    @property
    def message(self) -> str:
        msgs = [s.message for s in self.sims() if s.status != "ok" and s.message]
        return " · ".join(msgs)

    # ------------------------------------------------------------------ the thread
    def _at_end(self, sim: Simulation) -> bool:
        """The run has reached the scenario's duration (the same step count as ``run()``)."""
        return sim.t >= float(self.scenario["duration"]) - 0.5 * sim.control_dt

    def _step_all(self) -> bool:
        """One control period of every simulation still running; False when none advanced."""
        advanced = False
        for sim in self.sims():
            if sim.running and not self._at_end(sim):
                advanced = sim.step() or advanced
        self.steps += 1
        if self._at_end(self.sim) and not self.finished:
            for sim in self.sims():
                if sim.running:
                    sim.finish()
            self.finished = True
        return advanced

    def _loop(self) -> None:
        period = 1.0 / self.display_hz
        next_frame = time.perf_counter()
        while not self._closed:
            changed = self._apply_edits()
            runnable = not self.paused and not self.finished and self.sim.running
            if self._step_requests and not self.finished:
                self._step_requests -= 1
                self._step_all()
                changed = True
                runnable = False
            if not runnable:
                if changed or self.status != self._shown_status:
                    self._frame()
                self._wake.wait(0.05)
                self._wake.clear()
                next_frame = time.perf_counter()
                continue
            speed = SPEEDS[self.state["speed"]]
            frame_end = next_frame + period
            if math.isinf(speed):
                while time.perf_counter() < frame_end and self._step_all():
                    if self._edits or self.finished:
                        break
            else:
                w0, s0 = self._rtf_mark
                target = s0 + speed * (frame_end - w0)
                while self.sim.t < target - 1e-9 and time.perf_counter() < frame_end:
                    if not self._step_all() or self._edits or self.finished:
                        break
                if self.sim.t < target - 0.25 * speed:  # too slow: do not try to catch up
                    self._rtf_mark = (time.perf_counter(), self.sim.t)
            self._frame()
            next_frame = frame_end
            delay = next_frame - time.perf_counter()
            if delay > 0:
                self._wake.wait(delay)
                self._wake.clear()
            else:
                next_frame = time.perf_counter()

    def _frame(self) -> None:
        self._shown_status = self.status
        now = time.perf_counter()
        w, s = self._rtf_win
        if now - w >= 0.5:
            self.rtf = (self.sim.t - s) / (now - w)  # over the last half second or more
            self._rtf_win = (now, self.sim.t)
        self.frames += 1
        if self.view is not None:
            try:
                self.view.frame(self)
            except Exception as ex:  # a display error must not kill the session
                self.notice = f"display error: {type(ex).__name__}: {ex}"

    def run_until(self, t_end: float, timeout: float = 60.0) -> None:
        """Block until the simulation time reaches ``t_end`` or the run stops (tests)."""
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < timeout:
            if self.sim.t >= t_end - 1e-9 or self.finished or not self.sim.running:
                return
            time.sleep(0.005)
        raise TimeoutError(f"the session did not reach t = {t_end} s in {timeout} s")

    def wait_edits(self, timeout: float = 5.0) -> None:
        """Block until every queued edit has been applied (tests)."""
        t0 = time.perf_counter()
        while self._edits:
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("edits were not applied")
            self._wake.set()
            time.sleep(0.002)

    def close(self) -> None:
        """End the thread and drop the simulations (the tab closed)."""
        self._closed = True
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.view = None
        self._edits.clear()
        self.sim_b = None


def nominal_model(sim: Simulation, scale: float) -> RobotModel:
    """The controllers' model with every link inertia scaled by ``scale`` (believed payload
    kept), built from the same URDF as the plant."""
    import pinocchio as pin

    r = sim.robot
    base = pin.buildModelFromXML(r.urdf)
    base.armature = np.array(r.truth.model.armature)
    base.gravity = r.truth.model.gravity
    return RobotModel(base, r.spec.ee_frame, r.nominal.payload, scale)


def _nv(robot: str) -> int:
    return build_robot(robot).nv
