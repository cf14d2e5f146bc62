"""The lab process's one stepping thread (app.lab.stepper): every tab advances on it, a tab at
max speed does not hold a tab at 1× back, a Pause or an edit is taken at once, a tab's fault
stays in that tab, and a closed tab leaves the others running."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from app.lab.pace import BEHIND_S, DisplayGovernor
from app.lab.presets import default_scenario_dict
from app.lab.session import LabSession, pace_lags
from app.lab.stepper import Stepper
from app.lab.wsclient import wait_until


def _session(speed: str, duration: float = 60.0) -> LabSession:
    sc = default_scenario_dict("planar2")
    sc["duration"] = duration
    return LabSession({"scenario": sc, "speed": speed}, start=False)


def _slowed(s: LabSession, extra: float) -> Callable[[float, float], bool]:
    """``s._run_to`` with each control step ``extra`` seconds longer: the session's own loop
    takes one step at a time (a target half a period ahead), after a sleep. The sleep and its
    step are one slowed step: the step is taken even when the sleep ran past the pass's end
    (with the pass's limit a late wake-up under load lost the step, and the tab its pace)."""
    run_to = s._run_to

    def slowed(target: float, limit: float) -> bool:
        while s.sim.t < target - 1e-9 and time.perf_counter() < limit:
            time.sleep(extra)
            if run_to(min(target, s.sim.t + 0.5 * s.sim.control_dt), math.inf):
                return True
        return False

    return slowed


def test_tabs_on_one_thread_keep_their_pace_beside_a_tab_at_max_speed():
    stepper = Stepper()
    # the max-speed tab's run is long enough not to end during the test: at 30 sim-s a second
    # (a quiet machine) a 60 s run ended before the check that it goes on after b's fault
    fast, a, b = _session("max", duration=3600.0), _session("1×"), _session("1×")
    try:
        for s in (fast, a, b):
            s.start(stepper)
            assert s._thread is stepper.thread
        # the pace from when the 1x tabs run (a clean-clone run measured from before a's first
        # step and read 1.67 s in 2.0 s: its start, not its pace)
        wait_until(lambda: a.sim.t > 0.0 and b.sim.t > 0.0, 10, "the 1x tabs' first steps")
        # 1×: real time (the stepper's slices give the fast tab the rest of the thread). Up to
        # three windows of 2 s: a window in which the machine stalled this process (a clean-
        # clone run beside a Chromium test read 0.69: a stall of more than 0.25 s is given up,
        # not caught up) says nothing about the slices; a stepper that starves its 1x tabs
        # fails all three
        seen = []
        for _ in range(3):
            t0 = time.perf_counter()
            a0, b0 = a.sim.t, b.sim.t
            time.sleep(2.0)
            wall = time.perf_counter() - t0
            rates = [(s.sim.t - s0) / wall for s, s0 in ((a, a0), (b, b0))]
            seen.append(rates)
            if all(0.9 < r < 1.1 for r in rates):
                break
        else:
            raise AssertionError(f"the 1x tabs' pace in three windows: {seen}")
        # and the max-speed tab is not held to 1× (it runs ahead: 5-10× on a quiet machine, and
        # 1.26-1.74× with six CPU hogs beside it, which left the process a quarter of a core)
        assert fast.sim.t > 1.1 * a.sim.t
        assert a.frames > 20 and fast.frames > 20  # each shows its frames
        # a Pause holds at once; an edit is applied though nothing else wakes the tab
        a.pause()
        wait_until(lambda: a.status == "paused", 2, "the pause")
        with a._tick_lock:  # the pass under way when the Pause came ends with its step (a run
            t_paused = a.sim.t  # read t between that step's start and end: 0.5 ms apart)
        a.set_param("a", "K_P", 321.0)
        wait_until(lambda: a.sim.controller.params.K_P == 321.0, 2, "the edit")
        time.sleep(0.3)
        assert a.sim.t == t_paused

        # a tab that fails says so and stops; the others go on
        def boom(slice_end=None):  # type: ignore[no-untyped-def]
            raise RuntimeError("a bug in a pass")

        b._tick = boom  # type: ignore[method-assign]
        b._wake.set()
        wait_until(lambda: "a bug in a pass" in b.notice, 2, "the fault in its notice")
        assert b.paused
        fast_t = fast.sim.t
        wait_until(lambda: fast.sim.t > fast_t + 0.5, 5, "the other tab going on")
        # a closed tab leaves the thread and the others running
        fast.close()
        assert fast not in stepper._sessions and len(stepper) == 2
        a.resume()
        t1 = a.sim.t
        wait_until(lambda: a.sim.t > t1 + 0.3, 5, "the resumed tab")
        assert stepper.thread.is_alive()
    finally:
        for s in (fast, a, b):
            s.close()
        stepper.stop()
    assert not stepper.thread.is_alive()


def test_a_tab_at_max_speed_gets_only_what_the_tabs_with_a_pace_leave():
    """A tab at ¼× whose control steps need about 70 % of the thread (a 2.6 ms sleep in each
    of its 250 steps a second) beside a tab at max speed: it keeps the pace it keeps alone, and
    the max-speed tab still runs. With equal 4 ms slices in turn (before) the two shared the
    thread about evenly and the paced tab fell to 0.81-0.87 of its pace (1.00 alone).

    Measured in pairs of 2 s windows, the max-speed tab paused, then running: with six CPU
    hogs beside this process the paced tab alone keeps 0.93-1.02 of its pace (the sleeps wake
    late), so "as alone" is the claim, and a pair counts if the paced tab kept 0.95 of its pace
    or within 0.05 of what it kept alone just before."""
    stepper = Stepper()
    fast, a = _session("max"), _session("¼×")
    try:
        a._run_to = _slowed(a, 0.0026)  # type: ignore[method-assign]
        for s in (fast, a):
            s.start(stepper)
        wait_until(lambda: a.sim.t > 0.0 and fast.sim.t > 0.0, 10, "both tabs' first steps")

        def window() -> tuple[float, float]:
            t0, f0, a0 = time.perf_counter(), fast.sim.t, a.sim.t
            time.sleep(2.0)
            wall = time.perf_counter() - t0
            return round((a.sim.t - a0) / (0.25 * wall), 3), round(fast.sim.t - f0, 3)

        seen = []
        for _ in range(3):
            fast.pause()
            alone, _ = window()
            fast.resume()
            beside, ran = window()
            seen.append((alone, beside, ran))
            if beside > 0.95 or beside >= alone - 0.05:
                break
        else:
            raise AssertionError(
                f"(the paced tab's pace alone, beside the max tab, the max tab's advance): {seen}"
            )
        assert ran > 0.05, seen  # the max-speed tab ran in what was left
    finally:
        for s in (fast, a):
            s.close()
        stepper.stop()


def test_a_tab_that_rebuilds_does_not_hold_the_others():
    """A rebuild (another robot, a preset, a follow-me to every tab) runs its pass off the
    stepping thread: a tab at 1× keeps its pace meanwhile."""
    stepper = Stepper()
    a, b = _session("1×"), _session("1×")
    try:
        for s in (a, b):
            s.start(stepper)
        wait_until(lambda: a.sim.t > 0.3 and b.sim.t > 0.3, 5, "both running")
        done = []

        def slow_rebuild() -> None:  # the GUI and the scene built again, slowly
            time.sleep(0.8)
            done.append(time.perf_counter())

        b._show_rebuilt = slow_rebuild  # type: ignore[method-assign]
        t0, a0 = time.perf_counter(), a.sim.t
        b.reset()
        wait_until(lambda: bool(done), 5, "the rebuild")
        ran = a.sim.t - a0
        wall = done[0] - t0
        assert wall >= 0.8 and ran > 0.75 * wall, (ran, wall)  # a went on at its pace
        wait_until(lambda: b.sim.t > 0.2, 5, "the rebuilt tab running again on the stepper")
        assert not b._busy and b._thread is stepper.thread
    finally:
        for s in (a, b):
            s.close()
        stepper.stop()


# 6 planar2 tabs at 1× need 0.43 of a core here (70 µs a control step); at ¼× four need 0.05, so
# they keep their pace on a 2-core machine with eight CPU hogs beside them (3 tabs at 1× did not)
TABS, SPEED = 4, "¼×"


def test_tabs_that_keep_their_pace_keep_the_display_rate_and_a_slow_one_lowers_it():
    """The display governor reads how far behind their pace the tabs are (pace_lags). Tabs on
    the stepper that keep real time read as keeping it, every second, and the rate stays; a tab
    whose control steps take longer than their period reads as behind, and the rate falls.
    (Read as a real-time factor over half a second, as before, tabs that kept real time read
    0.88–0.95 now and then, and each such reading lowered every tab's rate.)"""
    stepper = Stepper()
    tabs = [_session(SPEED) for _ in range(TABS)]
    gov = DisplayGovernor(30.0)
    try:
        for s in tabs:
            s.start(stepper)
        # a tab counts once it has run 1.5 s
        wait_until(lambda: len(pace_lags(tabs)) == TABS, 10, "every tab counted")
        # tries of 4 s. A try counts only if every tab really kept its pace through it, as this
        # test measures it (sim time against the wall clock: at least 0.99 over the try, and at
        # each half second never behind the try's start by more than BEHIND_S less a frame): on
        # a loaded 2-core machine the process can lack the CPU for its tabs for many seconds (a
        # clean-clone run beside a Chromium test: six tabs 0.26-0.31 s behind for 12 s; the
        # process got 0.29 of a core here with six CPU hogs beside it, six tabs needed 0.43), or
        # for a moment (another clean-clone run: 0.14 s behind in the try's first second, caught
        # up by its end), and then the tabs are behind and reading them so is right. In a try
        # that counts, a reading that calls them behind, or a governor that lowers it, fails.
        seen = []
        for _ in range(6):
            gov = DisplayGovernor(30.0)
            lags_seen, own = [], []
            w0, t0 = time.perf_counter(), [s.sim.t for s in tabs]
            for _ in range(8):
                time.sleep(0.5)
                lags = pace_lags(tabs)
                now = time.perf_counter()
                own.append(
                    max(
                        (0.25 * (now - w0) - (s.sim.t - a)) / 0.25
                        for s, a in zip(tabs, t0, strict=True)
                    )
                )
                assert len(lags) == TABS
                gov.decide(lags, idle_cores=1.0)
                lags_seen.append(round(max(lags), 3))
            wall = time.perf_counter() - w0
            pace = min((s.sim.t - a) / (0.25 * wall) for s, a in zip(tabs, t0, strict=True))
            seen.append((round(pace, 3), round(max(own), 3), lags_seen))
            if pace >= 0.99 and max(own) <= BEHIND_S - 1.0 / 30.0:
                assert max(lags_seen) <= BEHIND_S and gov.hz == 30.0, seen
                break
        else:
            raise AssertionError(
                f"in none of six tries of 4 s did the tabs keep their pace (the process lacked "
                f"the CPU for {TABS} tabs): (slowest pace, most behind as measured here, "
                f"largest lag read each half second): {seen}"
            )
        slow = tabs[0]
        # a control period (1 ms of sim, 4 ms of real time at ¼×) in 8 ms
        slow._run_to = _slowed(slow, 0.008)  # type: ignore[method-assign]
        time.sleep(1.2)
        lags = pace_lags(tabs)
        gov.decide(lags, idle_cores=1.0)
        assert gov.behind == 1 and lags[0] > BEHIND_S, lags
        assert gov.hz < 30.0
        assert all(lag < BEHIND_S for lag in lags[1:]), lags  # the others keep their pace
    finally:
        for s in tabs:
            s.close()
        stepper.stop()
