"""The exception and warning hierarchy of springlike.

Every package raises these, so a caller (the command line above all) can tell
bad input (exit status 2) from an internal error (exit status 1). They subclass
the builtins, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "SpringlikeError",
    "RecordingError",
    "ScheduleError",
    "SubjectError",
    "DesignError",
    "OutputExistsError",
    "SpringlikeWarning",
    "ConditioningWarning",
    "TruncatedFileWarning",
    "DataWarning",
    "plain",
]


def plain(value) -> str:
    """repr of `value` for a message, with numpy scalars and arrays as Python values: 3.0, not np.float64(3.0)."""
    if hasattr(value, "tolist") and callable(value.tolist):
        try:
            value = value.tolist()
        except Exception:  # noqa: BLE001 - an odd object: its own repr
            pass
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class SpringlikeError(Exception):
    """Base class of every error springlike raises on bad input."""


class RecordingError(SpringlikeError, ValueError):
    """A recording (file or arrays) is malformed: missing columns, bad samples."""


class ScheduleError(SpringlikeError, ValueError):
    """A perturbation schedule is malformed or its options are out of range."""


class SubjectError(SpringlikeError, ValueError):
    """A synthetic subject description is malformed."""


class DesignError(SpringlikeError, ValueError):
    """The perturbations cannot identify what was asked (rank-deficient design)."""


class OutputExistsError(SpringlikeError, FileExistsError):
    """An output file exists and overwriting it was not asked for."""


class SpringlikeWarning(UserWarning):
    """Base class of springlike's warnings."""


class ConditioningWarning(SpringlikeWarning):
    """The design is ill-conditioned: the estimate is valid but imprecise."""


class TruncatedFileWarning(SpringlikeWarning):
    """A file ended early (recorder killed); what preceded the cut was recovered."""


class DataWarning(SpringlikeWarning):
    """The data needed a repair that does not change the result (e.g. duplicated stamps dropped)."""
