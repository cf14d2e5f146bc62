"""The port plot (``motionlab ports``): |Z(jω)| and the phase of Z with the passive band."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scenes.linearize import PortReport  # noqa: E402


def plot_port(report: PortReport, path: str | Path) -> Path:
    """Write a two-panel PNG: magnitude and phase of the driving-point impedance."""
    w = report.omega
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a0.loglog(w, np.abs(report.Z), lw=1.4)
    a0.set_ylabel("|Z(jω)| [N·s/m]")
    ph = report.phase_deg.copy()
    ph[1:][np.abs(np.diff(ph)) > 180.0] = np.nan  # do not draw the wrap from +180° to −180°
    a1.semilogx(w, ph, lw=1.4, color="C1")
    a1.axhspan(-90.0, 90.0, color="C2", alpha=0.12, label="passive band ±90°")
    a1.axhline(90.0, color="C2", lw=0.8)
    a1.axhline(-90.0, color="C2", lw=0.8)
    a1.set_ylim(-185.0, 185.0)
    a1.set_yticks([-180, -90, 0, 90, 180])
    a1.set_ylabel("phase of Z [deg]")
    a1.set_xlabel("ω [rad/s]")
    a1.legend(loc="lower left")
    verdict = "passive" if report.passive else "NOT passive"
    coupled = ""
    if report.poles_coupled is not None and report.environment is not None:
        stable = bool(np.all(report.poles_coupled.real < 0))
        coupled = (
            f"; on k_e = {report.environment[0]:g} N/m: "
            f"{'stable' if stable else 'UNSTABLE'} (max Re λ = "
            f"{report.poles_coupled.real.max():.3g} 1/s)"
        )
    a0.set_title(
        f"{report.scenario}\nport along {report.direction}: {verdict}{coupled}", fontsize=9
    )
    for a in (a0, a1):
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
