"""The lab server: one viser server, one :class:`LabView` + :class:`LabSession` per browser tab.

``serve(host, port)`` is what ``motionlab serve`` runs. Each tab gets its own simulation, GUI
and scene (viser's per-client API); a closed tab's session is closed and dropped. A tab opened
from a share link (``?websocket=ws://host:port/?lab=CODE``) starts in the state of the code.

To embed the lab in another page (the lesson pages of a later FastAPI front), put viser's page
in an iframe: ``<iframe src="http://host:port/?websocket=ws://host:port/?lab=CODE">``; the lab
needs nothing else from the embedding server.
"""

from __future__ import annotations

import ctypes
import dataclasses
import gc
import signal
import threading
import warnings
from typing import Any

import viser

from app.lab import session as session_mod
from app.lab.classroom import ClassroomHooks
from app.lab.embed import embed_from_path
from app.lab.pace import DisplayGovernor
from app.lab.scene3d import arm_geometry
from app.lab.session import LabSession
from app.lab.share import ShareCodeError, code_from_request_path, decode_state
from app.lab.stepper import Stepper
from app.lab.view import LabView

# A tab that closes mid-frame: the rest of that frame goes nowhere, which is fine.
warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection")


def release_memory() -> None:
    """Collect the closed session's reference cycles and hand freed heap back to the system.

    Each session thread allocates from its own glibc arena; without ``malloc_trim`` the freed
    memory of a closed tab stays in the process (measured: 10 UR5 tabs, +100 MB, only −6 MB
    after closing; with the trim the RSS went back below the baseline).
    """
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: nothing to trim
        pass


IDLE_TRIM_SECONDS = 1.0  # after the last tab closed: collect and trim once more
M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter (malloc.h)
MMAP_THRESHOLD = 128 * 1024


def large_blocks_from_mmap() -> None:
    """Serve every block of 128 KiB or more by its own ``mmap``, so that freeing it returns it.

    glibc raises its mmap threshold each time a mapped block is freed (up to 32 MiB). After the
    first closed tab, a session's traces (e.g. UR5, 20 s at 1 kHz: 20001 × 6 doubles, about
    1 MB a column) come from the heap instead, and what a closed tab freed stays as holes that
    neither ``free`` nor ``malloc_trim`` gives back. Measured here: 100 bare UR5 simulations
    built and dropped grew the RSS 271 → 362 MB; with the threshold fixed at 128 KiB, 199 →
    208 MB (and a worker's RSS no longer climbs ~75 kB a tab: tests/test_cluster.py churn).
    Setting it also turns glibc's adjustment off; a no-op where the C library is not glibc.
    """
    try:
        ctypes.CDLL("libc.so.6").mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    except (OSError, AttributeError):
        pass


def freeze_what_is_alive() -> None:
    """Leave the objects alive now (the modules, viser's server, the caches built so far) out
    of the cyclic collector's full collections: collected once, then frozen (``gc.freeze``).

    A full collection holds the GIL, so every tab of the process stops for it: physics,
    frames and edits. Measured in a lab process on this machine (2026-12-18): about 129 000
    objects are tracked before the first tab; a full collection took 61–69 ms with 4 UR5 tabs
    and 58–103 ms with 12 (the one that came by itself in 40 s: 85 and 104 ms); with these
    frozen, 2–3 and 6–29 ms (by itself: 14 ms with 12 tabs). The collection at each closed
    tab (:func:`release_memory`) gets as cheap. What a tab creates later is collected as
    before; :meth:`LabServer.stop` unfreezes.
    """
    gc.collect()
    gc.freeze()


class LabServer:
    """A running lab: ``url``, ``views`` (client id → LabView), ``stop()``."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8000,
        *,
        verbose: bool = False,
        submit_url: str = "",
    ):
        large_blocks_from_mmap()  # the process hosts tabs that come and go: return their traces
        self.viser = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.submit_url = submit_url  # the classroom's POST /api/lab/submit (app.web)
        self.host = host
        self.port = self.viser.get_port()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        self.url = f"http://{shown}:{self.port}"
        self.views: dict[int, LabView] = {}
        self._lock = threading.Lock()
        self.opened = self.closed = 0
        # one display rate for every tab, lowered together when the physics falls behind
        self.governor = DisplayGovernor(session_mod.DISPLAY_HZ).start(self.tab_lags)
        self.stepper = Stepper()  # one thread steps every tab (app.lab.stepper says why)
        self.viser.on_client_connect(self._connect)
        self.viser.on_client_disconnect(self._disconnect)
        freeze_what_is_alive()  # full collections stop every tab: they skip what lives on

    def _request(self, client: Any) -> tuple[str, str]:
        """(path, host) of the tab's websocket request: the path carries ?lab=CODE, the Host
        header the address the student used (for share links that work on their network).
        (viser internals, pinned version 1.1.1; tests/test_lab_sessions.py checks this.)"""
        conns = getattr(self.viser._websock_server, "_live_connections", {})
        req = getattr(conns.get(client.client_id), "request", None)
        path = str(getattr(req, "path", "") or "")
        headers = getattr(req, "headers", None)
        host = str(headers.get("Host", "")) if headers is not None else ""
        return path, host

    def _connect(self, client: Any) -> None:
        state, problem, room = None, "", None
        path, host = self._request(client)
        code = code_from_request_path(path)
        if code:
            try:
                state = decode_state(code)
                room = state.pop("classroom", None)  # never shown, never in a share code
                LabSession._validated(state)
            except (ShareCodeError, ValueError) as ex:
                state, problem = None, f"the link's code could not be opened: {ex}"
        embed = embed_from_path(path)  # a lesson's or an assignment's frame (app.lab.embed)
        submits = bool(self.submit_url and isinstance(room, dict) and room.get("ticket"))
        if embed is not None and submits:  # room for the Submit button under Run
            embed = dataclasses.replace(embed, reserve=40)
        view = LabView(
            client,
            state,
            f"http://{host}" if host else self.url,
            embed,
            stepper=self.stepper,
            pace=self.governor,
        )
        if problem:
            view._err(problem)
        view.classroom = ClassroomHooks(
            view, room if isinstance(room, dict) else None, self.submit_url
        )
        with self._lock:
            self.views[client.client_id] = view
            self.opened += 1

    def _disconnect(self, client: Any) -> None:
        with self._lock:
            view = self.views.pop(client.client_id, None)
            self.closed += 1
        if view is not None:
            view.closed = True  # no more frames for a closed tab
            view.session.close()
            view.session = None  # type: ignore[assignment]
            del view
            release_memory()
        if not self.views:
            # what viser and the websocket free after the last tab's close (its message buffer,
            # its connection) comes back too once the process is idle: measured, a worker whose
            # last tab had closed still held 10–17 MB more for seconds, now and then
            timer = threading.Timer(IDLE_TRIM_SECONDS, self._trim_if_idle)
            timer.daemon = True
            timer.start()

    def _trim_if_idle(self) -> None:
        with self._lock:
            idle = not self.views
        if idle:
            release_memory()

    def tab_lags(self) -> list[float]:
        """How far behind its pace each running tab is (:func:`app.lab.session.pace_lags`):
        what the display governor reads every second."""
        return session_mod.pace_lags(self.sessions())

    def sessions(self) -> list[LabSession]:
        with self._lock:
            return [v.session for v in self.views.values()]

    def broadcast_state(self, state: dict[str, Any], note: str = "") -> int:
        """ "Follow me": open ``state`` (a share-code state) in every open tab; returns how many.
        Validated once first (a bad state raises and changes nothing)."""
        st = {k: v for k, v in state.items() if k != "classroom"}
        LabSession._validated(st)
        arm_geometry(str(st["scenario"]["robot"]))  # loaded once here, not by every tab at once
        title = st["scenario"].get("title") or st["scenario"].get("name", "")
        with self._lock:
            views = list(self.views.values())
        n = 0
        for view in views:
            session = view.session
            if view.closed or session is None:
                continue
            text = note or f"your instructor opened: {title}"
            view.announce(text, title)  # first: the rebuild holds the tab's messages meanwhile
            session.load_state(st)
            session.notice = text
            session.waiting = session.paused = False  # it runs on arrival
            n += 1
        return n

    def classroom_students(self) -> list[int]:
        """The student ids of the open tabs that the classroom front opened for a student."""
        with self._lock:
            hooks = [getattr(v, "classroom", None) for v in self.views.values()]
        return sorted({h.student for h in hooks if h is not None and h.student is not None})

    def stop(self) -> None:
        self.governor.stop()
        self.stepper.stop()
        for view in list(self.views.values()):
            view.session.close()
        self.views.clear()
        self.viser.stop()
        gc.unfreeze()  # what was frozen may be collected again (e.g. a test's other objects)


def serve(host: str = "127.0.0.1", port: int = 8000, workers: int | None = None) -> int:
    """Run the lab until Ctrl-C. ``workers`` > 1 is not supported yet (one process)."""
    if workers not in (None, 1):
        raise ValueError(
            f"--workers {workers}: this version runs the lab in one process (--workers 1); "
            "for more students start several `motionlab serve --port P` processes"
        )
    lab = LabServer(host, port)
    print(f"motionlab lab: open {lab.url}/ in a browser (Ctrl-C to stop)", flush=True)
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())  # a service manager's stop
    try:
        while not stop.wait(1.0):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        lab.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m app.lab.server [--host H] [--port P]`` (the benchmark starts it this way)."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m app.lab.server")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    args = p.parse_args(argv)
    return serve(args.host, args.port)


if __name__ == "__main__":
    raise SystemExit(main())
