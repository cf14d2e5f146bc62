"""The live plots work on their window only: the same values as computed over the whole run."""

from __future__ import annotations

import numpy as np
import pytest

from app.lab.plots import plot_data, violation_marks, window_indices
from controllers.base import Reference
from scenes.trace import Trace


def _trace(n: int, seed: int, error_space: str = "joint") -> Trace:
    rng = np.random.default_rng(seed)
    tr = Trace(nv=2, error_space=error_space, capacity=n)
    V = np.abs(np.cumsum(rng.normal(0.0, 0.05, n))) + 1.0
    V[rng.integers(0, n, 30)] += 0.5  # jumps the bound forbids
    V[rng.integers(0, n, 10)] = np.nan  # samples without a certificate
    for k in range(n):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        ref = Reference(q_d=rng.normal(size=2), dq_d=np.zeros(2), ddq_d=np.zeros(2))
        e = rng.normal(size=3) if error_space == "task" else None
        if error_space == "task":
            ref = Reference(X_d=np.zeros(3), dX_d=np.zeros(3), ddX_d=np.zeros(3))
        tr.append(k * 1e-3, q, dq, ref, e, e, q, q, float(V[k]), -0.5, {"s": float(k)})
    return tr


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_violations_from_a_start_are_the_tail_of_the_whole(seed):
    tr = _trace(3000, seed)
    whole = tr.violations()
    assert whole.any()  # the test has something to compare
    for start in (0, 1, 5, 6, 7, 11, 500, 2993, 2999, 3000, 4000):
        np.testing.assert_array_equal(tr.violations(start=start), whole[start:])


def _uncached(tr: Trace, start: int) -> np.ndarray:
    V = tr.V[np.isfinite(tr.V)]
    scale = max(1.0, float(np.max(np.abs(V)))) if V.size else 1.0
    return tr._violations(0.05, 1e-4, min(start, len(tr)), scale)


def test_violations_kept_from_the_last_call_are_what_the_rows_give_now():
    """A live plot asks for its window's violations every few hundred samples; the values that
    cannot change are kept from the last call. They must be what the rows give at every call:
    while rows are appended, when V reaches a new largest value (the floor's scale: a slow
    rise of V that violates a zero bound at V's first scale is within the floor after a spike
    of V), when the trace rolls (max_samples) and when a certificate is filled in afterwards."""
    rng = np.random.default_rng(7)
    tr = Trace(nv=2, capacity=64, max_samples=3000)
    ref = Reference(q_d=np.zeros(2), dq_d=np.zeros(2), ddq_d=np.zeros(2))
    z = np.zeros(2)
    checked = kept = 0
    flipped = False
    for k in range(9000):
        V = 5.0 + 0.01 * k * 1e-3  # rising at 0.01/s against a bound of 0
        if k % 700 == 0:
            V += rng.normal(0.0, 0.5)  # a few jumps
        if k == 4000:
            V = 500.0  # a new largest V: the floor's scale ×100
        tr.append(k * 1e-3, z, z, ref, None, None, z, z, V, 0.0, {})
        if k % 97 == 0 or k in (3999, 4001, 4050):
            n = len(tr)
            start = max(0, n - 1000)  # the window: 1 s
            c = tr._viol
            reuse = c is not None and c.start <= start <= c.upto
            before = None if c is None else c.values.copy()
            got = tr.violations(start=start)
            np.testing.assert_array_equal(got, _uncached(tr, start), err_msg=f"row {k}")
            np.testing.assert_array_equal(tr.violations(start=start + 3), got[3:])
            checked += 1
            kept += reuse
            if k == 4001:  # the slow rise was a violation; at the new scale it is not
                assert before is not None and before[-200:].all() and not got[-300:-10].any()
                flipped = True
    assert checked > 90 and kept > 50 and flipped  # the kept values were used, and checked
    # a certificate filled in afterwards (V the same, its largest value too; a bound that
    # allows the rise): the kept values of the old bound are gone
    start = len(tr) - 1000
    assert tr.violations(start=start).mean() > 0.9  # the slow rise, at the scale of 500
    tr.fill_certificate(tr.V.copy(), np.full(len(tr), 1e4))
    assert not tr.violations(start=start).any()
    np.testing.assert_array_equal(tr.violations(), _uncached(tr, 0))
    # a V that wanders (each step's slack is the largest change within ±5 periods, so the
    # last five samples' values change as rows come)
    tr = Trace(nv=2, capacity=64)
    V = 2.0
    for k in range(3000):
        V = abs(V + rng.normal(0.0, 0.05))
        tr.append(k * 1e-3, z, z, ref, None, None, z, z, V, -0.5, {})
        if k % 89 == 0:
            start = max(0, len(tr) - 1000)
            np.testing.assert_array_equal(tr.violations(start=start), _uncached(tr, start))


def test_the_plots_on_their_window_match_the_whole_run():
    for space in ("joint", "task"):
        tr = _trace(4000, 3, space)
        idx = window_indices(tr.t, window=1.5, max_points=200)
        assert idx[0] > 2000  # the window is the run's tail
        # violation marks: as if computed from the run's violations
        bad = tr.violations()
        ref = np.full(idx.size, np.nan)
        for k, i in enumerate(idx):
            lo = i if k == 0 else idx[k - 1] + 1
            if bad[lo : i + 1].any():
                ref[k] = tr.V[i]
        np.testing.assert_array_equal(violation_marks(tr, idx), ref)
        x, series = plot_data("error", {"a": tr, "b": tr}, window=1.5, max_points=200)
        by = {s.label: s.values for s in series}
        np.testing.assert_allclose(by["‖e‖ A"], tr.e_norm[idx])
        np.testing.assert_allclose(by["‖e‖ B (dashed)"], tr.e_norm[idx])
        np.testing.assert_allclose(by["e1 A"], tr.e[idx, 0])
