r"""Compiled per-step writes and the warm-start shift of the receding-horizon QPs.

A closed-loop step writes some two thousand values into its QP, gathers the changing
entries of ``A`` for the step's :class:`~formulations.qp.QPUpdate` and shifts the last
solution into a hint. Written as NumPy statements that is a dozen or two array calls of a
microsecond or more each (several, once a solver has run between two steps and evicted the
interpreter from the caches), which was most of the harness's time per step. Each kernel
here does one formulation's whole job in one call, from index maps the formulation
computes when it is built; the formulas are the ones in :mod:`formulations.horizon`,
:mod:`formulations.mpc` and :mod:`formulations.lmpc`, and the tests check the values
against hand-built QPs.

Index maps name positions: ``*_rows`` in ``l``/``u``, ``*_vars`` in ``q`` or a solution,
``*_pos`` in ``A.data``.

A kernel's constant arguments lead its parameters and come from a named bundle
(:class:`MPCWriteArrays`, :class:`LMPCWriteArrays`, :class:`ShiftArrays`) that the
formulation builds once and unpacks at each call, ``kernel(*bundle, ...)``; the step's own
values follow. A bundle's fields are the kernel's leading parameters, name for name (the
tests check it). The bundle itself never enters a kernel: numba would type the tuple at
every call, which costs several microseconds.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class HorizonMaps(NamedTuple):
    """The horizon's index maps, the leading arguments of :func:`write_horizon`."""

    initial_rows: np.ndarray
    lower_rows: np.ndarray
    upper_rows: np.ndarray
    normal_pos: np.ndarray


@njit(cache=True)
def write_horizon(
    initial_rows: np.ndarray, lower_rows: np.ndarray, upper_rows: np.ndarray,
    normal_pos: np.ndarray, l: np.ndarray, u: np.ndarray, A_data: np.ndarray,
    x0: np.ndarray, normals: np.ndarray, lower: np.ndarray, upper: np.ndarray, first: int,
) -> None:  # pragma: no cover - compiled
    """The initial-state rows and the track rows: ``x0``, the bounds and the normals.

    The N steps' rows are those of ``normals[first : first + N]``, (N, 2, 3), and likewise
    of ``lower`` and ``upper``, (N, 2); ``normal_pos`` (R, N, 2, 3) holds each of the R
    copies of the normals (the exact form repeats them in its upper rows).
    """
    for i in range(x0.size):
        l[initial_rows[i]] = x0[i]
        u[initial_rows[i]] = x0[i]
    N, pairs = lower_rows.shape
    for k in range(N):
        for p in range(pairs):
            l[lower_rows[k, p]] = lower[first + k, p]
            u[upper_rows[k, p]] = upper[first + k, p]
    for r in range(normal_pos.shape[0]):
        for k in range(N):
            for p in range(pairs):
                for c in range(3):
                    A_data[normal_pos[r, k, p, c]] = normals[first + k, p, c]


class StageMaps(NamedTuple):
    """A time-varying horizon's maps, the leading arguments of :func:`write_stages`."""

    dynamics_rows: np.ndarray
    A_pos: np.ndarray
    A_rows: np.ndarray
    A_cols: np.ndarray
    B_pos: np.ndarray
    B_rows: np.ndarray
    B_cols: np.ndarray


@njit(cache=True)
def write_stages(
    dynamics_rows: np.ndarray, A_pos: np.ndarray, A_rows: np.ndarray, A_cols: np.ndarray,
    B_pos: np.ndarray, B_rows: np.ndarray, B_cols: np.ndarray, l: np.ndarray, u: np.ndarray,
    A_data: np.ndarray, A: np.ndarray, B: np.ndarray, c: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Each stage's dynamics ``x_{k+1} - A_k x_k - B_k u_k = c_k``: ``-A_k``, ``-B_k``, ``c_k``.

    ``A_pos[k, e]`` is where entry ``(A_rows[e], A_cols[e])`` of stage ``k``'s ``A`` lives
    in ``A_data`` (likewise for ``B``); ``dynamics_rows[k]`` are stage ``k``'s rows.
    """
    N = dynamics_rows.shape[0]
    for k in range(N):
        for e in range(A_rows.size):
            A_data[A_pos[k, e]] = -A[k, A_rows[e], A_cols[e]]
        for e in range(B_rows.size):
            A_data[B_pos[k, e]] = -B[k, B_rows[e], B_cols[e]]
        for i in range(dynamics_rows.shape[1]):
            l[dynamics_rows[k, i]] = c[k, i]
            u[dynamics_rows[k, i]] = c[k, i]


@njit(cache=True)
def gather(
    A_data: np.ndarray, A_changing: np.ndarray, A_values: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The changing entries of ``A.data`` into ``A_values``, in pattern order."""
    for i in range(A_changing.size):
        A_values[i] = A_data[A_changing[i]]


class LMPCWriteArrays(NamedTuple):
    """LMPC's index maps and QP arrays, the leading arguments of :func:`write_lmpc`."""

    initial_rows: np.ndarray
    lower_rows: np.ndarray
    upper_rows: np.ndarray
    normal_pos: np.ndarray
    safe_set_pos: np.ndarray
    lambda_vars: np.ndarray
    cost_unit: float
    relative: bool
    q: np.ndarray
    l: np.ndarray
    u: np.ndarray
    A_data: np.ndarray
    A_changing: np.ndarray
    A_values: np.ndarray


@njit(cache=True)
def write_lmpc(
    initial_rows: np.ndarray, lower_rows: np.ndarray, upper_rows: np.ndarray,
    normal_pos: np.ndarray, safe_set_pos: np.ndarray, lambda_vars: np.ndarray,
    cost_unit: float, relative: bool, q: np.ndarray, l: np.ndarray, u: np.ndarray,
    A_data: np.ndarray, A_changing: np.ndarray, A_values: np.ndarray, x0: np.ndarray,
    normals: np.ndarray, lower: np.ndarray, upper: np.ndarray, track_first: int,
    safe_set: np.ndarray, cost_to_go: np.ndarray, first: int,
) -> None:  # pragma: no cover - compiled
    """LMPC's step: the horizon's rows, ``-X_SS`` in the terminal rows, ``Q_SS`` in ``q``.

    The K safe-set points are ``safe_set[first : first + K]`` with their ``cost_to_go``;
    the track rows start at ``track_first`` (:func:`write_horizon`). ``q`` takes
    ``(Q_SS - base) / cost_unit``, where ``base`` is the window's smallest cost-to-go
    when ``relative``, else 0 (then with ``cost_unit = 1`` it is ``Q_SS`` itself).
    """
    write_horizon(initial_rows, lower_rows, upper_rows, normal_pos, l, u, A_data,
                  x0, normals, lower, upper, track_first)
    K, nx = safe_set_pos.shape
    base = 0.0
    if relative:
        base = cost_to_go[first]
        for j in range(1, K):
            base = min(base, cost_to_go[first + j])
    for j in range(K):
        for i in range(nx):
            A_data[safe_set_pos[j, i]] = -safe_set[first + j, i]
        q[lambda_vars[j]] = (cost_to_go[first + j] - base) / cost_unit
    gather(A_data, A_changing, A_values)


class MPCWriteArrays(NamedTuple):
    """MPC's index maps, weights and QP arrays, the leading arguments of :func:`write_mpc`."""

    initial_rows: np.ndarray
    lower_rows: np.ndarray
    upper_rows: np.ndarray
    normal_pos: np.ndarray
    stage_weight: np.ndarray
    terminal_weight: np.ndarray
    state_vars: np.ndarray
    terminal_rows: np.ndarray
    q: np.ndarray
    l: np.ndarray
    u: np.ndarray
    A_data: np.ndarray
    A_changing: np.ndarray
    A_values: np.ndarray


@njit(cache=True)
def write_mpc(
    initial_rows: np.ndarray, lower_rows: np.ndarray, upper_rows: np.ndarray,
    normal_pos: np.ndarray, stage_weight: np.ndarray, terminal_weight: np.ndarray,
    state_vars: np.ndarray, terminal_rows: np.ndarray,
    q: np.ndarray, l: np.ndarray, u: np.ndarray, A_data: np.ndarray, A_changing: np.ndarray,
    A_values: np.ndarray, x0: np.ndarray, normals: np.ndarray, lower: np.ndarray,
    upper: np.ndarray, x_f: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """MPC's step: the horizon's rows, the target's gradient in ``q``, the terminal rows.

    ``stage_weight`` is the diagonal of ``-Q`` and ``terminal_weight`` the dense ``-P``
    (P holds the weights as they are): the gradient of x_k is ``-Q x_f`` for k < N and
    ``-P x_f`` for x_N;
    the terminal rows take ``x_f`` as both bounds.
    """
    write_horizon(initial_rows, lower_rows, upper_rows, normal_pos, l, u, A_data,
                  x0, normals, lower, upper, 0)
    N, nx = state_vars.shape[0] - 1, x_f.size
    for i in range(nx):
        g = stage_weight[i] * x_f[i]
        for k in range(N):
            q[state_vars[k, i]] = g
        acc = 0.0
        for j in range(nx):
            acc += terminal_weight[i, j] * x_f[j]
        q[state_vars[N, i]] = acc
        l[terminal_rows[i]] = x_f[i]
        u[terminal_rows[i]] = x_f[i]
    gather(A_data, A_changing, A_values)


@njit(cache=True)
def affine_step(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, x: np.ndarray, u: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """``out = A x + B u + C``, each row summed in column order (x's, then u's).

    The one affine step of the project: the warm start's predicted last state and the
    simulation's plant (:mod:`qpbench.world.drone`) both take it, so they round alike.
    """
    for i in range(out.size):
        acc = 0.0
        for j in range(x.size):
            acc += A[i, j] * x[j]
        for j in range(u.size):
            acc += B[i, j] * u[j]
        out[i] = acc + C[i]


class ShiftArrays(NamedTuple):
    """The shift's index maps, model and positions, the leading arguments of :func:`shift`."""

    primal_index: np.ndarray
    dual_index: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    first_state: int
    last_state: int
    last_input: int
    simplex_vars: np.ndarray


@njit(cache=True)
def shift(
    primal_index: np.ndarray, dual_index: np.ndarray, A: np.ndarray, B: np.ndarray,
    C: np.ndarray, first_state: int, last_state: int, last_input: int,
    simplex_vars: np.ndarray, z: np.ndarray, y: np.ndarray, x0: np.ndarray, advance: int,
    x: np.ndarray, y_out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The warm start: ``z`` and ``y`` gathered one step on into ``x`` and ``y_out``.

    The gathers follow ``primal_index`` and ``dual_index`` (an empty ``y`` fills nothing).
    The last state, from position ``last_state``, becomes the model's step
    (:func:`affine_step`) from ``z``'s last state and its last input (from ``last_input``).
    The simplex block (``simplex_vars``, empty for none) is shifted by ``advance`` places,
    zero-filled, and renormalised to sum to one, or made uniform when nothing of it is left.
    A non-empty ``x0`` replaces the first state (from ``first_state``).

    The caller allocates the outputs: each array a compiled function returns is boxed
    through a Python-level call (numba's ``_numba_unpickle``), which the kernels here avoid.
    """
    for i in range(primal_index.size):
        x[i] = z[primal_index[i]]
    nx, nu = B.shape
    affine_step(A, B, C, z[last_state : last_state + nx], z[last_input : last_input + nu],
                x[last_state : last_state + nx])
    for i in range(x0.size):
        x[first_state + i] = x0[i]
    K = simplex_vars.size
    total = 0.0
    for j in range(K):
        source = j + advance
        value = z[simplex_vars[source]] if 0 <= source < K else 0.0
        x[simplex_vars[j]] = value
        total += value
    for j in range(K):
        x[simplex_vars[j]] = x[simplex_vars[j]] / total if total > 0 else 1.0 / K
    for i in range(y.size):
        y_out[i] = y[dual_index[i]]
