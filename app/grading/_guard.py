"""The sandbox's layers, applied inside the child before the student's file is imported.

Operating-system layers (the real boundary, where the OS allows them):

* **namespaces** (Linux, as root): a new network namespace (no interface is up, not even
  loopback: no internet, no database, no grading server) and a new mount namespace in which
  every private path (the assignment file, hidden scenario files, the folder of the
  submission, anything the caller adds) is covered by an empty read-only tmpfs (a folder) or
  by /dev/null (a file);
* **an unprivileged uid** of its own (as root; folders on the way to the Python installation
  that only root may enter are replaced, in the child's view, by a tmpfs holding just the way
  through): the student's process cannot undo the mounts,
  cannot read files that are not world-readable, cannot signal or trace other sandboxes
  (``PR_SET_DUMPABLE`` 0), and gets ``PR_SET_NO_NEW_PRIVS``;
* **resource limits**: RLIMIT_CPU, RLIMIT_AS, RLIMIT_FSIZE, RLIMIT_NOFILE, RLIMIT_CORE = 0
  (and RLIMIT_NPROC under its own uid). The parent adds the wall clock and the output cap.

Interpreter layer (always on, also where the OS layers are unavailable, e.g. not root or in a
container without CAP_SYS_ADMIN): an audit hook (:pep:`578`). It makes reading a private path
or calling into ``ctypes`` fatal (reported, then ``os._exit``), and it refuses, with a
``PermissionError`` the student can see, reading outside the Python installation, the project's
``.py`` files and the sandbox folder, writing outside the sandbox folder, sockets, subprocesses,
``fork``/``exec`` and signals. (It lets ``setrlimit`` through: the grader moves the soft CPU
limit between runs, and without privileges a process can only lower a hard limit.) An audit
hook is a tripwire, not a wall: C extensions do not raise audit events, and Python code that
is determined to can reach the hook's own state. Where the OS layers are missing, say so to
whoever relies on it (the grade result lists the layers that were active).
"""

from __future__ import annotations

import ctypes
import os
import resource
import signal
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

CLONE_NEWNS, CLONE_NEWNET = 0x00020000, 0x40000000
MS_RDONLY, MS_NOSUID, MS_NODEV, MS_NOEXEC = 1, 2, 4, 8
MS_BIND, MS_REC, MS_PRIVATE = 4096, 16384, 1 << 18
MNT_DETACH = 2
PR_SET_PDEATHSIG, PR_SET_DUMPABLE, PR_SET_NO_NEW_PRIVS = 1, 4, 38


def _libc() -> Any:
    return ctypes.CDLL(None, use_errno=True)


def _err(what: str) -> str:
    e = ctypes.get_errno()
    return f"{what}: {os.strerror(e)}"


def _expose(libc: Any, needed: Iterable[str]) -> list[str]:
    """Make ``needed`` folders reachable for another uid, inside this mount namespace only.

    A folder on the way that others may not traverse (``/root`` is 0700 when Python lives in
    ``/root/.pyenv``) is covered by a tmpfs of mode 0711 holding only the entries that lead
    to a needed folder, each bound back from the original. Everything else in it disappears
    from the child's view (``/root/.ssh`` ...). Returns the folders covered so."""
    paths = sorted({os.path.realpath(n) for n in needed})
    closed: list[str] = []
    for n in paths:
        parts = n.strip("/").split("/")
        for i in range(1, len(parts) + 1):
            d = "/" + "/".join(parts[:i])
            if d not in closed and not os.stat(d).st_mode & 0o001 and d != n:
                closed.append(d)
    covered = []
    for d in sorted(closed, key=len):
        children = sorted({p[len(d) + 1 :].split("/")[0] for p in paths if p.startswith(d + "/")})
        stage = tempfile.mkdtemp(prefix="motionlab-stage-")
        if libc.mount(d.encode(), stage.encode(), None, MS_BIND | MS_REC, None) != 0:
            raise OSError(_err(f"bind {d}"))
        if libc.mount(b"tmpfs", d.encode(), b"tmpfs", MS_NOSUID | MS_NODEV, b"mode=0711,size=64k"):
            raise OSError(_err(f"cover {d}"))
        for c in children:
            src, dst = os.path.join(stage, c), os.path.join(d, c)
            if os.path.isdir(src):
                os.mkdir(dst)
            else:
                open(dst, "w").close()
            if libc.mount(src.encode(), dst.encode(), None, MS_BIND | MS_REC, None) != 0:
                raise OSError(_err(f"bind back {dst}"))
        libc.umount2(stage.encode(), MNT_DETACH)
        os.rmdir(stage)
        covered.append(d)
    return covered


def isolate(private: Iterable[str], uid: int | None, needed: Iterable[str] = ()) -> dict[str, Any]:
    """Namespaces, masks and the uid drop; returns what could be applied (never raises).

    ``private`` must not hold a folder the child needs (the caller filters those out);
    ``needed`` are the folders the child must still reach under its own uid."""
    layers: dict[str, Any] = {"network": "open", "masked": [], "uid": os.getuid()}
    if os.getuid() != 0 or not sys.platform.startswith("linux"):
        layers["note"] = "not root: no namespaces, no uid drop (audit hook and limits only)"
        return layers
    libc = _libc()
    if libc.unshare(CLONE_NEWNS | CLONE_NEWNET) != 0:
        layers["note"] = _err("unshare(CLONE_NEWNS | CLONE_NEWNET) failed")
    else:
        layers["network"] = "none (own network namespace)"
        libc.mount(b"none", b"/", None, MS_REC | MS_PRIVATE, None)
        if uid is not None:
            try:
                layers["covered"] = _expose(libc, needed)
            except OSError as ex:
                layers.setdefault("errors", []).append(str(ex))
                uid = None  # the child could not import its libraries as another uid
        for p in private:
            rp = os.path.realpath(p)
            if not os.path.exists(rp):
                continue
            if os.path.isdir(rp):
                flags = MS_RDONLY | MS_NOSUID | MS_NODEV | MS_NOEXEC
                ok = libc.mount(b"tmpfs", rp.encode(), b"tmpfs", flags, b"size=4k,mode=0") == 0
            else:
                ok = libc.mount(b"/dev/null", rp.encode(), None, MS_BIND, None) == 0
            if ok:
                layers["masked"].append(rp)
            else:
                layers.setdefault("errors", []).append(_err(f"mask {rp}"))
    if uid is not None:
        try:
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            layers["uid"] = os.getuid()
        except OSError as ex:
            layers.setdefault("errors", []).append(f"uid drop failed: {ex}")
    libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)
    libc.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0)
    return layers


def die_with_parent(parent: int) -> None:
    """SIGKILL when the grader dies (Linux; set after the uid change, which clears it).

    Linux sends it when the *thread* that spawned the child ends: grade() spawns, runs and
    closes its sandboxes in one call, on one thread."""
    if sys.platform.startswith("linux"):
        _libc().prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # it died before the line above
        os._exit(1)


def vm_size() -> int:
    """Current address space of this process, bytes."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def cpu_used() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def set_limits(memory_mb: int, cpu_total: float, own_uid: bool) -> dict[str, Any]:
    """Address space = now + memory_mb; CPU hard limit = now + cpu_total; files 16 MiB."""
    address = vm_size() + memory_mb * 1024 * 1024
    cpu_hard = int(cpu_used() + cpu_total) + 2
    limits = {
        resource.RLIMIT_CORE: (0, 0),
        resource.RLIMIT_AS: (address, address),
        resource.RLIMIT_CPU: (cpu_hard - 1, cpu_hard),
        resource.RLIMIT_FSIZE: (16 << 20, 16 << 20),
        resource.RLIMIT_NOFILE: (256, 256),
    }
    if own_uid:
        limits[resource.RLIMIT_NPROC] = (16, 16)
    for res, val in limits.items():
        resource.setrlimit(res, val)
    return {"address_space_mb": address >> 20, "cpu_hard_s": cpu_hard}


def set_cpu_budget(seconds: float) -> None:
    """Soft CPU limit = now + seconds (SIGXCPU then), capped by the hard limit."""
    _, hard = resource.getrlimit(resource.RLIMIT_CPU)
    soft = int(cpu_used() + seconds) + 1
    resource.setrlimit(resource.RLIMIT_CPU, (min(soft, hard), hard))


# --------------------------------------------------------------------------- the audit hook

_WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
_REFUSED = {
    "subprocess.Popen": "starting programs",
    "os.system": "starting programs",
    "os.exec": "starting programs",
    "os.posix_spawn": "starting programs",
    "os.spawn": "starting programs",
    "os.fork": "forking",
    "os.forkpty": "forking",
    "os.kill": "sending signals",
    "os.killpg": "sending signals",
    "socket.__new__": "network access",
    "socket.connect": "network access",
    "socket.bind": "network access",
    "socket.getaddrinfo": "network access",
    "socket.gethostbyname": "network access",
    "socket.sendto": "network access",
    "os.link": "making links",
    "os.symlink": "making links",
    "sys.addaudithook": "adding audit hooks",
}
_FATAL_PREFIXES = ("ctypes.", "gc.get_referrers", "gc.get_referents", "gc.get_objects")


def code_roots() -> tuple[str, ...]:
    """Folders whose contents a sandboxed controller may read: the Python installation."""
    roots = set()
    for scheme_vars in ({}, {"base": sys.base_prefix, "platbase": sys.base_exec_prefix}):
        paths = sysconfig.get_paths(vars=scheme_vars) if scheme_vars else sysconfig.get_paths()
        for key in ("stdlib", "platstdlib", "purelib", "platlib"):
            roots.add(os.path.realpath(paths[key]))
    roots.add(os.path.realpath("/usr/share/zoneinfo"))
    return tuple(sorted(roots))


def install_audit_hook(
    *,
    sandbox: str,
    project: str,
    private: Iterable[str],
    report: Callable[[str, str], None],
) -> None:
    """Install the hook. ``report(kind, message)`` is called for a fatal event (then _exit).

    Readable: the Python installation, ``*.py`` under ``project``'s code packages, the sandbox
    folder, /dev/null, /dev/urandom, /proc/self. Writable: the sandbox folder only.
    """
    sandbox_r = os.path.realpath(sandbox)
    private_r = tuple(os.path.realpath(p) for p in private)
    roots = code_roots()
    code_pkgs = tuple(
        os.path.join(os.path.realpath(project), d) for d in ("controllers", "scenes", "app")
    )
    devices = ("/dev/null", "/dev/urandom", "/dev/zero")
    proc_self = os.path.realpath("/proc/self")  # /proc/<pid>: what realpath makes of it
    refused = dict(_REFUSED)
    realpath, fspath, isinstance_, str_ = os.path.realpath, os.fspath, isinstance, str

    def under(path: str, root: str) -> bool:
        return path == root or path.startswith(root + "/")

    def fatal(kind: str, message: str) -> None:
        report(kind, message)
        os._exit(13)

    def check(path: Any, writing: bool, what: str) -> None:
        if isinstance_(path, int):
            return  # an already-open file descriptor
        try:
            raw = fspath(path)
            text = raw.decode() if isinstance_(raw, bytes) else str_(raw)
            rp = realpath(text)
        except Exception:
            raise PermissionError(f"sandbox: {what} of {path!r} is not allowed") from None
        for p in private_r:
            if under(rp, p):
                fatal("forbidden", f"tried to read {text!r}, a private file of the grader")
        if under(rp, sandbox_r):
            return
        if writing:
            raise PermissionError(
                f"sandbox: writing {text!r} is not allowed (only the working folder)"
            )
        if rp in devices or under(rp, proc_self):
            return
        if any(under(rp, r) for r in roots):
            return
        if any(under(rp, r) for r in code_pkgs) and (rp.endswith(".py") or what == "listing"):
            return
        raise PermissionError(f"sandbox: {what} {text!r} is not allowed")

    def hook(event: str, args: tuple[Any, ...]) -> None:
        if event == "open":
            path, mode, flags = (tuple(args) + (None, None, 0))[:3]
            writing = bool(isinstance_(flags, int) and flags & _WRITE_FLAGS) or bool(
                isinstance_(mode, str) and any(c in mode for c in "wax+")
            )
            check(path, writing, "opening")
        elif event in ("os.listdir", "os.scandir"):
            if args and args[0] is not None:
                check(args[0], False, "listing")
        elif event in ("os.rename", "os.remove", "os.rmdir", "os.mkdir", "os.chmod", "os.truncate"):
            for a in args[:2]:
                if isinstance_(a, str_ | bytes | os.PathLike):
                    check(a, True, event.removeprefix("os."))
        elif event in refused:
            raise PermissionError(f"sandbox: {refused[event]} is not allowed ({event})")
        elif event.startswith(_FATAL_PREFIXES):
            fatal("forbidden", f"used {event}, which the sandbox does not allow")

    sys.addaudithook(hook)


def project_root() -> Path:
    return Path(__file__).resolve().parents[2]
