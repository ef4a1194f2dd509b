"""The affine drone model of the paper (section II-A, Appendix A, with the NOTES errata).

The model is :math:`x_{k+1} = A x_k + B u_k + C` with ten states and three inputs. Each
horizontal axis is a block ``[x, dx, th, dth]``; the vertical axis is ``[x3, dx3]`` with
x3 pointing up. The sampling period used for lap times is 0.05 s (the paper's convention,
see docs/paper.md, Conventions), although the position rows integrate velocity with 0.025 per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from formulations._kernels import affine_step

DT = 0.05
"""Seconds per step, as the paper counts lap time (steps x 0.05 s)."""


class S(IntEnum):
    """Names of the ten state components."""

    X1 = 0
    VX1 = 1
    TH1 = 2
    DTH1 = 3
    X2 = 4
    VX2 = 5
    TH2 = 6
    DTH2 = 7
    X3 = 8
    VX3 = 9


class U(IntEnum):
    """Names of the three inputs."""

    PITCH = 0
    ROLL = 1
    THRUST = 2


N_STATES = len(S)
N_INPUTS = len(U)
POSITION = np.array([S.X1, S.X2, S.X3])
"""Indices of the position components, in the order x1, x2, x3."""
VELOCITY = np.array([S.VX1, S.VX2, S.VX3])
"""Indices of the velocity components."""

_A_T = np.array([[1.0, 0.025], [0.0, 1.0]])
_BT_C_THETA = np.array([[0.0031, 0.0], [0.2453, 0.0]])
_A_THETA = np.array([[0.7969, 0.0225], [-1.7976, 0.9767]])  # NOTES: -1.7976, not +
_B_L = np.array([0.0, 0.0, 0.01, 0.9921])
_B_Z = np.array([0.00021875, 0.0175])
_K_Z = np.array([-0.0031, -0.2453])

INPUT_BOUND = np.array([15.0, 5.0, 20.0])
"""Symmetric input bounds ``|u| <= INPUT_BOUND`` (NOTES)."""
STATE_BOUND = np.array([200.0, 50.0, 50.0, 50.0, 200.0, 50.0, 50.0, 50.0, 200.0, 50.0])
"""Symmetric state bounds ``|x| <= STATE_BOUND`` (NOTES)."""


def _horizontal_block() -> np.ndarray:
    block = np.zeros((4, 4))
    block[0:2, 0:2] = _A_T
    block[0:2, 2:4] = _BT_C_THETA
    block[2:4, 2:4] = _A_THETA
    return block


@dataclass(frozen=True)
class DroneModel:
    """The discrete affine model ``x+ = A x + B u + C``.

    Attributes
    ----------
    A, B, C
        Dynamics matrices, shapes (10, 10), (10, 3) and (10,).

    """

    A: np.ndarray = field(repr=False)
    B: np.ndarray = field(repr=False)
    C: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        expected = {"A": (N_STATES, N_STATES), "B": (N_STATES, N_INPUTS), "C": (N_STATES,)}
        for name, shape in expected.items():
            value = getattr(self, name)
            if value.shape != shape:
                raise ValueError(f"DroneModel.{name} has shape {value.shape}, expected {shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"DroneModel.{name} has non-finite entries")

    @classmethod
    def paper(cls) -> DroneModel:
        """Return the paper's model (Appendix A) with the stable sign of A_theta."""
        a = np.zeros((N_STATES, N_STATES))
        a[0:4, 0:4] = _horizontal_block()
        a[4:8, 4:8] = _horizontal_block()
        a[8:10, 8:10] = _A_T
        b = np.zeros((N_STATES, N_INPUTS))
        b[0:4, U.PITCH] = _B_L
        b[4:8, U.ROLL] = _B_L
        b[8:10, U.THRUST] = _B_Z
        c = np.zeros(N_STATES)
        c[8:10] = _K_Z
        return cls(a, b, c)

    @property
    def hover_input(self) -> np.ndarray:
        """The input that holds the vertical velocity at zero: ``u3 = 0.2453 / 0.0175``."""
        u = np.zeros(N_INPUTS)
        u[U.THRUST] = -self.C[S.VX3] / self.B[S.VX3, U.THRUST]
        return u

    def step(self, x: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Advance one step: ``A x + B u + C``, into ``out`` when given.

        One compiled call (:func:`formulations._kernels.affine_step`): the plant steps once per
        closed-loop step, so this is harness overhead.
        """
        if out is None:
            out = np.empty(N_STATES)
        affine_step(self.A, self.B, self.C, x, u, out)
        return out
