"""PIQP: a proximal interior-point solver with a persistent workspace, sparse or dense.

On the sparse form it is PIQP's ``SparseSolver``; on the condensed form its
``DenseSolver`` (dense Cholesky of the small condensed KKT system), with the same modes.
On the stage-wise form it is the ``SparseSolver`` again, with its KKT solver following
the form: ``sparse_multistage``, which finds the QP's stage blocks in the variables' order
and factorises the block-tridiagonal KKT system stage by stage, is the form's default and
is refused on the other forms (:meth:`PIQPBackend.form_refuses`). The stage-wise form
poses the initial state as bounds with equal sides and LMPC's sum of the safe-set weights
as a general row with equal sides; PIQP takes those as equality rows, as the sparse form
poses them (equal bounds leave an interior-point method no interior).
Both solvers' ``update`` take ``P`` in place (``update(P=...)``, the setup's pattern), so
hot mode holds on a sequence whose ``P`` changes, as the condensed form of time-varying
stages does: the step's ``P`` goes in with the rest, and an interior-point method
factorises its KKT system afresh at every solve anyway.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import piqp

from formulations.qp import QPUpdate, WarmStart
from formulations.split import Split
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.forms import DenseParts
from qpbench.solvers.settings import assign, captured_output, first_line, tiny_qp

_STATUS = {
    "PIQP_SOLVED": Status.SOLVED,
    "PIQP_MAX_ITER_REACHED": Status.MAX_ITER,
    "PIQP_PRIMAL_INFEASIBLE": Status.PRIMAL_INFEASIBLE,
    "PIQP_DUAL_INFEASIBLE": Status.DUAL_INFEASIBLE,
    "PIQP_NUMERICS": Status.NUMERICAL,
    "PIQP_UNSOLVED": Status.ERROR,
    "PIQP_INVALID_SETTINGS": Status.ERROR,
}


class PIQPBackend(Backend):
    """PIQP's ``SparseSolver``: ``setup`` once, then ``update`` of vectors and matrices.

    PIQP has no warm start (an interior-point method starts from its own point), so it
    runs ``cold`` and ``hot`` only.
    """

    name: ClassVar[str] = "piqp"
    solver: ClassVar[str] = "piqp"
    package: ClassVar[str] = "piqp"
    extra: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = Capabilities(
        update=frozenset("qluAP"), forms=frozenset({"sparse", "condensed", "stagewise"}))
    pinned: ClassVar[dict[str, Any]] = {"verbose": False, "compute_timings": True}
    form_pinned: ClassVar[dict[str, dict[str, Any]]] = {
        "stagewise": {"kkt_solver": "sparse_multistage"}}
    """The stage-wise form is posed for a structure-exploiting factorisation: its variables in
    stage order are what ``sparse_multistage`` needs (``--set piqp.kkt_solver=sparse_ldlt``
    measures the general one on it)."""

    @staticmethod
    def version() -> str:
        """PIQP's version."""
        return str(piqp.__version__)

    @classmethod
    def settings_object(cls) -> Any:
        """The settings of a fresh ``SparseSolver``."""
        return piqp.SparseSolver().settings

    @classmethod
    def rejects(cls, settings: dict[str, Any]) -> str | None:
        """PIQP's check of its settings, which a solve of a trivial QP reports.

        ``PIQP_INVALID_SETTINGS`` for a value out of range; ``PIQP_UNSOLVED`` when the
        setup refused them (a ``kkt_solver`` the sparse solver lacks), with its printed
        reason.
        """
        P, q, G, _, u = tiny_qp()
        solver = piqp.SparseSolver()
        with captured_output() as said:
            assign(solver.settings, settings)
            solver.setup(P, q, None, None, G, None, u, None, None)
            status = str(solver.solve()).split(".")[-1]
        if status not in ("PIQP_INVALID_SETTINGS", "PIQP_UNSOLVED"):
            return None
        return status if status == "PIQP_INVALID_SETTINGS" else first_line(said.text) or status

    @classmethod
    def form_refuses(cls, form: str, settings: dict[str, Any]) -> str | None:
        """``sparse_multistage`` off the stage-wise form; any sparse KKT solver on the condensed.

        Measured, not assumed (LMPC steps of the paper track, both constraint forms): on the
        sparse form, whose variables are grouped by kind (every state, then every input),
        ``sparse_multistage`` finds blocks that span the horizon and took 30 to 73 ms a
        solve where ``sparse_ldlt`` took 2 to 12 ms, the same answers.
        """
        kkt = str(settings.get("kkt_solver", "")).rsplit(".", 1)[-1]
        if form == "condensed" and kkt not in ("", "dense_cholesky"):
            return (f"piqp's kkt_solver {kkt} is a sparse one: the condensed form runs "
                    f"PIQP's DenseSolver, whose only KKT solver is dense_cholesky")
        if form != "stagewise" and kkt.startswith("sparse_multistage"):
            return (f"piqp's kkt_solver {kkt} exploits stages in the variables' order, which "
                    f"only the stagewise form has (on the {form} form it found blocks as long "
                    f"as the horizon: 10 to 20 times sparse_ldlt's solve time)")
        return None

    def _setup(self) -> None:
        if self.form == "condensed":
            self._setup_dense()
            return
        split: Split | None = getattr(self, "_split", None)
        if split is None or not split.same_fixed(self.qp):
            self._split = Split(self.qp, equal_bounds=self.form == "stagewise")
        s = self._split.split(self.qp)
        self._s = s
        solver = piqp.SparseSolver()
        assign(solver.settings, self.solver_settings)
        solver.setup(s.P, s.q, s.A_eq, s.b, s.G, s.h_l, s.h_u, s.x_l, s.x_u)
        self._solver = solver

    def _setup_dense(self) -> None:
        """The condensed form in PIQP's ``DenseSolver``."""
        if not hasattr(self, "_parts"):
            self._parts = DenseParts(self.qp)
        p = self._parts
        p.refresh(self.qp)
        solver = piqp.DenseSolver()
        assign(solver.settings, self.solver_settings)
        solver.setup(p.P, self.qp.q, p.A_eq, p.b, p.G, p.h_l, p.h_u, p.x_l, p.x_u)
        self._solver = solver

    def _update(self, update: QPUpdate) -> None:
        changes = self.qp.P_changes  # then the update holds P_values, and self.qp them
        if self.form == "condensed":
            p = self._parts
            p.refresh(self.qp)
            self._solver.update(P=p.P if changes else None, c=update.q, A=p.A_eq, b=p.b,
                                G=p.G, h_l=p.h_l, h_u=p.h_u, x_l=p.x_l, x_u=p.x_u)
            return
        if not self._split.same_fixed(self.qp):
            self._setup()  # a fixed variable that no longer is: new rows
            return
        s = self._s
        self._split.refresh(self.qp, s)  # s.P is the QP's own P, current
        self._solver.update(P=s.P if changes else None, c=s.q, A=s.A_eq, b=s.b, G=s.G,
                            h_l=s.h_l, h_u=s.h_u, x_l=s.x_l, x_u=s.x_u)

    def _warm_start(self, hint: WarmStart) -> None:  # pragma: no cover - no warm start
        raise NotImplementedError

    def _solve(self) -> SolveResult:
        status, ns = timed(self._solver.solve)
        result = self._solver.result
        mapped = _STATUS.get(str(status).split(".")[-1], Status.ERROR)
        ok = mapped in (Status.SOLVED, Status.MAX_ITER)
        x = y = None
        if ok:
            x = np.array(result.x)
            to_rows = (self._parts.duals if self.form == "condensed"
                       else self._split.duals_to_canonical)
            y = to_rows(
                np.array(result.y), np.array(result.z_u) - np.array(result.z_l),
                np.array(result.z_bu) - np.array(result.z_bl), self.qp.m,
            )
        info = result.info
        return SolveResult(mapped, x, y, int(info.iter), solve_ns=ns,
                           solver_time_s=float(info.run_time), message=str(status))
