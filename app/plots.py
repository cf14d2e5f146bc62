"""Static plots of a run (``plot.png``): tracking, error, torque, V(t) and controller signals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scenes.trace import Trace  # noqa: E402

MAX_BUCKETS = 4000  # a long run's lines are drawn from at most 2 × this many points each


def envelope(t: np.ndarray, y: np.ndarray, buckets: int = MAX_BUCKETS) -> tuple[Any, Any]:
    """(t, y) thinned for drawing: the smallest and the largest sample of each of ``buckets``
    equal runs of samples, in time order, so a single-sample spike still shows. Short series
    are returned as they are; all-NaN runs stay NaN (a gap)."""
    n = y.size
    if n <= 2 * buckets:
        return t, y
    k = -(-n // buckets)  # samples per bucket
    rows = -(-n // k)
    pad = rows * k - n
    Y = np.concatenate((y, np.full(pad, np.nan))).reshape(rows, k)
    nan = np.isnan(Y)
    lo = np.where(nan, np.inf, Y).argmin(axis=1)
    hi = np.where(nan, -np.inf, Y).argmax(axis=1)
    base = np.arange(rows) * k
    idx = np.sort(np.stack((base + lo, base + hi), axis=1), axis=1).ravel()
    idx = np.minimum(idx, n - 1)
    return t[idx], y[idx]


def plot_trace(
    trace: Trace,
    path: str | Path,
    *,
    title: str = "",
    tau_limit: np.ndarray | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Write a multi-panel PNG of a run and return its path."""
    t = trace.t
    sig = {k: v for k, v in trace.signals.items() if np.isfinite(v).any()}
    rows = 4 + (1 if sig else 0)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.3 * rows), sharex=True, squeeze=False)
    ax = axes[:, 0]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # 1. tracking
    if trace.error_space == "joint":
        for j in range(trace.nv):
            c = colors[j % len(colors)]
            ax[0].plot(*envelope(t, trace.q[:, j]), color=c, lw=1.4, label=f"q{j}")
            ax[0].plot(*envelope(t, trace.q_d[:, j]), color=c, lw=1.0, ls="--")
        ax[0].set_ylabel("q, q_d [rad]")
    else:
        for j, name in enumerate("xyz"):
            c = colors[j]
            ax[0].plot(*envelope(t, trace.X[:, j]), color=c, lw=1.4, label=name)
            ax[0].plot(*envelope(t, trace.X_d[:, j]), color=c, lw=1.0, ls="--")
        ax[0].set_ylabel("X, X_d [m]")
    ax[0].legend(loc="upper right", fontsize=7, ncol=min(7, trace.ne))
    ax[0].set_title("solid: actual, dashed: reference", fontsize=8, loc="left")
    # 2. error
    unit = "rad" if trace.error_space == "joint" else "m"
    en = trace.e_norm
    top = float(np.nanmax(en)) if np.isfinite(en).any() and np.nanmax(en) > 0 else 1.0
    ax[1].semilogy(*envelope(t, np.maximum(en, top * 1e-6)), color="k", lw=1.2)
    ax[1].set_ylim(top * 1e-6, top * 2)
    ax[1].set_ylabel(f"‖e‖ [{unit}]")
    # 3. torque
    for j in range(trace.nv):
        c = colors[j % len(colors)]
        ax[2].plot(*envelope(t, trace.tau[:, j]), color=c, lw=1.0)
        if tau_limit is not None:
            ax[2].axhline(tau_limit[j], color=c, lw=0.6, ls=":")
            ax[2].axhline(-tau_limit[j], color=c, lw=0.6, ls=":")
    ax[2].set_ylabel("τ [N·m]")
    # 4. Lyapunov function
    V = trace.V
    if np.isfinite(V).any():
        ax[3].plot(*envelope(t, V), color="tab:purple", lw=1.4, label="V(t)")
        bad = np.flatnonzero(trace.violations())
        if bad.size:
            bad = bad[:: -(-bad.size // MAX_BUCKETS)]  # at most MAX_BUCKETS marks
            ax[3].plot(t[bad], V[bad], "r.", ms=3, label="V̇ above the theorem's bound")
        ax[3].legend(loc="upper right", fontsize=7)
        ax[3].set_ylabel("V")
    else:
        ax[3].text(
            0.5,
            0.5,
            "this law has no Lyapunov certificate",
            ha="center",
            va="center",
            transform=ax[3].transAxes,
        )
        ax[3].set_yticks([])
    # 5. controller signals
    if sig:
        for k, v in list(sig.items())[:8]:
            ax[4].plot(*envelope(t, v), lw=1.0, label=k)
        ax[4].legend(loc="upper right", fontsize=7, ncol=2)
        ax[4].set_ylabel("signals")
    ax[-1].set_xlabel("t [s]")
    head = title
    if metrics is not None:
        head += f"   status: {metrics.get('status')}"
        if metrics.get("rms_error") is not None:
            head += f"   rms ‖e‖ = {metrics['rms_error']:.3g} {unit}"
    fig.suptitle(head, fontsize=10)
    if trace.status != "ok" and trace.message:
        fig.text(0.01, 0.005, trace.message[:160], fontsize=7, color="red")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
