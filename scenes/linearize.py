"""Linearize a scene (MuJoCo plant + controller + force sensor) about a rest point.

Two views of the same closed loop, both by central finite differences of the model the scene
builds (nothing typed in by hand):

* :func:`robot_port` — the robot *without* its environment, seen from the end effector along a
  world direction n: M q̈ + (D_p + G_v) q̇ + (K_p + G_q) q = (c + G_f) F, v = cᵀq̇, with
  c = J(q0)ᵀ[n; 0]. M is MuJoCo's mass matrix; K_p, D_p the plant's own stiffness and damping
  (−∂(qfrc_passive − qfrc_bias)/∂(q, q̇): springs, joint damping, gravity); G_q, G_v, G_f the
  controller's τ(q, q̇, W) derivatives, W = [nF; 0] the wrench its sensor would read. The
  result is a :class:`controllers.ports.Port`: admittance, impedance, passivity, coupling.
* :func:`closed_loop_matrix` — the whole scene as it runs, environment included: A of
  [q; q̇] from MuJoCo's forward dynamics with the controller in the loop, reading its sensor.

For the two-mass scene, ``robot_port(...).coupled(k_e).poles()`` and the eigenvalues of
``closed_loop_matrix`` agree (tests/test_interaction.py): the port picture and the simulated
plant are one model.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from controllers.base import Controller, Reference, State
from controllers.ports import Port, closed_loop_port
from scenes.robots import Robot

__all__ = ["closed_loop_matrix", "robot_port"]


def _forward(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray, dq: np.ndarray) -> None:
    d.qpos[:] = q
    d.qvel[:] = dq
    mujoco.mj_forward(m, d)


def _jac(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, eps: float) -> np.ndarray:
    """Central-difference Jacobian of fn at x.  # (len(fn(x)), len(x))"""
    cols = []
    for i in range(x.size):
        h = np.zeros_like(x)
        h[i] = eps
        cols.append((fn(x + h) - fn(x - h)) / (2 * eps))
    return np.column_stack(cols)


def _torque(
    ctrl: Controller, q: np.ndarray, dq: np.ndarray, W: np.ndarray, ref: Reference
) -> np.ndarray:
    return ctrl.torque(State(0.0, q, dq, np.zeros_like(q), W), ref)


def robot_port(
    robot: Robot,
    controller: Controller,
    ref: Reference,
    q0: Sequence[float] | np.ndarray | None = None,
    direction: Sequence[float] = (1.0, 0.0, 0.0),
    eps: float = 1e-6,
) -> Port:
    """The controlled robot's port at the end effector along ``direction``, about q0 at rest.

    The environment is taken away first (the spring's stiffness and damping set to zero, wall
    contacts disabled): the port is what an environment *would* be coupled to.
    """
    m = copy.copy(robot.mj_model)
    if robot.spec.interaction is not None:
        robot.spec.interaction.detach(m)
    d = mujoco.MjData(m)
    nv = robot.nv
    q0a = np.array(robot.q_home if q0 is None else q0, dtype=float)
    z = np.zeros(nv)
    _forward(m, d, q0a, z)
    M = np.zeros((nv, nv))
    mujoco.mj_fullM(m, d, M)

    def plant_q(q: np.ndarray) -> np.ndarray:
        _forward(m, d, q, z)
        return d.qfrc_passive - d.qfrc_bias

    def plant_v(v: np.ndarray) -> np.ndarray:
        _forward(m, d, q0a, v)
        return d.qfrc_passive - d.qfrc_bias

    K_p, D_p = -_jac(plant_q, q0a, eps), -_jac(plant_v, z, eps)
    n = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    c = robot.truth.J(q0a).T @ np.concatenate([n, np.zeros(3)])
    W0 = np.zeros(6)
    controller.reset()
    _torque(controller, q0a, z, W0, ref)  # a first step (laws that latch a pose do it here)
    G_q = -_jac(lambda q: _torque(controller, q, z, W0, ref), q0a, eps)
    G_v = -_jac(lambda v: _torque(controller, q0a, v, W0, ref), z, eps)
    dW = np.concatenate([n, np.zeros(3)])
    G_f = _jac(lambda f: _torque(controller, q0a, z, f[0] * dW, ref), np.zeros(1), eps)[:, 0]
    return closed_loop_port(M, D_p, K_p, c, G_q, G_v, G_f)


def closed_loop_matrix(
    robot: Robot,
    controller: Controller,
    ref: Reference,
    q0: Sequence[float] | np.ndarray | None = None,
    eps: float = 1e-6,
) -> np.ndarray:
    """A of ẋ = A x, x = [q − q0; q̇], for the scene as simulated (environment and sensor in).

    Each column is a central difference of MuJoCo's q̈ under τ = controller(q, q̇, sensed W).
    # (2nv, 2nv)
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    nv = robot.nv
    q0a = np.array(robot.q_home if q0 is None else q0, dtype=float)
    sense = robot.sense
    controller.reset()

    def f(x: np.ndarray) -> np.ndarray:
        q, dq = q0a + x[:nv], x[nv:]
        _forward(m, d, q, dq)
        W = sense(d)[0] if sense is not None else np.zeros(6)
        d.ctrl[:] = _torque(controller, q, dq, W, ref)
        mujoco.mj_forward(m, d)
        return np.concatenate([dq, d.qacc])

    f(np.zeros(2 * nv))
    return _jac(f, np.zeros(2 * nv), eps)
