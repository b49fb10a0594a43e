"""springlike.protocols: perturbation schedules, the Recording data model, log readers and writers.

Depends on nothing else of springlike.
"""

from .atomic import atomic_path, check_outputs, check_writable, write_text
from .budget import BudgetError
from .metadata import validate_metadata
from .version import SPRINGLIKE_VERSION
from .formats.csvfile import REQUIRED_COLUMNS, parse_columns, read_csv, write_csv
from .detect import detect_phases, labels_from_schedule, perturbation_kind, with_command, with_epochs
from .formats.dispatch import READERS, WRITERS, output_files, read_recording, write_recording
from .epochs import EPOCH_PHASES, PHASES, Epoch, epochs_from_labels, label_epochs
from .errors import (
    ConditioningWarning,
    DataWarning,
    DesignError,
    OutputError,
    OutputExistsError,
    RecordingError,
    ScheduleError,
    SpringlikeError,
    SpringlikeWarning,
    SubjectError,
    TruncatedFileWarning,
)
from .jsonutil import read_sidecar, sidecar_path, to_jsonable
from .formats.mcap_read import TIME_SOURCES, read_mcap
from .formats.mcap_write import PROFILES, write_mcap
from .formats.parquetfile import read_parquet, write_parquet
from .formats.c3d import write_c3d
from .formats.kinarm import read_c3d, read_kinarm_zip
from .formats.matlab import read_mat, write_mat
from .formats.rosbag import read_bag
from .formats.tf import parse_pose_frame
from .formats.units import parse_units
from .recording import Recording
from .schedule import (SPACE_DIRECTIONS, Schedule, min_jerk, pulses, ramp_and_hold, read_schedule, schedule_files,
                       sphere_directions, write_schedule)
from .stochastic import STOCHASTIC_KINDS, multisine, stochastic

__all__ = [
    "Schedule", "ramp_and_hold", "pulses", "sphere_directions", "SPACE_DIRECTIONS", "stochastic", "multisine",
    "STOCHASTIC_KINDS", "min_jerk",
    "read_schedule", "write_schedule", "schedule_files",
    "Recording", "Epoch", "epochs_from_labels", "label_epochs", "PHASES", "EPOCH_PHASES",
    "detect_phases", "perturbation_kind", "labels_from_schedule", "with_command", "with_epochs",
    "read_recording", "write_recording", "output_files", "READERS", "WRITERS",
    "read_csv", "write_csv", "read_parquet", "write_parquet", "read_mcap", "write_mcap",
    "read_bag", "read_c3d", "write_c3d", "read_kinarm_zip", "read_mat", "write_mat", "parse_units", "parse_pose_frame",
    "parse_columns", "REQUIRED_COLUMNS", "TIME_SOURCES", "PROFILES",
    "SPRINGLIKE_VERSION", "validate_metadata", "atomic_path", "check_writable", "check_outputs", "write_text", "to_jsonable", "read_sidecar", "sidecar_path",
    "SpringlikeError", "BudgetError", "RecordingError", "ScheduleError", "SubjectError", "DesignError",
    "OutputExistsError", "OutputError", "SpringlikeWarning", "ConditioningWarning", "TruncatedFileWarning", "DataWarning",
]
