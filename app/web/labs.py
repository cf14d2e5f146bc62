"""Where a student's lab runs: the one small interface between the front and the lab processes.

The front never builds a lab link itself; it asks a :class:`LabDirectory`:

* ``url_for(student, state, host)`` — the address of a lab opened in ``state`` for the student
  (an iframe ``src``). ``state`` is a lab state (``app.lab.share``) and may carry a
  ``"classroom"`` table (``{"student": id, "assignment": id, "ticket": …}``) that the lab takes
  out before the state is shown or shared; ``host`` is the host name the browser used for the
  front, so the lab link works from the students' network, not only on the server.
* ``broadcast(state)`` — "follow me": open ``state`` in every lab open now; returns how many.
* ``connected()`` — the student ids that have a lab open now.

:class:`InProcessLab` is the single lab process of ``motionlab serve``; :class:`RemoteLab` is a
lab served elsewhere at a fixed address (no follow-me). A pool of lab workers (``--workers N``)
implements the same three methods.
"""

from __future__ import annotations

import urllib.parse
from typing import Any, Protocol

from app.lab.share import encode_state

__all__ = ["InProcessLab", "LabDirectory", "RemoteLab", "lab_link"]


class LabDirectory(Protocol):
    def url_for(self, student: int | None, state: dict[str, Any], host: str = "") -> str: ...
    def broadcast(self, state: dict[str, Any]) -> int: ...
    def connected(self) -> set[int]: ...


def lab_link(base: str, state: dict[str, Any]) -> str:
    """viser's page at ``base`` with the websocket address that carries the state's code.
    The code is base64url (no ``&``, ``#`` or ``?``), so the link needs no further escaping."""
    base = base.rstrip("/")
    ws = base.replace("https://", "wss://", 1).replace("http://", "ws://", 1)
    return f"{base}/?websocket={ws}/?lab={encode_state(state)}"


def _host_name(host: str) -> str:
    """``example.org:8000`` → ``example.org``; ``[::1]:8000`` → ``[::1]``."""
    if not host:
        return ""
    parts = urllib.parse.urlsplit(f"//{host}")
    name = parts.hostname or ""
    return f"[{name}]" if ":" in name else name


class InProcessLab:
    """The lab server running in this process (``app.lab.server.LabServer``).

    Links use ``public_url`` when given, else ``http://<the host name the browser used>:<lab
    port>``: a student who reached the front at ``http://10.0.0.5:8000`` gets the lab at
    ``http://10.0.0.5:8001``.
    """

    def __init__(self, lab: Any, public_url: str = "") -> None:
        self.lab = lab
        self.public_url = public_url.rstrip("/")

    def base_url(self, host: str = "") -> str:
        if self.public_url:
            return self.public_url
        name = _host_name(host) or "127.0.0.1"
        return f"http://{name}:{self.lab.port}"

    def url_for(self, student: int | None, state: dict[str, Any], host: str = "") -> str:
        return lab_link(self.base_url(host), state)

    def broadcast(self, state: dict[str, Any]) -> int:
        return int(self.lab.broadcast_state(state))

    def connected(self) -> set[int]:
        return set(self.lab.classroom_students())


class RemoteLab:
    """A lab at a fixed address that this process does not control (links only)."""

    def __init__(self, base_url: str) -> None:
        self.base = base_url.rstrip("/")

    def url_for(self, student: int | None, state: dict[str, Any], host: str = "") -> str:
        return lab_link(self.base, state)

    def broadcast(self, state: dict[str, Any]) -> int:
        return 0

    def connected(self) -> set[int]:
        return set()
