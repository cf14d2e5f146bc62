"""The front's lab routes: viser's page and a websocket relay to the lab workers.

:func:`mount_relay` adds to a FastAPI/Starlette app:

* ``GET /lab/`` — viser's client page (one self-contained file shipped with viser) with a
  small script in front of it: it gives the tab a *seat* (kept in the page address, so a reload
  keeps it), points viser's websocket at this same address (``/lab/?seat=…&lab=CODE``) and
  reports when the tab is hidden or shown (``POST /lab/visibility``: a hidden tab's run is held
  and costs no CPU; a report the worker cannot place yet — ``{"found": false}`` while the tab's
  session is being built, or no answer from a busy worker — is sent again each second while
  the page stays so, up to ``REPORT_TRIES`` times);
* ``WS /lab/`` — the relay: the pool places the seat on a worker, the relay opens the
  worker's viser websocket (with the browser's Host, so share links point at the front) and
  copies frames both ways. Only viser's own messages go to the worker: binary msgpack maps of
  at most ``MAX_MESSAGE`` bytes whose ``type`` is one of viser's message types; anything else
  closes that tab's connection (1008) with a message saying what was wrong, and nothing else
  is touched. When the worker dies (its connection breaks without a close frame), the tab is
  closed with 1012 and :data:`RESTART_REASON`; viser's page shows "reconnecting" and connects
  again within a second, and the pool places it on a live worker in its last configuration.
  When a live worker ends one tab's connection itself (viser closes with 1011 when it cannot
  handle a message), the tab hears exactly that, with the worker's code, not of a restart;
* ``GET /cluster/status`` — workers, their load and restarts, the front's own CPU: for the
  cluster token (header ``X-Motionlab-Token``) or, on the classroom front, a signed-in
  instructor (``may_read_status``); anybody else gets 401;
* ``POST /cluster/register`` — a remote worker's heartbeat (:mod:`app.cluster.remote`).

Lab links are relative (``/lab/?lab=CODE``): they work at whatever address the browser used.
"""

from __future__ import annotations

import asyncio
import gzip
import hmac
import re
import urllib.parse
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import msgspec
import viser
import websockets
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response
from starlette.websockets import WebSocket, WebSocketDisconnect

from app.cluster.pool import LabWorkerPool, PoolError
from app.cluster.remote import TOKEN_HEADER
from app.nesting import loads_json
from app.web.render import render

PREFIX = "/lab"
MAX_MESSAGE = 1 << 20  # bytes from a browser: viser's own are under a few kB
ATTACH_WAIT = 15.0  # s a connecting tab waits for a worker to be up (during a restart)
SEAT_RE = re.compile(r"^[A-Za-z0-9._-]{1,80}$")
EMBED_RE = re.compile(r"^(\d{1,5}x\d{1,5}|1)$")
CLOSE_RESTART = 1012  # "service restart": viser's page reconnects
CLOSE_POLICY = 1008
CLOSE_TRY_AGAIN = 1013
RESTART_REASON = "the lab worker restarted: reconnecting with your last configuration"
WORKER_CLOSED_REASON = (
    "the lab worker closed this tab's connection (code {code}{why}); it did not restart: "
    "reconnecting with your last configuration"
)

REPORT_TRIES = 120  # a visibility report is sent again each second at most so many times

PAGE_SCRIPT = """<script>
(function () {
  var REPORT_TRIES = @TRIES@;
  var loc = window.location, page = new URLSearchParams(loc.search);
  var ws = page.get("websocket") || "";
  var inner = new URLSearchParams(ws.indexOf("?") >= 0 ? ws.slice(ws.indexOf("?") + 1) : "");
  function pick(k) { return page.get(k) || inner.get(k) || ""; }
  var seat = pick("seat");
  if (!/^[A-Za-z0-9._-]{1,80}$/.test(seat)) {
    var a = new Uint8Array(8);
    crypto.getRandomValues(a);
    seat = Array.from(a, function (b) { return ("0" + b.toString(16)).slice(-2); }).join("");
  }
  var dir = loc.pathname.replace(/\\/?$/, "/");
  var q = new URLSearchParams();
  q.set("seat", seat);
  var lab = pick("lab");
  if (lab) q.set("lab", lab);
  var embed = pick("embed");  // a lesson's frame: its size (app/lab/embed.py)
  if (/^[0-9]{1,5}x[0-9]{1,5}$|^1$/.test(embed)) q.set("embed", embed);
  var out = new URLSearchParams(q);
  out.set("websocket", (loc.protocol === "https:" ? "wss://" : "ws://") + loc.host + dir + "?" + q);
  history.replaceState(null, "", dir + "?" + out);
  // hidden or shown: the worker holds or resumes the run. Until the tab's session exists (its
  // worker may take seconds to build it) the answer is {"found": false}, and a busy worker
  // may not answer at all (503): asked again each second while the page stays as it was,
  // so a tab hidden early is held all the same
  function report(tries) {
    var hidden = document.hidden;
    var body = JSON.stringify({ seat: seat, hidden: hidden });
    if (!window.fetch) {
      if (navigator.sendBeacon) navigator.sendBeacon(dir + "visibility", body);
      return;
    }
    function again() {
      if (tries < REPORT_TRIES && document.hidden === hidden)
        setTimeout(function () { if (document.hidden === hidden) report(tries + 1); }, 1000);
    }
    fetch(dir + "visibility", { method: "POST", body: body, keepalive: true })
      .then(function (r) { return r.json(); })
      .then(function (d) { if (!(d && d.found === true)) again(); })
      .catch(again);
  }
  document.addEventListener("visibilitychange", function () { report(0); });
  if (document.hidden) report(0);  // opened in a background tab
})();
</script>""".replace("@TRIES@", str(REPORT_TRIES))


FULL_RETRY = 30  # s: a full lab's page tries again this often


def full_page(why: str) -> str:
    """The page a tab gets instead of the lab when the lab is full (:meth:`LabWorkerPool.full`):
    the template ``lab_full.html`` of the web pages (autoescaped: ``why`` may quote a name)."""
    return render("lab_full.html", why=why[:1].upper() + why[1:], retry=FULL_RETRY)


class HostileMessage(ValueError):  # noqa: N818 (a message, not an error of ours)
    """A browser sent what viser's page never sends."""


@cache
def viser_message_types() -> frozenset[str]:
    """The ``type`` names of viser's messages (what its page can send, and more)."""
    from viser._messages import Message

    return frozenset(Message._subclass_from_type_string())


@cache
def page_bytes() -> tuple[bytes, bytes]:
    """viser's client page with the seat/visibility script; (plain, gzip)."""
    html = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    patched = html.replace("<head>", "<head>" + PAGE_SCRIPT, 1).encode()
    return patched, gzip.compress(patched, 6)


def check_message(data: bytes | None) -> bytes:
    """A browser's message as viser's page sends it (binary msgpack map with a 'type'), or
    :class:`HostileMessage` saying what was expected."""
    if data is None:
        raise HostileMessage("the lab accepts only viser's binary messages, got a text frame")
    if len(data) > MAX_MESSAGE:
        raise HostileMessage(f"a message of {len(data)} bytes; at most {MAX_MESSAGE} are accepted")
    try:
        msg = msgspec.msgpack.decode(data)
    except msgspec.DecodeError:
        raise HostileMessage("a message that is not msgpack (viser's wire format)") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise HostileMessage("a msgpack message without a 'type' (viser's messages are typed maps)")
    if msg["type"] not in viser_message_types():
        raise HostileMessage(
            f"a message of unknown type {msg['type'][:40]!r}; viser's page sends only viser's "
            "message types"
        )
    return data


def worker_path(seat: str, code: str, restore: str, embed: str = "") -> str:
    params = {"seat": seat}
    if restore:
        params.update(lab=restore, restored="1")
    elif code:
        params["lab"] = code
    if EMBED_RE.match(embed):  # the embedded layout, for a lesson's frame (app.lab.embed)
        params["embed"] = embed
    return "/?" + urllib.parse.urlencode(params)


class Relay:
    """The lab routes of one front, bound to its pool (see the module docstring)."""

    def __init__(
        self, pool: LabWorkerPool, may_read_status: Callable[[Request], bool] | None = None
    ) -> None:
        self.pool = pool
        self.may_read_status = may_read_status  # e.g. "a signed-in instructor" (sync: a thread)
        self.open = 0  # relayed connections now
        self.total = 0
        self.rejected = 0  # hostile messages

    async def page(self, request: Request) -> Response:
        why = self.pool.full(request.query_params.get("seat", ""))
        if why:
            self.pool.refused += 1
            return HTMLResponse(full_page(why), 503, headers={"Retry-After": str(FULL_RETRY)})
        plain, packed = page_bytes()
        gz = "gzip" in request.headers.get("accept-encoding", "")
        headers = {"Cache-Control": "no-cache"}
        if gz:
            headers["Content-Encoding"] = "gzip"
        return Response(packed if gz else plain, media_type="text/html", headers=headers)

    async def visibility(self, request: Request) -> Response:
        body = await _bounded_body(request, 1000)
        if body is None:
            return JSONResponse({"error": "a visibility report is at most 1000 bytes"}, 413)
        try:
            d = loads_json(body, "a visibility report")
            seat, hidden = d["seat"], d["hidden"]
            if not (isinstance(seat, str) and SEAT_RE.match(seat) and isinstance(hidden, bool)):
                raise ValueError
        except (ValueError, KeyError, TypeError):
            return JSONResponse({"error": 'expected {"seat": "...", "hidden": true|false}'}, 400)
        try:
            found = await run_in_threadpool(self.pool.set_hidden, seat, hidden)
        except (OSError, PoolError) as ex:
            return JSONResponse({"error": f"the lab worker did not answer: {ex}"}, 503)
        return JSONResponse({"found": found})

    async def status(self, request: Request) -> Response:
        token = request.headers.get(TOKEN_HEADER, "")
        allowed = bool(self.pool.token) and hmac.compare_digest(
            token.encode(), self.pool.token.encode()
        )
        if not allowed and self.may_read_status is not None:
            allowed = await run_in_threadpool(self.may_read_status, request)
        if not allowed:
            return JSONResponse(
                {
                    "error": "the cluster status is for the instructor (sign in) or for the "
                    f"cluster token in the {TOKEN_HEADER} header (MOTIONLAB_CLUSTER_TOKEN)"
                },
                401,
            )
        st = self.pool.status()
        st["relay"] = {"open": self.open, "total": self.total, "rejected": self.rejected}
        return JSONResponse(st)

    async def register(self, request: Request) -> Response:
        want = self.pool.token
        if not want:
            return JSONResponse(
                {
                    "error": "this front accepts no remote workers: start it with "
                    "MOTIONLAB_CLUSTER_TOKEN set (the same secret on every worker)"
                },
                403,
            )
        if not hmac.compare_digest(request.headers.get(TOKEN_HEADER, "").encode(), want.encode()):
            return JSONResponse({"error": f"wrong or missing {TOKEN_HEADER}"}, 403)
        body = await _bounded_body(request, 4000)
        if body is None:
            return JSONResponse({"error": "a registration is at most 4000 bytes"}, 413)
        try:
            d = loads_json(body, "a worker's registration")
            new = self.pool.register_remote(str(d["name"]), d["lab_url"], d["control_url"])
        except (ValueError, KeyError, TypeError) as ex:
            return JSONResponse({"error": f"expected name, lab_url, control_url: {ex}"}, 400)
        return JSONResponse({"registered": new})

    async def socket(self, ws: WebSocket) -> None:
        protos = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")]
        if not protos:
            await ws.close(CLOSE_POLICY, "expected viser's websocket subprotocol viser-v…")
            return
        q = ws.query_params
        seat = q.get("seat", "")
        if not SEAT_RE.match(seat):
            seat = self.pool.new_seat_id()
        elif self.pool.seat_in_use(seat):  # the same page open twice: two seats
            seat = f"{seat[:60]}-{self.pool.new_seat_id()[:6]}"
        why = self.pool.full(seat)
        if why:  # a page opened before the lab filled up (a new one is told at GET /lab/)
            self.pool.refused += 1
            await ws.accept(subprotocol=protos[0])  # so that the reason reaches the page
            await ws.close(CLOSE_TRY_AGAIN, f"the lab is full: {why}"[:120])
            return
        got = None
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while got is None and loop.time() - t0 < ATTACH_WAIT:
            got = self.pool.attach(seat)
            if got is None:
                await asyncio.sleep(0.2)
        if got is None:
            await ws.close(CLOSE_TRY_AGAIN, "no lab worker is up yet: retrying")
            return
        worker, restore = got
        headers = {"X-Forwarded-Host": ws.headers.get("host", ""), "X-Forwarded-Prefix": PREFIX}
        try:
            upstream = await websockets.connect(
                worker.lab_url + worker_path(seat, q.get("lab", ""), restore, q.get("embed", "")),
                subprotocols=[websockets.Subprotocol(protos[0])],
                additional_headers=headers,
                max_size=None,
                compression=None,
                open_timeout=30,  # a worker that is building other tabs' panels is slow
                ping_interval=None,
            )
        except (OSError, websockets.InvalidHandshake, TimeoutError) as ex:
            self.pool.check(worker.name, refused=True)
            self.pool.detach(seat)
            await ws.close(CLOSE_RESTART, f"the lab worker could not be reached ({ex}): retrying")
            return
        await ws.accept(subprotocol=protos[0])
        self.open += 1
        self.total += 1
        broken, close = False, None
        try:
            broken, close = await self._pump(ws, upstream, worker.name)
        finally:
            self.open -= 1
            # before the tab hears of it: its reconnection must find the seat orphaned
            self.pool.detach(seat, broken=broken)
        if close is not None:
            await _close(ws, *close)

    async def _pump(
        self, ws: WebSocket, upstream: Any, worker: str
    ) -> tuple[bool, tuple[int, str] | None]:
        """Copy frames both ways until one side ends. Returns (the worker's side broke, the
        close code and reason the tab is to get, or None when the tab itself went away)."""

        async def up() -> str:
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return "browser"
                await upstream.send(check_message(msg.get("bytes")))

        async def down() -> str:
            async for raw in upstream:
                await ws.send_bytes(raw if isinstance(raw, bytes) else raw.encode())
            return "worker"

        tasks = [asyncio.create_task(up()), asyncio.create_task(down())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        first = next(iter(done))
        ex = first.exception()
        if (ex is None and first.result() == "browser") or isinstance(
            ex, WebSocketDisconnect | RuntimeError
        ):  # the tab closed or went away
            await upstream.close()
            return False, None
        if isinstance(ex, HostileMessage):
            self.rejected += 1
            await upstream.close()
            return False, (CLOSE_POLICY, str(ex)[:120])
        rcvd = upstream.protocol.close_rcvd  # None: the connection broke without a close frame
        if rcvd is not None and rcvd.code not in (1000, 1001):
            # the worker, alive, ended this one connection (1011: viser could not handle a
            # message): say so; the page reconnects to its last configuration
            why = f": {rcvd.reason[:60]}" if rcvd.reason else ""
            return True, (CLOSE_RESTART, WORKER_CLOSED_REASON.format(code=rcvd.code, why=why))
        if isinstance(ex, websockets.ConnectionClosedError) or upstream.close_code not in (
            1000,
            1001,
        ):  # the worker died (or hung and was killed): the page reconnects
            self.pool.check(worker)
            return True, (CLOSE_RESTART, RESTART_REASON)
        await upstream.close()
        return False, (upstream.close_code or 1000, upstream.close_reason or "")


async def _bounded_body(request: Request, limit: int) -> bytes | None:
    """The body, read as it streams; None once it passes ``limit`` bytes (the rest unread).
    (The classroom front's guard bounds bodies too; a bare front has only this.)"""
    out = bytearray()
    async for chunk in request.stream():
        out += chunk
        if len(out) > limit:
            return None
    return bytes(out)


async def _close(ws: WebSocket, code: int, reason: str) -> None:
    try:
        await ws.close(code, reason)
    except (RuntimeError, OSError):  # already closed by the browser
        pass


def mount_relay(
    app: Any, pool: LabWorkerPool, may_read_status: Callable[[Request], bool] | None = None
) -> Relay:
    """Add the lab routes to ``app`` (FastAPI or Starlette); returns the :class:`Relay`.
    ``may_read_status(request)``: who besides the cluster token may read ``/cluster/status``."""
    relay = Relay(pool, may_read_status)
    for path in (PREFIX, PREFIX + "/"):
        app.router.add_route(path, relay.page, methods=["GET"])
        app.router.add_websocket_route(path, relay.socket)
    app.router.add_route(PREFIX + "/visibility", relay.visibility, methods=["POST"])
    app.router.add_route("/cluster/status", relay.status, methods=["GET"])
    app.router.add_route("/cluster/register", relay.register, methods=["POST"])
    return relay
