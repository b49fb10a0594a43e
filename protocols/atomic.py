"""Atomic file output: write to a temporary file beside the target, then rename.

A reader never sees half a file, and an existing file is only replaced when the
caller says so (``force=True``). Temporary files are named ``.NAME.PID.XXXX.tmp``;
a write to NAME first removes the ones left by processes that no longer run (a
killed ``synth -o x.mcap`` left 23-39 MB behind).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputExistsError

__all__ = ["atomic_path", "check_writable", "write_text", "remove_stale_temps"]


def check_writable(path: str | os.PathLike, *, force: bool = False) -> Path:
    """Return `path` as a Path, raising OutputExistsError if it exists and not `force`."""
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force (force=True) to overwrite it")
    if path.exists() and path.is_dir():
        raise OutputExistsError(f"{path}: is a directory, expected a file path")
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto `path` on success.

    On an exception the temporary file is removed and `path` is untouched.
    """
    path = check_writable(path, force=force)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of `path` whose writing process is gone; return them."""
    path = Path(path)
    gone = []
    for tmp in path.parent.glob(f".{glob_escape(path.name)}.*.tmp"):
        parts = tmp.name[len(path.name) + 2 :].split(".")
        if len(parts) >= 3 and parts[0].isdigit() and not _running(int(parts[0])):
            try:
                tmp.unlink()
                gone.append(tmp)
            except OSError:
                pass
    return gone


def glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def write_text(path: str | os.PathLike, text: str, *, force: bool = False) -> Path:
    """Write `text` (UTF-8) to `path` atomically; refuse to overwrite unless `force`."""
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)
