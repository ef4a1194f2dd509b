"""The registry of QP backends: one module per solver, registered here.

A backend whose solver is not installed stays known (for ``qpbench list`` and for a clear
error naming what to install) but cannot be built.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from formulations.qp import SparseQP
from qpbench.errors import ConfigError, SolverNotAvailable
from qpbench.solvers.base import MODES, PROFILES, Backend, Capabilities, SolveResult, Status

__all__ = [
    "MODES", "PROFILES", "Backend", "BackendInfo", "Capabilities", "SolveResult", "Status",
    "available", "backend_class", "known", "make_backend",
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
        BackendInfo("osqp", "qpbench.solvers.osqp_", "OSQPBackend", "pip install osqp"),
        BackendInfo("piqp", "qpbench.solvers.piqp_", "PIQPBackend", "pip install piqp"),
    )
}


def known() -> list[str]:
    """Names of every backend qpbench knows, installed or not."""
    return sorted(_KNOWN)


def backend_class(name: str) -> type[Backend]:
    """The backend class for ``name``.

    Raises
    ------
    ConfigError
        For a name qpbench does not know.
    SolverNotAvailable
        When the solver's package is not installed (the message says how to install it).

    """
    info = _KNOWN.get(name)
    if info is None:
        raise ConfigError(f"unknown solver '{name}' (known: {', '.join(known())})")
    try:
        module = importlib.import_module(info.module)
    except ImportError as exc:
        raise SolverNotAvailable(f"solver '{name}' is not installed: {info.install}") from exc
    cls: type[Backend] = getattr(module, info.cls)
    return cls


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
    settings: dict[str, Any] | None = None,
) -> Backend:
    """Build the backend ``name`` for the QP sequence of ``qp``."""
    cls = backend_class(name)
    return cls(qp, mode=mode, profile=profile, settings=dict(settings or {}))
