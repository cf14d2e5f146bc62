"""The lab flags an interaction scene's contact port as passive or not, live (issue 8: "the lab
flags it passive when the phase stays within ±90°"), from the same ``port_report`` that
``motionlab ports`` writes."""

from __future__ import annotations

import pytest

from app.lab.port import PortFlag, port_text
from app.lab.presets import default_scenario_dict
from app.lab.server import LabServer
from app.lab.share import encode_state
from app.lab.wsclient import ClientPool, wait_until
from scenes.linearize import port_report
from scenes.scenario import CATALOG_DIR, load_scenario, scenario_to_dict


def _catalog(stem: str) -> dict:
    (path,) = CATALOG_DIR.glob(f"{stem}_*.toml")
    return scenario_to_dict(load_scenario(path))


def test_the_port_line_says_what_the_report_says():
    ff = port_text(port_report(load_scenario(next(CATALOG_DIR.glob("61_*.toml")))))
    assert ff.startswith("Port: **not passive**") and "reaches" in ff
    assert "k_e = 100 N/m" in ff and "**unstable**" in ff and "2.87 ± 5.02j" in ff
    pd = port_text(port_report(load_scenario(next(CATALOG_DIR.glob("62_*.toml")))))
    assert pd.startswith("Port: **passive**") and "loop is stable" in pd


def test_an_arm_that_touches_nothing_has_no_port_line():
    flag = PortFlag()
    assert flag.text(default_scenario_dict("ur5")) == ""
    assert flag.computed == 0


@pytest.fixture(scope="module")
def lab():
    server = LabServer("127.0.0.1", 0)
    pool = ClientPool()
    yield server, pool
    pool.close()
    server.stop()


def _port_lines(tab) -> list[str]:
    return [line for md in tab.markdown() for line in md.splitlines() if "Port:" in line]


def test_the_lab_shows_the_flag_and_it_follows_the_force_feedback_gain(lab):
    server, pool = lab
    code = encode_state({"scenario": _catalog("61")})
    tab = pool.connect(server.url, f"/?lab={code}")
    wait_until(lambda: any("not passive" in s for s in _port_lines(tab)), 20, "the port flag")
    (line,) = _port_lines(tab)
    assert "**unstable**" in line
    tab.set("K_f", 0.0, "GuiSliderMessage")  # no force feedback: PD alone is passive
    wait_until(
        lambda: any(s.startswith("Port: **passive**") for s in _port_lines(tab)),
        20,
        "the flag to turn passive",
    )
    (line,) = _port_lines(tab)
    assert "loop is stable" in line
    tab.close_threadsafe()
