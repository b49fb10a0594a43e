"""One entry point per direction: `read_recording` and `write_recording` choose the format by suffix."""

from __future__ import annotations

import functools
import importlib
import inspect
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError, SpringlikeError, plain, shown
from ..quality import warn_on_damage
from ..recording import Recording
from .units import parse_units

__all__ = ["read_recording", "write_recording", "output_files", "checked_format", "READERS", "WRITERS", "LFS_POINTER"]

class _Formats(Mapping):
    """Suffix -> reader (or writer) function, each module imported when its format is first used: a CSV
    fit loads neither ezc3d nor mcap nor scipy.spatial."""

    def __init__(self, table: dict[str, tuple[str, str]]) -> None:
        self._table, self._loaded = table, {}

    def __getitem__(self, key: str):
        if key not in self._loaded:
            module, name = self._table[key]
            self._loaded[key] = getattr(importlib.import_module(module, __package__), name)
        return self._loaded[key]

    def __iter__(self):
        return iter(self._table)

    def __len__(self) -> int:
        return len(self._table)


READERS = _Formats({".csv": (".csvfile", "read_csv"), ".parquet": (".parquetfile", "read_parquet"),
                    ".mcap": (".mcap_read", "read_mcap"), ".db3": (".rosbag", "read_bag"), ".bag": (".rosbag", "read_bag"),
                    "rosbag2 folder": (".rosbag", "read_bag"), ".c3d": (".kinarm", "read_c3d"),
                    ".zip": (".kinarm", "read_kinarm_zip"), ".mat": (".matlab", "read_mat"),
                    ".nwb": (".nwb", "read_nwb")})
WRITERS = _Formats({".csv": (".csvfile", "write_csv"), ".parquet": (".parquetfile", "write_parquet"),
                    ".mcap": (".mcap_write", "write_mcap"), ".c3d": (".c3d", "write_c3d"),
                    ".mat": (".matlab", "write_mat"), ".nwb": (".nwb", "write_nwb")})
#: The first bytes of a Git LFS pointer file, which stands in for a file not yet pulled.
LFS_POINTER = b"version https://git-lfs"


def _suffix(path: Path) -> str:
    if path.is_dir():
        return "rosbag2 folder"
    return path.suffix.lower()


def _check_path(path: Path) -> None:
    """One clear line for what is not a readable file: missing, a symbolic-link loop, a FIFO or device, or a
    folder that carries a file format's suffix (a rosbag2 folder has metadata.yaml or an .mcap file)."""
    import errno
    import stat

    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise RecordingError(f"{path}: a symbolic link loop, not a file") from None
        raise RecordingError(f"{path}: cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(mode):
        suffix = path.suffix.lower()
        if suffix in READERS and not ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap"))):
            raise RecordingError(f"{path}: is a folder, expected a {suffix} file")
        return
    if not stat.S_ISREG(mode):
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file")
        raise RecordingError(f"{path}: {kind}, not a recording file")


def _check_lfs(path: Path) -> None:
    try:
        with open(path, "rb") as f:
            head = f.read(len(LFS_POINTER))
    except OSError:
        return  # the reader says what is wrong with it
    if head == LFS_POINTER:
        raise RecordingError(f"{path}: a Git LFS pointer, not the recording itself; run `git lfs pull` to fetch it")


def _check_range(start, end) -> None:
    """`start` and `end` (s from the file's start): finite, start >= 0 and before end."""
    for name, value in (("start", start), ("end", end)):
        if value is not None and not (isinstance(value, (int, float)) and np.isfinite(value) and 0 <= value <= 1e7):
            raise RecordingError(f"invalid value for the '{name}' parameter: expected seconds in [0, 1e7], "
                                 f"but got {plain(value)}")
    if start is not None and end is not None and not start < end:
        raise RecordingError(f"the time range is empty: --start {start:g} s is not before --end {end:g} s")


def checked_format(path: Path) -> str:
    """The reader key (`READERS`) of `path`, after checking that it is a readable file of that format (not
    missing, not a device or a folder with a file's suffix, not a Git LFS pointer)."""
    if not os.path.lexists(path):  # a missing file is missing, whatever its suffix
        raise RecordingError(f"{path}: no such file")
    suffix = _suffix(path)
    if suffix not in READERS:
        raise RecordingError(f"{shown(path)}: unsupported recording format {suffix or '(no suffix)'!r}; "
                             f"expected one of {', '.join(READERS)}")
    _check_path(path)
    if path.is_file():
        _check_lfs(path)
    return suffix


def read_recording(path: str | os.PathLike, **options: Any) -> Recording:
    """Read a recording with the reader its suffix names (see `READERS`; a folder is a rosbag2 bag).

    Options that are None are ignored; an option the reader does not take is an error. ``units`` and
    ``pose_frame`` may be given as their command-line strings (``"position=mm"``, ``"base_link:tool0"``).
    """
    _check_range(options.get("start"), options.get("end"))
    path = Path(path)
    suffix = checked_format(path)
    reader = READERS[suffix]
    given = {k: v for k, v in options.items() if v is not None}
    if isinstance(given.get("units"), str):
        given["units"] = parse_units(given["units"])
    if "pose_frame" in given:
        from .tf import parse_pose_frame

        given["pose_frame"] = parse_pose_frame(given["pose_frame"])
    accepted = inspect.signature(reader).parameters
    extra = sorted(k for k in given if k not in accepted)
    if extra:
        what = "folders" if suffix == "rosbag2 folder" else f"{suffix} files"
        raise RecordingError(f"{path}: option(s) {', '.join(extra)} do not apply to {what}")
    try:
        recording = reader(path, **given)
    except SpringlikeError as exc:
        raise _naming(exc, path) from None
    except _damage_classes() as exc:  # a library met damage its reader did not expect: the file's fault, named
        raise RecordingError(f"{shown(path)}: damaged or not a valid {_format_name(suffix)} ({_damage(exc)})") from None
    except OSError as exc:
        raise RecordingError(f"{shown(path)}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    warn_on_damage(recording, str(path))
    return recording


def _format_name(suffix: str) -> str:
    return suffix if suffix == "rosbag2 folder" else f"{suffix} file"


@functools.cache
def _damage_classes() -> tuple[type[BaseException], ...]:
    """The exceptions by which libraries say a file is damaged (evaluated only once an exception is raised)."""
    import lzma
    import sqlite3
    import struct
    import zipfile
    import zlib

    found: tuple[type[BaseException], ...] = (zlib.error, lzma.LZMAError, sqlite3.DatabaseError, struct.error, EOFError,
                                               UnicodeDecodeError, zipfile.BadZipFile, OverflowError)
    try:  # rosbags reads sqlite3 bags through apsw, whose errors are its own
        import apsw

        found += (apsw.Error,)
    except ImportError:
        pass
    return found



def _damage(exc: BaseException) -> str:
    """What a library's exception says about the file, in springlike's words."""
    import sqlite3
    import zlib

    if isinstance(exc, zlib.error):
        return "a compressed block does not decompress"
    if isinstance(exc, sqlite3.DatabaseError) or type(exc).__module__.startswith("apsw"):
        return "its sqlite3 database is malformed"
    if isinstance(exc, UnicodeDecodeError):
        return "text in it is not valid UTF-8"
    if isinstance(exc, (EOFError,)):
        return "it ends inside a record"
    return "a record in it cannot be decoded"


def _naming(exc: SpringlikeError, path: Path) -> SpringlikeError:
    """`exc` with the file named at the start of its message when the message does not name it already."""
    message = str(exc)
    if str(path) in message or path.name in message or shown(path) in message:
        return exc
    try:
        named = type(exc)(f"{shown(path)}: {message}")
    except TypeError:  # an exception class with its own constructor: keep it as it is
        return exc
    return named


#: The writers that put the metadata in a sidecar JSON beside the data file.
_SIDECAR_WRITERS = (".csv", ".parquet", ".c3d", ".mat")


def output_files(path: str | os.PathLike) -> list[Path]:
    """Every file `write_recording(rec, path)` writes: the data file and, for the table, C3D and MATLAB
    writers, its sidecar JSON (so a command can check them all before it does any work)."""
    from ..jsonutil import sidecar_path

    path = Path(path)
    return [path, sidecar_path(path)] if path.suffix.lower() in _SIDECAR_WRITERS else [path]


def write_recording(recording: Recording, path: str | os.PathLike, **options: Any) -> Path:
    """Write a recording with the writer its suffix names (see `WRITERS`)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITERS:
        raise RecordingError(f"{path}: unsupported output format {suffix or '(no suffix)'!r}; expected one of {', '.join(WRITERS)}")
    writer = WRITERS[suffix]
    accepted = inspect.signature(writer).parameters
    extra = sorted(k for k, v in options.items() if v is not None and k not in accepted)
    if extra:
        raise RecordingError(f"{path}: option(s) {', '.join(extra)} do not apply to {suffix} files")
    return writer(recording, path, **{k: v for k, v in options.items() if v is not None})
