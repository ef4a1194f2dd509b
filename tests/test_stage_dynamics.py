"""Time-varying dynamics in the horizon: each stage's own A_k, B_k, c_k on one fixed pattern."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from test_formulations import (
    A_DYN,
    B_DYN,
    BOXES,
    C_DYN,
    CASES,
    COST_UNIT,
    NU,
    NX,
    P_TERM,
    POS,
    Q_MU,
    U_REF,
    WEIGHT,
    K,
    N,
    Q,
    R,
    random_params,
    terminal_slack,
)

from formulations.horizon import AffineModel, Horizon, StagePattern, TrackSlack
from formulations.lmpc import LMPCFormulation
from formulations.mpc import MPCFormulation

FULL = StagePattern(np.ones((NX, NX), dtype=bool), np.ones((NX, NU), dtype=bool))
"""Every entry may vary (the test model's own zeros among them)."""


def build(name, kind, terminal, relative, varying):
    model = AffineModel(A_DYN, B_DYN, C_DYN, POS)
    h = Horizon(model, N, BOXES, TrackSlack(kind, WEIGHT), varying)
    if name == "mpc":
        return MPCFormulation(h, Q, R, U_REF, P_TERM, Q_MU)
    return LMPCFormulation(h, K, terminal_slack(terminal), COST_UNIT if relative else 1.0,
                           relative)


def write(f, p):
    if isinstance(f, MPCFormulation):
        return f.update(p["x0"], p["x_f"], p["normals"], p["lower"], p["upper"])
    return f.update(p["x0"], p["safe_set"], p["cost_to_go"], p["normals"], p["lower"],
                    p["upper"])


def random_stages(rng):
    return (A_DYN + 0.1 * rng.normal(size=(N, NX, NX)), B_DYN + 0.1 * rng.normal(size=(N, NX, NU)),
            rng.normal(size=(N, NX)))


@CASES
def test_the_models_own_stages_pose_the_constant_qp(name, kind, terminal, relative):
    """Written with the model at every stage, the varying QP is the constant one, bit for bit."""
    rng = np.random.default_rng(3)
    constant = build(name, kind, terminal, relative, None)
    varying = build(name, kind, terminal, relative, FULL)
    varying.write_stages(np.repeat(A_DYN[None], N, 0), np.repeat(B_DYN[None], N, 0),
                         np.repeat(C_DYN[None], N, 0))
    p = random_params(constant, rng)
    write(constant, p)
    write(varying, p)
    for a, b in ((constant.qp.A, varying.qp.A), (constant.qp.P, varying.qp.P)):
        assert_array_equal(a.toarray(), b.toarray())
    for attr in ("q", "l", "u"):
        assert_array_equal(getattr(constant.qp, attr), getattr(varying.qp, attr))
    assert varying.qp.A.nnz > constant.qp.A.nnz  # the pattern's zeros stay structural


@CASES
def test_each_stage_takes_its_own_dynamics(name, kind, terminal, relative):
    """A trajectory of the stages' own dynamics holds every dynamics row exactly."""
    rng = np.random.default_rng(4)
    f = build(name, kind, terminal, relative, FULL)
    A, B, c = random_stages(rng)
    f.write_stages(A, B, c)
    update = write(f, random_params(f, rng))
    f.qp.apply(update)  # the update carries the stages (A_values) as the solver sees them
    z = np.zeros(f.qp.n)
    x, u = f.horizon.x.view(z), f.horizon.u.view(z)
    x[0] = rng.normal(size=NX)
    u[:] = rng.normal(size=(N, NU))
    for k in range(N):
        x[k + 1] = A[k] @ x[k] + B[k] @ u[k] + c[k]
    rows = f.horizon.dynamics.index()
    Az = f.qp.A @ z
    assert np.allclose(Az[rows], c, atol=1e-12)
    assert_array_equal(f.qp.l[rows], c)
    assert_array_equal(f.qp.u[rows], c)
    hint = f.warm_start(z)
    last = f.horizon.x.view(hint.x)[-1]
    assert np.allclose(last, A[-1] @ x[-1] + B[-1] @ u[-1] + c[-1], atol=1e-12)


def test_stages_that_do_not_fit_are_refused():
    f = build("mpc", "exact", "quadratic", False, StagePattern(A_DYN != 0, B_DYN != 0))
    A, B, c = np.repeat(A_DYN[None], N, 0), np.repeat(B_DYN[None], N, 0), np.zeros((N, NX))
    f.write_stages(A, B, c)
    outside = A.copy()
    outside[1, 2, 0] = 1.0  # zero in A_DYN, so outside the pattern
    with pytest.raises(ValueError, match="outside the horizon's StagePattern"):
        f.write_stages(outside, B, c)
    with pytest.raises(ValueError, match="stages must be A"):
        f.write_stages(A[:-1], B, c)
    with pytest.raises(ValueError, match="finite"):
        f.write_stages(A, B, np.full((N, NX), np.nan))
    constant = build("mpc", "exact", "quadratic", False, None)
    with pytest.raises(ValueError, match="do not vary"):
        constant.write_stages(A, B, c)
