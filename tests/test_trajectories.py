"""Reference trajectories: exact derivatives, boundary conditions, limits, schema and errors."""

from __future__ import annotations

import ast
import dataclasses
import math
import re
import timeit
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenes.trajectories import (
    TRAJECTORIES,
    CartesianCircle,
    Multisine,
    Quintic,
    Setpoint,
    Sinusoid,
    Trajectory,
    TrajectoryError,
    Trapezoidal,
    from_dict,
    space_of,
)

Q0 = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.4])  # (6,) rad, initial joint configuration
X0 = np.array([0.4, 0.1, 0.5])  # (3,) m, initial end-effector position

# One representative table per kind: (table, times where q̈_d (or q̇_d) jumps, times where only
# the third derivative jumps). Finite differences must not straddle the first kind of point.
CASES: dict[str, tuple[dict[str, Any], list[float], list[float]]] = {
    "setpoint": ({"type": "setpoint", "target": [0.5, 0, 1, -1, 2, 0.3], "t_step": 1.0}, [1.0], []),
    "cubic": ({"type": "cubic", "target": 0.7, "duration": 2.0, "t0": 0.5}, [0.5, 2.5], []),
    "quintic": (
        {"type": "quintic", "target": [0.5, 0, 1, -1, 2, 0.3], "duration": 1.5, "t0": 0.5},
        [],
        [0.5, 2.0],
    ),
    "trapezoidal": (
        {
            "type": "trapezoidal",
            "target": [1.0, -0.5, 2.0, 0.0, 0.2, 1.5],
            "v_max": [1.0, 1.0, 1.5, 1.0, 1.0, 2.0],
            "a_max": 2.0,
            "t0": 0.25,
        },
        [],  # filled from the object below (corner times)
        [],
    ),
    "sinusoid": (
        {
            "type": "sinusoid",
            "amplitude": [0.3, 0.2, 0.1, 0.4, 0.5, 0.6],
            "frequency": 0.7,
            "phase": [0, 1, 2, 3, 4, 5],
        },
        [],
        [],
    ),
    "multisine": (
        {"type": "multisine", "amplitudes": 0.1, "frequencies": [0.1, 0.23, 0.37, 0.51, 0.9]},
        [],
        [],
    ),
    "cartesian_setpoint": (
        {"type": "cartesian_setpoint", "target": [0.5, 0.0, 0.4], "t_step": 0.5},
        [0.5],
        [],
    ),
    "cartesian_line": (
        {"type": "cartesian_line", "target": [0.5, -0.2, 0.3], "duration": 2.0},
        [],
        [0.0, 2.0],
    ),
    "cartesian_circle": (
        {
            "type": "cartesian_circle",
            "radius": 0.1,
            "frequency": 0.5,
            "normal": [0, 1, 1],
            "phase": 0.3,
            "ramp": 1.0,
        },
        [],
        [0.0, 1.0],
    ),
}


def build(d: dict[str, Any]) -> Any:
    """from_dict with the dim and start of the table's space (Any: tests read kind fields)."""
    return from_dict(d, 6, Q0) if space_of(d) == "joint" else from_dict(d, 3, X0)


def kinks(kind: str, traj: Trajectory) -> list[float]:
    if isinstance(traj, Trapezoidal):
        t0, t_a, T = traj.t0, traj.t_accel, traj.duration
        return [t0, t0 + t_a, t0 + T - t_a, t0 + T]
    return CASES[kind][1]


def fd_errors(traj: Trajectory, t: float, h: float) -> tuple[float, float]:
    """Relative errors of (ẋ, ẍ) against central differences of (x, ẋ) at t."""
    x_m, dx_m, _ = traj(t - h)
    x_p, dx_p, _ = traj(t + h)
    _, dx, ddx = traj(t)
    e1 = np.max(np.abs(dx - (x_p - x_m) / (2 * h))) / (1.0 + np.max(np.abs(dx)))
    e2 = np.max(np.abs(ddx - (dx_p - dx_m) / (2 * h))) / (1.0 + np.max(np.abs(ddx)))
    return float(e1), float(e2)


# --------------------------------------------------------------------------- every kind


def test_every_kind_has_a_case_and_a_formula() -> None:
    assert set(CASES) == set(TRAJECTORIES)
    for kind, cls in TRAJECTORIES.items():
        assert cls.kind == kind and cls.space in ("joint", "task")
        assert cls.__doc__ and "=" in cls.__doc__, f"{kind}: docstring must state the formula"
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.init:
                assert {"shape", "unit", "help"} <= set(f.metadata), (kind, f.name)


@pytest.mark.parametrize("kind", list(CASES))
def test_derivatives_match_finite_differences(kind: str) -> None:
    traj = build(CASES[kind][0])
    h = 1e-5
    bad = kinks(kind, traj)
    times = list(np.linspace(-1.0, 6.0, 301))
    for b in bad + CASES[kind][2]:  # just either side of every boundary
        times += [b - 1e-3, b - 3e-4, b + 3e-4, b + 1e-3]
    checked = 0
    for t in times:
        if any(abs(t - b) < 10 * h for b in bad):
            continue
        e1, e2 = fd_errors(traj, float(t), h)
        assert e1 < 1e-7 and e2 < 1e-7, f"{kind} at t = {t}: {e1:.2e}, {e2:.2e}"
        checked += 1
    assert checked > 250


@pytest.mark.parametrize("kind", [k for k in CASES if CASES[k][2]])
def test_smooth_across_c2_boundaries(kind: str) -> None:
    """Where only the jerk jumps, x, ẋ, ẍ are continuous and the differences hold across."""
    traj = build(CASES[kind][0])
    for b in CASES[kind][2]:
        e1, e2 = fd_errors(traj, b, 1e-6)
        assert e1 < 1e-6 and e2 < 1e-4, (b, e1, e2)
        for a, c in zip(traj(b - 1e-9), traj(b + 1e-9), strict=True):
            np.testing.assert_allclose(a, c, atol=1e-6)


@pytest.mark.parametrize("kind", ["cubic", "trapezoidal"])
def test_velocity_continuous_at_acceleration_jumps(kind: str) -> None:
    traj = build(CASES[kind][0])
    for b in kinks(kind, traj):
        e1, _ = fd_errors(traj, b, 1e-7)
        assert e1 < 1e-5, (b, e1)
        np.testing.assert_allclose(traj(b - 1e-9)[1], traj(b + 1e-9)[1], atol=1e-7)


@pytest.mark.parametrize("kind", list(CASES))
def test_shapes_and_fresh_arrays(kind: str) -> None:
    traj = build(CASES[kind][0])
    n = 6 if traj.space == "joint" else 3
    assert traj.dim == n
    out = traj(0.7)
    assert all(a.shape == (n,) and a.dtype == np.float64 for a in out)
    before = [a.copy() for a in out]
    for a in out:
        a += 1.0  # the caller may modify what it gets
    for a, b in zip(traj(0.7), before, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("kind", list(CASES))
def test_round_trip_through_toml(kind: str) -> None:
    tomli_w = pytest.importorskip("tomli_w")
    traj = build(CASES[kind][0])
    d = traj.to_dict()

    def plain(v: object) -> bool:
        if isinstance(v, list):
            return all(plain(x) for x in v)
        return type(v) in (float, str)

    assert d["type"] == kind and all(plain(v) for v in d.values()), d
    other_start = np.full(traj.dim, 9.0)  # unused: to_dict writes every field
    assert from_dict(d, traj.dim, other_start) == traj
    back = tomllib.loads(tomli_w.dumps({"trajectory": d}))["trajectory"]
    again = from_dict(back, traj.dim, other_start)
    assert again == traj
    np.testing.assert_array_equal(again(1.3)[0], traj(1.3)[0])


@pytest.mark.parametrize("kind", list(CASES))
def test_cheap_per_call(kind: str) -> None:
    traj = build(CASES[kind][0])
    ts = np.linspace(0.0, 5.0, 500).tolist()
    best = min(timeit.repeat(lambda: [traj(t) for t in ts], number=1, repeat=3)) / len(ts)
    assert best < 50e-6, f"{kind}: {best * 1e6:.1f} µs per call"


def test_imports_only_numpy_and_stdlib() -> None:
    src = Path(__file__).parents[1] / "scenes" / "trajectories.py"
    roots = set()
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            roots.add((node.module or "").split(".")[0])
    assert roots <= {"__future__", "collections", "dataclasses", "math", "numpy", "typing"}


def test_frozen_and_hashable() -> None:
    traj = build(CASES["quintic"][0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        traj.duration = 3.0
    assert hash(traj) == hash(build(CASES["quintic"][0]))


# --------------------------------------------------------------------------- per kind


def test_setpoint_step() -> None:
    traj = from_dict({"type": "setpoint", "target": 1.0, "t_step": 0.5}, 6, Q0)
    q, dq, ddq = traj(0.49)
    np.testing.assert_array_equal(q, Q0)
    np.testing.assert_array_equal(traj(0.5)[0], np.ones(6))
    assert not dq.any() and not ddq.any() and not traj(3.0)[1].any()
    # without a step: the target from t = 0 on; direct construction defaults start to target
    np.testing.assert_array_equal(from_dict({"type": "setpoint", "target": 1.0}, 6, Q0)(0.0)[0], 1)
    np.testing.assert_array_equal(Setpoint(target=(1.0, 2.0), t_step=1.0)(0.0)[0], [1.0, 2.0])


@pytest.mark.parametrize("kind", ["quintic", "cartesian_line"])
def test_rest_to_rest_endpoints(kind: str) -> None:
    traj = build(CASES[kind][0])
    t0, T = CASES[kind][0].get("t0", 0.0), CASES[kind][0]["duration"]
    start = Q0 if traj.space == "joint" else X0
    for t, x_end in (
        (t0, start),
        (t0 - 1.0, start),
        (t0 + T, traj.target),
        (t0 + T + 5, traj.target),
    ):
        x, dx, ddx = traj(t)
        np.testing.assert_array_equal(x, x_end)
        np.testing.assert_allclose(dx, 0.0, atol=1e-15)
        np.testing.assert_allclose(ddx, 0.0, atol=1e-15)
    # midpoint: half way with the peak speed 1.875 Δ/T and zero acceleration
    x, dx, ddx = traj(t0 + T / 2)
    delta = np.array(traj.target) - start
    np.testing.assert_allclose(x, start + delta / 2, atol=1e-14)
    np.testing.assert_allclose(dx, 1.875 * delta / T, atol=1e-14)
    np.testing.assert_allclose(ddx, 0.0, atol=1e-13)


def test_cubic_endpoints() -> None:
    traj = build(CASES["cubic"][0])
    np.testing.assert_allclose(traj(0.5)[0], Q0, atol=1e-15)
    np.testing.assert_allclose(traj(2.5)[0], 0.7, atol=1e-15)
    assert not traj(0.5)[1].any() and np.allclose(traj(2.5 - 1e-12)[1], 0.0, atol=1e-9)


def test_trapezoidal_closed_forms() -> None:
    trap = Trapezoidal(start=(0.0,), target=(2.0,), v_max=(1.0,), a_max=(1.0,))
    assert (trap.t_accel, trap.duration) == (1.0, 3.0)
    np.testing.assert_allclose(trap(1.5), ([1.0], [1.0], [0.0]))
    tri = Trapezoidal(start=(0.0,), target=(1.0,), v_max=(10.0,), a_max=(1.0,))
    assert (tri.t_accel, tri.duration) == (1.0, 2.0)  # triangular: peak √(aΔ) = 1 < 10
    np.testing.assert_allclose(tri(1.0)[:2], ([0.5], [1.0]))
    still = Trapezoidal(start=(0.3, 0.3), target=(0.3, 0.3), v_max=(1.0,), a_max=(1.0,))
    assert still.duration == 0.0 and np.array_equal(still(1.0)[0], [0.3, 0.3])


@pytest.mark.parametrize("v_max", [1.0, 100.0])  # trapezoid, then triangle
def test_trapezoidal_respects_limits_synchronized(v_max: float) -> None:
    v = np.array([1.0, 1.0, 1.5, 1.0, 1.0, 2.0]) * v_max
    a = np.array([2.0, 3.0, 2.0, 2.0, 1.0, 2.0])
    target = np.array([1.0, -0.5, 2.0, 0.0, 0.2, 1.5])
    traj = Trapezoidal(start=tuple(Q0), target=tuple(target), v_max=tuple(v), a_max=tuple(a))
    ts = np.linspace(-0.5, traj.duration + 0.5, 4001)
    q, dq, ddq = (np.array(x) for x in zip(*(traj(t) for t in ts), strict=True))
    assert np.all(np.abs(dq) <= v * (1 + 1e-12)) and np.all(np.abs(ddq) <= a * (1 + 1e-12))
    # the fastest such motion: some joint reaches its speed limit (or accel limit if triangular)
    assert np.isclose(np.max(np.abs(dq) / v), 1.0) or v_max > 1.0
    assert np.isclose(np.max(np.abs(ddq) / a), 1.0)
    if v_max > 1.0:
        assert np.max(np.abs(dq) / v) < 0.5  # triangular: cruise speed never reached
    # synchronized: every joint on the line start → target, all arriving at t0 + T
    s = (q - Q0) / np.where(target != Q0, target - Q0, 1.0)
    moving = target != Q0
    np.testing.assert_allclose(s[:, moving], s[:, [np.argmax(moving)]] * np.ones(moving.sum()))
    assert np.all(np.diff(s[:, moving], axis=0) >= -1e-15)  # monotone
    np.testing.assert_allclose(traj(traj.duration)[0], target, atol=1e-12)
    assert not traj(traj.duration)[1].any()


def test_sinusoid_amplitude_and_phase() -> None:
    traj = build(CASES["sinusoid"][0])
    assert isinstance(traj, Sinusoid)
    a, w = np.array(traj.amplitude), 2 * np.pi * np.array(traj.frequency)
    ts = np.linspace(0.0, 1 / 0.7, 20001)
    q = np.array([traj(t)[0] for t in ts])
    np.testing.assert_allclose(np.max(np.abs(q - Q0), axis=0), a, rtol=1e-6)
    np.testing.assert_allclose(traj(0.0)[0], Q0 + a * np.sin(traj.phase), atol=1e-15)
    q, dq, ddq = traj(2.3)
    np.testing.assert_allclose((q - Q0) ** 2 + (dq / w) ** 2, a**2, atol=1e-14)
    np.testing.assert_allclose(ddq, -(w**2) * (q - Q0), atol=1e-13)


def test_multisine_closed_form_and_default_phases() -> None:
    d = {
        "type": "multisine",
        "center": 0.2,
        "amplitudes": [0.1, [0.2, 0.1, 0.05]],
        "frequencies": [0.2, 0.5, 1.3],
    }
    traj = from_dict(d, 2, np.zeros(2))
    assert isinstance(traj, Multisine) and traj.phases is not None
    A, phi, w = (
        np.array(traj.amplitudes),
        np.array(traj.phases),
        2 * np.pi * np.array([0.2, 0.5, 1.3]),
    )
    assert A.shape == (2, 3) and np.array_equal(A[0], [0.1] * 3)
    t = 1.7
    q, dq, ddq = traj(t)
    np.testing.assert_allclose(q, 0.2 + (A * np.sin(w * t + phi)).sum(1), atol=1e-15)
    np.testing.assert_allclose(dq, (A * w * np.cos(w * t + phi)).sum(1), atol=1e-14)
    np.testing.assert_allclose(ddq, -(A * w**2 * np.sin(w * t + phi)).sum(1), atol=1e-13)
    # deterministic, and no two joints in phase at any frequency
    six = build(CASES["multisine"][0])
    assert six == build(CASES["multisine"][0])
    P = np.array(six.phases)
    for i in range(6):
        for j in range(i):
            assert np.all(np.abs(np.angle(np.exp(1j * (P[i] - P[j])))) > 0.05)
    # equal amplitudes, yet the joint signals are linearly independent (excitation)
    qs = np.array([six(t)[0] - Q0 for t in np.linspace(0, 20, 2001)])
    s = np.linalg.svd(qs, compute_uv=False)
    assert s[-1] / s[0] > 0.05


def test_circle_geometry() -> None:
    traj = build(CASES["cartesian_circle"][0])
    assert isinstance(traj, CartesianCircle)
    c, r = np.array(traj.center), traj.radius
    n = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)
    u, v = traj.in_plane_axes
    np.testing.assert_allclose([u @ u, v @ v, u @ v, u @ n, v @ n], [1, 1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.cross(u, v), n, atol=1e-15)
    np.testing.assert_allclose(traj(0.0)[0], X0, atol=1e-15)  # center omitted: through start
    for t in np.linspace(-1.0, 6.0, 157):
        X, dX, ddX = traj(t)
        assert abs(np.linalg.norm(X - c) - r) < 1e-15 and abs((X - c) @ n) < 1e-15
        assert abs(dX @ n) < 1e-15 and abs(ddX @ n) < 1e-14
    # ramp-in: at rest at t = 0, then the steady speed r ω and period 1/f
    assert not traj(0.0)[1].any() and not traj(0.0)[2].any()
    speed = np.linalg.norm(traj(3.0)[1])
    assert math.isclose(speed, r * 2 * math.pi * 0.5, rel_tol=1e-14)
    np.testing.assert_allclose(traj(3.0)[0], traj(5.0)[0], atol=1e-15)


def test_circle_documented_axis_and_direction() -> None:
    traj = CartesianCircle(center=(1.0, 2.0, 3.0), radius=0.5, frequency=1.0)
    X, dX, ddX = traj(0.0)  # default normal z, phase 0: starts at c + r x, moving along +y
    np.testing.assert_allclose(X, [1.5, 2.0, 3.0], atol=1e-15)
    np.testing.assert_allclose(dX, [0.0, 0.5 * 2 * np.pi, 0.0], atol=1e-15)
    np.testing.assert_allclose(ddX, [-0.5 * (2 * np.pi) ** 2, 0.0, 0.0], atol=1e-13)
    near_x = CartesianCircle(center=(0.0, 0.0, 0.0), radius=1.0, frequency=1.0, normal=(2.0, 0, 0))
    u, v = near_x.in_plane_axes  # normal along x: u from the world y axis
    np.testing.assert_allclose([u, v], [[0, 1, 0], [0, 0, 1]], atol=1e-15)


# --------------------------------------------------------------------------- broadcasting


def test_broadcasting_and_defaults() -> None:
    traj = from_dict({"type": "quintic", "target": 0.5, "duration": 1.0}, 6, Q0)
    assert isinstance(traj, Quintic)
    assert traj.target == (0.5,) * 6 and traj.start == tuple(Q0) and traj.t0 == 0.0
    listed: Any = from_dict(
        {"type": "quintic", "target": [0.5] * 6, "duration": 1, "start": 0}, 6, Q0
    )
    assert listed.target == traj.target and listed.start == (0.0,) * 6
    sin: Any = from_dict({"type": "sinusoid", "amplitude": 0.1, "frequency": [1, 2, 3]}, 3, Q0[:3])
    assert sin.phase == (0.0,) * 3 and sin.center == tuple(Q0[:3])
    # direct construction follows the same rule: length 1 broadcasts to the others' length
    assert Sinusoid(center=(0.0, 1.0), amplitude=(0.2,), frequency=(1.0,)).amplitude == (0.2, 0.2)
    q = Quintic(start=np.zeros(3), target=[1, 2, 3], duration=2)  # type: ignore[arg-type]
    assert q.start == (0.0, 0.0, 0.0) and q.target == (1.0, 2.0, 3.0)
    ms: Any = from_dict(
        {"type": "multisine", "amplitudes": [0.1, 0.2], "frequencies": [1, 2], "phases": 0},
        2,
        np.zeros(2),
    )
    assert ms.amplitudes == ((0.1, 0.1), (0.2, 0.2)) and ms.phases == ((0.0, 0.0), (0.0, 0.0))


# --------------------------------------------------------------------------- errors

KINDS = ", ".join(TRAJECTORIES)
ERRORS: list[tuple[object, int, object, str]] = [
    (
        {"type": "quintik"},
        6,
        Q0,
        f"trajectory.type: unknown type 'quintik'; allowed types: {KINDS}",
    ),
    ({"target": 1.0}, 6, Q0, f"trajectory: missing field 'type'; allowed types: {KINDS}"),
    ([1, 2], 6, Q0, "trajectory: expected a table with a 'type' field, got [1, 2]"),
    (
        {"type": "quintic", "target": 1, "durration": 2},
        6,
        Q0,
        "quintic: unknown field 'durration'; allowed fields: start, target, duration, t0",
    ),
    (
        {"type": "cartesian_circle", "radius": 0.1, "frequency": 1, "axis": [0, 0, 1]},
        3,
        X0,
        "cartesian_circle: unknown field 'axis'; allowed fields: "
        "center, radius, frequency, normal, phase, ramp",
    ),
    (
        {"type": "quintic", "target": 1},
        6,
        Q0,
        "quintic: missing field 'duration'; required fields: target, duration",
    ),
    (
        {"type": "quintic", "target": [1, 2, 3, 4], "duration": 1},
        6,
        Q0,
        "quintic.target: expected 1 or 6 numbers, got 4",
    ),
    (
        {"type": "quintic", "target": [0, float("nan"), 0, 0, 0, 0], "duration": 1},
        6,
        Q0,
        "quintic.target: expected finite numbers, got [0, nan, 0, 0, 0, 0] (element 1 is nan)",
    ),
    (
        {"type": "quintic", "target": 1, "duration": float("nan")},
        6,
        Q0,
        "quintic.duration: expected a finite number, got nan",
    ),
    (
        {"type": "sinusoid", "amplitude": float("inf"), "frequency": 1},
        6,
        Q0,
        "sinusoid.amplitude: expected a finite number, got inf",
    ),
    (
        {"type": "quintic", "target": 1, "duration": "2 s"},
        6,
        Q0,
        "quintic.duration: expected a number, got '2 s'",
    ),
    (
        {"type": "quintic", "target": 1, "duration": True},
        6,
        Q0,
        "quintic.duration: expected a number, got True",
    ),
    (
        {"type": "quintic", "target": [0, "a"], "duration": 1},
        2,
        Q0[:2],
        "quintic.target[1]: expected a number, got 'a'",
    ),
    (
        {"type": "quintic", "target": {"x": 1}, "duration": 1},
        2,
        Q0[:2],
        "quintic.target: expected a number or a list of numbers, got {'x': 1}",
    ),
    (
        {"type": "quintic", "target": 1, "duration": -1},
        6,
        Q0,
        "quintic.duration: must be > 0 s, got -1.0",
    ),
    (
        {"type": "trapezoidal", "target": 1, "v_max": [1, 0], "a_max": 1},
        2,
        Q0[:2],
        "trapezoidal.v_max: must be > 0 rad/s, got [1.0, 0.0]",
    ),
    (
        {"type": "sinusoid", "amplitude": 1, "frequency": -1},
        2,
        Q0[:2],
        "sinusoid.frequency: must be > 0 Hz, got [-1.0, -1.0]",
    ),
    (
        {"type": "multisine", "amplitudes": 1, "frequencies": [0.5, 1, 0.5]},
        2,
        Q0[:2],
        "multisine.frequencies: must be distinct and > 0 Hz, got [0.5, 1.0, 0.5]",
    ),
    (
        {"type": "multisine", "amplitudes": [1, 2, 3], "frequencies": [0.5, 1]},
        2,
        Q0[:2],
        "multisine.amplitudes: expected 1 or 2 numbers or rows, got 3",
    ),
    (
        {"type": "multisine", "amplitudes": [[1, 2, 3], 1], "frequencies": [0.5, 1]},
        2,
        Q0[:2],
        "multisine.amplitudes[0]: expected 1 or 2 numbers (one per frequency), got 3",
    ),
    (
        {"type": "cartesian_line", "target": [1, 2], "duration": 1},
        3,
        X0,
        "cartesian_line.target: expected 3 numbers (x, y, z), got 2",
    ),
    (
        {"type": "cartesian_line", "target": [1, 2, 3], "duration": 1},
        6,
        Q0,
        "cartesian_line: a task-space trajectory (end-effector position) needs dim = 3, got 6",
    ),
    (
        {"type": "cartesian_circle", "radius": 0.1, "frequency": 1, "normal": [0, 0, 0]},
        3,
        X0,
        "cartesian_circle.normal: expected a nonzero vector, got [0.0, 0.0, 0.0]",
    ),
    (
        {"type": "cartesian_circle", "radius": 0.1, "frequency": 1, "ramp": -1},
        3,
        X0,
        "cartesian_circle.ramp: must be >= 0 s, got -1.0",
    ),
    (
        {"type": "cartesian_circle", "radius": 0, "frequency": 1},
        3,
        X0,
        "cartesian_circle.radius: must be > 0 m, got 0.0",
    ),
    (
        {"type": "quintic", "target": 1, "duration": 1},
        6,
        Q0[:5],
        "quintic: start argument: expected 6 numbers, got 5",
    ),
    (
        {"type": "quintic", "target": 1, "duration": 1},
        0,
        Q0,
        "quintic: dim must be a positive integer, got 0",
    ),
]


@pytest.mark.parametrize(("d", "dim", "start", "message"), ERRORS)
def test_errors_teach(d: Any, dim: int, start: Any, message: str) -> None:
    with pytest.raises(TrajectoryError, match=f"^{re.escape(message)}$"):
        from_dict(d, dim, start)


def test_error_is_a_value_error_and_direct_construction_validates() -> None:
    assert issubclass(TrajectoryError, ValueError)
    with pytest.raises(
        TrajectoryError, match=re.escape("quintic.start: expected 1 or 3 numbers, got 2")
    ):
        Quintic(start=(0.0, 0.0), target=(1.0, 1.0, 1.0), duration=1.0)
    with pytest.raises(TrajectoryError, match=re.escape(f"allowed types: {KINDS}")):
        space_of({"type": "circle"})


# --------------------------------------------------------------------------- properties

floats = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(
    n=st.integers(1, 6),
    data=st.data(),
    T=st.floats(0.05, 10.0),
    t0=st.floats(-5.0, 5.0),
    frac=st.floats(0.01, 0.99) | st.floats(-0.5, -0.01) | st.floats(1.01, 1.5),
)
def test_quintic_property(n: int, data: st.DataObject, T: float, t0: float, frac: float) -> None:
    start = data.draw(st.lists(floats, min_size=n, max_size=n))
    target = data.draw(st.lists(floats, min_size=n, max_size=n))
    traj = Quintic(start=tuple(start), target=tuple(target), duration=T, t0=t0)
    for t, x in ((t0, start), (t0 + T, target)):
        q, dq, ddq = traj(t)
        np.testing.assert_allclose(q, x, atol=1e-12)
        # τ = ((t0 + T) − t0)/T may round to just below 1: allow that rounding, scaled
        assert np.all(np.abs(dq) < 1e-12 * (1 + 1 / T)) and np.all(np.abs(ddq) < 1e-9 / T**2)
    t = t0 + frac * T
    q = traj(t)[0]
    lo, hi = np.minimum(start, target), np.maximum(start, target)
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)  # monotone: never overshoots
    e1, e2 = fd_errors(traj, t, 1e-4 * T)
    assert e1 < 1e-6 * (1 + 1 / T) and e2 < 1e-6 * (1 + 1 / T**2), (e1, e2)


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(
    n=st.integers(1, 6),
    data=st.data(),
    f=st.floats(0.01, 5.0),
    t=st.floats(0.0, 100.0),
)
def test_sinusoid_property(n: int, data: st.DataObject, f: float, t: float) -> None:
    def vec(s: st.SearchStrategy[float]) -> tuple[float, ...]:
        return tuple(data.draw(st.lists(s, min_size=n, max_size=n)))

    c, a, phi = vec(floats), vec(st.floats(-2.0, 2.0)), vec(st.floats(-math.pi, math.pi))
    traj = Sinusoid(center=c, amplitude=a, frequency=(f,), phase=phi)
    w = 2 * math.pi * f
    q, dq, ddq = traj(t)
    A = np.array(a)
    assert np.all(np.abs(q - c) <= np.abs(A) + 1e-12)
    np.testing.assert_allclose((q - c) ** 2 + (dq / w) ** 2, A**2, atol=1e-9)
    np.testing.assert_allclose(ddq, -(w**2) * (q - np.array(c)), atol=1e-9 * (1 + w**2))
    e1, e2 = fd_errors(traj, t, 1e-4 / w)
    assert e1 < 1e-6 and e2 < 1e-6, (e1, e2)
