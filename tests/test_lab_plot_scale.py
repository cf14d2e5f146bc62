"""Tiny or huge values in a live plot are shown ×10^k with the power on the axis: uPlot prints
ticks with at most three decimals, so a V(t) that has decayed to 10⁻⁴ would otherwise be
labelled 0, 0, 0, 0 (seen in a screenshot of a settled planar2 run)."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
import viser

from app.lab.plots import RollingPlots, Series, decade, scaled_unit


def test_decade_leaves_readable_ranges_alone():
    assert decade((0.0, 1.0)) == decade((-0.02, 0.01)) == decade((0.0, 5000.0)) == 0
    assert decade((0.0, 5e-4)) == -6 and decade((0.0, 5e-3)) == -3 and decade((-2e-3, 0)) == -3
    assert decade((0.0, 2e5)) == 3 and decade((0.0, 0.0)) == 0
    assert scaled_unit("rad", -3) == "×10⁻³ rad" and scaled_unit("", -6) == "×10⁻⁶"
    assert scaled_unit("N", 0) == "N"


@pytest.fixture(scope="module")
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.mark.parametrize("peak", [3e-4, 0.4, 2e5])
def test_the_plot_shows_scaled_values_and_says_so(server, peak):
    plots = RollingPlots(server.gui, server.gui.add_folder(f"p{peak}"))
    x = np.linspace(0.0, 1.0, 50)
    v = peak * np.exp(-3 * x)
    plots.update("error", x, [Series("‖e‖ A", v, "#0072B2")], unit="rad")
    h = plots.handles["error"]
    k = decade(plots.ranges["error"])
    label = h.axes[1]["label"]
    lo, hi = h.scales["y"]["range"]
    shown = np.asarray(h.data[1])
    np.testing.assert_allclose(shown, v * 10.0**-k)  # the values as the axis labels them
    assert 1.0 <= hi < 1000.0 or k == 0
    assert lo <= shown.min() and shown.max() <= hi
    if k == 0:
        assert label == "e [rad]"
    else:
        assert label == f"e [{scaled_unit('rad', k)}]" and "×10" in label
    plots.update("error", x, [Series("‖e‖ A", 0.5 * v, "#0072B2")], unit="rad")  # in place
    np.testing.assert_allclose(np.asarray(plots.handles["error"].data[1]), 0.5 * v * 10.0**-k)


@contextmanager
def queued(h: Any) -> Any:
    """The messages a uPlot handle's GUI queues meanwhile (they are still sent)."""
    queue = h._impl.gui_api._websock_interface
    sent: list = []
    real: Callable[[Any], Any] = queue.queue_message
    queue.queue_message = lambda m: (sent.append(m), real(m))[1]
    try:
        yield sent
    finally:
        queue.queue_message = real


def test_the_lean_data_update_queues_what_the_setter_queues(server):
    """RollingPlots sends a plot's new window through send_data, not the handle's setter (viser
    1.1.1 internals: the handle's props, its uuid and the GUI's message queue). The message and
    the handle's state must be the setter's, or the tab would draw something else."""
    plots = RollingPlots(server.gui, server.gui.add_folder("lean"))
    x = np.linspace(0.0, 1.0, 40)
    plots.update("error", x, [Series("‖e‖", np.sin(x), "#0072B2")], unit="rad")
    h = plots.handles["error"]
    with queued(h) as sent:
        data = (x.copy(), np.cos(x))
        h.data = data  # the stock setter
        plots.update("error", x, [Series("‖e‖", np.cos(x), "#0072B2")], unit="rad")
    assert len(sent) == 2, "one message each (the second update changed only the data)"
    stock, lean = sent
    assert type(stock) is type(lean) and stock.uuid == lean.uuid == h._impl.uuid
    assert stock.updates.keys() == lean.updates.keys() == {"data"}
    for a, b in zip(stock.updates["data"], lean.updates["data"], strict=True):
        assert a.dtype == b.dtype == np.float64
        np.testing.assert_array_equal(a, b)
    for a, b in zip(h.data, lean.updates["data"], strict=True):  # the handle holds it too
        np.testing.assert_array_equal(a, b)


def test_a_chart_whose_props_stay_gets_them_again_every_refresh(server):
    """viser's page draws a chart's time ticks for the width its panel had when the chart was
    made, and again only when the x scale changes: in the first 10 s of a long run (the time
    axis fixed at [0, 10] s) a chart made as the tab opened, or one in the folded "More plots"
    panel opened later, showed no time ticks nor vertical grid (browser shots). Props that
    stay are sent again every REFRESH_S; between, only the data."""
    from app.lab.plots import REFRESH_S

    plots = RollingPlots(server.gui, server.gui.add_folder("refresh"))
    now = [100.0]
    plots.clock = lambda: now[0]
    x = np.linspace(0.0, 1.0, 40)

    def update() -> list[set[str]]:
        h = plots.handles.get("error")
        if h is None:
            plots.update(
                "error", x, [Series("‖e‖", np.sin(x), "#0072B2")], unit="rad", x_range=(0.0, 10.0)
            )
            return []
        with queued(h) as sent:
            plots.update(
                "error", x, [Series("‖e‖", np.sin(x), "#0072B2")], unit="rad", x_range=(0.0, 10.0)
            )
        return [set(m.updates) for m in sent]

    update()  # made
    for _ in range(3):
        now[0] += 0.5 * REFRESH_S
        assert update() == [{"data"}]  # not yet: only the data
        now[0] += 0.6 * REFRESH_S
        keys = set().union(*update())
        assert {"scales", "axes", "data"} <= keys  # the props again
