"""The sandboxed child: loads a student's controller file and answers the grader step by step.

Run by :mod:`app.grading.sandbox` as ``python -I -m app.grading._child IN_FD OUT_FD`` in an
empty working folder holding only the student's file. It never sees a scenario: the parent
runs the plant (MuJoCo) and the reference, sends the measured state, the reference and the
true state each control step, and gets back τ, V, the V̇ bound and the controller's signals.
So the student's code can neither read the hidden scenarios' files nor forge its own trace or
metrics. What it does learn is the robot and, for its certificate ``lyapunov(…, truth)``, the
true payload of the run; the grader only shows a hidden run's messages and output to the
student at the visibility level "full".

Order: read the init message → import the libraries and pre-build the robots → isolate
(:func:`._guard.isolate`) → limits → audit hook → import the student's file → answer requests.
"""

from __future__ import annotations

import json
import math
import os
import sys
import traceback
from typing import Any

import numpy as np

from app.grading import _guard
from app.grading import protocol as wire
from app.grading.imports import import_forbidden

FD_IN, FD_OUT = 3, 4


class NotAControllerError(Exception):
    """The file is not a gradable controller (no class, several, a forbidden base ...)."""


def _flush() -> None:
    """Flush the student's buffered prints before a reply, so output lands in its own run."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001  (a student may have replaced or closed them)
            pass


def _reply_json(kind: int, obj: Any) -> None:
    _flush()
    wire.send_json(FD_OUT, kind, obj)


def _send_error(kind: str, message: str, tb: str = "") -> None:
    _reply_json(wire.ERROR, {"kind": kind, "message": message, "traceback": tb})


def _student_tb(ex: BaseException, filename: str) -> tuple[str, str]:
    """(where, traceback) keeping only the frames in the student's file."""
    frames = [
        f for f in traceback.extract_tb(ex.__traceback__) if f.filename.endswith("/" + filename)
    ]
    where = f" (at {filename}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    lines = [f'  File "{filename}", line {f.lineno}, in {f.name}\n    {f.line}\n' for f in frames]
    tb = "".join(lines) + "".join(traceback.format_exception_only(type(ex), ex))
    return where, tb[-4000:]


MEMORY_MB = 0  # set from the init message, for the memory error's text


def _fail(ex: BaseException, filename: str, during: str) -> None:
    where, tb = _student_tb(ex, filename)
    if isinstance(ex, MemoryError):
        limit = f" (the sandbox allows {MEMORY_MB} MiB beyond the libraries)" if MEMORY_MB else ""
        _send_error("memory", f"ran out of memory{where} while {during}{limit}", tb)
        return
    msg = f"{type(ex).__name__}: {ex}"[:2000]
    _send_error("exception", f"{msg}{where}, while {during}", tb)


def _load(init: dict[str, Any]) -> type:
    """Import the student's file; its Controller subclass, or NotAControllerError."""
    import importlib.util

    from controllers.base import Controller

    path = os.path.join(os.getcwd(), init["filename"])
    spec = importlib.util.spec_from_file_location("submission", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["submission"] = mod
    spec.loader.exec_module(mod)
    found = [
        c
        for c in vars(mod).values()
        if isinstance(c, type) and issubclass(c, Controller) and c.__module__ == "submission"
    ]
    want = init.get("class_name")
    if want:
        found = [c for c in found if c.__name__ == want]
        if not found:
            raise NotAControllerError(
                f"{init['filename']} defines no Controller subclass named {want!r}"
            )
    if not found:
        raise NotAControllerError(
            f"{init['filename']} defines no subclass of controllers.base.Controller "
            "(class MyLaw(Controller): ... with a torque(self, state, ref) method)"
        )
    if len(found) > 1:
        names = ", ".join(c.__name__ for c in found)
        raise NotAControllerError(
            f"{init['filename']} defines several controllers ({names}); keep one"
        )
    cls = found[0]
    for base in cls.__mro__[1:]:
        if import_forbidden(base.__module__, init["forbidden_imports"], init["allowed_imports"]):
            raise NotAControllerError(
                f"{cls.__name__} builds on {base.__module__}.{base.__name__}, which this "
                "assignment does not allow; write the law yourself"
            )
    if cls.torque is Controller.torque:
        raise NotAControllerError(f"{cls.__name__} does not define torque(self, state, ref)")
    if cls.reference not in ("joint", "task"):
        raise NotAControllerError(
            f"{cls.__name__}.reference is {cls.reference!r}; expected 'joint' or 'task'"
        )
    return cls


class _Runner:
    """One scenario run's controller, models and reusable state objects."""

    def __init__(self, cls: type, msg: dict[str, Any], filename: str) -> None:
        from controllers.base import Reference, State, Truth
        from controllers.model import Payload
        from scenes.robots import build_robot

        self.filename = filename
        robot = build_robot(
            msg["robot"],
            payload_true=Payload(**msg["payload_true"]),
            payload_believed=Payload(**msg["payload_believed"]),
            armature=msg["armature"],
            gravity=msg["gravity"],
            link_mass_scale=msg["link_mass_scale"],
            environment=msg.get("environment") or None,
        )
        self.nominal, self.truth_model = robot.nominal, robot.truth
        nv = self.nv = robot.nv
        self.m = nv if msg["space"] == "joint" else 3
        self.joint = msg["space"] == "joint"
        self.state = State(0.0, np.zeros(nv), np.zeros(nv), np.zeros(nv))
        self.ref = Reference()
        self.truth = Truth(
            robot.truth, np.zeros(nv), np.zeros(nv), np.asarray(msg["B_damp"], float)
        )
        self.truth.stiffness = getattr(robot, "stiffness", None)
        self.ctrl = cls(robot.nominal)
        names = self.ctrl.signal_names()
        if not isinstance(names, tuple | list) or not all(isinstance(n, str) for n in names):
            raise TypeError(f"signal_names() must be a tuple of strings, got {names!r}")
        self.signals = tuple(str(n)[:64] for n in names)[:32]
        self.out = np.empty(nv + 2 + len(self.signals))

    def unpack(self, body: bytes) -> None:
        """[flags, t, q, q̇, q̈, r, ṙ, r̈, q_true, q̇_true] + optional parts (see remote.py)."""
        x = np.frombuffer(body, dtype="<f8")
        nv, m = self.nv, self.m
        flags = int(x[0]) if x.size else -1
        want = 2 + 5 * nv + 3 * m + (6 if flags & 1 else 0)
        want += (2 * nv if flags & 2 else 0) + (2 * nv if flags & 4 else 0)
        if flags < 0 or x.size != want:
            raise ValueError(f"step message of {x.size} numbers, expected {want}")
        s = self.state
        s.t = float(x[1])
        s.q, s.dq, s.ddq = (x[2 + i * nv : 2 + (i + 1) * nv].copy() for i in range(3))
        k = 2 + 3 * nv
        r = [x[k + i * m : k + (i + 1) * m].copy() for i in range(3)]
        if self.joint:
            self.ref.q_d, self.ref.dq_d, self.ref.ddq_d = r
        else:
            self.ref.X_d, self.ref.dX_d, self.ref.ddX_d = r
        k += 3 * m
        self.truth.q, self.truth.dq = x[k : k + nv].copy(), x[k + nv : k + 2 * nv].copy()
        k += 2 * nv
        s.force = None
        if flags & 1:
            s.force, k = x[k : k + 6].copy(), k + 6
        if flags & 2:
            s.q_motor, s.dq_motor = x[k : k + nv].copy(), x[k + nv : k + 2 * nv].copy()
            k += 2 * nv
        if flags & 4:
            self.truth.q_motor = x[k : k + nv].copy()
            self.truth.dq_motor = x[k + nv : k + 2 * nv].copy()

    def step(self, with_torque: bool) -> np.ndarray:
        nv, out = self.nv, self.out
        if with_torque:
            tau = np.asarray(self.ctrl.torque(self.state, self.ref), dtype=float)
            if tau.shape != (nv,):
                raise ValueError(
                    f"torque() returned an array of shape {tau.shape}; expected ({nv},)"
                )
            out[:nv] = tau
        V, bound = self.ctrl.lyapunov(self.state, self.ref, self.truth)
        out[nv], out[nv + 1] = float(V), float(bound)
        sig = self.ctrl.signals()
        for i, name in enumerate(self.signals):
            v = sig.get(name, math.nan) if hasattr(sig, "get") else math.nan
            out[nv + 2 + i] = float(v)
        return out if with_torque else out[nv:]


def _control(runner: _Runner | None, cls: type, msg: dict[str, Any], filename: str) -> Any:
    from controllers.model import Payload

    op = msg.get("op")
    if op == "setup":
        _guard.set_cpu_budget(float(msg["cpu_seconds"]))
        runner = _Runner(cls, msg, filename)
        _reply_json(wire.JSON, {"ok": True, "signals": list(runner.signals)})
        return runner
    if runner is None:
        raise ValueError(f"{op!r} before setup")
    if op == "reset":
        runner.ctrl.reset()
    elif op == "set_model":
        runner.nominal = runner.nominal.with_payload(Payload(**msg["payload"]))
        runner.ctrl.set_model(runner.nominal)
    elif op == "set_truth":
        runner.truth.model = runner.truth_model = runner.truth_model.with_payload(
            Payload(**msg["payload"])
        )
    else:
        raise ValueError(f"unknown request {op!r}")
    _reply_json(wire.JSON, {"ok": True})
    return runner


def main() -> int:
    got = wire.read_frame(FD_IN)
    if got is None:
        return 2
    init = json.loads(got[1])
    os.chdir(init["sandbox"])
    sys.dont_write_bytecode = True
    import controllers  # noqa: F401  (the built-in laws, before any limit applies)
    from scenes.robots import build_robot

    for name in init["robots"]:
        build_robot(name)  # parse and compile now; later runs copy the cached model
    keep = [
        os.path.realpath(k)
        for k in (sys.prefix, sys.base_prefix, init["sandbox"], str(_guard.project_root()))
    ]
    # A private folder that holds what the child needs (its own folder, the code) cannot be
    # hidden; the files in it that are private still are.
    private = [p for p in init["private"] if not any(k == p or k.startswith(p + "/") for k in keep)]
    needed = {*keep, *(p for p in sys.path if p and os.path.isdir(p))}
    if init.get("isolate", True):
        layers = _guard.isolate(private, init.get("uid"), needed)
    else:
        layers = {"network": "open", "masked": [], "uid": os.getuid(), "note": "isolation off"}
    _guard.die_with_parent(init["parent"])
    layers.update(
        _guard.set_limits(init["memory_mb"], init["cpu_total"], init.get("uid") is not None)
    )
    if init.get("audit", True):

        def report(kind: str, message: str) -> None:
            wire.send_json(FD_OUT, wire.VIOLATION, {"kind": kind, "message": message})

        _guard.install_audit_hook(
            sandbox=init["sandbox"],
            project=str(_guard.project_root()),
            private=private,
            report=report,
        )
        layers["audit_hook"] = True
    global MEMORY_MB
    MEMORY_MB = int(init["memory_mb"])
    wire.send(FD_OUT, wire.READY, b"")  # from here on the student's time counts
    filename = init["filename"]
    _guard.set_cpu_budget(float(init["cpu_seconds"]))
    try:
        cls = _load(init)
    except NotAControllerError as ex:
        _send_error("invalid", str(ex))
        return 0
    except BaseException as ex:  # noqa: BLE001  (anything the student's import does)
        _fail(ex, filename, "importing the file")
        return 0
    name = cls.name or cls.__name__
    reply = {"ok": True, "class": cls.__name__, "name": name, "reference": cls.reference}
    _reply_json(wire.JSON, {**reply, "sandbox": layers})
    runner: _Runner | None = None
    while True:
        got = wire.read_frame(FD_IN)
        if got is None:
            return 0
        kind, body = got
        try:
            if kind == wire.JSON:
                msg = json.loads(body)
                if msg.get("op") == "exit":
                    return 0
                runner = _control(runner, cls, msg, filename)
            else:
                assert runner is not None, "step before setup"
                runner.unpack(body)
                out = runner.step(kind == wire.STEP)
                _flush()
                wire.send_floats(FD_OUT, wire.STEP, out)
        except BaseException as ex:  # noqa: BLE001  (report every failure of the student's code)
            where = {wire.JSON: "setting up the controller", wire.LYAP: "evaluating lyapunov()"}
            _fail(ex, filename, where.get(kind, "computing the torque"))
            if isinstance(ex, MemoryError):
                return 0


if __name__ == "__main__":
    code = main()
    _flush()
    os._exit(code)
