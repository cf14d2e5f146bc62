"""Rolling live plots (uPlot) of a session: V(t), the tracking error, torques, the law's signals.

Each plot shows the last ``window`` seconds of the trace, thinned to at most ``max_points`` per
series. The V(t) plot marks the samples where V rose faster than the theorem's bound on V̇
allows (``Trace.violations``) as large vermillion points; a law without a certificate shows no
V. With compare mode on, the second controller's curves (reddish purple, dashed) lie over the
first (blue); its V has an axis of its own on the right (the two V's can differ by 10³).
The law's own signals are grouped (:mod:`app.lab.signals`): estimates against the true values,
monitors against their limit, flags as one strip — one plot per group, with its symbol and unit.

Values below a floor tied to the plot (10⁻⁹ of the largest value the run has shown on that
axis, and 10⁻¹² absolutely) are shown as 0: round-off of a settled run (V ≈ 10⁻²⁷) is zero,
not a curve on an axis ×10⁻²⁷. A plot's range, unit or series change in place (new props of
the same uPlot element): the plot is never removed and added again, so it never shows blank.
Colours: the Okabe–Ito palette, safe for the common colour-vision deficiencies.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from viser._messages import GuiUpdateMessage

from app.lab.signals import GROUPS, group_signals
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
DARK_YELLOW = "#8C6D00"  # Okabe–Ito's yellow is too light on white for a thin line
JOINT_COLORS = [OKABE_ITO[k] for k in ("sky", "green", "vermillion", "orange", "black")]
JOINT_COLORS.append(DARK_YELLOW)
# signal groups: the pair of an estimate and its true value share one of these
PAIR_COLORS = [OKABE_ITO[k] for k in ("blue", "vermillion", "green", "orange", "sky", "black")]
LIMIT_COLOR = "#555555"
FONT = "15px sans-serif"
LABEL_FONT = "bold 15px sans-serif"
B_DASH = (7, 4)  # the compared law's curves
REFRESH_S = 1.0  # s: a chart whose props have not changed gets them again (RollingPlots._stale)
REL_FLOOR = 1e-9  # of the largest |value| the run has shown on an axis: below it, 0
ABS_FLOOR = 1e-12


def send_data(h: Any, data: tuple[np.ndarray, ...]) -> None:
    """``h.data = data`` for a uPlot handle, queued as its setter would queue it but without
    the setter's per-assignment cast: viser 1.1.1 walks the tuple against its type hint and
    builds ``npt.NDArray[...]`` aliases to compare for every array, 0.67 ms of a 1.3 ms plot
    update of a UR5 tab (cProfile; static/docs/cluster.md). ``data``: float64 arrays made for
    this update (nothing else holds them, so the message needs no copy). viser internals, as
    the arm's joint frames (app.lab.scene3d); tests/test_lab_plot_scale.py compares the message
    with the setter's."""
    impl = h._impl
    if impl.removed:
        return
    impl.props.data = data
    impl.gui_api._websock_interface.queue_message(GuiUpdateMessage(impl.uuid, {"data": data}))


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
    scale: str = "y"  # "yB": the right-hand axis (the compared law's V)


@dataclass
class Plot:
    """One live plot: what :class:`RollingPlots` shows under ``key``."""

    key: str  # "V", "error", "torque" or "sig:<group>"
    title: str
    symbol: str  # y axis: symbol [unit]
    unit: str
    x: np.ndarray
    series: list[Series]
    flags: bool = False  # a strip of 0/1 flags, one row each (no y axis, legend without values)
    right: str = ""  # symbol of the right-hand axis ("yB" series), "" without one
    x_range: tuple[float, float] | None = None  # the time axis (None: from the data)


def x_range(
    t_last: float, duration: float, window: float = 10.0, step: float = 1.0
) -> tuple[float, float]:
    """The time axis of the live plots: the whole run when it fits the window (the curve
    fills it from the left, as on an oscilloscope), else the last ``window`` s, moving on in
    whole ``step`` s (so the axis changes once a second, not with every frame)."""
    if duration <= window + 1e-9:
        return (0.0, float(duration))
    hi = max(window, math.ceil(max(t_last, 0.0) / step - 1e-9) * step)
    return (hi - window, hi)


def _series_config(s: Series) -> dict[str, Any]:
    cfg: dict[str, Any] = {"label": s.label, "stroke": s.color, "width": s.width}
    if s.scale != "y":
        cfg["scale"] = s.scale
    if s.dash:
        cfg["dash"] = list(s.dash)
    if s.points_only:
        cfg.update(
            {"width": 0, "points": {"show": True, "size": 12, "fill": s.color, "stroke": s.color}}
        )
    else:
        cfg["points"] = {"show": False}
    return cfg


def _taker(a: Trace, idx: np.ndarray, x: np.ndarray) -> Callable[..., np.ndarray]:
    def take(tr: Trace, arr: np.ndarray | Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """Values of a trace at slot a's shown times (NaN where it has none). ``arr``: an
        array, or a function of the row indices (computed on those rows only)."""
        at = arr if callable(arr) else arr.__getitem__
        if tr is a:
            return np.asarray(at(idx), dtype=float)
        tb = tr.t
        if tb.size == 0 or x.size == 0:
            return np.full(x.size, np.nan)
        j = np.clip(np.searchsorted(tb, x - 1e-9), 0, tb.size - 1)
        v = np.array(at(j), dtype=float)
        v[np.abs(tb[j] - x) > 0.5 * a.dt + 1e-9] = np.nan
        return v

    return take


def plot_data(
    kind: str,
    traces: dict[str, Trace],
    *,
    window: float = 10.0,
    max_points: int = 200,
    tau_limit: np.ndarray | None = None,
) -> tuple[np.ndarray, list[Series]]:
    """(x, series) of one plot from the traces of slot "a" (and "b").

    kind: "V" (V and violation marks; the compared law's V on the right-hand axis "yB"),
    "error" (‖e‖ per slot and e_i of slot a), "torque" (τ_i of slot a with a ± pair per
    distinct effort limit). The compared law's curves are dashed.
    """
    a = traces["a"]
    idx = window_indices(a.t, window, max_points)
    x = a.t[idx]
    take = _taker(a, idx, x)
    out: list[Series] = []
    for slot, tr in traces.items():
        name, dash = ("A", None) if slot == "a" else ("B", B_DASH)
        if kind == "V":
            scale = "y" if slot == "a" else "yB"
            label = "V A" if slot == "a" else "V B (dashed, right axis)"
            out.append(Series(label, take(tr, tr.V), SLOT_COLOR[slot], 3, dash, scale=scale))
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
            label = f"‖e‖ {name}" + (" (dashed)" if dash else "")
            out.append(Series(label, take(tr, e_norm), SLOT_COLOR[slot], 3, dash))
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
                ldash = (8, 6) if k == 0 else (3, 4)
                for sign, lname in ((1.0, "+limit"), (-1.0, "−limit")):
                    out.append(
                        Series(
                            f"{lname}{tag}",
                            np.full(idx.size, sign * lim),
                            LIMIT_COLOR,
                            1.5,
                            ldash,
                        )
                    )
    return x, out


def signal_plots(
    traces: dict[str, Trace], *, window: float = 10.0, max_points: int = 200
) -> list[Plot]:
    """The law's own signals, one plot per group (app.lab.signals): estimates solid and their
    true value dashed in the same colour, a limit as a grey dashed line, flags as one strip.
    The compared law's signals (slot "b") are drawn in the same colours, dotted, its true
    values only where they are not the plant's (a plant quantity is the same for both)."""
    a = traces["a"]
    idx = window_indices(a.t, window, max_points)
    x = a.t[idx]
    take = _taker(a, idx, x)
    by_group: dict[str, list[Series]] = {}
    for slot, tr in traces.items():
        sig = tr.signals
        names = [n for n, v in sig.items() if np.isfinite(v).any()]
        for group, infos in group_signals(names):
            rows = by_group.setdefault(group.key, [])
            flags = [i for i in infos if i.role == "flag"]
            for info in infos:
                if slot == "b" and info.role == "true" and group.kind == "estimates":
                    continue  # the plant's value: A's line is B's too
                v = take(tr, sig[info.name])
                color = PAIR_COLORS[info.pair % len(PAIR_COLORS)]
                width, dash = 2.5, None
                if info.role == "true":
                    width, dash = 2.0, (8, 5)
                elif info.role == "limit":
                    color, width, dash = LIMIT_COLOR, 2.0, (4, 4)
                elif info.role == "flag":
                    k = flags.index(info)
                    color = PAIR_COLORS[k % len(PAIR_COLORS)]
                    row = len(flags) - 1 - k  # the first flag on the top row
                    v = row + 0.15 + 0.7 * np.where(np.isfinite(v), (v > 0.5).astype(float), np.nan)
                    width = 3.0
                label = info.label
                if slot == "b":
                    dash, label = (2, 3), f"{label} · B (dotted)"
                rows.append(Series(label, v, color, width, dash))
            if group.key == "d_over_K" and slot == "a":
                rows.append(Series("1 (K_i = |d_i|)", np.ones(x.size), LIMIT_COLOR, 2.0, (4, 4)))
            if group.key == "eta_over_rho" and slot == "a":
                rows.append(Series("1 (|η_i| = ρ_i)", np.ones(x.size), LIMIT_COLOR, 2.0, (4, 4)))
    out = []
    for key, series in sorted(by_group.items(), key=lambda kv: GROUPS[kv[0]].order):
        g = GROUPS[key]
        out.append(
            Plot(f"sig:{key}", g.title, g.symbol, g.unit, x, series, flags=g.kind == "flags")
        )
    return out


PLOT_TITLES = {
    "V": ("Lyapunov function V(t)", "V"),
    "error": ("Tracking error", "e"),
    "torque": ("Joint torques τ (applied)", "τ"),  # unit: N·m, or N on prismatic joints
}


def live_plots(
    traces: dict[str, Trace],
    *,
    units: dict[str, str],
    tau_limit: np.ndarray | None = None,
    certified: bool = True,
    duration: float | None = None,
    window: float = 10.0,
    max_points: int = 200,
) -> list[Plot]:
    """Every live plot of the traces: V (when the law has a certificate), the error, the
    torques and the signal groups. ``units``: {"error": …, "torque": …}. Before the first
    control step (an empty trace) the plots are there, empty: nothing moves when the run
    starts."""
    out = []
    empty = len(traces["a"]) == 0
    for kind in ("V", "error", "torque"):
        x, series = plot_data(
            kind, traces, window=window, max_points=max_points, tau_limit=tau_limit
        )
        if empty:  # one point at t = 0: viser's uPlot ranges x badly from no data at all
            x = np.zeros(1)
            for s_ in series:
                s_.values = np.full(1, np.nan)
        else:  # uPlot cannot range a series with no finite value: leave such out
            series = [s for s in series if np.isfinite(s.values).any() or s.points_only]
        if kind == "V" and not certified:
            continue  # no certificate: no V(t) plot
        title, sym = PLOT_TITLES[kind]
        right = "V B" if any(s.scale == "yB" for s in series) else ""
        out.append(Plot(kind, title, sym, units.get(kind, ""), x, series, right=right))
    out += signal_plots(traces, window=window, max_points=max_points)
    if duration is not None:
        t = traces["a"].t
        xr = x_range(float(t[-1]) if t.size else 0.0, duration, window)
        for p in out:
            p.x_range = xr
    return out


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
    """The live plots of a tab. ``place(key)`` gives the GUI container and the height of a
    plot (a compact embedded lab puts V and the error under its run buttons and the others in
    a tab of their own); by default every plot goes in ``container``, ``height`` px high."""

    KINDS = ("V", "error", "torque")

    def __init__(
        self,
        gui: Any,
        container: Any,
        height: int = 260,
        *,
        place: Callable[[str], tuple[Any, int]] | None = None,
        compact: bool = False,
    ) -> None:
        self.gui = gui
        self.container = container
        self.height = height
        self.place = place or (lambda key: (self.container, self.height))
        self.compact = compact
        self.handles: dict[str, Any] = {}
        self.config: dict[str, tuple[Any, ...]] = {}  # key → what the props were made from
        self.units: dict[str, str] = {}
        self.ranges: dict[str, tuple[float, float]] = {}  # per key (y) and key + ":yB"
        self.decades: dict[str, int] = {}  # values shown ×10^−k (see decade)
        self.peaks: dict[str, float] = {}  # largest |value| of this run per axis (the floor)
        self.updates = 0
        self.created = 0  # uPlot elements made (a re-range changes props, it makes none)
        # key → when its chart's props were last sent (see _stale: its x axis's ticks are laid
        # out for the width the chart had then)
        self.props_sent: dict[str, float] = {}
        self.clock: Callable[[], float] = time.monotonic

    # ------------------------------------------------------------------ axes
    def _axis(self, label: str, **extra: Any) -> dict[str, Any]:
        size = 56 if self.compact else 66
        return {
            "font": FONT,
            "labelFont": LABEL_FONT,
            "stroke": "#222",
            "label": label,
            "labelSize": 22 if self.compact else 26,
            "size": size,
            **extra,
        }

    def _time_axis(self) -> dict[str, Any]:
        """The x axis; compact (embedded): a smaller label."""
        if self.compact:
            return self._axis("t [s]", size=34, labelSize=18, labelFont="bold 13px sans-serif")
        return self._axis("t [s]")

    def _floor(self, key: str, values: list[np.ndarray]) -> float:
        finite = [np.abs(v[np.isfinite(v)]) for v in values]
        peak = max([float(f.max()) for f in finite if f.size] + [self.peaks.get(key, 0.0)])
        self.peaks[key] = peak
        return max(ABS_FLOOR, REL_FLOOR * peak)

    def forget_run(self) -> None:
        """A new run (a reset or a rebuild): the floors start again; the plots stay."""
        self.peaks.clear()

    # ------------------------------------------------------------------ updates
    def update(
        self, kind: str, x: np.ndarray, series: list[Series], unit: str = "", **plot: Any
    ) -> None:
        """Show one plot (see :meth:`show`); ``plot``: the other fields of :class:`Plot`."""
        title, sym = PLOT_TITLES.get(kind, (plot.pop("title", kind), plot.pop("symbol", "")))
        plot.pop("title", None)
        plot.pop("symbol", None)
        self._show(Plot(kind, title, sym, unit, x, series, **plot))

    def show(self, plots: list[Plot]) -> None:
        """Make the tab's plots these: each updated in place, a plot no longer listed (a law
        without signals, a V without certificate) removed."""
        keys = {p.key for p in plots}
        for key in [k for k in self.handles if k not in keys]:
            self.handles.pop(key).remove()
            self.config.pop(key, None)
            self.props_sent.pop(key, None)
        for p in plots:
            self._show(p)

    def _show(self, p: Plot) -> None:
        if not p.series:
            if p.key in self.handles:
                self.handles.pop(p.key).remove()
                self.config.pop(p.key, None)
                self.props_sent.pop(p.key, None)
            return
        x = p.x.astype(np.float64)
        columns = [s.values.astype(np.float64) for s in p.series]
        scales: dict[str, Any] = {"x": {"time": False}}
        if p.x_range is not None:  # fixed: viser's uPlot keeps no zoom state to go wrong
            scales["x"] = {"time": False, "auto": False, "range": list(p.x_range)}
        axes: list[dict[str, Any]] = [self._time_axis()]
        if p.flags:
            n = len(p.series)
            scales["y"] = {"auto": False, "range": [0.0, float(n)]}
            axes.append(self._axis("", show=False, size=8))
            shown_ranges: tuple[Any, ...] = ((0.0, float(n)),)
        else:
            shown_ranges = ()
            for scale in ("y", "yB") if p.right else ("y",):
                cols = [i for i, s in enumerate(p.series) if s.scale == scale]
                rkey = p.key if scale == "y" else f"{p.key}:yB"
                floor = self._floor(rkey, [columns[i] for i in cols])
                for i in cols:  # round-off is zero
                    c = columns[i]
                    columns[i] = np.where(np.abs(c) < floor, 0.0, c)
                yr = self._sticky(rkey, y_range([Series("", columns[i], "") for i in cols]))
                self.ranges[rkey] = yr
                k = decade(yr)
                self.decades[rkey] = k
                f = 10.0**-k
                for i in cols:
                    columns[i] = columns[i] * f
                lo, hi = yr[0] * f, yr[1] * f
                scales[scale] = {"auto": False, "range": [lo, hi]}
                sym = p.symbol if scale == "y" else p.right
                unit = scaled_unit(p.unit, k)
                label = sym + (f" [{unit}]" if unit else "")
                if scale == "y":
                    axes.append(self._axis(label))
                else:
                    axes.append(
                        self._axis(
                            label, scale="yB", side=1, stroke=SLOT_COLOR["b"], grid={"show": False}
                        )
                    )
                shown_ranges += ((lo, hi),)
        data = (x, *columns)
        series_cfg = ({"label": "t [s]"}, *[_series_config(s) for s in p.series])
        # labels only: live values read "--" until the pointer is over the plot, and take room
        legend = {"show": True, "live": False}
        config = (p.title, series_cfg, shown_ranges, p.x_range, tuple(a["label"] for a in axes))
        self.units[p.key] = p.unit
        h = self.handles.get(p.key)
        if h is None:
            container, height = self.place(p.key)
            if p.flags:
                height = 96 + 30 * len(p.series)  # one row a flag
            order = {"V": 10.0, "error": 11.0, "torque": 12.0}.get(p.key, 13.0)
            if p.key.startswith("sig:"):
                order += GROUPS[p.key[4:]].order / 100.0
            with container:
                self.handles[p.key] = self.gui.add_uplot(
                    data=data,
                    series=series_cfg,
                    title=p.title,
                    scales=scales,
                    axes=tuple(axes),
                    legend=legend,
                    height=height,
                    order=order,
                    padding=(14, 18, 0, 4),  # room for the top tick's label
                )
            self.created += 1
            self.props_sent[p.key] = self.clock()
        elif self.config.get(p.key) != config or self._stale(p.key):
            # in place: the element stays, the chart is redrawn with the new props
            self.props_sent[p.key] = self.clock()
            h.title = p.title
            h.series = series_cfg
            h.scales = scales
            h.axes = tuple(axes)
            h.legend = legend
            h.data = data
        else:
            send_data(h, data)
        self.config[p.key] = config
        self.updates += 1

    def _stale(self, key: str) -> bool:
        """The chart's props were last sent REFRESH_S ago or more: they are sent again (viser's
        page makes the chart anew; 0.5 ms of the server's CPU against 0.1 ms for the data
        alone, measured). viser's page draws a chart's time ticks and vertical grid for the
        width its panel had when the chart was made, and again only when the x scale changes
        (seen in browser shots: a chart made as its tab opened, and one in the folded "More
        plots" panel opened later, had none while the time axis stayed at [0, 10] s, the first
        10 s of a long run). Past them the axis moves every second anyway, so a chart is made
        about once a second either way."""
        sent = self.props_sent.get(key)
        return sent is not None and self.clock() - sent >= REFRESH_S

    def _sticky(self, key: str, yr: tuple[float, float]) -> tuple[float, float]:
        """Keep the shown range while the data fits in it and fills more than 30 % of it (a new
        range redraws the chart: rarely)."""
        old = self.ranges.get(key)
        if old is None:
            return yr
        inside = old[0] <= yr[0] and yr[1] <= old[1]
        if inside and (yr[1] - yr[0]) > 0.3 * (old[1] - old[0]):
            return old
        return yr

    def clear(self) -> None:
        for h in self.handles.values():
            h.remove()
        self.handles.clear()
        self.config.clear()
        self.ranges.clear()
        self.peaks.clear()
