"""``motionlab bench-lab``: the N-sessions benchmark runs against a real lab process.

A smoke run (one planar2 tab for 1 s: the numbers are not judged, they depend on the machine's
load) checks that every column is measured; the verdict "largest N at >= 20 Hz and real time"
is checked on made-up rows; the CLI refuses a bad --sessions list.
"""

from __future__ import annotations

import math

import pytest

from app.bench_lab import largest_ok, measure, report
from app.cli import main


def row(n: int, hz: float, rtf: float) -> dict[str, float]:
    return {
        "sessions": n,
        "display_hz_min": hz,
        "display_hz_median": hz,
        "rtf_min": rtf,
        "rtf_median": rtf,
        "server_cpu_percent": 10.0 * n,
        "rss_open_mb": 300.0,
        "rss_closed_mb": 250.0,
        "rss_base_mb": 250.0,
        "kib_per_s_per_tab": 40.0,
    }


def test_the_verdict_needs_20_hz_and_real_time_on_the_slowest_tab():
    rows = [row(1, 30.0, 1.0), row(5, 27.0, 0.99), row(10, 21.0, 0.90), row(15, 12.0, 0.7)]
    assert largest_ok(rows) == 5  # 10 tabs: 21 Hz but not real time
    assert largest_ok([row(1, 19.9, 1.0)]) == 0
    text = report(rows, "ur5")
    assert "largest N at >= 20 Hz display and real-time physics: 5" in text
    assert text.count("< 20 Hz or not real time") == 2


def test_one_tab_against_a_lab_process_is_measured():
    (r,) = measure([1], robot="planar2", seconds=1.0, warmup=1.5)
    assert r["sessions"] == 1
    for key, v in r.items():
        assert math.isfinite(v), key
    assert r["display_hz_min"] > 2.0  # frames that moved the arm arrived
    assert r["rtf_min"] > 0.1  # the status line's time advanced
    assert r["server_cpu_percent"] > 0.0 and r["rss_open_mb"] > 50.0


@pytest.mark.parametrize("bad", ["0", "a,b", ""])
def test_bench_lab_refuses_a_bad_sessions_list(bad, capsys):
    assert main(["bench-lab", "--sessions", bad]) == 2
    assert "--sessions expects" in capsys.readouterr().err
