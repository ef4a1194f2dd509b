"""HPIPM on its own C API: the stage-wise QP straight into HPIPM's OCP QP stages.

The libraries are the casadi wheel's (:mod:`qpbench.solvers.hpipm_c`); the stage-wise QP
becomes HPIPM's stages through fixed index maps (:mod:`qpbench.solvers.hpipm_ocp`):
dimensions, ``idxbx``/``idxbu``, the equalities (``idxe``) and every array set once per
workspace, then only the arrays a step changes (the initial state's bounds, the tube rows,
LMPC's terminal columns and cost-to-go, the ``ltv`` model's ``A_k, B_k, b_k``). Infinite
bounds are masked off (HPIPM's ``*_mask``), so no stand-in value enters the problem, unlike
the CasADi route (``hpipm-casadi``), which must give HPIPM a finite ``inf``.

Modes: ``cold`` builds every HPIPM object afresh each step and starts from HPIPM's own
point (``warm_start = 0``); ``warm`` builds afresh and starts from the harness's hint,
its primal written into HPIPM's solution (``warm_start = 1``); ``hot`` keeps one workspace,
sets only the changed arrays, and starts from the hint likewise (from its own previous
solution where there is no hint). Timing: ``solve_ns`` is ``d_ocp_qp_ipm_solve`` alone.

``--set hpipm.cond_horizon=N2`` solves the QP partially condensed into ``N2`` blocks
(:mod:`qpbench.solvers.hpipm_cond`); its answer is expanded back to every stage, and
``solve_ns`` then holds the condensing, the solve and the expansion, all HPIPM's work.
``--set hpipm.soft=1`` poses the ``safe`` form's exact-penalty tube slacks as HPIPM's own
soft constraints (:mod:`qpbench.solvers.hpipm_soft`), the same QP with two inputs and two
rows fewer a stage; off by default, since in the closed loop it took more iterations.
"""

from __future__ import annotations

import ctypes
import enum
import importlib.metadata
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from formulations.qp import QPUpdate, WarmStart
from formulations.stagewise import StagewiseQP
from qpbench.errors import Unsupported
from qpbench.solvers import hpipm_c as c
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.hpipm_cond import PartCond
from qpbench.solvers.hpipm_ocp import SOLUTION_FIELDS, OCPMap
from qpbench.solvers.hpipm_soft import SoftView


class Mode(enum.Enum):
    """HPIPM's ``enum hpipm_mode`` (its value), by its names in lower case."""

    speed_abs = c.MODES.index("speed_abs")
    speed = c.MODES.index("speed")
    balance = c.MODES.index("balance")
    robust = c.MODES.index("robust")

_STATUS = {0: Status.SOLVED, 1: Status.MAX_ITER, 2: Status.NUMERICAL, 3: Status.NUMERICAL,
           4: Status.PRIMAL_INFEASIBLE}

_DEFAULTS: dict[str, Any] = {
    "mode": Mode.robust, "iter_max": 100, "tol_stat": 1e-6, "tol_eq": 1e-8, "tol_ineq": 1e-8,
    "tol_comp": 1e-8, "mu0": 100.0, "alpha_min": 1e-12, "reg_prim": 1e-15, "pred_corr": 1,
    "cond_pred_corr": 1, "split_step": 0, "ric_alg": 1, "cond_horizon": 0, "soft": 0,
}
"""The settings offered, with HPIPM's values in ``robust`` mode (``d_ocp_qp_ipm_arg_set_default``);
only those a user or a profile sets are passed on, after the mode's defaults.
``cond_horizon`` and ``soft`` are qpbench's: ``N2`` blocks of HPIPM's partial condensing
(:mod:`qpbench.solvers.hpipm_cond`), 0 for none; 1 to pose the exact-penalty tube slacks
as HPIPM's soft constraints (:mod:`qpbench.solvers.hpipm_soft`)."""
_OURS = ("cond_horizon", "soft")
"""The settings that are qpbench's posing, not HPIPM's IPM arguments."""


class HPIPMBackend(Backend):
    """HPIPM's OCP QP IPM (``d_ocp_qp_ipm_solve``) on the stage-wise form (module docstring)."""

    name: ClassVar[str] = "hpipm"
    solver: ClassVar[str] = "hpipm"
    package: ClassVar[str] = "casadi"
    extra: ClassVar[str] = "casadi"
    capabilities: ClassVar[Capabilities] = Capabilities(
        warm_primal=True, update=frozenset("qluAP"), forms=frozenset({"stagewise"}))
    """The stage-wise form only: HPIPM's OCP solver exploits the stages, and a QP without
    them would be one dense stage. ``P`` in place too: a step sets any changed array."""
    pinned: ClassVar[dict[str, Any]] = {"mode": "robust"}
    """``robust``, what a practitioner picks after one look at these QPs: in ``balance``
    (acados' default) every sampled LMPC step of the ``paper`` form stopped at its 30
    iterations, 0.1 % to 150 % off the optimum, and given 100 it took 40 to 79; ``robust``
    (HPIPM's larger ``mu0`` and more iterative refinement) solved them in 31 to 34 and the
    ``safe`` form's in 16 to 25, with 100 iterations allowed. ``speed`` and ``speed_abs``
    stop at 15. ``--set hpipm.mode=balance`` measures the others."""

    @staticmethod
    def version() -> str:
        """The casadi wheel whose HPIPM this is (HPIPM reports no version of its own)."""
        return f"casadi {importlib.metadata.version('casadi')} wheel"

    @classmethod
    def build(cls) -> dict[str, str]:
        """HPIPM's origin and BLASFEO's version, target and needed instruction sets."""
        return c.build()

    @classmethod
    def settings_object(cls) -> Any:
        """The settings offered, with their ``robust``-mode values."""
        return SimpleNamespace(**_DEFAULTS)

    def _convert(self) -> None:
        if not hasattr(self, "_map"):
            if not isinstance(self.qp, StagewiseQP):
                raise Unsupported("hpipm needs the stage-wise form's dimensions")
            self._soft = SoftView(self.qp) if self.solver_settings.get("soft") else None
            self._map = OCPMap(self._posed(), None if self._soft is None else self._soft.ns)
            N, N2 = self._map.stages.N, int(self.solver_settings.get("cond_horizon", 0))
            if N2 > N:
                raise Unsupported(f"hpipm: cond_horizon {N2} is more blocks than this QP's "
                                  f"{N} stage transitions")
            self._values = np.zeros(self._map.size)
            self._new = np.zeros(self._map.size)
            self._answer = np.zeros(self._map.solution_size)
            self._answer_ptrs = self._pointers()

    def _pointers(self) -> list[Any]:
        """``d_ocp_qp_sol_get_all``'s arrays of per-stage pointers into the answer buffer."""
        base, stages = self._answer.ctypes.data, self._map.stages.N + 1
        out = []
        for field in SOLUTION_FIELDS:
            offsets = self._map.solution_offsets[field]
            out.append((ctypes.c_void_p * stages)(*(base + 8 * int(o) for o in offsets)))
        return out

    def _posed(self) -> StagewiseQP:
        """The QP HPIPM is given: the stage-wise one, or its view without the soft slacks."""
        if self._soft is None:
            return self.qp  # type: ignore[return-value]
        self._soft.refresh(self.qp)  # type: ignore[arg-type]
        return self._soft.qp

    def _setup(self) -> None:
        m, qp = self._map, self._posed()
        m.mark_equalities(qp)
        S = m.stage
        ne = list(zip(*m.ne))
        self._dim = c.dims([s.nx for s in S], [s.nu for s in S], [s.bx_rows.size for s in S],
                           [s.bu_rows.size for s in S], [s.general.size for s in S],
                           list(ne[0]), list(ne[1]), list(ne[2]), m.ns)
        self._qp = c.Struct("", self._dim.ptr)
        c.LIB.d_ocp_qp_create(self._dim.ptr, self._qp.ptr, self._qp.mem)
        idxs = self._soft_rows()
        for k, s in enumerate(S):
            for field, index in (("idxbx", s.bx_index), ("idxbu", s.bu_index),
                                 ("idxe", m.idxe[k]), ("idxs", idxs[k])):
                if index.size:
                    getattr(c.LIB, f"d_ocp_qp_set_{field}")(k, index.ctypes.data, self._qp.ptr)
        m.values(qp, self._values)
        self._set(m.slots)
        self._soft_cost: np.ndarray | None = None
        self._set_soft()
        self._sol = c.Struct("_sol", self._dim.ptr)
        c.LIB.d_ocp_qp_sol_create(self._dim.ptr, self._sol.ptr, self._sol.mem)
        N2 = int(self.solver_settings.get("cond_horizon", 0))
        self._cond = PartCond(self._dim, m.stages.N, N2) if N2 else None
        self._start_given = False
        solved = self._dim if self._cond is None else self._cond.dim
        self._arg = self._ipm_arg(solved)
        self._ws = c.Struct("_ipm_ws", solved.ptr, self._arg.ptr)
        c.LIB.d_ocp_qp_ipm_ws_create(solved.ptr, self._arg.ptr, self._ws.ptr, self._ws.mem)

    def _ipm_arg(self, dim: c.Struct) -> c.Struct:
        """The IPM's arguments: the mode's defaults, then the settings given, then the start."""
        arg = c.Struct("_ipm_arg", dim.ptr)
        c.LIB.d_ocp_qp_ipm_arg_create(dim.ptr, arg.ptr, arg.mem)
        settings = dict(self.solver_settings)
        for ours in _OURS:
            settings.pop(ours, None)
        mode = settings.pop("mode")
        mode = mode if isinstance(mode, Mode) else Mode[mode]
        c.LIB.d_ocp_qp_ipm_arg_set_default(mode.value, arg.ptr)
        for name, value in settings.items():
            c.set_arg(arg, name, value)
        c.set_arg(arg, "warm_start", 0 if self.mode == "cold" else 1)
        return arg

    def _set(self, slots: Any) -> None:
        """Set each slot's array from the value vector (HPIPM copies it)."""
        base, qp = self._values.ctypes.data, self._qp.ptr
        for slot in slots:
            getattr(c.LIB, f"d_ocp_qp_set_{slot.field}")(slot.stage, base + 8 * slot.start, qp)

    def _soft_rows(self) -> list[np.ndarray]:
        """Each stage's ``idxs`` (none without soft constraints)."""
        S = self._map.stage
        if self._soft is None:
            return [np.zeros(0, dtype=np.int32)] * len(S)
        return self._soft.soft_rows([int(s.general[0]) if s.general.size else 0 for s in S],
                                    [s.bx_rows.size + s.bu_rows.size for s in S])

    def _set_soft(self) -> None:
        """The slacks' costs ``zl = zu`` where they changed (and, at setup, ``Z = 0``, bounds 0)."""
        if self._soft is None:
            return
        soft = self._soft
        cost = soft.costs(self.qp)  # type: ignore[arg-type]
        if self._soft_cost is not None and np.array_equal(cost, self._soft_cost):
            return
        first = self._soft_cost is None
        self._soft_cost = cost
        for k in np.unique(soft.stage):  # HPIPM copies each array
            mine = soft.stage == k
            z = np.ascontiguousarray(cost[mine][np.argsort(soft.rank[mine])])
            ones, zeros = np.ones(z.size), np.zeros(z.size)
            fields = {"zl": z, "zu": z}
            if first:
                fields.update(Zl=zeros, Zu=zeros, lls=zeros, lus=zeros, lls_mask=ones,
                              lus_mask=ones)
            for field, value in fields.items():
                getattr(c.LIB, f"d_ocp_qp_set_{field}")(int(k), value.ctypes.data, self._qp.ptr)

    def _update(self, update: QPUpdate) -> None:
        m, qp = self._map, self._posed()
        if not m.same_equalities(qp):
            self._setup()  # an equality that no longer is: new dimensions
            return
        m.values(qp, self._new)
        changed = m.changed(self._values, self._new)
        self._values[:] = self._new
        self._set(changed)
        self._set_soft()

    def _warm_start(self, hint: WarmStart) -> None:
        x, y = (hint.x, hint.y) if self._soft is None else self._soft.restrict(hint.x, hint.y)
        self._map.hint(x, y, self._answer)
        c.LIB.d_ocp_qp_sol_set_all(*self._answer_ptrs, self._sol.ptr)
        self._start_given = True

    def _solve(self) -> SolveResult:
        if self._cond is None:
            _, ns = timed(c.LIB.d_ocp_qp_ipm_solve, self._qp.ptr, self._sol.ptr, self._arg.ptr,
                          self._ws.ptr)
        else:
            _, ns = timed(self._solve_condensed, self._cond)
        code = c.get_int("d_ocp_qp_ipm_get_status", self._ws)
        iterations = c.get_int("d_ocp_qp_ipm_get_iter", self._ws)
        status = _STATUS.get(code, Status.ERROR)
        message = c.STATUS_NAMES[code] if 0 <= code < len(c.STATUS_NAMES) else f"status {code}"
        x = y = None
        if status in (Status.SOLVED, Status.MAX_ITER):
            c.LIB.d_ocp_qp_sol_get_all(self._sol.ptr, *self._answer_ptrs)
            x, y = self._map.answer(self._answer)
            if self._soft is not None:
                x, y = self._expand_soft(x, y)
        elif self.mode == "hot":
            self._ready = False  # no answer to start the next step from: a fresh workspace
        return SolveResult(status, x, y, iterations, solve_ns=ns, message=message,
                           solver_residuals=self.residuals())

    def _expand_soft(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stage-wise QP's answer from the view's, with the slacks and their rows'."""
        soft, m, buffer = self._soft, self._map, self._answer
        assert soft is not None
        lam_l, lam_u = m.row_duals(soft.merged, buffer)
        slack = m.slacks(soft.stage, soft.rank, buffer)
        return soft.expand(self.qp, x, y, slack, lam_l, lam_u)  # type: ignore[arg-type]

    def _solve_condensed(self, cond: PartCond) -> None:
        """Condense (and the starting point given), solve, expand the answer to every stage."""
        cond.condense(self._qp)
        if self._start_given:
            cond.condense_start(self._qp, self._sol)
            self._start_given = False
        c.LIB.d_ocp_qp_ipm_solve(cond.qp.ptr, cond.sol.ptr, self._arg.ptr, self._ws.ptr)
        cond.expand(self._qp, self._sol)

    def residuals(self) -> tuple[float, float, float, float]:
        """HPIPM's own largest residuals of its last solve: stat, eq, ineq, comp."""
        stat, eq, ineq, comp = (c.get_double(f"d_ocp_qp_ipm_get_max_res_{name}", self._ws)
                                for name in ("stat", "eq", "ineq", "comp"))
        return stat, eq, ineq, comp
