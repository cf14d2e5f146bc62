"""The lab tab: a viser client's GUI, 3-D scene and plots wired to its :class:`LabSession`.

Built once per browser tab by the server. GUI callbacks (viser's thread pool) only validate
and queue edits on the session; everything that draws runs on the session thread
(``frame`` at the display rate, ``rebuild`` after a restart), batched per frame in
``client.atomic()``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from app.lab import gui as lg
from app.lab import session as session_mod
from app.lab.embed import Embed, page_script
from app.lab.plots import OKABE_ITO, live_plots
from app.lab.port import PortFlag
from app.lab.presets import presets
from app.lab.scene3d import ArmView, PayloadMarks, Trail, arm_geometry
from app.lab.session import LabSession
from app.lab.tabs import (
    PAYLOAD_MAX,
    PLOT_HZ,
    RATES,
    STATUS_HZ,
    LabTabs,
    controller_menu,
    law_markdown,
)
from scenes.robots import get_robot_spec, joint_units
from scenes.trajectories import TRAJECTORIES


def link_angles(sim: Any) -> np.ndarray:
    """The joint angles to draw: the plant's (on a flexible-joint arm each link's angle, motor
    + spring: :class:`scenes.plant.FlexiblePlant`)."""
    return sim.plant.joint_angles()


EMBED_HZ = 20.0
TRAIL_HZ = 10.0  # trail updates a second at most (they were sent at half the display rate)


class LabView(LabTabs):
    """One browser tab of the lab."""

    classroom: Any = None  # app.lab.classroom.ClassroomHooks, set by the server

    def __init__(
        self,
        client: Any,
        state: dict[str, Any] | None,
        http_url: str,
        embed: Embed | None = None,
        stepper: Any = None,
        pace: Any = None,
    ) -> None:
        """``stepper``: the lab process's :class:`app.lab.stepper.Stepper`, which runs this
        tab's session with every other (None: a thread of its own)."""
        self.client, self.gui, self.scene = client, client.gui, client.scene
        self.http_url = http_url
        self.embed = embed
        self.menu = controller_menu()
        self.names = {v: k for k, v in self.menu.items()}
        self.presets = presets()
        self.robot = ""
        self.arm_a: ArmView | None = None
        self.panels: dict[str, lg.ParamPanel | None] = {"a": None, "b": None}
        self._last_plot = self._last_status = self._last_trail = 0.0
        self._status_shown = ""
        self.port = PortFlag()
        self.plot_updates = 0
        self.scripts = 0  # page scripts sent (app.lab.embed)
        self.closed = False
        self._tick = 0
        self.skipped = 0  # frames skipped because the tab had not taken the last one
        conn = getattr(client, "_websock_connection", None)
        self._buffer = conn.get_message_buffer() if conn is not None else None
        # embedded: the run waits until the page shows the lab (its script presses Run)
        # embedded: at most EMBED_HZ frames a second — the frame shares the page's renderer,
        # which on a laptop without a GPU draws the arm in software
        hz = None if embed is None else min(session_mod.DISPLAY_HZ, EMBED_HZ)
        self.session = LabSession(state, view=None, start=False, display_hz=hz)
        if embed is not None:
            self.session.paused = True
            self.session.waiting = True
        self._build_gui()
        self.rebuild(self.session)
        self.session.view = self
        self.session.pace = pace  # before it runs: its first frame is at the process's rate
        self.session.start(stepper)

    # ------------------------------------------------------------------ GUI
    def _scene_for_robot(self, robot: str) -> None:
        if self.arm_a is not None:
            for name in ("/arm_a", "/ghost", "/arm_b", "/trails", "/target"):
                self.scene.remove_by_name(name)
        geom = arm_geometry(robot)
        self.arm_a = ArmView(self.scene, geom, "/arm_a")
        self.ghost = ArmView(
            self.scene, geom, "/ghost", color=(110, 110, 110), opacity=0.28, collision=True
        )
        self.arm_b = ArmView(  # the compared controller's arm: reddish purple (Okabe-Ito)
            self.scene, geom, "/arm_b", color=(204, 121, 167), opacity=0.8, collision=True
        )
        self.trail_a = Trail(self.scene, "/trails/a", (0, 114, 178))
        self.trail_d = Trail(self.scene, "/trails/desired", (40, 40, 40), width=0.005)
        self.trail_b = Trail(self.scene, "/trails/b", (204, 121, 167))
        self.target = self.scene.add_icosphere(
            "/target", radius=0.025, color=(213, 94, 0), opacity=0.8
        )
        self.payload = PayloadMarks(self.scene, self.arm_a.ee_path)
        self.scene.remove_by_name("/grid")
        self.scene.add_grid(
            "/grid",
            width=6.0,
            height=6.0,
            cell_size=0.25,
            section_size=1.0,
            position=(0.0, 0.0, geom.floor_z),
        )
        R = geom.reach
        planar = robot in ("planar2", "pendulum", "double_pendulum")
        # A planar arm sweeps a disc of radius R about its base: centre the view on the base.
        look = np.array((0.0, 0.0, 0.0)) if planar else np.array((0.3 * R, 0.0, 0.3 * R))
        d = np.array((0.15, -1.0, 0.25)) if planar else np.array((1.0, -1.0, 0.7))
        cam = self.client.camera
        cam.position = look + 2.4 * R * d / np.linalg.norm(d)  # position first: it moves look_at
        cam.look_at = look
        self.robot = robot

    def rebuild(self, session: LabSession) -> None:
        """Bring the tab in line with the session state (after a restart or a switch)."""
        s = session
        st = s.snapshot()
        sc = st["scenario"]
        with self.client.atomic():
            if sc["robot"] != self.robot:
                self._scene_for_robot(sc["robot"])
            for tr in (self.trail_a, self.trail_d, self.trail_b):
                tr.clear()
            titles = tuple(self.robot_titles())
            if tuple(self.robot_dd.options) != titles:
                self.robot_dd.options = titles
            self.robot_dd.value = get_robot_spec(sc["robot"]).title
            label = next((k for k, v in self.presets.items() if v == sc), "(edited)")
            self.preset_dd.value = label
            self.ctrl_dd.value = self.names[sc["controller"]["name"]]
            self.law_md.content = law_markdown(sc["controller"]["name"])
            cmp = st["compare"]
            self.cmp_box.value = cmp is not None
            self.cmp_dd.value = self.names[cmp["name"]] if cmp else self.ctrl_dd.value
            self.cmp_law.content = law_markdown(cmp["name"]) if cmp else ""
            self._gain_panel("a")
            self._gain_panel("b")
            pmax = PAYLOAD_MAX.get(sc["robot"], 5.0)
            for w, which in ((self.m_true, "true"), (self.m_bel, "believed")):
                w.max = max(pmax, float(sc["payload"][which]["mass"]))
                w.value = float(sc["payload"][which]["mass"])
            self.c_true.value = tuple(sc["payload"]["true"]["com"])
            self.c_bel.value = tuple(sc["payload"]["believed"]["com"])
            self.link_scale.value = float(sc.get("model", {}).get("link_mass_scale", 1.0))
            fr = sc["physics"].get("friction", 0.0)
            self.friction.value = float(fr if isinstance(fr, int | float) else max(fr))
            self.duration.value = float(sc["duration"])
            self.limit_dd.value = sc["limits"]["torque"]
            self.limit_scale.value = float(sc["limits"]["scale"])
            rate = sc["control"].get("rate")
            self.rate_dd.value = (
                RATES[0]
                if rate is None
                else next((r for r in RATES[1:] if float(r.split()[0]) == rate), RATES[0])
            )
            self.q_noise.value = float(sc["noise"]["q_std"])
            self.dq_noise.value = float(sc["noise"]["dq_std"])
            traj = sc["trajectory"]
            space = TRAJECTORIES[traj["type"]].space
            self.traj_dd.options = tuple(lg.trajectory_kinds(space))
            self.traj_dd.value = traj["type"]
            self._traj_fields(traj["type"], traj)
        self.plots.forget_run()  # the plots stay (no blank frame); their floors start again
        self._send_script(sc)

    def announce(self, text: str, title: str) -> None:
        """Say at once (from any thread) what is about to open: the notice under the status
        line, and the embedding page's header (``motionlab:opening``); the rebuild follows on
        the session thread."""
        if self.closed:
            return
        self._info(text)
        if self.classroom is not None:
            self.classroom.post_to_page({"type": "motionlab:opening", "title": title})

    def _send_script(self, sc: dict[str, Any]) -> None:
        """The page script (app.lab.embed): in every tab it ties the labels to their inputs;
        embedded, it reports the experiment's title to the page once it is on screen (sent
        again on each rebuild) and, while the run waits for the page, presses Run."""
        if self.embed is None and self.scripts:
            return  # a full tab needs it once (the label fix)
        self.scripts += 1
        title = str(sc.get("title") or sc.get("name") or "")
        waiting = bool(getattr(self.session, "waiting", False))
        self.script.content = page_script(
            title, autostart=waiting, n=self.scripts, embed=self.embed is not None
        )

    # ------------------------------------------------------------------ frames
    def frame(self, session: LabSession) -> None:
        if self.closed:
            return
        s = session
        force = bool(getattr(s, "force_frame", False))
        if not force and self.backlogged():
            self.skipped += 1  # the last frame is still on its way: this one would queue
            return
        now = time.perf_counter()
        sim, sim_b = s.sim, s.sim_b
        assert self.arm_a is not None
        self._tick += 1
        odd = self._tick % 2 == 1  # the ghost at half the display rate
        # the trails at most TRAIL_HZ (a trail is its whole last 90 points: the largest
        # scene update of a frame)
        trails = force or now - self._last_trail >= 1.0 / TRAIL_HZ - 1e-3
        if trails:
            self._last_trail = now
        with self.client.atomic():
            self.arm_a.update(link_angles(sim))
            self.trail_a.add(self.arm_a.ee_position(), send=trails)
            ref = sim.reference(sim.t)
            joint = ref.q_d is not None
            self.ghost.visible = joint
            if self.target.visible != (not joint):
                self.target.visible = not joint
            if ref.q_d is not None:
                if odd:
                    self.ghost.update(ref.q_d)
                self.trail_d.add(self.ghost.ee_position(), send=trails)
            else:
                assert ref.X_d is not None
                if not np.array_equal(self.target.position, ref.X_d):
                    self.target.position = ref.X_d
                self.trail_d.add(ref.X_d, send=trails)
            self.arm_b.visible = sim_b is not None
            if sim_b is not None:
                self.arm_b.update(link_angles(sim_b))
                self.trail_b.add(self.arm_b.ee_position(), send=trails)
            pay = s.scenario["payload"]
            for which in ("true", "believed"):
                self.payload.set(which, pay[which]["mass"], tuple(pay[which]["com"]))
            st = s.status
            fresh = st != self._status_shown or force
            # the status's and the plots' rates fall with the display's when a busy process
            # lowers it (the plots' updates were half of what frames cost a saturated worker:
            # static/docs/cluster.md)
            slower = max(1.0, s.display_hz * s.frame_period())
            if fresh or now - self._last_status >= slower / STATUS_HZ:
                self._last_status = now
                self._status_shown = st
                self._status(s)
            if fresh or now - self._last_plot >= slower / PLOT_HZ:
                self._last_plot = now
                self._plots(s)

    def backlogged(self) -> bool:
        """The tab has not taken the last frame yet: viser's sender for it still holds queued
        messages (its socket is full, or the event loop is behind). The frame is then skipped
        rather than queued: the tab gets the newest state when it is ready, and the process
        does not pay for frames nobody sees. (viser 1.1.1 internals: the client's message
        buffer and its sender's cursor; tests/test_lab_sessions.py checks them.)"""
        buf = self._buffer
        if buf is None:
            return False
        cursor = buf.generator_cursors.get(self.client.client_id)
        return cursor is not None and cursor < buf.message_counter - 1

    def _status(self, s: LabSession) -> None:
        sim = s.sim
        st = s.status
        names = sim.controller.title or sim.controller.name
        if s.sim_b is not None:
            names += f" vs {s.sim_b.controller.title or s.sim_b.controller.name}"
        port = self.port.text(s.scenario)  # interaction scenes: is the contact port passive?
        t = f"{sim.t:.{time_decimals(sim.control_dt)}f}"
        shown = st
        if getattr(s, "waiting", False) and st == "paused":
            shown = "starting when the page shows it"
        elif st == "finished":
            shown = "finished — Run replays it"
        if self.embed is not None:  # one column: two short lines (the law is in the header)
            self.status.content = (
                f"**t = {t} s** · {shown}  \n"
                f"real-time factor {s.rtf:.2f}× · speed {s.state['speed']}"
                + (f" · {names}" if s.sim_b is not None else "")
                + (f"\n\n{port}" if port else "")
            )
        else:
            self.status.content = (
                f"### t = {t} s · {shown}\n"
                f"real-time factor **{s.rtf:.2f}×** · speed {s.state['speed']} · {names}"
                + (f"\n\n{port}" if port else "")
            )
        bad = s.message
        if bad:
            self.alarm.content = f"**⚠ The run stopped.** {bad}\n\nPress **Reset** to start again."
        self.alarm.visible = bool(bad)
        if s.notice:
            self._info(s.notice)
            s.notice = ""
        if self.classroom is not None:
            self.classroom.status(st)  # tells the embedding page when a run ends

    def _plots(self, s: LabSession) -> None:
        traces = {"a": s.sim.trace}
        if s.sim_b is not None:
            traces["b"] = s.sim_b.trace
        e_unit, tau_unit = joint_units(s.sim.scenario.robot)
        units = {"error": e_unit if s.sim.trace.error_space == "joint" else "m", "torque": tau_unit}
        certified = bool(s.sim.controller.guarantee)
        self.plots.show(
            live_plots(
                traces,
                units=units,
                tau_limit=s.sim.tau_limit,
                certified=certified,
                duration=float(s.scenario["duration"]),
            )
        )
        self.plot_updates += 1


def time_decimals(dt: float) -> int:
    """Decimals of t that resolve one control period: 3 at 1 kHz (1 ms), 2 at 100 Hz."""
    if not dt > 0.0:
        return 3
    return max(2, min(6, math.ceil(-math.log10(dt) - 1e-9)))


__all__ = ["OKABE_ITO", "LabView"]
