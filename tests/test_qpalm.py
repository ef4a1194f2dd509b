"""QPALM's native backend: its own reasons for a bad setting, its status map, its warm start.

The known-solution problems, the dual signs and the recorded LMPC sequence of every mode
are in tests/test_backends.py, which runs every backend that takes the sparse form.
"""

import numpy as np
import pytest
from test_backends import PROBLEMS, small_qp, to_update

from formulations.qp import WarmStart
from qpbench.errors import ConfigError
from qpbench.solvers import Status, available, backend_class, make_backend
from qpbench.solvers.profiles import budget_profile

pytestmark = pytest.mark.skipif("qpalm" not in available(),
                                reason="qpalm is not installed: pip install '.[all]'")


def mixed():
    P, steps, rows = PROBLEMS["mixed"]()
    qp = small_qp(P, steps, rows)
    update = to_update(qp, steps[0])
    qp.apply(update)
    return qp, update, steps[0]


def test_a_bad_setting_is_refused_before_any_work_with_qpalms_own_reason():
    with pytest.raises(ConfigError, match="delta must be greater than 1"):
        backend_class("qpalm").check_settings({"delta": 0.5})
    backend_class("qpalm").check_settings({"delta": 2.0, "max_iter": 50})


def test_a_budget_of_one_iteration_ends_at_max_iter_with_its_iterate():
    qp, update, _ = mixed()
    result = make_backend("qpalm", qp, mode="cold", profile=budget_profile(1)).solve(update, None)
    assert result.status is Status.MAX_ITER and result.iterations == 1
    assert result.x is not None and np.all(np.isfinite(result.x))


def test_a_warm_start_from_the_answer_takes_fewer_iterations_than_a_cold_one():
    qp, update, step = mixed()
    cold = make_backend("qpalm", qp, mode="cold").solve(update, None)
    assert cold.status is Status.SOLVED and cold.iterations > 1
    warm = make_backend("qpalm", qp, mode="warm").solve(update, WarmStart(step.z, step.y))
    assert warm.status is Status.SOLVED and warm.iterations < cold.iterations
    assert np.allclose(warm.x, step.z, atol=1e-3)
