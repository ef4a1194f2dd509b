"""HPIPM's C API through ``ctypes``, on the ``libhpipm`` and ``libblasfeo`` of the casadi wheel.

The libraries are found in the installed casadi package's directory (no search path, no
build): where casadi or either library is missing, importing this module raises
:class:`ImportError` with the reason, which the registry reports as a solver that is not
installed. The signatures are those of the headers the wheel ships
(``casadi/include/hpipm_d_ocp_qp*.h``): ``hpipm_size_t`` is ``size_t``, every struct is
passed by pointer, and :class:`Struct` holds a struct's bytes and its memory together.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
import re
from pathlib import Path
from typing import Any

_SIZE, _INT, _PTR, _DBL = ctypes.c_size_t, ctypes.c_int, ctypes.c_void_p, ctypes.c_double

MODES = ("speed_abs", "speed", "balance", "robust")
"""HPIPM's ``enum hpipm_mode``, in its order (the value is the position)."""
STATUS_NAMES = ("success", "maximum number of iterations reached", "minimum step length reached",
                "NaN in the solution", "inconsistent equality constraints")
"""HPIPM's ``enum hpipm_status``, in its order."""

DIM_FIELDS = ("nx", "nu", "nbx", "nbu", "ng", "ns", "nbxe", "nbue", "nge")
QP_FIELDS = ("A", "B", "b", "Q", "S", "R", "q", "r", "lbx", "lbx_mask", "ubx", "ubx_mask",
             "lbu", "lbu_mask", "ubu", "ubu_mask", "C", "D", "lg", "lg_mask", "ug", "ug_mask",
             "Zl", "Zu", "zl", "zu", "lls", "lls_mask", "lus", "lus_mask")
"""The ``d_ocp_qp_set_FIELD(stage, double *, qp)`` setters the backend uses."""
INDEX_FIELDS = ("idxbx", "idxbu", "idxe", "idxs")
"""The ``d_ocp_qp_set_FIELD(stage, int *, qp)`` setters."""
ARG_DOUBLES = ("mu0", "alpha_min", "tol_stat", "tol_eq", "tol_ineq", "tol_comp", "reg_prim")
ARG_INTS = ("iter_max", "warm_start", "pred_corr", "cond_pred_corr", "split_step", "ric_alg")
"""``d_ocp_qp_ipm_arg_set_NAME(type *, arg)``: the IPM settings qpbench offers."""


def _directory() -> Path:
    """The casadi package's directory, which holds the libraries."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("casadi is not installed (its wheel ships libhpipm and libblasfeo)")
    return Path(next(iter(spec.submodule_search_locations)))


def _load() -> tuple[ctypes.CDLL, ctypes.CDLL, str]:
    """``libhpipm``, ``libblasfeo`` (loaded first, globally, for its symbols), the directory."""
    where = _directory()
    for name in ("libblasfeo.so", "libhpipm.so"):
        if not (where / name).exists():
            raise ImportError(f"the installed casadi has no {name} in {where}")
    try:
        blasfeo = ctypes.CDLL(str(where / "libblasfeo.so"), mode=ctypes.RTLD_GLOBAL)
        lib = ctypes.CDLL(str(where / "libhpipm.so"))
    except OSError as exc:
        raise ImportError(f"HPIPM's libraries in {where} do not load: {exc}") from exc
    _declare(lib)
    blasfeo.blasfeo_processor_library_features.restype = None
    blasfeo.blasfeo_processor_library_features.argtypes = [_PTR]
    return lib, blasfeo, str(where)


def _declare(lib: ctypes.CDLL) -> None:
    """Argument and result types of every function used (a missing one: ImportError)."""
    sig: dict[str, tuple[Any, list[Any]]] = {
        "d_ocp_qp_dim_strsize": (_SIZE, []), "d_ocp_qp_dim_memsize": (_SIZE, [_INT]),
        "d_ocp_qp_dim_create": (None, [_INT, _PTR, _PTR]),
        "d_ocp_qp_strsize": (_SIZE, []), "d_ocp_qp_memsize": (_SIZE, [_PTR]),
        "d_ocp_qp_create": (None, [_PTR, _PTR, _PTR]),
        "d_ocp_qp_sol_strsize": (_SIZE, []), "d_ocp_qp_sol_memsize": (_SIZE, [_PTR]),
        "d_ocp_qp_sol_create": (None, [_PTR, _PTR, _PTR]),
        "d_ocp_qp_sol_get_all": (None, [_PTR] * 12), "d_ocp_qp_sol_set_all": (None, [_PTR] * 12),
        "d_ocp_qp_ipm_arg_strsize": (_SIZE, []), "d_ocp_qp_ipm_arg_memsize": (_SIZE, [_PTR]),
        "d_ocp_qp_ipm_arg_create": (None, [_PTR, _PTR, _PTR]),
        "d_ocp_qp_ipm_arg_set_default": (None, [_INT, _PTR]),
        "d_ocp_qp_ipm_ws_strsize": (_SIZE, []), "d_ocp_qp_ipm_ws_memsize": (_SIZE, [_PTR, _PTR]),
        "d_ocp_qp_ipm_ws_create": (None, [_PTR, _PTR, _PTR, _PTR]),
        "d_ocp_qp_ipm_solve": (None, [_PTR] * 4),
        "d_ocp_qp_ipm_get_status": (None, [_PTR, _PTR]),
        "d_ocp_qp_ipm_get_iter": (None, [_PTR, _PTR]),
        "d_ocp_qp_ipm_get_stat": (None, [_PTR, _PTR]),
        "d_ocp_qp_ipm_get_stat_m": (None, [_PTR, _PTR]),
        "d_part_cond_qp_arg_memsize": (_SIZE, [_INT]),
        "d_part_cond_qp_arg_create": (None, [_INT, _PTR, _PTR]),
        "d_part_cond_qp_arg_set_default": (None, [_PTR]),
        "d_part_cond_qp_compute_block_size": (None, [_INT, _PTR]),
        "d_part_cond_qp_compute_dim": (None, [_PTR, _PTR, _PTR]),
        "d_part_cond_qp_ws_memsize": (_SIZE, [_PTR] * 4),
        "d_part_cond_qp_ws_create": (None, [_PTR] * 6),
        "d_part_cond_qp_cond": (None, [_PTR] * 4),
        "d_part_cond_qp_cond_sol": (None, [_PTR] * 6),
        "d_part_cond_qp_expand_sol": (None, [_PTR] * 5),
    }
    sig.update({f"d_ocp_qp_dim_set_{f}": (None, [_INT, _INT, _PTR]) for f in DIM_FIELDS})
    sig.update({f"d_ocp_qp_set_{f}": (None, [_INT, _PTR, _PTR])
                for f in QP_FIELDS + INDEX_FIELDS})
    sig.update({f"d_ocp_qp_ipm_arg_set_{f}": (None, [_PTR, _PTR])
                for f in ARG_DOUBLES + ARG_INTS})
    sig.update({f"d_ocp_qp_ipm_get_max_res_{f}": (None, [_PTR, _PTR])
                for f in ("stat", "eq", "ineq", "comp")})
    for name, (restype, argtypes) in sig.items():
        try:
            fn = getattr(lib, name)
        except AttributeError as exc:
            raise ImportError(f"this libhpipm has no {name}") from exc
        fn.restype, fn.argtypes = restype, argtypes


LIB, BLASFEO, DIRECTORY = _load()

_FEATURES = {0x1: "AVX", 0x2: "AVX2", 0x4: "FMA", 0x8: "SSE3", 0x100: "VFPv3/NEON"}
"""BLASFEO's ``BLASFEO_PROCESSOR_FEATURES`` flags (``blasfeo_processor_features.h``)."""
_TARGET = re.compile(r"#define\s+TARGET_((?:X64|X86|ARMV\w+?)_\w+|GENERIC)\b")
"""A target name among the ``TARGET_`` macros of ``blasfeo_target.h`` (not ``NEED_FEATURE``)."""


def build() -> dict[str, str]:
    """What the libraries are: BLASFEO's version (from its file name), target and features.

    The target is the one ``blasfeo_target.h`` (shipped beside the libraries, written by
    BLASFEO's build) defines; the instruction sets the library needs are the library's own
    answer (``blasfeo_processor_library_features``): none for a generic build, which is
    then plain C at the x86-64 baseline (SSE2).
    """
    files = sorted(p.name for p in Path(DIRECTORY).glob("libblasfeo.so.*.*"))
    version = files[-1].removeprefix("libblasfeo.so.") if files else "unknown"
    header = Path(DIRECTORY) / "include" / "blasfeo_target.h"
    try:
        targets = _TARGET.findall(header.read_text(errors="replace"))
    except OSError:
        targets = []
    flags = ctypes.c_int(0)
    BLASFEO.blasfeo_processor_library_features(ctypes.byref(flags))
    needs = [name for bit, name in _FEATURES.items() if flags.value & bit]
    casadi = importlib.metadata.version("casadi")
    return {"hpipm": f"the casadi {casadi} wheel's (HPIPM exports no version)",
            "blasfeo": version, "blasfeo_target": ", ".join(targets) or "unknown",
            "blasfeo_needs": ", ".join(needs) or "none (no AVX, AVX2, FMA or SSE3)"}


class Struct:
    """One HPIPM object: its struct (``*_strsize`` bytes) and its memory (``*_memsize``).

    HPIPM aligns within the memory it is given (its ``memsize`` counts the slack), so
    plain byte buffers do.
    """

    def __init__(self, kind: str, *memsize_args: Any) -> None:
        self.struct = ctypes.create_string_buffer(getattr(LIB, f"d_ocp_qp{kind}_strsize")())
        size = getattr(LIB, f"d_ocp_qp{kind}_memsize")(*memsize_args)
        self.memory = ctypes.create_string_buffer(size)
        self.ptr = ctypes.cast(self.struct, ctypes.c_void_p).value
        self.mem = ctypes.cast(self.memory, ctypes.c_void_p).value


def dims(nx: list[int], nu: list[int], nbx: list[int], nbu: list[int], ng: list[int],
         nbxe: list[int], nbue: list[int], nge: list[int], ns: list[int] | None = None
         ) -> Struct:
    """A ``d_ocp_qp_dim`` of ``len(nx) - 1`` stage transitions, ``ns`` soft constraints."""
    N = len(nx) - 1
    dim = Struct("_dim", N)
    LIB.d_ocp_qp_dim_create(N, dim.ptr, dim.mem)
    values = {"nx": nx, "nu": nu, "nbx": nbx, "nbu": nbu, "ng": ng, "ns": ns or [0] * (N + 1),
              "nbxe": nbxe, "nbue": nbue, "nge": nge}
    for field in DIM_FIELDS:
        setter = getattr(LIB, f"d_ocp_qp_dim_set_{field}")
        for stage, value in enumerate(values[field]):
            setter(stage, value, dim.ptr)
    return dim


def set_arg(arg: Struct, name: str, value: float | int) -> None:
    """One IPM setting (HPIPM's setters take a pointer to the value)."""
    box = ctypes.c_double(value) if name in ARG_DOUBLES else ctypes.c_int(int(value))
    getattr(LIB, f"d_ocp_qp_ipm_arg_set_{name}")(ctypes.byref(box), arg.ptr)


def get_int(fn: str, ws: Struct) -> int:
    """An integer HPIPM reports from its workspace (status, iterations)."""
    out = ctypes.c_int(-1)
    getattr(LIB, fn)(ws.ptr, ctypes.byref(out))
    return out.value


def get_double(fn: str, ws: Struct) -> float:
    """A number HPIPM reports from its workspace (a residual)."""
    out = ctypes.c_double(float("nan"))
    getattr(LIB, fn)(ws.ptr, ctypes.byref(out))
    return out.value
