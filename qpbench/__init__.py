"""qpbench: a QP-solver benchmark built on Learning MPC for drone racing."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("qpbench")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
