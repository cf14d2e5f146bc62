"""Static plots of a run (``plot.png``): tracking, error, torque, V(t) and controller signals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scenes.trace import Trace  # noqa: E402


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
            ax[0].plot(t, trace.q[:, j], color=c, lw=1.4, label=f"q{j}")
            ax[0].plot(t, trace.q_d[:, j], color=c, lw=1.0, ls="--")
        ax[0].set_ylabel("q, q_d [rad]")
    else:
        for j, name in enumerate("xyz"):
            c = colors[j]
            ax[0].plot(t, trace.X[:, j], color=c, lw=1.4, label=name)
            ax[0].plot(t, trace.X_d[:, j], color=c, lw=1.0, ls="--")
        ax[0].set_ylabel("X, X_d [m]")
    ax[0].legend(loc="upper right", fontsize=7, ncol=min(7, trace.ne))
    ax[0].set_title("solid: actual, dashed: reference", fontsize=8, loc="left")
    # 2. error
    unit = "rad" if trace.error_space == "joint" else "m"
    en = trace.e_norm
    top = float(np.nanmax(en)) if np.isfinite(en).any() and np.nanmax(en) > 0 else 1.0
    ax[1].semilogy(t, np.maximum(en, top * 1e-6), color="k", lw=1.2)
    ax[1].set_ylim(top * 1e-6, top * 2)
    ax[1].set_ylabel(f"‖e‖ [{unit}]")
    # 3. torque
    for j in range(trace.nv):
        c = colors[j % len(colors)]
        ax[2].plot(t, trace.tau[:, j], color=c, lw=1.0)
        if tau_limit is not None:
            ax[2].axhline(tau_limit[j], color=c, lw=0.6, ls=":")
            ax[2].axhline(-tau_limit[j], color=c, lw=0.6, ls=":")
    ax[2].set_ylabel("τ [N·m]")
    # 4. Lyapunov function
    V = trace.V
    if np.isfinite(V).any():
        ax[3].plot(t, V, color="tab:purple", lw=1.4, label="V(t)")
        bad = trace.violations()
        if bad.any():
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
            ax[4].plot(t, v, lw=1.0, label=k)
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
