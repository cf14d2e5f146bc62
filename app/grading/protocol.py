"""Framing between the grader and the sandboxed child: ``<u32 length><u8 kind><payload>``.

The payload is JSON (control messages) or raw little-endian float64 (the per-step messages).
Nothing from the child is ever unpickled: a student's process can only send numbers and text,
and the parent checks every length before it allocates.
"""

from __future__ import annotations

import json
import os
import struct
from typing import Any

import numpy as np

HEADER = struct.Struct("<IB")
MAX_MESSAGE = 1 << 20  # bytes; a longer frame from the child is a protocol failure

JSON = ord("J")  # control request or reply, a JSON object
STEP = ord("S")  # step request (state, reference, truth) / reply (τ, V, V̇ bound, signals)
LYAP = ord("L")  # certificate only (the last sample of a run): same layout as STEP
ERROR = ord("E")  # the student's code failed: JSON {kind, message, traceback}
READY = ord("R")  # the child's own setup is done; the student's file is imported next
NOTE = ord("W")  # the sandbox refused something (JSON {message}); the run goes on
VIOLATION = ord("V")  # the sandbox caught a forbidden access; the child exits right after


def frame(kind: int, payload: bytes) -> bytes:
    return HEADER.pack(len(payload), kind) + payload


def write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def send(fd: int, kind: int, payload: bytes) -> None:
    write_all(fd, frame(kind, payload))


def send_json(fd: int, kind: int, obj: Any) -> None:
    send(fd, kind, json.dumps(obj, allow_nan=True).encode())


def send_floats(fd: int, kind: int, values: np.ndarray) -> None:
    send(fd, kind, np.ascontiguousarray(values, dtype="<f8").tobytes())


def read_exact(fd: int, n: int) -> bytes:
    """Blocking read of exactly n bytes (the child side); b"" at end of file."""
    chunks, got = [], 0
    while got < n:
        b = os.read(fd, n - got)
        if not b:
            return b""
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def read_frame(fd: int) -> tuple[int, bytes] | None:
    """Blocking read of one frame (the child side); None at end of file."""
    head = read_exact(fd, HEADER.size)
    if not head:
        return None
    n, kind = HEADER.unpack(head)
    if n > MAX_MESSAGE:
        raise ValueError(f"frame of {n} bytes is larger than {MAX_MESSAGE}")
    body = read_exact(fd, n) if n else b""
    if n and not body:
        return None
    return kind, body


class FrameBuffer:
    """Accumulates bytes read without blocking and yields complete frames (the parent side)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> None:
        self.buf += data

    def pop(self) -> tuple[int, bytes] | None:
        if len(self.buf) < HEADER.size:
            return None
        n, kind = HEADER.unpack_from(self.buf)
        if n > MAX_MESSAGE:
            raise ValueError(f"the submission's process sent a frame of {n} bytes")
        end = HEADER.size + n
        if len(self.buf) < end:
            return None
        body = bytes(self.buf[HEADER.size : end])
        del self.buf[:end]
        return kind, body
