"""Atomic file output: write to a temporary file beside the target, then rename.

A reader never sees half a file, and an existing file is only replaced when the
caller says so (``force=True``), and then only a regular file (or a symbolic
link to one): ``--force`` never turns a device into a file or removes one.
Temporary files are named ``.NAME.PID.XXXX.tmp``; a write to NAME first removes
the ones left by processes that no longer run (a killed ``synth -o x.mcap``
left 23-39 MB behind).

`check_outputs` is what a command calls before any work: every output it will
write, checked together and against the command's inputs, so that a refused
command has done nothing and written nothing.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import OutputError, OutputExistsError, shown

__all__ = ["atomic_path", "check_writable", "check_outputs", "write_text", "remove_stale_temps"]


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_writable(path: str | os.PathLike, *, force: bool = False) -> Path:
    """Return `path` as a Path if a file can be written there, else raise.

    Raises OutputExistsError if it exists and not `force`; OutputError if the path is empty, names a folder,
    a device or anything but a regular file (with `force` too), or if its folder cannot be made or written
    into (a parent that is a file, a read-only file system).
    """
    if str(path) == "":
        raise OutputError("an output path is empty; expected a file name")
    path = Path(path)
    if os.path.lexists(path):
        if path.is_dir():
            raise OutputExistsError(f"{shown(path)}: is a directory, expected a file path")
        if not force:
            raise OutputExistsError(f"{shown(path)}: exists; pass --force (force=True) to overwrite it")
        try:
            mode = os.stat(path).st_mode
        except OSError:  # a dangling symbolic link: the rename replaces the link itself
            mode = stat.S_IFREG
        if not stat.S_ISREG(mode):
            raise OutputError(f"{shown(path)}: is not a regular file; --force replaces regular files only")
        return path
    folder = _nearest_existing(path.parent)
    if not folder.is_dir():
        raise OutputError(f"{shown(path)}: cannot be written, {shown(folder)} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{shown(path)}: cannot be written, {shown(folder)} is not writable")
    return path


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def check_outputs(outputs: Iterable[str | os.PathLike | None], *, inputs: Iterable[str | os.PathLike | None] = (),
                  force: bool = False) -> list[Path]:
    """Check every output of a command before it does any work; return them as Paths (None entries skipped).

    Each output is checked by `check_writable`; no two may be the same path or one inside the other, and none
    may be one of the command's `inputs` (the same file, by device and inode, whatever the path says).
    """
    paths = [check_writable(p, force=force) for p in outputs if p is not None]
    seen: dict[Path, Path] = {}
    for p in paths:
        a = Path(os.path.abspath(p))
        if a in seen:
            raise OutputError(f"{shown(p)}: given for two outputs; each output needs its own path")
        seen[a] = p
    for a, p in seen.items():
        outer = next((seen[q] for q in a.parents if q in seen), None)
        if outer is not None:
            raise OutputError(f"{shown(p)}: lies inside the output {shown(outer)}; give outputs that do not "
                              "contain one another")
    taken = {_identity(Path(p)): p for p in inputs if p is not None}
    taken.pop(None, None)
    for p in paths:
        ident = _identity(p)
        if ident is not None and ident in taken:
            raise OutputError(f"{shown(p)}: is this command's input {shown(taken[ident])}; write the output "
                              "elsewhere")
    return paths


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
        try:
            yield tmp_path
            os.replace(tmp_path, path)
        except OSError as exc:
            if isinstance(exc, OutputError) or exc.strerror is None:
                raise
            raise OutputError(f"{shown(path)}: cannot be written ({exc.strerror})") from None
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
