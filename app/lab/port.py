"""The lab's passivity flag of an interaction scene's port.

For a scene that touches something (``two_mass``, the UR5 at a wall), the lab shows whether
the controlled robot, seen from its contact point, is a passive port: the phase of its
driving-point impedance Z(jω) stays within ±90° at every frequency of the grid (and it is
stable alone) — see ``scenes.linearize.port_report``. A passive port cannot be destabilized by
any passive environment; a non-passive one can, and when the scene has an environment spring
the line also says what the coupled closed-loop poles do.

The report is recomputed off the session thread whenever the tab's scenario (gains, robot,
environment …) changes; until it is ready the previous line stays.
"""

from __future__ import annotations

import json
import threading
from typing import Any

import numpy as np

from scenes.linearize import PortReport, port_report
from scenes.robots import get_robot_spec
from scenes.scenario import scenario_from_dict


def _poles(p: np.ndarray) -> str:
    """The right-most pole (pair) as text, e.g. '2.87 ± 5.02j'."""
    z = p[np.argmax(p.real)]
    return f"{z.real:.3g} ± {abs(z.imag):.3g}j" if abs(z.imag) > 1e-9 else f"{z.real:.3g}"


def port_text(r: PortReport) -> str:
    """One markdown line for the lab's status panel."""
    worst = float(np.abs(r.phase_deg).max())
    stable_alone = bool(np.all(r.poles_alone.real < 0))
    if r.passive:
        text = (
            f"Port: **passive** — the phase of Z(jω) at the contact stays within ±90° "
            f"(largest {worst:.0f}°)"
        )
    elif not stable_alone:
        text = f"Port: **not passive** — unstable on its own (pole {_poles(r.poles_alone)})"
    else:
        text = f"Port: **not passive** — the phase of Z(jω) at the contact reaches {worst:.0f}°"
    if r.environment is not None and r.poles_coupled is not None:
        k, _ = r.environment
        ok = bool(np.all(r.poles_coupled.real < 0))
        verdict = "stable" if ok else "**unstable**"
        text += (
            f"; touching its environment (k_e = {k:g} N/m) the loop is {verdict} "
            f"(right-most pole {_poles(r.poles_coupled)})"
        )
    return text


class PortFlag:
    """``text(scenario_dict)``: the port line for the tab's current scenario ('' for an arm
    that touches nothing). Recomputed in a background thread when the scenario changes."""

    def __init__(self) -> None:
        self._key = ""
        self._text = ""
        self._lock = threading.Lock()
        self._busy = False
        self.computed = 0  # reports finished (tests)

    def text(self, scenario: dict[str, Any]) -> str:
        spec = get_robot_spec(scenario["robot"])
        if getattr(spec, "interaction", None) is None:
            self._key, self._text = "", ""
            return ""
        key = json.dumps(scenario, sort_keys=True, default=str)
        with self._lock:
            if key != self._key and not self._busy:
                self._key, self._busy = key, True
                threading.Thread(
                    target=self._compute, args=(json.loads(key),), daemon=True, name="lab-port"
                ).start()
            return self._text

    def _compute(self, scenario: dict[str, Any]) -> None:
        try:
            text = port_text(port_report(scenario_from_dict(scenario)))
        except Exception as ex:  # a port that cannot be linearized must not stop the tab
            text = f"Port: not computed ({type(ex).__name__}: {ex})"
        with self._lock:
            self._text = text
            self._busy = False
            self.computed += 1
