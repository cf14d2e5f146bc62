"""Rolling live plots (uPlot) of a session: V(t), the tracking error, torques, the law's signals.

Each plot shows the last ``window`` seconds of the trace, thinned to at most ``max_points`` per
series. The V(t) plot marks the samples where V rose faster than the theorem's bound on V̇
allows (``Trace.violations``) as large vermillion points; a law without a certificate shows no
V. With compare mode on, the second controller's curves (reddish purple) lie over the first
(blue).
Colours: the Okabe–Ito palette, safe for the common colour-vision deficiencies.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from scenes.trace import Trace

# Okabe & Ito (2008): distinguishable with protanopia, deuteranopia and tritanopia.
OKABE_ITO = {
    "blue": "#0072B2",
    "orange": "#E69F00",
    "sky": "#56B4E9",
    "green": "#009E73",
    "yellow": "#F0E442",
    "vermillion": "#D55E00",
    "purple": "#CC79A7",
    "black": "#000000",
}
SLOT_COLOR = {"a": OKABE_ITO["blue"], "b": OKABE_ITO["purple"]}  # the compared law: purple
JOINT_COLORS = [OKABE_ITO[k] for k in ("sky", "green", "vermillion", "black", "orange", "yellow")]
FONT = "16px sans-serif"
LABEL_FONT = "bold 16px sans-serif"


def window_indices(t: np.ndarray, window: float, max_points: int) -> np.ndarray:
    """Indices of the samples in the last ``window`` s, every k-th so at most ``max_points``."""
    n = t.size
    if n == 0:
        return np.zeros(0, dtype=int)
    i0 = int(np.searchsorted(t, t[-1] - window, side="left"))
    step = max(1, math.ceil((n - i0) / max_points))
    idx = np.arange(n - 1, i0 - 1, -step)[::-1]  # always keep the newest sample
    return idx


def violation_marks(trace: Trace, idx: np.ndarray) -> np.ndarray:
    """V at the shown samples whose step violates the V̇ bound (NaN elsewhere).

    A thinned sample carries a mark when any step since the previous shown sample violated it,
    so no violation disappears in the thinning.
    """
    V = trace.V
    out = np.full(idx.size, np.nan)
    if idx.size == 0 or V.size < 2:
        return out
    i0 = int(idx[0])
    bad = trace.violations(start=i0)  # samples i0 … N − 1 only: the window, not the run
    if not bad.any():
        return out
    c = np.concatenate(([0], np.cumsum(bad)))  # c[k] = violations before sample i0 + k
    rel = idx - i0
    prev = np.concatenate(([0], rel[:-1]))
    hit = c[rel + 1] - c[prev + 1] > 0
    hit[0] = bool(bad[0])
    out[hit] = V[idx][hit]
    return out


@dataclass
class Series:
    label: str
    values: np.ndarray
    color: str
    width: float = 2.5
    dash: tuple[int, ...] | None = None
    points_only: bool = False


def _series_config(s: Series) -> dict[str, Any]:
    cfg: dict[str, Any] = {"label": s.label, "stroke": s.color, "width": s.width}
    if s.dash:
        cfg["dash"] = list(s.dash)
    if s.points_only:
        cfg.update(
            {"width": 0, "points": {"show": True, "size": 12, "fill": s.color, "stroke": s.color}}
        )
    else:
        cfg["points"] = {"show": False}
    return cfg


def plot_data(
    kind: str,
    traces: dict[str, Trace],
    *,
    window: float = 10.0,
    max_points: int = 200,
    tau_limit: np.ndarray | None = None,
) -> tuple[np.ndarray, list[Series]]:
    """(x, series) of one plot from the traces of slot "a" (and "b").

    kind: "V" (V and violation marks), "error" (‖e‖ per slot and e_i of slot a), "torque"
    (τ_i of slot a with a ± pair per distinct effort limit), "signals" (every controller
    signal of each slot).
    """
    a = traces["a"]
    idx = window_indices(a.t, window, max_points)
    x = a.t[idx]
    out: list[Series] = []

    def take(tr: Trace, arr: np.ndarray | Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Values of a trace at slot a's shown times (NaN where it has none). ``arr``: an
        array, or a function of the row indices (computed on those rows only)."""
        at = arr if callable(arr) else arr.__getitem__
        if tr is a:
            return at(idx)
        tb = tr.t
        if tb.size == 0 or x.size == 0:
            return np.full(x.size, np.nan)
        j = np.clip(np.searchsorted(tb, x - 1e-9), 0, tb.size - 1)
        v = np.array(at(j), dtype=float)
        v[np.abs(tb[j] - x) > 0.5 * a.dt + 1e-9] = np.nan
        return v

    for slot, tr in traces.items():
        name = "A" if slot == "a" else "B"
        if kind == "V":
            out.append(Series(f"V {name}", take(tr, tr.V), SLOT_COLOR[slot], width=3))
            if slot == "a":
                out.append(
                    Series(
                        "V̇ bound violated (A)",
                        violation_marks(a, idx),
                        OKABE_ITO["vermillion"],
                        points_only=True,
                    )
                )
        elif kind == "error":
            e_norm = lambda rows, tr=tr: np.linalg.norm(tr.e_at(rows), axis=1)  # noqa: E731
            out.append(Series(f"‖e‖ {name}", take(tr, e_norm), SLOT_COLOR[slot], width=3))
        elif kind == "signals":
            for k, (sname, vals) in enumerate(tr.signals.items()):
                color = JOINT_COLORS[k % len(JOINT_COLORS)] if slot == "a" else SLOT_COLOR["b"]
                out.append(
                    Series(
                        f"{sname} {name}",
                        take(tr, vals),
                        color,
                        width=2,
                        dash=None if slot == "a" else (6, 4),
                    )
                )
    if kind == "error":
        e = a.e_at(idx)
        for j in range(e.shape[1]):
            out.append(Series(f"e{j + 1} A", e[:, j], JOINT_COLORS[j % 6], width=1.5))
    if kind == "torque":
        for j in range(a.nv):
            out.append(Series(f"τ{j + 1} A", a.tau[idx, j], JOINT_COLORS[j % 6], width=2))
        if tau_limit is not None:  # one dashed pair per distinct effort limit (UR5: 150, 28)
            lims = sorted({round(float(v), 6) for v in np.asarray(tau_limit).ravel()}, reverse=True)
            for k, lim in enumerate(lims):
                tag = "" if len(lims) == 1 else f" {lim:g}"
                dash = (8, 6) if k == 0 else (3, 4)
                for sign, name in ((1.0, "+limit"), (-1.0, "−limit")):
                    out.append(
                        Series(
                            f"{name}{tag}",
                            np.full(idx.size, sign * lim),
                            OKABE_ITO["black"],
                            1.5,
                            dash,
                        )
                    )
    return x, out


PLOT_TITLES = {
    "V": ("Lyapunov function V(t)", "V"),
    "error": ("Tracking error", "e"),
    "torque": ("Joint torques τ (applied)", "τ"),  # unit: N·m, or N on prismatic joints
    "signals": ("The controller's own signals", "value"),
}


def nice(v: float, up: bool) -> float:
    """v rounded to a 1-2-5 step: up (≥ v) or down (≤ v)."""
    if v == 0.0 or not math.isfinite(v):
        return 0.0
    a = abs(v)
    p = 10.0 ** math.floor(math.log10(a))
    steps = (1.0, 2.0, 5.0, 10.0)
    away = (v > 0) == up  # round the magnitude up (away from zero) or down
    m = (
        min(x for x in steps if x * p >= a * (1 - 1e-12))
        if away
        else max(x for x in steps[:-1] if x * p <= a * (1 + 1e-12))
    )
    return math.copysign(m * p, v)


def y_range(series: list[Series]) -> tuple[float, float]:
    """A 1-2-5 range holding every finite value. uPlot is given it instead of ranging the data
    itself: its own ranging fails on a series that starts with NaN (a gap), as the violation
    marks and a compared law that stopped early do."""
    vals = [s.values[np.isfinite(s.values)] for s in series]
    vals = [v for v in vals if v.size]
    if not vals:
        return (0.0, 1.0)
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    lo_n, hi_n = (nice(lo, up=False) if lo < 0 else 0.0), nice(hi, up=True) if hi > 0 else 0.0
    if hi_n <= lo_n:
        hi_n = lo_n + (abs(lo_n) or 1.0)
    return (lo_n, hi_n)


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def decade(yr: tuple[float, float]) -> int:
    """The power of ten (a multiple of 3) a plot's values are shown in, 0 when they read well
    as they are. uPlot prints ticks with at most 3 decimals, so a range within ±0.005 would be
    labelled 0, 0, 0 …: such a plot shows its values ×10⁻³ (or ×10⁻⁶ …) and says so on the
    axis; so does one beyond ±10⁴."""
    m = max(abs(yr[0]), abs(yr[1]))
    if m == 0.0 or not math.isfinite(m) or 1e-2 <= m < 1e4:
        return 0
    return 3 * math.floor(math.log10(m) / 3)


def scaled_unit(unit: str, k: int) -> str:
    """The axis unit of values shown ×10^−k, e.g. ('rad', −3) → '×10⁻³ rad'."""
    if k == 0:
        return unit
    return (f"×10{str(k).translate(_SUPERSCRIPT)} " + unit).strip()


class RollingPlots:
    """The four live plots of a tab, inside the current viser GUI container."""

    KINDS = ("V", "error", "torque", "signals")

    def __init__(self, gui: Any, container: Any, height: int = 260) -> None:
        self.gui = gui
        self.container = container
        self.height = height
        self.handles: dict[str, Any] = {}
        self.layout: dict[str, tuple[str, ...]] = {}
        self.units: dict[str, str] = {}
        self.ranges: dict[str, tuple[float, float]] = {}
        self.decades: dict[str, int] = {}  # values shown ×10^−k (see decade)
        self.updates = 0

    def _axes(self, kind: str, unit: str) -> tuple[dict[str, Any], ...]:
        ylabel = PLOT_TITLES[kind][1] + (f" [{unit}]" if unit else "")
        common = {"font": FONT, "labelFont": LABEL_FONT, "stroke": "#222", "size": 60}
        return (
            {**common, "label": "t [s]", "labelSize": 28},
            {**common, "label": ylabel, "labelSize": 28, "size": 70},
        )

    def update(self, kind: str, x: np.ndarray, series: list[Series], unit: str = "") -> None:
        """Show new data; the plot is (re)created when its set of series changes."""
        labels = tuple(s.label for s in series)
        data = (x.astype(np.float64), *[s.values.astype(np.float64) for s in series])
        h = self.handles.get(kind)
        yr = self._sticky(kind, y_range(series))
        labels = (*labels, f"{yr[0]:g}..{yr[1]:g}")  # a new range re-creates the plot
        k = decade(yr)
        if k:  # tiny or huge values: shown ×10^−k, the axis says so
            f = 10.0**-k
            data = (data[0], *[v * f for v in data[1:]])
        shown = (yr[0] * 10.0**-k, yr[1] * 10.0**-k)
        self.decades[kind] = k
        if not series:  # nothing to show (a law without signals or without V): no plot
            if h is not None:
                h.remove()
                del self.handles[kind]
                self.layout.pop(kind, None)
            return
        if h is None or self.layout.get(kind) != labels or self.units.get(kind) != unit:
            if h is not None:
                h.remove()
            with self.container:
                self.handles[kind] = self._add(kind, data, series, scaled_unit(unit, k), shown)
            self.layout[kind] = labels
            self.units[kind] = unit
            self.ranges[kind] = yr
        else:
            h.data = data
        self.updates += 1

    def _sticky(self, kind: str, yr: tuple[float, float]) -> tuple[float, float]:
        """Keep the shown range while the data fits in it and fills a quarter of it: a plot is
        re-created (viser's uPlot does not take a new scale in place), so rarely."""
        old = self.ranges.get(kind)
        if old is None:
            return yr
        inside = old[0] <= yr[0] and yr[1] <= old[1]
        if inside and (yr[1] - yr[0]) >= 0.25 * (old[1] - old[0]):
            return old
        return yr

    @staticmethod
    def _scales(yr: tuple[float, float]) -> dict[str, Any]:
        return {"x": {"time": False}, "y": {"auto": False, "range": [yr[0], yr[1]]}}

    def _add(
        self,
        kind: str,
        data: tuple[np.ndarray, ...],
        series: list[Series],
        unit: str,
        yr: tuple[float, float],
    ) -> Any:
        cfgs = [_series_config(s) for s in series]
        return self.gui.add_uplot(
            data=data,
            series=({"label": "t [s]"}, *cfgs),
            title=PLOT_TITLES[kind][0],
            scales=self._scales(yr),
            axes=self._axes(kind, unit),
            legend={"show": True, "live": True},
            height=self.height,
            order=10 + self.KINDS.index(kind),
        )

    def clear(self) -> None:
        for h in self.handles.values():
            h.remove()
        self.handles.clear()
        self.layout.clear()
