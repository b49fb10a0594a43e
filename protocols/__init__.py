"""springlike.protocols: perturbation schedules, the Recording data model, log readers and writers.

Depends on nothing else of springlike.

Public names load their module on first use (`protocols.lazy`).
"""

from .lazy import lazy_exports

_EXPORTS = {
    "Schedule": ".schedule",
    "ramp_and_hold": ".schedule",
    "pulses": ".schedule",
    "sphere_directions": ".schedule",
    "SPACE_DIRECTIONS": ".schedule",
    "stochastic": ".stochastic",
    "multisine": ".stochastic",
    "STOCHASTIC_KINDS": ".stochastic",
    "min_jerk": ".schedule",
    "read_schedule": ".schedule",
    "write_schedule": ".schedule",
    "schedule_files": ".schedule",
    "Recording": ".recording",
    "Epoch": ".epochs",
    "epochs_from_labels": ".epochs",
    "label_epochs": ".epochs",
    "PHASES": ".epochs",
    "EPOCH_PHASES": ".epochs",
    "detect_phases": ".detect",
    "perturbation_kind": ".detect",
    "labels_from_schedule": ".detect",
    "with_command": ".detect",
    "with_epochs": ".detect",
    "read_recording": ".formats.dispatch",
    "write_recording": ".formats.dispatch",
    "output_files": ".formats.dispatch",
    "READERS": ".formats.dispatch",
    "WRITERS": ".formats.dispatch",
    "read_csv": ".formats.csvfile",
    "write_csv": ".formats.csvfile",
    "read_parquet": ".formats.parquetfile",
    "write_parquet": ".formats.parquetfile",
    "read_mcap": ".formats.mcap_read",
    "write_mcap": ".formats.mcap_write",
    "read_bag": ".formats.rosbag",
    "read_c3d": ".formats.kinarm",
    "write_c3d": ".formats.c3d",
    "read_kinarm_zip": ".formats.kinarm",
    "read_mat": ".formats.matlab",
    "write_mat": ".formats.matlab",
    "read_nwb": ".formats.nwb",
    "write_nwb": ".formats.nwb",
    "read_nwb_fit": ".formats.nwb",
    "parse_units": ".formats.units",
    "parse_pose_frame": ".formats.tf",
    "parse_columns": ".formats.csvfile",
    "REQUIRED_COLUMNS": ".formats.csvfile",
    "TIME_SOURCES": ".formats.mcap_read",
    "PROFILES": ".formats.mcap_write",
    "SPRINGLIKE_VERSION": ".version",
    "validate_metadata": ".metadata",
    "atomic_path": ".atomic",
    "check_writable": ".atomic",
    "check_outputs": ".atomic",
    "write_text": ".atomic",
    "to_jsonable": ".jsonutil",
    "read_sidecar": ".jsonutil",
    "sidecar_path": ".jsonutil",
    "SpringlikeError": ".errors",
    "BudgetError": ".budget",
    "RecordingError": ".errors",
    "ScheduleError": ".errors",
    "SubjectError": ".errors",
    "DesignError": ".errors",
    "OutputExistsError": ".errors",
    "OutputError": ".errors",
    "SpringlikeWarning": ".errors",
    "ConditioningWarning": ".errors",
    "TruncatedFileWarning": ".errors",
    "DataWarning": ".errors",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

# `stochastic` is also the name of its module: the first import of the submodule (``from protocols.stochastic
# import ...`` anywhere) sets the package's attribute to the module, and the lazy lookup is never asked again,
# so `from protocols import stochastic` returned the module. Bound now instead (the module needs numpy only).
from .stochastic import STOCHASTIC_KINDS, multisine, stochastic  # noqa: E402, F401
