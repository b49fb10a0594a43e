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
    "OutputError",
    "SpringlikeWarning",
    "ConditioningWarning",
    "TruncatedFileWarning",
    "DataWarning",
    "plain",
    "shown",
    "one_line",
    "NOT_ABOUT_THE_DATA",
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


def shown(path) -> str:
    """A file name as a message shows it: as it is when it is plain, else quoted repr-style, so that a name
    holding a newline, a control character or surrounding blanks cannot break or disguise the line."""
    text = str(path)
    plain_name = text and text == text.strip() and text.isprintable() and "'" not in text and '"' not in text
    return text if plain_name else repr(text)


def one_line(text: str) -> str:
    """`text` with its control characters (newlines above all) escaped: one line, whatever it quotes."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


#: Warnings about the software, not about a recording or a fit: neither kept in a batch's rows nor made errors by
#: --strict.
NOT_ABOUT_THE_DATA: tuple[type[Warning], ...] = (DeprecationWarning, PendingDeprecationWarning, FutureWarning,
                                                 ImportWarning, ResourceWarning)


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


class OutputError(SpringlikeError, OSError):
    """An output cannot be written where it was asked for (no such folder, not a regular file, an input of the
    command, a full disk); raised before any work when it can be known then."""


class SpringlikeWarning(UserWarning):
    """Base class of springlike's warnings."""


class ConditioningWarning(SpringlikeWarning):
    """The design is ill-conditioned: the estimate is valid but imprecise."""


class TruncatedFileWarning(SpringlikeWarning):
    """A file ended early (recorder killed); what preceded the cut was recovered."""


class DataWarning(SpringlikeWarning):
    """The data needed a repair that does not change the result (e.g. duplicated stamps dropped)."""
