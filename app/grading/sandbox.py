"""The parent side of the sandbox: one child process per group of runs of a student's file.

:class:`Sandbox` starts ``app.grading._child`` with ``posix_spawn`` (no ``fork`` of a threaded
server, no ``preexec_fn``) in a fresh empty folder holding only the student's file, with a
clean environment (none of the server's variables), stdin on /dev/null, stdout and stderr on
one pipe, and two pipes for requests and replies. The child isolates itself (see
:mod:`._guard`); the parent enforces what a process cannot enforce on itself:

* the wall clock: each run has ``limits.wall_seconds``; past it the process group is killed;
* the output: up to ``limits.output_kb`` per run is kept, and more than
  ``limits.max_output_kb`` kills the process (a submission that prints megabytes fails);
* the replies: every frame is length-checked and decoded as JSON or float64, never unpickled.

Every way a child can fail ends in a :class:`SandboxError` with a ``kind`` and a message
for the student: ``exception``, ``invalid``, ``timeout``, ``cpu``, ``memory``, ``output``,
``forbidden``, ``crash``, ``protocol``. ``fatal`` says the process is gone (or unusable) and
the next run needs a new one. Nothing here raises anything else for a bad submission.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import select
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from app.grading import protocol as wire
from app.grading._guard import project_root
from app.grading.assignment import Limits

START_SECONDS = 60.0  # interpreter start and libraries, before the student's file is imported


class SandboxError(Exception):
    def __init__(self, kind: str, message: str, *, fatal: bool, traceback: str = "") -> None:
        super().__init__(message)
        self.kind, self.message, self.fatal, self.traceback = kind, message, fatal, traceback

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "message": self.message, "traceback": self.traceback}


def _high(fd: int) -> int:
    """A close-on-exec copy of fd numbered >= 10 (so the dup2 actions cannot collide)."""
    new = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return new


class Sandbox:
    def __init__(
        self,
        source: str,
        filename: str,
        *,
        limits: Limits,
        robots: Iterable[str],
        runs: int,
        class_name: str | None = None,
        forbidden_imports: Iterable[str] = (),
        allowed_imports: Iterable[str] = (),
        private: Iterable[str] = (),
        isolate: bool = True,
        audit: bool = True,
    ) -> None:
        self.source, self.filename, self.limits = source, filename, limits
        self.robots, self.runs = sorted(set(robots)), runs
        self.class_name, self.forbidden = class_name, list(forbidden_imports)
        self.allowed = list(allowed_imports)
        self.private = sorted({os.path.realpath(p) for p in private})
        self.isolate, self.audit = isolate, audit
        self.pid: int | None = None
        self.dir: str | None = None
        self.info: dict[str, Any] = {}
        self.notes: list[str] = []
        self._buf = wire.FrameBuffer()
        self._out = bytearray()
        self._out_total = 0
        self._kill_reason: SandboxError | None = None
        self._violation: dict[str, Any] | None = None
        self._deadline = 0.0
        self.cpu_hard = 0.0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> dict[str, Any]:
        """Spawn the child and import the student's file; the init reply, or SandboxError."""
        self.dir = tempfile.mkdtemp(prefix="motionlab-sandbox-")
        path = os.path.join(self.dir, self.filename)
        with open(path, "w") as f:
            f.write(self.source)
        uid = None
        if self.isolate and os.getuid() == 0 and sys.platform.startswith("linux"):
            uid = 60000 + random.randrange(5000)  # its own uid: no other sandbox shares it
            os.chown(self.dir, uid, uid)
            os.chown(path, uid, uid)
        req_r, self._req_w = os.pipe()
        self._rep_r, rep_w = os.pipe()
        self._out_r, out_w = os.pipe()
        req_r, rep_w, out_w = _high(req_r), _high(rep_w), _high(out_w)
        root = str(project_root())
        code = (
            f"import sys, runpy; sys.path.insert(0, {root!r}); "
            "runpy.run_module('app.grading._child', run_name='__main__')"
        )
        env = {
            "PATH": "/usr/bin:/bin",
            "HOME": self.dir,
            "TMPDIR": self.dir,
            "LANG": "C.UTF-8",
            "LC_ALL": "C.UTF-8",
            "OPENBLAS_NUM_THREADS": "1",
            "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
            "PYTHONHASHSEED": "0",
        }
        try:
            self.pid = os.posix_spawn(
                sys.executable,
                [sys.executable, "-I", "-c", code],
                env,
                file_actions=[
                    (os.POSIX_SPAWN_OPEN, 0, "/dev/null", os.O_RDONLY, 0),
                    (os.POSIX_SPAWN_DUP2, out_w, 1),
                    (os.POSIX_SPAWN_DUP2, out_w, 2),
                    (os.POSIX_SPAWN_DUP2, req_r, 3),
                    (os.POSIX_SPAWN_DUP2, rep_w, 4),
                ],
                setsid=True,
            )
        finally:
            for fd in (req_r, rep_w, out_w):
                os.close(fd)
        os.set_blocking(self._out_r, False)
        self.cpu_hard = self.limits.cpu_seconds * (self.runs + 1) + 2
        init = {
            "sandbox": self.dir,
            "filename": self.filename,
            "class_name": self.class_name,
            "forbidden_imports": self.forbidden,
            "allowed_imports": self.allowed,
            "robots": self.robots,
            "private": self.private,
            "uid": uid,
            "isolate": self.isolate,
            "parent": os.getpid(),
            "audit": self.audit,
            "memory_mb": self.limits.memory_mb,
            "cpu_total": self.cpu_hard,
            "cpu_seconds": self.limits.cpu_seconds,
        }
        self._deadline = time.monotonic() + START_SECONDS
        self._send(wire.JSON, json.dumps(init).encode())
        self.info = self._json_reply()
        return self.info

    @property
    def alive(self) -> bool:
        return self.pid is not None

    def close(self) -> None:
        if self.pid is not None:
            try:
                wire.send_json(self._req_w, wire.JSON, {"op": "exit"})
            except OSError:
                pass
            self._reap(grace=0.5)
        for name in ("_req_w", "_rep_r", "_out_r"):
            fd = getattr(self, name, None)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
                setattr(self, name, None)
        if self.dir:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    def __enter__(self) -> Sandbox:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ runs
    def begin_run(self) -> None:
        """A new run: its own wall-clock budget and output buffer (the load output stays)."""
        self._deadline = time.monotonic() + self.limits.wall_seconds
        self.notes = []

    def take_output(self) -> str:
        """The output captured since the last call (cut at output_kb, with a note)."""
        keep = self.limits.output_kb * 1024
        text = bytes(self._out[:keep]).decode(errors="replace")
        if self._out_total > keep:
            text += f"\n[... {self._out_total - keep} more bytes of output not kept]\n"
        self._out.clear()
        self._out_total = 0
        return text

    def control(self, msg: dict[str, Any]) -> dict[str, Any]:
        self._send(wire.JSON, json.dumps(msg).encode())
        return self._json_reply()

    def step(self, values: np.ndarray, *, lyapunov_only: bool = False) -> np.ndarray:
        kind = wire.LYAP if lyapunov_only else wire.STEP
        self._send(kind, np.ascontiguousarray(values, dtype="<f8").tobytes())
        rkind, body = self._recv()
        if rkind != wire.STEP or len(body) % 8:
            raise self._protocol(f"expected numbers, got a frame of kind {rkind}")
        return np.frombuffer(body, dtype="<f8")

    # ------------------------------------------------------------------ plumbing
    def _send(self, kind: int, payload: bytes) -> None:
        if self.pid is None:
            raise SandboxError("crash", "the submission's process is not running", fatal=True)
        try:
            wire.write_all(self._req_w, wire.frame(kind, payload))
        except (BrokenPipeError, OSError):
            raise self._died() from None

    def _json_reply(self) -> dict[str, Any]:
        kind, body = self._recv()
        if kind != wire.JSON:
            raise self._protocol(f"expected a JSON reply, got a frame of kind {kind}")
        try:
            reply = json.loads(body)
        except ValueError:
            raise self._protocol("the reply is not JSON") from None
        if not isinstance(reply, dict):
            raise self._protocol("the reply is not a JSON object")
        return reply

    def _recv(self) -> tuple[int, bytes]:
        while True:
            try:
                got = self._buf.pop()
            except ValueError as ex:
                raise self._protocol(str(ex)) from None
            if got is not None:
                kind, body = got
                if kind == wire.NOTE:
                    self.notes.append(body.decode(errors="replace")[:500])
                    continue
                if kind == wire.READY:  # the student's import starts: its own wall budget
                    self._deadline = time.monotonic() + self.limits.wall_seconds
                    continue
                if kind == wire.VIOLATION:
                    self._violation = _json(body)
                    raise self._died()
                if kind == wire.ERROR:
                    err = _json(body)
                    ek = str(err.get("kind", "exception"))
                    raise SandboxError(
                        ek,
                        str(err.get("message", "")),
                        fatal=ek in ("memory", "invalid"),
                        traceback=str(err.get("traceback", "")),
                    )
                return kind, body
            left = self._deadline - time.monotonic()
            if left <= 0:
                self._kill(
                    SandboxError(
                        "timeout",
                        f"no answer within {self.limits.wall_seconds:g} s of wall time (an endless "
                        "loop, a sleep, or a law far too slow for the control rate?)",
                        fatal=True,
                    )
                )
                raise self._died()
            fds = [self._rep_r] + ([self._out_r] if self._out_r is not None else [])
            ready, _, _ = select.select(fds, [], [], left)
            if self._out_r in ready:
                self._drain_output()
                if self._kill_reason is not None:
                    raise self._died()
            if self._rep_r in ready:
                data = os.read(self._rep_r, 1 << 16)
                if not data:
                    raise self._died()
                self._buf.feed(data)

    def _drain_output(self) -> None:
        assert self._out_r is not None
        limit = self.limits.max_output_kb * 1024
        keep = self.limits.output_kb * 1024
        while True:
            try:
                data = os.read(self._out_r, 1 << 16)
            except BlockingIOError:
                return
            if not data:
                os.close(self._out_r)
                self._out_r = None
                return
            self._out_total += len(data)
            if len(self._out) < keep:
                self._out += data[: keep - len(self._out)]
            if self._out_total > limit:
                self._kill(
                    SandboxError(
                        "output",
                        f"printed more than {self.limits.max_output_kb} KiB of output (the limit); "
                        "print less, e.g. not at every control step",
                        fatal=True,
                    )
                )
                return

    def _kill(self, reason: SandboxError) -> None:
        self._kill_reason = self._kill_reason or reason
        if self.pid is not None:
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def _protocol(self, what: str) -> SandboxError:
        self._kill(
            SandboxError(
                "protocol", f"the submission's process broke the protocol: {what}", fatal=True
            )
        )
        return self._died()

    def _reap(self, grace: float) -> tuple[int, Any] | None:
        """Wait for the child (killing it after ``grace`` s); (status, rusage) or None."""
        if self.pid is None:
            return None
        end = time.monotonic() + grace
        while True:
            pid, status, usage = os.wait4(self.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() > end:
                try:
                    os.killpg(self.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                pid, status, usage = os.wait4(self.pid, 0)
                break
            time.sleep(0.005)
        self.pid = None
        if self._out_r is not None:
            self._drain_output()
        return status, usage

    def _died(self) -> SandboxError:
        """The child is gone or must go: reap it and say why, for the student."""
        got = self._reap(grace=0.5)
        if self._violation is not None:
            v = self._violation
            return SandboxError(
                str(v.get("kind", "forbidden")), str(v.get("message", "")), fatal=True
            )
        if self._kill_reason is not None:
            return self._kill_reason
        if got is None:
            return SandboxError("crash", "the submission's process is not running", fatal=True)
        status, usage = got
        code = os.waitstatus_to_exitcode(status)
        cpu = usage.ru_utime + usage.ru_stime
        rss_mb = usage.ru_maxrss / 1024
        if code == -signal.SIGXCPU or (code == -signal.SIGKILL and cpu >= self.cpu_hard - 1.5):
            msg = f"used more than {self.limits.cpu_seconds:g} s of CPU time (the limit per run)"
            return SandboxError("cpu", msg, fatal=True)
        if code == -signal.SIGXFSZ:
            return SandboxError("crash", "wrote a file larger than 16 MiB", fatal=True)
        if code < 0:
            name = signal.Signals(-code).name
            hint = (
                f" (it used {rss_mb:.0f} MiB; out of memory?)"
                if rss_mb > 0.8 * self.limits.memory_mb
                else ""
            )
            return SandboxError(
                "crash", f"the submission's process was killed by {name}{hint}", fatal=True
            )
        return SandboxError(
            "crash", f"the submission's process exited (code {code}) without answering", fatal=True
        )


def _json(body: bytes) -> dict[str, Any]:
    try:
        d = json.loads(body)
    except ValueError:
        return {"message": body[:500].decode(errors="replace")}
    return d if isinstance(d, dict) else {"message": str(d)[:500]}
