"""The exception tree of qpbench.

Every error that qpbench raises on purpose derives from :class:`QPBenchError`. The command
line turns these into one-line messages and exit code 2; anything else is a bug.
"""


class QPBenchError(Exception):
    """Base class of every error raised by qpbench on purpose."""


class ConfigError(QPBenchError, ValueError):
    """A setting, option or parameter is out of its allowed set or range."""


class Unsupported(ConfigError):
    """A valid combination that a backend cannot honour (a mode, a profile, a problem)."""


class TrackError(QPBenchError, ValueError):
    """A track definition is malformed or geometrically invalid."""


class SolverError(QPBenchError):
    """A backend failed in a way that is not a recordable solve failure."""


class SolverNotAvailable(SolverError):
    """A backend is known but its solver package is not installed."""


class UsageError(QPBenchError):
    """Bad command-line input: an option's value, or options that do not go together."""


class ResultsError(QPBenchError):
    """A results file or directory cannot be read, written or resumed."""


class TraceError(QPBenchError):
    """A trace file (a recorded QP sequence) or an exported QP is malformed or unreadable."""


class CaseStopped(QPBenchError):
    """A solve failed before any plan existed to fall back on: the case cannot go on."""
