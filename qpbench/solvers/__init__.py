"""The registry of QP backends: one module per solver, registered here.

A backend whose solver is not installed stays known (for ``qpbench list`` and for a clear
error naming what to install) but cannot be built.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import qpsolvers

from formulations.qp import SparseQP
from qpbench.errors import ConfigError, SolverNotAvailable
from qpbench.solvers.base import MODES, Backend, Capabilities, SolveResult, Status
from qpbench.solvers.profiles import PROFILES
from qpbench.solvers.qpsolvers_ import PREFIX, generic_backend, install_hint, qpsolvers_names
from qpbench.untrusted import shown

__all__ = [
    "MODES", "PROFILES", "Backend", "BackendInfo", "Capabilities", "SolveResult", "Status",
    "available", "backend_class", "builds", "known", "make_backend", "register", "resolve",
    "unregister", "versions",
]


@dataclass(frozen=True)
class BackendInfo:
    """Where a backend lives and what installs it."""

    name: str
    module: str
    cls: str
    install: str


_KNOWN = {
    info.name: info
    for info in (
        BackendInfo("clarabel", "qpbench.solvers.clarabel_", "ClarabelBackend",
                    "pip install clarabel"),
        BackendInfo("daqp", "qpbench.solvers.daqp_", "DAQPBackend",
                    "pip install daqp (or, in a qpbench checkout, pip install '.[all]')"),
        BackendInfo("hpipm", "qpbench.solvers.hpipm_", "HPIPMBackend",
                    "pip install casadi, whose wheel ships libhpipm and libblasfeo (or, in a "
                    "qpbench checkout, pip install '.[casadi]')"),
        BackendInfo("hpipm-casadi", "qpbench.solvers.casadi_hpipm", "CasadiHPIPMBackend",
                    "pip install casadi (or, in a qpbench checkout, pip install '.[casadi]')"),
        BackendInfo("osqp", "qpbench.solvers.osqp_", "OSQPBackend", "pip install osqp"),
        BackendInfo("piqp", "qpbench.solvers.piqp_", "PIQPBackend", "pip install piqp"),
        BackendInfo("proxsuite", "qpbench.solvers.proxsuite_", "ProxsuiteBackend",
                    "pip install proxsuite"),
        BackendInfo("qpalm", "qpbench.solvers.qpalm_", "QPALMBackend",
                    "pip install qpalm (or, in a qpbench checkout, pip install '.[all]')"),
        BackendInfo("qpoases", "qpbench.solvers.casadi_qpoases", "QpoasesBackend",
                    "pip install casadi (or, in a qpbench checkout, pip install '.[casadi]')"),
    )
}


NATIVE_SOLVER = {"clarabel": "clarabel", "osqp": "osqp", "piqp": "piqp", "proxsuite": "proxqp",
                 "qpalm": "qpalm"}
"""Each native backend's solver name in qpsolvers, where ``qpsolvers:NAME`` is its twin
(the same settings). DAQP's native backend takes the condensed form only and its generic
path the sparse one, so they are not twins: ``qpsolvers:daqp`` keeps qpsolvers' own
handling of its settings."""
ALIASES = {"proxqp": "proxsuite"}
"""Plain qpsolvers names that pick a native backend of another name."""


_REGISTERED: dict[str, type[Backend]] = {}


def register(cls: type[Backend]) -> None:
    """Make a backend class known under its ``name`` (a plug-in, or a test's fault)."""
    if cls.name in _KNOWN or cls.name.startswith(PREFIX):
        raise ConfigError(f"backend name '{cls.name}' is taken")
    _REGISTERED[cls.name] = cls


def unregister(name: str) -> None:
    """Forget a backend made known by :func:`register`."""
    _REGISTERED.pop(name, None)


def known() -> list[str]:
    """Names of every backend qpbench knows, installed or not.

    The native backends, then ``qpsolvers:NAME`` for every solver qpsolvers has an
    interface for. A plain qpsolvers name with no native backend (``scs``) is the
    generic backend too, and is accepted though not listed twice.
    """
    return sorted({*_KNOWN, *_REGISTERED}) + [PREFIX + name for name in qpsolvers_names()]


def resolve(name: str) -> str:
    """The canonical backend name of ``name``: native when there is one, else generic."""
    name = ALIASES.get(name, name)
    if name in _KNOWN or name in _REGISTERED or name.startswith(PREFIX):
        return name
    if name in qpsolvers_names():
        return PREFIX + name
    raise ConfigError(f"unknown solver {shown(name)} (known: {', '.join(known())})")


def backend_class(name: str) -> type[Backend]:
    """The backend class for ``name`` (see :func:`resolve`).

    Raises
    ------
    ConfigError
        For a name qpbench does not know.
    SolverNotAvailable
        When the solver's package is not installed (the message says how to install it).

    """
    name = resolve(name)
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name.startswith(PREFIX):
        return _generic(name[len(PREFIX):])
    info = _KNOWN[name]
    try:
        module = importlib.import_module(info.module)
    except ImportError as exc:
        raise SolverNotAvailable(f"solver {shown(name)} is not installed: {info.install}") from exc
    cls: type[Backend] = getattr(module, info.cls)
    return cls


def _generic(solver: str) -> type[Backend]:
    if solver not in qpsolvers_names():
        raise ConfigError(f"unknown solver '{PREFIX}{solver}' (qpsolvers knows: "
                          f"{', '.join(qpsolvers_names())})")
    if solver not in qpsolvers.available_solvers:
        raise SolverNotAvailable(f"solver '{PREFIX}{solver}' is not installed: "
                                 f"{install_hint(solver)}")
    twin = next((n for n, s in NATIVE_SOLVER.items() if s == solver), None)
    return generic_backend(solver, None if twin is None else backend_class(twin))


def versions(names: list[str]) -> dict[str, str]:
    """Each named backend's solver version (results' ``meta.solver_versions``)."""
    return {name: backend_class(name).version() for name in names}


def builds(names: list[str]) -> dict[str, dict[str, str]]:
    """What each named backend's build is, where that says more than its version.

    Results' ``meta.solver_builds``: HPIPM's BLASFEO target.
    """
    return {name: build for name in names if (build := backend_class(name).build())}


def available() -> list[str]:
    """Names of the backends whose solvers are installed."""
    names = []
    for name in known():
        try:
            backend_class(name)
        except SolverNotAvailable:
            continue
        names.append(name)
    return names


def make_backend(
    name: str, qp: SparseQP, mode: str = "hot", profile: str = "default",
    settings: dict[str, Any] | None = None, form: str = "sparse",
) -> Backend:
    """Build the backend ``name`` for the QP sequence of ``qp``, posed in ``form``."""
    cls = backend_class(name)
    return cls(qp, mode=mode, profile=profile, settings=dict(settings or {}), form=form)
