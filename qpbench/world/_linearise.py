"""The nonlinear plant's step linearised about N points, in one compiled call.

The ``ltv`` model linearises the plant about every stage of its horizon at every step
(:meth:`qpbench.world.plant.NonlinearPlant.linearise`): written with NumPy that is some
forty array calls, a third of a millisecond a step, harness overhead beside a solver's one
to three. The formulas are the plant module's; its tests check the Jacobians against
finite differences of the plant's own step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class StepMaps(NamedTuple):
    """The plant's constant maps, the leading arguments of :func:`linearise_steps`."""

    A_model: np.ndarray
    B_model: np.ndarray
    C_model: np.ndarray
    M: np.ndarray
    G: np.ndarray
    gain: float
    gravity: float
    position: np.ndarray
    velocity: np.ndarray
    pitch: int
    roll: int
    thrust: int


@njit(cache=True)
def linearise_steps(
    A_model: np.ndarray, B_model: np.ndarray, C_model: np.ndarray, M: np.ndarray,
    G: np.ndarray, gain: float, gravity: float, position: np.ndarray, velocity: np.ndarray,
    pitch: int, roll: int, thrust: int, xs: np.ndarray, us: np.ndarray, A: np.ndarray,
    B: np.ndarray, c: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``A[k]``, ``B[k]``, ``c[k]``: the step's Jacobians and offset about ``(xs[k], us[k])``.

    The attitude rows are the model's (``A_model``, ``B_model``, ``C_model``); each axis's
    position and velocity rows are its RK4 map ``M[axis] (p, v) + G[axis] a`` with the
    forcing ``a = gain u3 r(pitch, roll) - gravity e3`` and its derivatives.
    """
    nxt = np.empty(xs.shape[1])
    for k in range(xs.shape[0]):
        x, u = xs[k], us[k]
        _model_rows(A_model, B_model, C_model, x, u, A[k], B[k], nxt)
        sp, cp = np.sin(x[pitch]), np.cos(x[pitch])
        sr, cr = np.sin(x[roll]), np.cos(x[roll])
        push = gain * u[thrust]
        direction = (sp, cp * sr, cp * cr)
        d_pitch = (cp * push, -sp * sr * push, -sp * cr * push)
        d_roll = (0.0, cp * cr * push, -cp * sr * push)
        for axis in range(3):
            forcing = push * direction[axis] - (gravity if axis == 2 else 0.0)
            _axis_rows(M[axis], G[axis], position[axis], velocity[axis], pitch, roll, thrust,
                       d_pitch[axis], d_roll[axis], gain * direction[axis], forcing, x,
                       A[k], B[k], nxt)
        _offset(A[k], B[k], x, u, nxt, c[k])


@njit(cache=True)
def _model_rows(
    A_model: np.ndarray, B_model: np.ndarray, C_model: np.ndarray, x: np.ndarray,
    u: np.ndarray, A: np.ndarray, B: np.ndarray, nxt: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The model's rows into ``A`` and ``B``, and its step from ``(x, u)`` into ``nxt``."""
    for i in range(x.size):
        acc = 0.0
        for j in range(x.size):
            A[i, j] = A_model[i, j]
            acc += A_model[i, j] * x[j]
        for j in range(u.size):
            B[i, j] = B_model[i, j]
            acc += B_model[i, j] * u[j]
        nxt[i] = acc + C_model[i]


@njit(cache=True)
def _axis_rows(
    M: np.ndarray, G: np.ndarray, rp: int, rv: int, pitch: int, roll: int, thrust: int,
    d_pitch: float, d_roll: float, d_thrust: float, forcing: float, x: np.ndarray,
    A: np.ndarray, B: np.ndarray, nxt: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One axis's position and velocity rows: its RK4 map and the forcing's derivatives."""
    for r in range(2):
        row = rp if r == 0 else rv
        A[row, :] = 0.0
        B[row, :] = 0.0
        A[row, rp] = M[r, 0]
        A[row, rv] = M[r, 1]
        A[row, pitch] = G[r] * d_pitch
        A[row, roll] = G[r] * d_roll
        B[row, thrust] = G[r] * d_thrust
        nxt[row] = M[r, 0] * x[rp] + M[r, 1] * x[rv] + forcing * G[r]


@njit(cache=True)
def _offset(A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray, nxt: np.ndarray,
            c: np.ndarray) -> None:  # pragma: no cover - compiled
    """``c = nxt - A x - B u``: the offset that makes the model exact at ``(x, u)``."""
    for i in range(x.size):
        acc = nxt[i]
        for j in range(x.size):
            acc -= A[i, j] * x[j]
        for j in range(u.size):
            acc -= B[i, j] * u[j]
        c[i] = acc
