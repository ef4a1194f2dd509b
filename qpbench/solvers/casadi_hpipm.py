"""HPIPM through CasADi (``hpipm-casadi``): a Riccati-based interior-point method, stage-wise.

HPIPM takes the QP of :mod:`formulations.stagewise` with its per-stage dimensions
(CasADi's ``N``, ``nx``, ``nu``, ``ng`` options, given rather than detected), the stage
rows as ``A`` and the identity rows as variable bounds. CasADi gives HPIPM a bound on
every state and input and no way to mask one off, replacing an infinite bound by its
``inf`` option: at CasADi's 1e8, the one-sided rows of the ``safe`` form (the track
slacks' ``eta >= 0``, the safe-set weights' ``lambda >= 0``) kept HPIPM at its iteration
limit on every sampled LMPC step, while at 1e4 it converged in about 25 iterations to the
same objective. qpbench pins ``inf = 1e4``: a hundred times every finite bound and
every value these problems take (metres, m/s, rad, weights at most 1). Were a stand-in
bound ever active, the answer would have a multiplier the canonical problem does not, and
the harness's stationarity and gap rules would reject it.

The tolerance profiles set HPIPM's four absolute residual limits (stationarity,
equalities, inequalities, complementarity); HPIPM has no relative ones.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from formulations.stagewise import Stages
from qpbench.errors import Unsupported
from qpbench.solvers.base import Capabilities, Status
from qpbench.solvers.casadi_ import CasadiBackend, ConicData

_RETURN = {
    0: (Status.SOLVED, "solved"),
    1: (Status.MAX_ITER, "maximum number of iterations reached"),
    2: (Status.NUMERICAL, "minimum step length reached"),
    3: (Status.NUMERICAL, "NaN in computations"),
}


class CasadiHPIPMBackend(CasadiBackend):
    """HPIPM (CasADi's ``hpipm`` conic plugin) on the stage-wise form only.

    CasADi reaches HPIPM's OCP QP solver, whose speed is the stage structure. A QP without
    stages would be one stage of inputs and general rows, factorised densely: measured on the
    condensed form of the safe LMPC laps (3 laps), 143 ms a call median against 8.4 ms
    stage-wise, and 650 of 2984 solves at its 100 iterations. HPIPM's own dense QP solver,
    made for that form, is not what CasADi exposes; nobody would hand the OCP solver a
    condensed QP, so the benchmark does not either.
    """

    name: ClassVar[str] = "hpipm-casadi"
    solver: ClassVar[str] = "hpipm-casadi"
    """Not qpsolvers' name: HPIPM's settings here are CasADi's spelling of them
    (``res_g_max`` for HPIPM's ``tol_stat``), their own row in the profile table."""
    plugin: ClassVar[str] = "hpipm"
    capabilities: ClassVar[Capabilities] = Capabilities(
        update=frozenset("qluA"), forms=frozenset({"stagewise"}))
    """Not the sparse form either: one dense stage of every variable (5.7 s a solve on the
    N = 30 LMPC QP, ending at the minimum step length)."""
    conic_settings: ClassVar[frozenset[str]] = frozenset({"inf"})
    pinned: ClassVar[dict[str, Any]] = {"inf": 1e4, "mode": "robust"}
    """CasADi's stand-in for an infinite bound, and HPIPM's ``robust`` mode, CasADi's
    default said outright: ``speed`` and ``speed_abs`` stop at their 15 iterations on
    LMPC steps that take 16 to 30 (module docstring)."""
    defaults: ClassVar[dict[str, Any]] = {
        "inf": 1e8, "mode": "robust", "mu0": 1e2, "alpha_min": 1e-12, "res_g_max": 1e-6,
        "res_b_max": 1e-8, "res_d_max": 1e-8, "res_m_max": 1e-8, "iter_max": 100,
        "stat_max": 100, "pred_corr": 1, "cond_pred_corr": 1, "itref_pred_max": 0,
        "itref_corr_max": 4, "reg_prim": 1e-15, "lq_fact": 2, "lam_min": 1e-16,
        "t_min": 1e-16, "warm_start": 0, "abs_form": 0, "comp_dual_sol_eq": 1,
        "comp_res_exit": 1,
    }
    """HPIPM's options as CasADi passes them, with the defaults of its ``robust`` mode
    (CasADi's choice), and CasADi's ``inf``."""

    @classmethod
    def _plugin_options(cls, settings: dict[str, Any], stages: Stages | None
                        ) -> dict[str, Any]:
        """The stage dimensions and HPIPM's own options, as CasADi's ``hpipm`` dictionary."""
        if stages is None:
            raise Unsupported("hpipm-casadi needs the stage-wise form's dimensions")
        return {"N": stages.N, "nx": list(stages.nx), "nu": list(stages.nu),
                "ng": list(stages.ng), "hpipm": settings}

    def _data(self) -> ConicData:
        """The stage rows as ``A`` and the bound rows as variable bounds."""
        stages = self._stages()
        return ConicData(self.qp, np.arange(stages.m), np.arange(stages.m, self.qp.m),
                         self.qp.bounded)  # type: ignore[attr-defined]

    def _stages(self) -> Stages:
        """The form's stages (a QP without them is refused)."""
        stages = getattr(self.qp, "stages", None)
        if stages is None:
            raise Unsupported("hpipm-casadi needs the stage-wise form's dimensions")
        return stages  # type: ignore[no-any-return]

    def _status(self, stats: dict[str, Any]) -> tuple[Status, str]:
        code = int(stats.get("return_status", -1))
        return _RETURN.get(code, (Status.ERROR, f"HPIPM return status {code}"))
