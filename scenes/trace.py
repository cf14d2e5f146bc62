"""Trace: what one run recorded, one row per control step, in preallocated arrays.

The error ``e`` is the true (noise-free) tracking error in the reference's space: joint space
(e = q − q_d, rad) for joint trajectories, task space (e = X − X_d, m) for Cartesian ones.
``Vdot`` is the numerical derivative of the recorded V (second-order central differences);
``violations()`` marks the samples where it exceeds the theorem's bound ``Vdot_bound``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import Reference

_VEC = ("q", "dq", "q_d", "dq_d", "ddq_d", "tau_cmd", "tau")
_TASK = ("X", "X_d", "dX_d", "ddX_d")
_ERR = ("e", "de")
_SCALAR = ("t", "V", "Vdot_bound")
_WINDOW = 5  # control periods each side for the relative slack of violations()


class _ViolationCache:
    """Trace.violations' final values of samples ``start`` … ``upto`` − 1 for ``key``."""

    __slots__ = ("key", "start", "upto", "values")

    def __init__(self, key: tuple[Any, ...], start: int, upto: int, values: np.ndarray) -> None:
        self.key, self.start, self.upto, self.values = key, start, upto, values


class Trace:
    """Recorded signals of a run. Arrays are views of the filled part: ``trace.q`` is (N, nv)."""

    def __init__(
        self,
        nv: int,
        error_space: str = "joint",
        signal_names: Sequence[str] = (),
        capacity: int = 1024,
        max_samples: int | None = None,
        dt: float = 0.001,
    ) -> None:
        self.nv = nv
        self.error_space = error_space
        self.ne = nv if error_space == "joint" else 3
        self.max_samples = max_samples
        self.dt = dt
        self.status = "ok"
        self.message = ""
        self._n = 0
        self._epoch = 0  # +1 whenever recorded rows change (a roll, a certificate filled in)
        self._peak: tuple[int, int, float] | None = None  # (epoch, rows seen, max |V|)
        self._viol: _ViolationCache | None = None
        self._cap = max(2, capacity)
        self._buf: dict[str, np.ndarray] = {}
        for k in _SCALAR:
            self._buf[k] = np.full(self._cap, np.nan)
        for k in _VEC:
            self._buf[k] = np.full((self._cap, nv), np.nan)
        if error_space == "task":  # joint space: e = q − q_d, ė = q̇ − q̇_d, computed on read
            for k in _ERR:
                self._buf[k] = np.full((self._cap, self.ne), np.nan)
            for k in _TASK:
                self._buf[k] = np.full((self._cap, 3), np.nan)
        self.signal_names: list[str] = []
        self._sig: dict[str, np.ndarray] = {}
        for s in signal_names:
            self._add_signal(s)

    # ------------------------------------------------------------------ writing
    def _add_signal(self, name: str) -> None:
        self.signal_names.append(name)
        self._sig[name] = np.full(self._cap, np.nan)

    def _make_room(self) -> None:
        if self.max_samples is not None and self._n >= self.max_samples:
            keep = self.max_samples // 2  # a rolling window: drop the oldest half
            for arrs in (self._buf, self._sig):
                for a in arrs.values():
                    a[:keep] = a[self._n - keep : self._n]
                    a[keep:] = np.nan
            self._n = keep
            self._epoch += 1
            return
        new = self._cap * 2
        if self.max_samples is not None:
            new = min(new, self.max_samples)
        for arrs in (self._buf, self._sig):
            for k, a in arrs.items():
                b = np.full((new, *a.shape[1:]), np.nan)
                b[: self._n] = a[: self._n]
                arrs[k] = b
        self._cap = new

    def append(
        self,
        t: float,
        q: np.ndarray,
        dq: np.ndarray,
        ref: Reference,
        e: np.ndarray | None,
        de: np.ndarray | None,
        tau_cmd: np.ndarray,
        tau: np.ndarray,
        V: float,
        Vdot_bound: float,
        signals: dict[str, Any],
        X: np.ndarray | None = None,
    ) -> None:
        if self._n >= self._cap:
            self._make_room()
        i, b = self._n, self._buf
        b["t"][i] = t
        b["q"][i] = q
        b["dq"][i] = dq
        b["tau_cmd"][i] = tau_cmd
        b["tau"][i] = tau
        b["V"][i] = V
        b["Vdot_bound"][i] = Vdot_bound
        if ref.q_d is not None:
            b["q_d"][i] = ref.q_d
            b["dq_d"][i] = ref.dq_d
            b["ddq_d"][i] = ref.ddq_d
        elif "X_d" in b:
            b["e"][i] = e
            b["de"][i] = de
            b["X"][i] = X
            b["X_d"][i] = ref.X_d
            b["dX_d"][i] = ref.dX_d
            b["ddX_d"][i] = ref.ddX_d
        if signals:
            sig = self._sig
            for k, v in signals.items():
                if k not in sig:
                    self._add_signal(k)
                    sig = self._sig
                sig[k][i] = v
        self._n = i + 1

    # ------------------------------------------------------------------ reading
    def fill_certificate(self, V: np.ndarray, bound: np.ndarray) -> None:
        """Set V and the V̇ bound of the first rows, from a certificate evaluated after the run
        (a student's ``lyapunov()`` in the grader's separate sandbox)."""
        n = min(len(V), self._n)
        self._epoch += 1
        self._buf["V"][:n] = V[:n]
        self._buf["Vdot_bound"][:n] = bound[:n]

    def __len__(self) -> int:
        return self._n

    def __getattr__(self, name: str) -> np.ndarray:
        buf = self.__dict__.get("_buf")
        if buf is not None and name in buf:
            return buf[name][: self._n]
        raise AttributeError(name)

    @property
    def e(self) -> np.ndarray:
        """(N, ne) tracking error: q − q_d (joint reference) or X − X_d (task reference)."""
        if self.error_space == "joint":
            return self.q - self.q_d
        return self._buf["e"][: self._n]

    @property
    def de(self) -> np.ndarray:
        if self.error_space == "joint":
            return self.dq - self.dq_d
        return self._buf["de"][: self._n]

    @property
    def signals(self) -> dict[str, np.ndarray]:
        return {k: v[: self._n] for k, v in self._sig.items()}

    @property
    def e_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e, axis=1)

    def e_at(self, rows: np.ndarray) -> np.ndarray:
        """The tracking error at the given sample indices only (the live plots' few rows)."""
        if self.error_space == "joint":
            return self.q[rows] - self.q_d[rows]
        return self._buf["e"][: self._n][rows]

    @property
    def Vdot(self) -> np.ndarray:
        """dV/dt by second-order central differences (one-sided at the ends)."""
        V, t = self.V, self.t
        if V.size < 3:
            return np.full(V.size, np.nan)
        return np.gradient(V, t, edge_order=2)

    def violations(self, rtol: float = 0.05, floor: float = 1e-4, start: int = 0) -> np.ndarray:
        """Samples where V rose faster than the theorem's bound on V̇ allows.

        Checked in integrated form, one control period at a time: the step from sample k to
        k + 1 violates the bound when ΔV_k − ∫ bound dt (trapezoid) exceeds
        ``rtol`` × (|ΔV| + |∫ bound dt|) (largest within ±5 periods) + ``floor`` × max(1, max V)
        × Δt. The relative slack covers the zero-order hold and the quadrature error when the
        state moves fast within a period (right after a set-point step); the floor, a rate of
        1e-4 of V's scale per second, hides the zero-order-hold residue that a continuous-time
        theorem ignores once V has decayed by several decades (a rise that slow is invisible on
        the plot; real violations raise V at a good fraction of its scale per second). Samples
        without a certificate (NaN) never count.

        ``start``: only samples ``start`` … N − 1 (the live plot's window; the same values as
        ``violations()[start:]``, at a cost that does not grow with the run). Values that can
        no longer change (every sample within ±5 periods recorded, V's scale the same) are kept
        from the last call, so a live plot asking again a few hundred samples later computes
        only those (a UR5 tab's 10 s window: 0.17 ms a plot update before).
        """
        N = self._n
        start = min(max(0, start), N)
        scale = self._v_scale()
        key = (self._epoch, rtol, floor, scale)
        c = self._viol
        if c is None or c.key != key or not (c.start <= start <= c.upto):
            c = self._viol = _ViolationCache(key, start, start, np.zeros(0, dtype=bool))
        fresh = self._violations(rtol, floor, c.upto, scale)  # samples c.upto … N − 1
        out = np.concatenate((c.values[start - c.start :], fresh))
        upto = max(c.upto, N - 1 - _WINDOW)  # before it, the values are final
        c.values = np.concatenate((c.values, fresh[: upto - c.upto]))
        c.upto = upto
        return out

    def _v_scale(self) -> float:
        """max(1, V's largest |value| over the recorded rows): the floor's scale, kept up to
        date row by row (the same maximum as over all rows at once)."""
        n, V = self._n, self._buf["V"]
        p = self._peak
        if p is None or p[0] != self._epoch or p[1] > n:
            p = (self._epoch, 0, 0.0)
        new = V[p[1] : n]
        new = new[np.isfinite(new)]
        peak = max(p[2], float(np.max(np.abs(new)))) if new.size else p[2]
        self._peak = (self._epoch, n, peak)
        return max(1.0, peak)

    def _violations(self, rtol: float, floor: float, start: int, scale: float) -> np.ndarray:
        """:meth:`violations` for samples ``start`` … N − 1, computed from the rows."""
        V_all = self.V
        s0 = max(0, start - _WINDOW - 1)  # the slack's window reaches back _WINDOW samples
        V, bound, t = V_all[s0:], self.Vdot_bound[s0:], self.t[s0:]
        out = np.zeros(V.size, dtype=bool)
        if V.size < 2:
            return out[start - s0 :]
        dV = np.diff(V)
        dt = np.diff(t)
        ib = 0.5 * (bound[1:] + bound[:-1]) * dt
        finite = np.isfinite(dV) & np.isfinite(ib)
        if not finite.any():
            return out[start - s0 :]
        excess = np.where(finite, dV - ib, 0.0)
        mag = np.where(finite, np.abs(dV) + np.abs(ib), 0.0)
        w = _WINDOW
        padded = np.pad(mag, w, mode="edge")
        local = padded[: mag.size].copy()  # the largest within ±w samples, one shift at a time
        for k in range(1, 2 * w + 1):  # (10× faster than a sliding_window_view's max)
            np.maximum(local, padded[k : k + mag.size], out=local)
        slack = rtol * local + floor * scale * dt
        out[:-1] = finite & (excess > slack)
        return out[start - s0 :]  # before start the edge padding left of s0 is not the run's

    # ------------------------------------------------------------------ export
    def columns(self) -> dict[str, np.ndarray]:
        """Flat, named columns (the CSV): t, q0.., dq0.., q_d0.., e0.., tau0.., V ..."""
        cols: dict[str, np.ndarray] = {"t": self.t}
        for k in ("q", "dq", "q_d", "dq_d", "ddq_d", "e", "de", "tau", "tau_cmd"):
            a = getattr(self, k)
            for j in range(a.shape[1]):
                cols[f"{k}{j}"] = a[:, j]
        if self.error_space == "task":
            for k in _TASK:
                a = getattr(self, k)
                for j in range(3):
                    cols[f"{k}{j}"] = a[:, j]
        cols["V"] = self.V
        cols["Vdot_bound"] = self.Vdot_bound
        cols["Vdot"] = self.Vdot
        for k, v in self.signals.items():
            cols[k] = v
        return cols

    def to_csv(self, path: str | Path | None = None) -> str:
        """Write (or return) the trace as CSV with a header row."""
        cols = self.columns()
        data = np.column_stack(list(cols.values())) if self._n else np.zeros((0, len(cols)))
        out = io.StringIO()
        np.savetxt(out, data, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
        text = out.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text

    def last(self, name: str) -> float | np.ndarray:
        a = getattr(self, name)
        return a[-1] if len(a) else math.nan
