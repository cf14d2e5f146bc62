"""Request helpers shared by the routes: the viewer behind a request, access checks, errors.

``need_student`` / ``need_instructor`` raise :class:`DeniedError`; the app turns it into a page (or
JSON under ``/api``) with status 401 (nobody signed in: a link to join or sign in) or 403
(signed in, but not allowed).
"""

from __future__ import annotations

import time
from typing import Any

from fastapi import Request

from app.web.auth import COOKIE, Viewer

__all__ = ["DeniedError", "NotFoundError", "need_instructor", "need_student", "room", "viewer"]

TOUCH_EVERY = 15.0  # s: a student's "last seen" is written at most this often


class DeniedError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


class NotFoundError(Exception):
    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


def room(request: Request) -> Any:
    """The app's :class:`app.web.classroom.Classroom`."""
    return request.app.state.room


def viewer(request: Request) -> Viewer:
    """Who sent the request (from the session cookie); anonymous without a valid one."""
    cached = getattr(request.state, "viewer", None)
    if cached is not None:
        return cached  # type: ignore[no-any-return]
    store = room(request).store
    token = request.cookies.get(COOKIE, "")
    row = store.session(token) if token else None
    v = Viewer()
    if row is not None and row["role"] == "instructor":
        if row["instructor"] in room(request).settings.instructors:
            v = Viewer("instructor", None, row["instructor"], token)
    elif row is not None and row["student_id"] is not None:
        st = store.student(int(row["student_id"]))
        if st is not None:
            if time.time() - st["last_seen"] > TOUCH_EVERY:
                store.touch(int(st["id"]))
            v = Viewer("student", st, "", token)
    request.state.viewer = v
    return v


def need_student(request: Request) -> Viewer:
    v = viewer(request)
    if v.is_student:
        return v
    if v.is_instructor:
        raise DeniedError(
            403, "this page is a student's: instructors see submissions on the dashboard"
        )
    raise DeniedError(401, "join a class first (the code comes from your instructor)")


def need_instructor(request: Request) -> Viewer:
    v = viewer(request)
    if v.is_instructor:
        return v
    if v.is_student:
        raise DeniedError(403, "this page needs instructor rights")
    raise DeniedError(401, "sign in as an instructor first")
