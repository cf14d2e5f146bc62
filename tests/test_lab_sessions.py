"""The browser lab in-process: real viser server, fake tabs speaking viser's websocket protocol.

Each tab has its own session; edits reach the running controller at its next step; a session
diverges without taking the server down and a reset recovers it; a closed tab frees its
session; the browser session and ``motionlab run`` produce the same trace.
"""

from __future__ import annotations

import gc
import io
import json
import subprocess
import sys
import time
import urllib.parse
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.cli import main as cli_main
from app.lab.gui import ParamPanel, hint, label, symbol, trajectory_from_texts
from app.lab.plots import nice, plot_data, violation_marks, window_indices, y_range
from app.lab.presets import default_scenario_dict
from app.lab.server import LabServer
from app.lab.session import LabSession
from app.lab.share import ShareCodeError, code_from_request_path, decode_state, encode_state
from app.lab.wsclient import ClientPool, wait_until
from controllers.base import controller_classes, param_specs
from scenes.scenario import dumps_scenario, scenario_from_dict
from scenes.trace import Trace


@pytest.fixture(scope="module")
def lab():
    server = LabServer("127.0.0.1", 0)
    pool = ClientPool()
    yield server, pool
    pool.close()
    server.stop()


def session_of(server: LabServer, n_before: int) -> LabSession:
    wait_until(lambda: server.opened > n_before, 10, "the session")
    return max(server.views.items())[1].session


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


# --------------------------------------------------------------------------- pure parts


def test_share_code_round_trip_and_errors():
    state = {"v": 1, "scenario": default_scenario_dict("planar2"), "compare": None, "speed": "1×"}
    code = encode_state(state)
    assert code.startswith("ml1.") and len(code) < 2000
    assert decode_state(code) == state
    with pytest.raises(ShareCodeError, match="starts with 'ml1.'"):
        decode_state("hello")
    with pytest.raises(ShareCodeError, match="damaged"):
        decode_state(code[:-10])
    assert code_from_request_path(f"/?lab={code}") == code
    assert code_from_request_path("/") is None


def test_gain_panels_are_generated_for_every_registered_controller():
    """No controller needs UI code: every field of every Params gets a widget with its unit
    in the label and its symbol and meaning in the hint."""

    class FakeWidget:
        def __init__(self, kind: str, lab: str, hint: str | None = None, **_: Any):
            self.kind, self.label, self.hint, self.visible, self.value = kind, lab, hint, True, None
            self.cbs: list[Any] = []

        def on_update(self, cb: Any) -> None:
            self.cbs.append(cb)

        def remove(self) -> None:
            pass

    class FakeGui:
        def __init__(self) -> None:
            self.widgets: list[FakeWidget] = []

        def __getattr__(self, name: str) -> Any:
            def add(lab: str, *args: Any, hint: str | None = None, **kw: Any) -> FakeWidget:
                w = FakeWidget(name, lab, hint)
                w.value = kw.get("initial_value", args[0] if args else None)
                self.widgets.append(w)
                return w

            return add

    for cls in controller_classes():
        gui = FakeGui()
        changes: list[tuple[str, Any]] = []
        panel = ParamPanel(gui, cls, 2, {}, lambda n, v, c=changes: c.append((n, v)), print)
        specs = param_specs(cls.Params)
        assert set(panel.handles) == set(specs), cls.name
        for name, spec in specs.items():
            first = panel.handles[name][0]
            assert symbol(name) in first.label, (cls.name, name)
            if spec.unit and spec.choices is None:
                assert f"[{spec.unit}]" in first.label
            if spec.per_joint:
                assert len(panel.handles[name]) == 3  # all joints + one per joint (nv = 2)
        if "gain_form" in specs:  # only the active form's gains are visible
            form = cls.Params().gain_form
            shown = {n for n, hs in panel.handles.items() if any(w.visible for w in hs)}
            assert ("omega" in shown) == (form == "omega_zeta")
            assert ("K_P" in shown) == (form == "raw")
    assert symbol("omega") == "ω" and symbol("gamma1") == "γ1" and symbol("K_P") == "K_P"
    assert label("K_D", "N·m·s/rad", 1) == "K_D2 [N·m·s/rad]"
    assert hint("K_D", "derivative gain", "N·m·s/rad") == "K_D — derivative gain, N·m·s/rad"
    assert trajectory_from_texts("sinusoid", {"amplitude": "0.2, 0.1", "frequency": "0.5"}) == {
        "type": "sinusoid",
        "amplitude": [0.2, 0.1],
        "frequency": 0.5,
    }


def test_plot_thinning_keeps_every_violation():
    tr = Trace(nv=1, capacity=4000)
    from controllers.base import Reference

    V = np.linspace(3.0, 0.0, 3000)  # V̇ = −1 ≤ the bound −0.5: no violation ...
    V[[100, 1501, 2999 - 5]] += 0.5  # ... but three jumps the bound forbids
    for k in range(3000):
        z = np.zeros(1)
        tr.append(
            k * 1e-3, z, z, Reference(q_d=z, dq_d=z, ddq_d=z), z, z, z, z, float(V[k]), -0.5, {}
        )
    idx = window_indices(tr.t, window=10.0, max_points=100)
    assert idx[-1] == len(tr) - 1 and idx.size <= 100
    marks = violation_marks(tr, idx)
    bad = np.flatnonzero(tr.violations())
    assert set(bad) == {99, 1500, 2993}  # the steps into the jumps
    for b in bad:  # each violation is marked at the first shown sample after it
        j = np.searchsorted(idx, b)
        assert np.isfinite(marks[min(j, idx.size - 1)])
    x, series = plot_data("V", {"a": tr}, window=10.0, max_points=100)
    assert x.size == idx.size and series[0].label == "V A"
    # the plot's range holds every finite value, whatever gaps (NaN) the marks start with
    lo, hi = y_range(series)
    assert np.isnan(series[1].values[0]) and lo == 0.0 and hi >= np.nanmax(series[1].values)
    assert (nice(0.115, up=True), nice(-0.7, up=False), nice(-0.7, up=True)) == (0.2, -1.0, -0.5)


# --------------------------------------------------------------------------- sessions


def test_browser_session_and_cli_give_the_same_trace(lab, tmp_path):
    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    tab.set("K_P [N·m/rad]", 150.0, "GuiSliderMessage")
    tab.set("m true [kg]", 1.0, "GuiSliderMessage")  # a payload the law does not know
    tab.set("duration [s]", 0.5, "GuiNumberMessage")
    wait_until(
        lambda: (
            s.snapshot()["scenario"]["payload"]["true"]["mass"] == 1.0
            and s.snapshot()["scenario"]["duration"] == 0.5
            and s.snapshot()["scenario"]["controller"]["params"].get("K_P") == 150.0
        ),
        5,
        "the three edits",
    )
    s.wait_edits()
    tab.click("Speed", "max")
    tab.click("Run", "Reset")
    wait_until(lambda: s.finished and len(s.sim.trace) > 400, 30, "the end of the run")
    tab.click("Download the trace (CSV)")
    name = f"{s.scenario['name']}_trace.csv"
    wait_until(lambda: len(tab.files.get(name, b"")) > 1000, 10, "the CSV download")
    lab_csv = tab.files[name].decode()
    sc_path = tmp_path / "lab.toml"
    sc_path.write_text(dumps_scenario(scenario_from_dict(s.snapshot()["scenario"])))
    out = tmp_path / "run"
    assert cli_main(["run", str(sc_path), "--out", str(out), "--no-plot"]) == 0
    cli_csv = (out / "trace.csv").read_text()
    a = np.loadtxt(io.StringIO(lab_csv), delimiter=",", skiprows=1)
    b = np.loadtxt(io.StringIO(cli_csv), delimiter=",", skiprows=1)
    assert lab_csv.splitlines()[0] == cli_csv.splitlines()[0]
    assert (
        a.shape == b.shape and a.shape[0] == 501
    )  # 500 steps from t = 0 and the final sample at 0.5 s
    np.testing.assert_array_equal(a, b)
    assert s.snapshot()["scenario"]["controller"]["params"] == {"K_P": 150.0}
    assert s.snapshot()["scenario"]["payload"]["true"]["mass"] == 1.0
    tab.click("Download the plots (PNG)")  # rendered off the GUI threads, then sent
    png = f"{s.scenario['name']}_plots.png"
    wait_until(lambda: len(tab.files.get(png, b"")) > 10_000, 30, "the PNG download")
    assert bytes(tab.files[png][:8]) == b"\x89PNG\r\n\x1a\n"
    tab.close_threadsafe()


def test_two_tabs_are_independent_and_edits_reach_the_controller_fast(lab):
    server, pool = lab
    n = server.opened
    t1 = pool.connect(server.url)
    s1 = session_of(server, n)
    t2 = pool.connect(server.url)
    s2 = session_of(server, n + 1)
    assert s1 is not s2 and s1.sim is not s2.sim
    latencies = []
    for k in range(5):
        sent = time.time()
        t1.set("K_D [N·m·s/rad]", 30.0 + k, "GuiSliderMessage")
        wait_until(lambda k=k: s1.sim.controller.params.K_D == 30.0 + k, 5, "the new gain")
        latencies.append(s1.last_edit["applied_wall"] - sent)
    assert s2.sim.controller.params.K_D == 20.0  # the other tab kept its gain
    assert "K_D" not in s2.snapshot()["scenario"]["controller"]["params"]
    assert max(latencies) < 0.1, latencies  # event → controller using it, < 100 ms
    print(
        f"\nedit latency (ws message → applied at a control step): "
        f"median {1e3 * float(np.median(latencies)):.1f} ms, max {1e3 * max(latencies):.1f} ms"
    )
    w1, w2 = t1.arm_windows, t2.arm_windows
    wait_until(lambda: t1.arm_windows > w1 + 5 and t2.arm_windows > w2 + 5, 5, "frames")
    t1.close_threadsafe()
    t2.close_threadsafe()


def test_controller_switch_mid_run_regenerates_the_gain_panel(lab):
    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    s.run_until(0.3)
    t_switch = s.sim.t
    tab.set("Controller", "Inverse dynamics · Computed torque (joint-space inverse dynamics)")
    wait_until(lambda: s.sim.controller.name == "computed_torque", 5, "the switch")
    assert s.sim.t >= t_switch  # the run went on: no restart
    wait_until(
        lambda: any(el["props"].get("label") == "ω [rad/s]" for el in list(tab.gui.values())),
        5,
        "the ω slider",
    )
    with pytest.raises(KeyError):
        tab.find("K_P [N·m/rad]", timeout=0.0)  # PD's panel is gone
    tab.set("ω [rad/s]", 7.0, "GuiSliderMessage")
    wait_until(lambda: s.sim.controller.params.omega == 7.0, 5, "ω")
    tab.close_threadsafe()


def test_divergence_is_reported_and_reset_recovers(lab):
    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    tab.set("control rate", "20 Hz")
    tab.set("K_P [N·m/rad]", 1000.0, "GuiSliderMessage")
    tab.set("K_D [N·m·s/rad]", 200.0, "GuiSliderMessage")
    # the three edits land before the run is sped up: one that arrives after the divergence
    # runs it again from t = 0 (again_if_over) and the message below would be gone
    wait_until(
        lambda: (
            s.snapshot()["scenario"]["control"].get("rate") == 20.0
            and s.snapshot()["scenario"]["controller"]["params"].get("K_P") == 1000.0
            and s.snapshot()["scenario"]["controller"]["params"].get("K_D") == 200.0
        ),
        10,
        "the gains and the rate",
    )
    tab.click("Speed", "max")
    wait_until(lambda: s.status == "diverged", 20, "the divergence")
    wait_until(lambda: any("The run stopped" in m for m in tab.markdown()), 5, "the alarm")
    assert "diverged" in s.message and "reset" in s.message.lower()
    tab.set("control rate", "physics rate")  # K_D T / M > 2 is unstable at 20 Hz
    tab.set("K_D [N·m·s/rad]", 20.0, "GuiSliderMessage")
    tab.click("Speed", "1×")
    # GUI callbacks run on viser's thread pool, in no fixed order: let the edits reach the
    # state before the reset rebuilds from it
    wait_until(
        lambda: (
            "rate" not in s.snapshot()["scenario"]["control"]
            and s.snapshot()["scenario"]["controller"]["params"].get("K_D") == 20.0
            and s.state["speed"] == "1×"
        ),
        5,
        "the milder settings",
    )
    tab.click("Run", "Reset")
    wait_until(lambda: s.status == "running" and s.sim.t > 0.2, 10, "a healthy run")
    wait_until(lambda: not any("The run stopped" in m for m in tab.markdown()), 5, "no alarm")
    assert any(v.session is s for v in server.views.values())  # the server lived on
    tab.close_threadsafe()


def test_share_link_reopens_the_same_state(lab):
    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    tab.set("m true [kg]", 1.5, "GuiSliderMessage")
    tab.set("K_P [N·m/rad]", 333.0, "GuiSliderMessage")
    wait_until(
        lambda: (
            s.snapshot()["scenario"]["payload"]["true"]["mass"] == 1.5
            and s.snapshot()["scenario"]["controller"]["params"].get("K_P") == 333.0
        ),
        5,
        "both edits in the state",
    )
    s.wait_edits()
    tab.click("Make a link")
    wait_until(lambda: "lab=" in str(tab.value("link")), 5, "the link")
    link = str(tab.value("link"))
    ws_url = urllib.parse.parse_qs(urllib.parse.urlsplit(link).query)["websocket"][0]
    path = "/" + ws_url.split("/", 3)[3]
    other = pool.connect(server.url, path)
    s2 = session_of(server, n + 1)
    st1, st2 = s.snapshot(), s2.snapshot()
    assert st2["scenario"] == st1["scenario"]
    assert st2["scenario"]["payload"]["true"]["mass"] == 1.5
    assert s2.sim.controller.params.K_P == 333.0
    tab.close_threadsafe()
    other.close_threadsafe()


def test_a_closed_tab_frees_its_session(lab):
    server, pool = lab
    gc.collect()
    base = rss_mb()
    n, c = server.opened, server.closed  # a tab another test left open is not counted here
    tabs = [pool.connect(server.url) for _ in range(3)]
    wait_until(lambda: server.opened >= n + 3, 10, "three sessions")
    refs = [weakref.ref(v.session) for v in list(server.views.values())[-3:]]
    sims = [weakref.ref(r().sim) for r in refs if r() is not None]
    # the lab process's one stepping thread runs them (app.lab.stepper), no thread of their own
    assert all(r() is not None and r()._stepper is server.stepper for r in refs)
    assert {r()._thread for r in refs} == {server.stepper.thread}
    time.sleep(0.5)
    peak = rss_mb()
    for t in tabs:
        t.close_threadsafe()
    wait_until(lambda: server.closed >= c + 3, 15, "three disconnects")
    wait_until(lambda: all(r() is None or r().view is None for r in refs), 10, "closed sessions")
    wait_until(lambda: len(server.stepper) <= len(server.views), 5, "the stepper to drop them")
    assert server.stepper.thread.is_alive()  # the other tabs go on
    # the server lets go of a closed tab on viser's threads, after the disconnect is counted
    # (a loaded machine showed the session still held at the first look): freed, not at once
    wait_until(
        lambda: gc.collect() >= 0 and all(r() is None for r in [*refs, *sims]),
        10,
        "a closed tab's session and simulation to be freed",
    )
    after = rss_mb()
    print(f"\nRSS: before {base:.1f} MB, 3 tabs open {peak:.1f} MB, after closing {after:.1f} MB")
    assert after - base < 0.5 * max(peak - base, 1.0) + 15.0


def test_a_full_collection_walks_only_what_came_after_the_lab_started():
    """A full collection of the cyclic GC holds the GIL, so every tab of the process waits for
    it: the lab freezes what is alive when it starts (app.lab.server.freeze_what_is_alive;
    measured: 58–103 ms a full collection with 4–12 UR5 tabs, 2–29 ms frozen), and unfreezes
    when it stops. What the tabs make is still collected: the test above frees a closed tab."""
    code = (
        "import gc, json; from app.lab.server import LabServer\n"
        "s = LabServer('127.0.0.1', 0)\n"
        "a = [gc.get_freeze_count(), len(gc.get_objects())]\n"
        "s.stop(); print(json.dumps(a + [gc.get_freeze_count()]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    frozen, walked, after_stop = json.loads(out.stdout.strip().splitlines()[-1])
    assert frozen > 50_000, frozen  # the modules, viser's server (about 129 000 here)
    assert walked < 0.1 * frozen, (walked, frozen)
    assert after_stop == 0


def test_live_rate_and_duration_edits_keep_the_run_going():
    """A lower control rate mid-run holds τ longer (ZOH); the run still ends at its duration."""
    sc = default_scenario_dict("planar2")
    sc["duration"] = 1.0
    s = LabSession({"scenario": sc, "speed": "max"})
    try:
        s.run_until(0.3)
        s.set_rate(100.0)
        s.wait_edits()
        assert s.sim.control_dt == pytest.approx(0.01) and s.sim.running
        s.set_duration(1.5)
        wait_until(lambda: s.finished, 20, "the end of the run")
        assert s.sim.t == pytest.approx(1.5, abs=0.006)
        dt = np.diff(s.sim.trace.t)
        assert dt.min() == pytest.approx(0.001) and dt[-20:].min() == pytest.approx(0.01)
    finally:
        s.close()


def test_the_drawn_arm_follows_the_plant_kinematics():
    """Pinocchio's visual model gives every catalog robot meshes; the display's forward
    kinematics puts the end effector where the controllers' model does; an update sends one
    orientation per joint and nothing when q has not changed."""
    from app.lab.scene3d import ArmView, arm_geometry
    from scenes.robots import ROBOTS, build_robot

    class FakeScene:
        def __init__(self) -> None:
            self.sent: list[Any] = []

        def _queue_scene_message(self, msg: Any) -> None:
            self.sent.append(msg)

        def __getattr__(self, name: str) -> Any:
            return lambda *a, **k: type("H", (), {"visible": True})()

    rng = np.random.default_rng(1)
    for name in ROBOTS:
        geom = arm_geometry(name)
        assert geom.visual and all(p.faces.shape[1] == 3 for p in geom.visual), name
        robot = build_robot(name)
        scene = FakeScene()
        arm = ArmView(scene, geom, "/arm")
        q = robot.q_home + rng.uniform(-0.5, 0.5, robot.nv)
        arm.update(q)
        assert len(scene.sent) == robot.nv
        np.testing.assert_allclose(arm.ee_position(), robot.truth.ee_pose(q)[0], atol=1e-12)
        arm.update(q.copy())
        assert len(scene.sent) == robot.nv  # unchanged: nothing sent
    tris = sum(p.faces.shape[0] for p in arm_geometry("ur5").visual)
    assert tris > 50_000  # the COLLADA meshes were read, not boxes


def test_a_preset_of_every_robot_is_drawn_and_plotted(lab):
    """One catalog preset per robot (rigid arms, the flexible-joint arm, the interaction
    scenes) opens in a tab: the arm is drawn at the plant's link angles, the plots update and
    no display error appears."""
    from app.lab.presets import presets
    from app.lab.view import link_angles

    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    view = max(server.views.items())[1]
    by_robot: dict[str, dict[str, Any]] = {}
    for sc in presets().values():
        by_robot.setdefault(sc["robot"], sc)
    assert {"planar2_flexible", "two_mass", "ur5_wall", "ur5", "panda"} <= set(by_robot)
    for robot, sc in by_robot.items():
        s.load_scenario_dict(sc)
        wait_until(lambda r=robot: s.sim.robot.spec.name == r and s.sim.t > 0.05, 20, robot)
        plots, windows = view.plot_updates, tab.arm_windows
        wait_until(lambda p=plots: view.plot_updates > p + 1, 10, f"{robot}: the plots")
        assert tab.arm_windows > windows, f"{robot}: the arm was not drawn"
        assert "display error" not in s.notice, f"{robot}: {s.notice}"
        q = link_angles(s.sim)
        assert q.shape == (s.sim.nv,), robot
        arm = view.arm_a
        assert arm is not None and arm.q is not None
        np.testing.assert_allclose(
            arm.ee_position(), s.sim.robot.truth.ee_pose(arm.q)[0], atol=1e-12
        )
        slides = arm.geom.prismatic[1:]
        prismatic = all(slides)  # the two-mass scene and the slider slide
        mixed = any(slides) and not prismatic  # the RP arm: a revolute and a prismatic joint
        err_unit = "m" if prismatic or s.sim.trace.error_space == "task" else "rad"
        err_unit = "rad or m" if mixed and s.sim.trace.error_space == "joint" else err_unit
        assert view.plots.units["error"] == err_unit, robot
        torque_unit = "N·m or N" if mixed else ("N" if prismatic else "N·m")
        assert view.plots.units["torque"] == torque_unit, robot
        # a law without a certificate (PID, force feedback ...) gets no V(t) plot
        assert ("V" in view.plots.handles) == bool(s.sim.controller.guarantee), robot
        menu = tab.gui[tab.find("Robot", "GuiDropdownMessage")]
        assert menu["value"] in menu["props"]["options"], (robot, menu["value"])
        if s.sim.robot.flexible:  # drawn at link = motor + spring angle, not the raw qpos
            qpos = s.sim.d.qpos
            m, k = list(s.sim.robot.motor_dofs), list(s.sim.robot.link_dofs)
            np.testing.assert_allclose(q, qpos[m] + qpos[k])
    tab.close_threadsafe()


def test_pause_step_run_and_the_speeds(lab):
    """Pause holds the time; Step advances exactly one control period per click; Run goes on;
    ¼×, 1×, 2× pace the simulated time against the wall clock, max outruns them."""
    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    s.run_until(0.2)
    tab.click("Run", "Pause")
    # paused, and the lab's thread has shown it: no control period is under way any more
    wait_until(lambda: s.status == "paused" and s._shown_status == "paused", 5, "the pause")
    t0 = s.sim.t
    time.sleep(0.3)
    assert s.sim.t == t0
    k0 = s.sim.k
    for i in range(3):
        tab.click("Run", "Step")
        wait_until(lambda i=i: s.sim.k == k0 + i + 1, 5, "one step")
    time.sleep(0.2)
    assert s.sim.k == k0 + 3 and s.status == "paused"
    tab.click("Run", "Run")
    wait_until(lambda: s.status == "running" and s.sim.t > t0 + 0.1, 5, "the run going on")
    rates: dict[str, list[float]] = {}
    ok = {"¼×": lambda r: 0.18 < r < 0.32, "2×": lambda r: 1.6 < r < 2.2, "max": lambda r: r > 2.5}
    for speed in ("¼×", "2×", "max"):
        tab.click("Speed", speed)
        wait_until(lambda sp=speed: s.state["speed"] == sp, 5, speed)
        time.sleep(0.3)
        # up to three 1.5 s windows: another test loading both cores can starve one window
        # (the lab then falls behind and says so in its RTF); a wrong pace misses all three
        for _ in range(3):
            w, t = time.perf_counter(), s.sim.t
            time.sleep(1.5)
            rates.setdefault(speed, []).append((s.sim.t - t) / (time.perf_counter() - w))
            if ok[speed](rates[speed][-1]):
                break
    print(f"\nsimulated s per wall s: {rates}")
    for speed, good in ok.items():
        assert good(rates[speed][-1]), rates
    tab.close_threadsafe()


def test_a_pasted_code_reopens_its_state(lab):
    """Share tab: a code from another tab, pasted and opened, restarts this tab in that state."""
    from app.lab.share import encode_state

    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    sc = default_scenario_dict("planar2")
    sc["controller"] = {"name": "computed_torque", "params": {"omega": 12.0}}
    sc["payload"]["true"]["mass"] = 0.7
    code = encode_state({"scenario": sc, "speed": "2×"})
    tab.set("paste a code", code)
    tab.click("Open the code")
    wait_until(lambda: s.sim.controller.name == "computed_torque", 10, "the code's state")
    assert s.sim.controller.params.omega == 12.0 and s.sim.robot.truth.payload.mass == 0.7
    assert s.state["speed"] == "2×"
    tab.set("paste a code", "ml1.broken")
    tab.click("Open the code")
    wait_until(lambda: any("⚠" in m for m in tab.markdown()), 5, "the error")
    assert s.sim.controller.name == "computed_torque"  # a bad code changes nothing
    tab.close_threadsafe()


def test_the_payload_is_drawn_at_the_flange_scaled_with_its_mass():
    from app.lab.scene3d import PayloadMarks, payload_radius

    class Scene:
        def __init__(self) -> None:
            self.spheres: dict[str, dict[str, Any]] = {}

        def add_icosphere(self, name: str, **kw: Any) -> None:
            self.spheres[name] = kw

        def remove_by_name(self, name: str) -> None:
            self.spheres.pop(name, None)

    scene = Scene()
    marks = PayloadMarks(scene, "/arm/j2/ee")
    marks.set("true", 2.0, (0.0, 0.0, 0.05))
    marks.set("believed", 0.25, (0.0, 0.0, 0.0))
    true, bel = (
        scene.spheres["/arm/j2/ee/payload_true"],
        scene.spheres["/arm/j2/ee/payload_believed"],
    )
    assert true["position"] == (0.0, 0.0, 0.05) and not true["wireframe"] and bel["wireframe"]
    assert true["radius"] == payload_radius(2.0) and bel["radius"] == payload_radius(0.25)
    assert payload_radius(8.0) - 0.02 == pytest.approx(2 * (payload_radius(1.0) - 0.02))
    marks.set("true", 0.0, (0.0, 0.0, 0.0))  # no payload: nothing drawn
    assert "/arm/j2/ee/payload_true" not in scene.spheres


def test_a_tab_that_has_taken_its_frames_is_not_backlogged(lab):
    """The frame skip (LabView.backlogged) reads viser's per-client buffer and its sender's
    cursor (viser 1.1.1 internals): both are there, and a tab whose client reads its frames
    is not skipped once it has settled (a paused run sends nothing new)."""
    server, pool = lab
    n0 = server.opened  # (not len(views): another test's tab closing meanwhile kept it equal)
    c = pool.connect(server.url, "/")
    wait_until(lambda: server.opened > n0, 20, "the tab")
    view = server.views[max(server.views)]  # the newest tab: this one
    assert view._buffer is not None and hasattr(view._buffer, "generator_cursors")
    view.session.pause()
    wait_until(lambda: not view.backlogged(), 60, "the paused tab's frames taken")
    assert view.skipped >= 0
    c.close_threadsafe()


def test_the_plots_slow_down_with_the_display_when_the_process_lowers_its_rate(lab):
    """A busy lab process lowers every tab's display rate together (app.lab.pace); the plots,
    the largest part of a frame, and the status line fall with it: at half the display rate,
    half the plots."""
    from app.lab.pace import DisplayGovernor
    from app.lab.tabs import PLOT_HZ, STATUS_HZ

    server, pool = lab
    n = server.opened
    tab = pool.connect(server.url)
    s = session_of(server, n)
    view = max(server.views.items())[1]
    wait_until(lambda: s.sim.t > 0.2, 20, "the run")
    s.display_hz = 20.0
    s.pace = DisplayGovernor(20.0)  # this tab's own: the process's would change it meanwhile
    s.pace.hz = 5.0  # a quarter of the rate: frames at 5 Hz, plots at PLOT_HZ / 4
    time.sleep(0.6)  # (the next frame comes at the new rate)
    shown = []
    status = view._status
    view._status = lambda s_: (shown.append(1), status(s_))[1]  # type: ignore[method-assign]
    p0, f0, t0 = view.plot_updates, s.frames, time.perf_counter()
    time.sleep(4.0)
    wall = time.perf_counter() - t0
    plots, frames = (view.plot_updates - p0) / wall, (s.frames - f0) / wall
    lines = len(shown) / wall
    assert frames <= 5.0 * 1.1 and plots > 0.0 and lines > 0.0, (frames, plots, lines)
    assert plots <= PLOT_HZ / 4 * 1.3 + 0.25, f"plots {plots:.2f}/s, frames {frames:.2f}/s"
    assert lines <= STATUS_HZ / 4 * 1.3 + 0.25, f"status {lines:.2f}/s, frames {frames:.2f}/s"
    tab.close_threadsafe()


def test_the_arm_s_joint_rotations_at_once_are_pinocchio_s():
    """ArmView sends every joint frame's rotation computed at once from q (JointRotations):
    for every catalog robot's drawn model they are Pinocchio's joint placements at random
    configurations, and a model whose joints are not all one-dof is left to Pinocchio."""
    import pinocchio as pin

    from app.lab.scene3d import JointRotations, arm_geometry
    from scenes.robots import robot_names

    rng = np.random.default_rng(11)
    for name in robot_names():
        model = arm_geometry(name).model
        rot = JointRotations.of(model)
        assert rot is not None, name
        data = model.createData()
        for _ in range(20):
            q = rng.uniform(-3.0, 3.0, model.nq)
            pin.forwardKinematics(model, data, q)
            for i, wxyz in enumerate(rot(q), start=1):
                assert abs(np.linalg.norm(wxyz) - 1.0) < 1e-12
                np.testing.assert_allclose(
                    pin.Quaternion(*wxyz).matrix(), data.liMi[i].rotation, atol=1e-12, err_msg=name
                )
    ball = pin.Model()
    ball.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    assert JointRotations.of(ball) is None
