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

The loop paces the simulation at a speed of ¼×, 1×, 2× real time or as fast as it can, and
calls ``view.frame(session)`` at the display rate. It runs as passes (``_tick``): in a lab
process the one stepping thread of :mod:`app.lab.stepper` runs every tab's passes in turn; a
session started without it (tests, scripts) runs its own on a thread of its own. A diverged
run stops with its message; a reset rebuilds everything from the state. ``close()`` ends the
session's passes and drops the simulations (the server calls it when the tab closes).
"""

from __future__ import annotations

import copy
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from app.lab.edits import MAX_LAB_DURATION, LabError, LiveEdits
from app.lab.presets import default_scenario_dict
from controllers.base import get_controller_class, params_from_dict
from scenes.build import build
from scenes.edit_queue import EditQueue
from scenes.robots import build_robot
from scenes.scenario import (
    Scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from scenes.simulation import Simulation
from scenes.trace import Trace

__all__ = ["MAX_LAB_DURATION", "SPEEDS", "LabError", "LabSession", "View", "pace_lags"]

SPEEDS: dict[str, float] = {"¼×": 0.25, "1×": 1.0, "2×": 2.0, "max": math.inf}
MAX_SAMPLES = 20_100  # rolling trace per simulation: all of a 20 s run at 1 kHz (20 001 samples)
STATE_VERSION = 1
DISPLAY_HZ = 30.0  # frames per second a tab is sent; a lab worker may set it (--display-hz)


class View(Protocol):
    """What the session needs from its display (the viser tab, or nothing in tests)."""

    def rebuild(self, session: LabSession) -> None: ...  # robot/controllers/state changed
    def frame(self, session: LabSession) -> None: ...  # a display frame


# --------------------------------------------------------------------------- the session


class LabSession(LiveEdits):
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
        display_hz: float | None = None,
        max_samples: int = MAX_SAMPLES,
        start: bool = True,
    ) -> None:
        self.view = view
        self.display_hz = display_hz or DISPLAY_HZ  # this tab's most frames a second
        self.pace: Any = None  # the process's DisplayGovernor (app.lab.pace): its .hz caps ours
        self.max_samples = max_samples
        self._lock = threading.RLock()
        self.edits = EditQueue(self._applied)  # the one queue: the simulations' and ours
        self._wake = threading.Event()
        self._closed = False
        self.paused = False
        self.waiting = False  # an embedded tab: paused until its page shows it (app.lab.embed)
        self.force_frame = False
        self._step_requests = 0
        self.notice = ""  # last message for the student (a bad edit, a rebuild ...)
        self.edit_latencies: deque[float] = deque(maxlen=200)  # s, edit → applied
        self.last_edit: dict[str, Any] = {}
        self.rtf = 0.0  # achieved real-time factor (sim time / wall time)
        # real seconds of its pace the run gave up, in all (too far behind: not caught up)
        self.slipped = 0.0
        self._slip_seen = 0.0  # ``slipped`` at the process's last look (LabServer.tab_lags)
        self.frames = 0
        self.steps = 0
        self._shown_status = ""
        self._received_wall = 0.0
        self.first_step_wall = 0.0  # time.time() of the run's first control step (0: none yet)
        self.state = self._validated(state or {"scenario": default_scenario_dict("planar2")})
        self.sim: Simulation
        self.sim_b: Simulation | None = None
        self._build()
        self._thread: threading.Thread | None = None
        self._stepper: Any = None  # the process's Stepper that runs this session, if any
        self._next_frame: float | None = None  # perf_counter time the current frame began
        self._tick_lock = threading.Lock()  # held by a stepper's pass (close waits for it)
        self._due = 0.0  # (the stepper's) perf_counter time of the next pass
        self._woken = False  # (the stepper's) a pass is due now: an edit, a Pause, a Step
        self._heavy = False  # (the stepper's) a rebuild is queued: that pass runs elsewhere
        self._busy = False  # (the stepper's) that pass is running elsewhere now
        if start:
            self.start()

    def start(self, stepper: Any = None) -> None:
        """Run the session (once): on a thread of its own, or, given the process's
        :class:`app.lab.stepper.Stepper`, on that one thread with every other tab."""
        if self._thread is not None:
            return
        if stepper is not None:
            self._stepper = stepper
            self._wake = stepper.waker(self)
            self._thread = stepper.thread
            stepper.add(self)
            return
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
        self.sim = Simulation(build(sc), max_samples=self.max_samples, edits=self.edits)
        cmp = self.state["compare"]
        self.sim_b = None
        if cmp is not None:
            self.sim_b = Simulation(
                build(sc, cmp["name"], params=cmp["params"]),
                max_samples=self.max_samples,
                edits=self.edits,
            )
        self.finished = False
        self.first_step_wall = 0.0  # of this run
        self._rtf_mark = self._rtf_win = (time.perf_counter(), 0.0)
        self.rtf = 0.0

    def sims(self) -> list[Simulation]:
        return [self.sim] if self.sim_b is None else [self.sim, self.sim_b]

    # ------------------------------------------------------------------ the edit queue
    def _enqueue(self, label: str, fn: Callable[[], None]) -> None:
        """Queue ``fn`` for the session thread, before its next control step. ``fn`` makes
        the typed live edits of the simulations running then (they apply at once: the queue
        is being applied) or rebuilds them."""
        self.edits.submit(label, fn)
        self._received_wall = time.time()
        self._wake.set()

    def _applied(self, label: str, latency: float, error: Exception | None) -> None:
        """The queue's hook: the notice of an edit that failed, the latency of each."""
        if error is not None:  # an edit that fails here must not stop the session
            self.notice = f"could not apply {label}: {error}"
        self.edit_latencies.append(latency)
        self.last_edit = {
            "label": label,
            "latency": latency,  # s, queued → applied before a control step
            "received_wall": self._received_wall,  # time.time() when the edit arrived
            "applied_wall": time.time(),
        }

    def _apply_edits(self) -> bool:
        return self.edits.apply()

    def _rebuild_later(self, label: str) -> None:
        def fn() -> None:
            self._build()
            self._show_rebuilt()

        self._heavy = True  # (a stepper runs the pass that rebuilds off its own thread)
        self._enqueue(label, fn)

    def _show_rebuilt(self) -> None:
        if self.view is not None:
            self.view.rebuild(self)

    # ------------------------------------------------------------------ run control
    def pause(self) -> None:
        self.paused = True
        self._wake.set()

    def resume(self) -> None:
        """Run. A finished run runs again from t = 0 (the same settings)."""
        with self._lock:
            self.waiting = False
            if self.finished:
                self._rebuild_later("run again")
            self.paused = False
            self._rtf_mark = (time.perf_counter(), self.sim.t)
            self._wake.set()

    def again_if_over(self, what: str) -> None:
        """A change to a run that is over (finished, or stopped by a divergence) runs it again
        from t = 0 with the change: the student sees what the change does."""
        with self._lock:
            over = self.finished or not self.sim.running
            if not over:
                return
            self.notice = f"the run was over: it runs again from t = 0 with the new {what}"
            self.waiting = False
            self.paused = False
            self._rebuild_later(f"run again ({what})")

    def step_once(self) -> None:
        """One control period (pauses the run)."""
        self.paused = True
        self.waiting = False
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
        if not self.first_step_wall:
            self.first_step_wall = time.time()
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

    def _run_to(self, target: float, limit: float) -> bool:
        """Control steps until the simulation time reaches ``target`` or the clock ``limit``;
        True when an edit, a Pause, the run's end or a failure stopped them first. One running
        simulation (no compare) takes a lean loop: the same steps and checks as
        :meth:`_step_all` each period, without its per-step list and end tests (1.8 of a
        UR5 tab's 30 µs a step in the lab before; static/docs/cluster.md)."""
        sim = self.sim
        if self.sim_b is not None or not sim.running or self.finished:
            while sim.t < target - 1e-9 and time.perf_counter() < limit:
                if not self._step_all() or self.edits or self.finished or self.paused:
                    return True
            return False
        if not self.first_step_wall:
            self.first_step_wall = time.time()
        end = float(self.scenario["duration"]) - 0.5 * sim.control_dt  # as _at_end
        goal = min(target - 1e-9, end)
        step, clock, edits = sim.step, time.perf_counter, self.edits
        while sim.t < goal and clock() < limit:
            ok = step()
            self.steps += 1
            if not ok or edits or self.paused:
                break
        else:
            if sim.t < end:
                return False  # the target or the limit: the run goes on
        if self._at_end(sim) and not self.finished:
            if sim.running:
                sim.finish()
            self.finished = True
        return True

    def frame_period(self) -> float:
        """s between two frames: this tab's rate, or the process's when that is lower (a busy
        lab lowers every tab's rate together so that the physics keeps real time)."""
        hz = self.display_hz
        if self.pace is not None:
            hz = min(hz, self.pace.hz)
        return 1.0 / hz

    def _loop(self) -> None:
        """The session's own thread (``start()`` without a stepper): its passes, one after
        the other, waiting in between until the next is due or something wakes it."""
        while not self._closed:
            due = self._tick()
            delay = due - time.perf_counter()
            if delay > 0:
                self._wake.wait(delay)
            self._wake.clear()

    def _speed(self) -> float:
        """The run's speed as a factor of real time (inf: max)."""
        return SPEEDS.get(self.state.get("speed", "1×"), 1.0)

    @property
    def flat_out(self) -> bool:
        """Runs at max speed now (the stepper gives such a pass only the time the tabs with a
        pace to keep leave over)."""
        return not self.paused and not self.finished and math.isinf(self._speed())

    def _tick(self, slice_end: float | None = None) -> float:
        """One pass of the loop: the queued edits, the control steps due, and a frame when one
        is due. Returns the ``perf_counter`` time at which the next pass is due (an edit, a
        Pause or a Step wakes it earlier). ``slice_end``: the process's stepper
        (:class:`app.lab.stepper.Stepper`) runs every tab in turn and gives each pass until
        then; a pass cut short there is due again at once, after the other tabs."""
        period = self.frame_period()
        changed = self._apply_edits()
        runnable = not self.paused and not self.finished and self.sim.running
        if self._step_requests and not self.finished:
            self._step_requests -= 1
            self._step_all()
            changed = True
            runnable = False
        if not runnable:
            if changed or self.status != self._shown_status or self.notice:
                self._frame(force=True)  # a Step, an edit, a notice while paused: now
            self._next_frame = None  # a run that starts again starts its frames then
            return time.perf_counter() + 0.05
        if self._next_frame is None:
            self._next_frame = time.perf_counter()
        speed = SPEEDS[self.state["speed"]]
        frame_end = self._next_frame + period
        limit = frame_end if slice_end is None else min(frame_end, slice_end)
        stopped = False  # an edit, a Pause, the end: the frame shows it now
        if math.isinf(speed):
            while time.perf_counter() < limit:
                if not self._step_all() or self.edits or self.finished or self.paused:
                    stopped = True
                    break
            if not stopped and time.perf_counter() < frame_end:
                return time.perf_counter()  # the rest of this frame's steps after the others
        else:
            w0, s0 = self._rtf_mark
            target = s0 + speed * (frame_end - w0)
            stopped = self._run_to(target, limit)  # a Pause holds the time at once
            now = time.perf_counter()
            if not stopped and self.sim.t < target - 1e-9 and now < frame_end:
                return now  # cut at the slice's end: the rest after the other tabs
            if self.sim.t < target - 0.25 * speed:  # too slow: do not try to catch up
                self.slipped += (target - self.sim.t) / speed
                self._rtf_mark = (now, self.sim.t)
        # the last frame of a run is shown whatever the display's rate limit: nothing follows
        self._frame(force=self.finished or not self.sim.running)
        self._next_frame = frame_end
        now = time.perf_counter()
        if frame_end <= now:
            self._next_frame = now
        return self._next_frame

    def lag(self) -> float:
        """Real seconds the physics is behind its pace now: ≤ 0 while it keeps it (a pass steps
        up to the end of the coming frame, so a tab that keeps up is ahead by up to a frame);
        0 when it is not running at a finite speed. It grows while the process lacks the CPU,
        and a quarter of a second behind the run gives the time up (``slipped``)."""
        speed = self._speed()
        if self.paused or self.finished or not self.sim.running or not math.isfinite(speed):
            return 0.0
        w0, s0 = self._rtf_mark
        return (s0 + speed * (time.perf_counter() - w0) - self.sim.t) / speed

    def _frame(self, force: bool = False) -> None:
        self.force_frame = force  # the view shows the status and the plots even if just shown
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
        while self.edits:
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("edits were not applied")
            self._wake.set()
            time.sleep(0.002)

    def trace_copy(self, slot: str = "a", timeout: float = 10.0) -> Trace:
        """A copy of a simulation's trace, taken on the session thread between two control
        steps (a download reads it while the run goes on: the live trace grows, and rolls,
        under it)."""
        done = threading.Event()
        out: list[Trace] = []

        def fn() -> None:
            sim = self.sim if slot == "a" else self.sim_b
            if sim is not None:
                out.append(copy.deepcopy(sim.trace))
            done.set()

        if self._thread is None or not self._thread.is_alive():
            fn()  # no session thread: nothing steps the simulation meanwhile
        else:
            self._enqueue("copy of the trace", fn)
        if not done.wait(timeout) or not out:
            raise LabError(f"the trace of slot {slot!r} could not be copied (is the tab open?)")
        return out[0]

    def close(self) -> None:
        """End the thread and drop the simulations (the tab closed)."""
        self._closed = True
        self._wake.set()
        if self._stepper is not None:
            self._stepper.remove(self)
            if threading.current_thread() is not self._thread:
                with self._tick_lock:  # a pass of the stepper's under way ends first
                    pass
        elif self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self.view = None
        self.edits.clear()
        self.sim_b = None


def _nv(robot: str) -> int:
    return build_robot(robot).nv


def pace_lags(sessions: Iterable[LabSession | None]) -> list[float]:
    """How far behind its pace each tab that runs at a finite speed (and has run for more than
    1.5 s) is, in real seconds: behind now (:meth:`LabSession.lag`) or, if more, what it gave up
    since the last look (``slipped``). A tab keeping up reads ≤ 0. The display governor
    (:mod:`app.lab.pace`) reads this, not a short-window real-time factor: measured on the
    2-core machine, the factor over half a second read 0.88–0.95 for tabs that kept their pace
    (the sim time advances a frame's worth at a time, a pass waits for the stepper's round), and
    each such reading lowered every tab's display rate: 12 UR5 tabs in one process that kept
    real time (RTF over 20 s: 0.997) were held at 11 Hz of 30."""
    now = time.time()
    out = []
    for s in sessions:
        if s is None or s.status != "running" or not s.first_step_wall:
            continue
        if math.isfinite(s._speed()) and now - s.first_step_wall > 1.5:
            gave_up, s._slip_seen = s.slipped - s._slip_seen, s.slipped
            lag = s.lag()
            out.append(max(lag, gave_up) if gave_up > 0 else lag)
    return out
