"""springlike.protocols: perturbation schedules, the Recording data model, log readers and writers.

Depends on nothing else of springlike.
"""

from .atomic import atomic_path, check_writable, write_text
from .csvfile import REQUIRED_COLUMNS, parse_columns, read_csv, write_csv
from .epochs import EPOCH_PHASES, PHASES, Epoch, epochs_from_labels, label_epochs
from .errors import (
    ConditioningWarning,
    DesignError,
    OutputExistsError,
    RecordingError,
    ScheduleError,
    SpringlikeError,
    SpringlikeWarning,
    SubjectError,
)
from .jsonutil import read_sidecar, sidecar_path, to_jsonable
from .recording import Recording
from .schedule import Schedule, min_jerk, ramp_and_hold, read_schedule, write_schedule

__all__ = [
    "Schedule", "ramp_and_hold", "min_jerk", "read_schedule", "write_schedule",
    "Recording", "Epoch", "epochs_from_labels", "label_epochs", "PHASES", "EPOCH_PHASES",
    "read_csv", "write_csv", "read_recording", "parse_columns", "REQUIRED_COLUMNS",
    "atomic_path", "check_writable", "write_text", "to_jsonable", "read_sidecar", "sidecar_path",
    "SpringlikeError", "RecordingError", "ScheduleError", "SubjectError", "DesignError",
    "OutputExistsError", "SpringlikeWarning", "ConditioningWarning",
]


def read_recording(path, **options) -> Recording:
    """Read a recording, choosing the reader by the file's suffix.

    Supported: ``.csv``. Other suffixes raise RecordingError naming the supported ones.
    """
    from pathlib import Path

    suffix = Path(path).suffix.lower()
    readers = {".csv": read_csv}
    if suffix not in readers:
        raise RecordingError(
            f"{path}: unsupported recording format {suffix or '(no suffix)'!r}; expected one of {', '.join(readers)}"
        )
    return readers[suffix](path, **options)
