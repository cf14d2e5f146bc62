"""Absurd sizes in a scenario are refused before anything runs, and a long run's plot is drawn
from a bounded number of points that still shows every spike."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.lab.presets import default_scenario_dict
from app.plots import MAX_BUCKETS, envelope, plot_trace
from controllers.base import Reference
from scenes.scenario import MAX_EVENTS, MAX_SAMPLES, ScenarioError, scenario_from_dict
from scenes.trace import Trace
from scenes.trajectories import MAX_HARMONICS


def test_a_run_that_would_record_too_many_samples_is_refused():
    d = default_scenario_dict("panda")
    d["duration"] = 3000.0
    d["physics"]["dt"] = 5e-4  # 6·10⁶ physics steps: allowed ...
    with pytest.raises(ScenarioError, match=r"6e\+06 control periods; at most 4e\+06"):
        scenario_from_dict(d)  # ... but every one of them recorded is not
    d["control"] = {"rate": 1000.0}  # the same run recording at 1 kHz: 3·10⁶ rows
    assert scenario_from_dict(d).duration == 3000.0
    assert MAX_SAMPLES == 4_000_000


def test_a_multisine_with_a_hundred_thousand_frequencies_is_refused():
    d = default_scenario_dict("planar2")
    k = 100_000
    f = list(np.linspace(0.1, 10.0, k))
    d["trajectory"] = {"type": "multisine", "frequencies": f, "amplitudes": [[0.01] * k] * 2}
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=f"100000 frequencies; at most {MAX_HARMONICS}"):
        scenario_from_dict(d)
    assert time.perf_counter() - t0 < 5.0
    k = MAX_HARMONICS
    f = list(np.linspace(0.1, 10.0, k))
    d["trajectory"] = {"type": "multisine", "frequencies": f, "amplitudes": [[0.01] * k] * 2}
    assert scenario_from_dict(d).trajectory.kind == "multisine"


def test_too_many_events_are_refused():
    d = default_scenario_dict("planar2")
    d["events"] = [{"t": 1e-4 * i, "push": [1.0, 0.0]} for i in range(MAX_EVENTS + 1)]
    with pytest.raises(ScenarioError, match=f"{MAX_EVENTS + 1} events; at most {MAX_EVENTS}"):
        scenario_from_dict(d)


def test_the_envelope_keeps_spikes_and_order_and_leaves_short_series_alone():
    t = np.arange(10) * 1.0
    y = np.sin(t)
    assert envelope(t, y)[1] is y
    n = 1_000_003
    t = np.arange(n) * 1e-3
    y = np.sin(t)
    y[777_777] = 50.0  # a one-sample spike
    y[123_456] = -50.0
    y[500_000:500_010] = np.nan
    te, ye = envelope(t, y)
    assert te.size <= 2 * MAX_BUCKETS and np.all(np.diff(te) >= 0)
    assert np.nanmax(ye) == 50.0 and np.nanmin(ye) == -50.0
    assert te[0] == 0.0 and te[-1] <= t[-1]
    assert set(ye[np.isfinite(ye)]) <= set(y[np.isfinite(y)])  # samples, not averages


def test_a_million_sample_run_plots_in_bounded_time(tmp_path):
    n = 1_000_000
    tr = Trace(nv=2, capacity=n)
    z = np.zeros(2)
    tr.append(0.0, z, z, Reference(q_d=z, dq_d=z, ddq_d=z), None, None, z, z, 1.0, -1.0, {})
    t = np.arange(n) * 1e-3  # the rows a 1000 s run records, written straight into the buffers
    b = tr._buf
    b["t"][:] = t
    for k in ("q", "dq", "q_d", "tau", "tau_cmd"):
        b[k][:] = np.column_stack((np.sin(t), np.cos(3 * t)))
    b["dq_d"][:] = b["ddq_d"][:] = 0.0
    b["V"][:] = np.exp(-t / 100.0)
    b["Vdot_bound"][:] = -b["V"] / 100.0
    tr._n = n
    t0 = time.perf_counter()
    out = plot_trace(tr, tmp_path / "plot.png", title="a long run")
    took = time.perf_counter() - t0
    assert out.stat().st_size > 10_000
    assert took < 30.0, f"plotting 10⁶ samples took {took:.1f} s"
    print(f"plot of 10⁶ samples: {took:.1f} s")
