"""The README's example runs, and the scenario documentation names every field."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from scenes import scenario, trajectories

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_example_runs(capsys) -> None:
    text = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S)
    assert code is not None
    lines = [ln for ln in code.group(1).splitlines() if ln.strip()]
    assert len(lines) <= 8, "the README promises eight lines"
    exec(compile(code.group(1), "README.md", "exec"), {})
    printed = capsys.readouterr().out.split()
    assert float(printed[0]) > 0.01  # the unknown payload spoils the tracking
    assert printed[2] == "True"  # and V rises above the bound


def test_scenario_doc_covers_every_field_and_trajectory() -> None:
    doc = (ROOT / "static" / "docs" / "scenarios.md").read_text()
    for cls in (
        scenario.Physics,
        scenario.Control,
        scenario.Limits,
        scenario.Noise,
        scenario.Disturbance,
        scenario.Event,
        scenario.Metrics,
    ):
        for f in dataclasses.fields(cls):
            assert re.search(rf"\b{f.name}\b", doc), f"{cls.__name__}.{f.name} undocumented"
    for kind in trajectories.TRAJECTORIES:
        assert f"`{kind}`" in doc, f"trajectory {kind} undocumented"


def test_scenario_doc_example_is_a_valid_scenario() -> None:
    doc = (ROOT / "static" / "docs" / "scenarios.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S)
    assert block is not None
    sc = scenario.loads_scenario(block.group(1))
    assert sc.robot == "planar2" and len(sc.events) == 2
