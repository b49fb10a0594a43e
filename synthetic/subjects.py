"""Subject descriptions in JSON, dispatched on ``"type"``: ``"linear"``, ``"arm"`` or ``"ankle"``.

``Subject.from_json(path_or_text)`` builds either kind; every subject's
``to_json()`` gives text that reads back to an equal description. Files are
parsed as JSON, never evaluated.

This module is the bottom of synthetic's subjects: it imports none of them. Each subject class names its
JSON ``kind`` and registers itself by subclassing `Subject`; a simulator registers the function that runs
a kind (`Subject.register_simulator`), so that ``subject.simulate(...)`` needs no import of the simulator
by the subject's own module.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from protocols.atomic import write_text
from protocols.errors import SubjectError

__all__ = ["Subject", "subject_from_dict", "load_subject", "SUBJECT_TYPES"]


class Subject:
    """Base of the synthetic subjects: JSON in and out, and ``simulate`` through the registered simulator."""

    #: The JSON "type" of a subject class (set by each subclass).
    kind: str = ""
    _types: dict[str, type] = {}
    _simulators: dict[type, Any] = {}

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("kind"):
            Subject._types[cls.kind] = cls

    @classmethod
    def register_simulator(cls, simulate) -> None:
        """Make ``subject.simulate(schedule, seed=...)`` of this class run ``simulate([subject], schedule,
        seeds=[seed], **options)[0]``."""
        Subject._simulators[cls] = simulate

    def simulate(self, schedule, *, seed: int | None = 0, **options):
        """Run `schedule` on this subject with its registered simulator; returns one Recording."""
        if type(self) not in Subject._simulators:
            _import_kinds()  # the simulators register themselves when their modules load
        run = Subject._simulators.get(type(self))
        if run is None:
            raise SubjectError(f"no simulator is registered for {type(self).__name__} (import synthetic)")
        return run([self], schedule, seeds=[seed], **options)[0]

    def to_dict(self) -> dict[str, Any]:  # pragma: no cover - every subject defines it
        raise NotImplementedError

    def to_json(self, path: str | os.PathLike | None = None, *, force: bool = False) -> str:
        """The subject as JSON text; written atomically to `path` when given."""
        text = json.dumps(self.to_dict(), indent=2)
        if path is not None:
            write_text(path, text + "\n", force=force)
        return text

    @staticmethod
    def from_dict(obj: Any) -> "Subject":
        return subject_from_dict(obj)

    @staticmethod
    def from_json(source: str | os.PathLike) -> "Subject":
        """A subject from a JSON file path, or from JSON text (a string starting with '{')."""
        if isinstance(source, str) and source.lstrip().startswith("{"):
            try:
                return subject_from_dict(json.loads(source))
            except json.JSONDecodeError as exc:
                raise SubjectError(f"subject JSON is not valid ({exc})") from None
        return load_subject(source)


SUBJECT_TYPES = ("linear", "arm", "ankle")
#: The modules that define each kind (and register its simulator): loaded when a kind is first asked for.
_KIND_MODULES = ("synthetic.linear", "synthetic.arm", "synthetic.ankle", "synthetic.simulator")


def _import_kinds() -> None:
    import importlib

    for name in _KIND_MODULES:
        importlib.import_module(name)


def subject_from_dict(obj: Any) -> Subject:
    """Build a subject from its JSON object, dispatching on ``"type"`` (default ``"linear"``)."""
    if not isinstance(obj, dict):
        raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
    kind = obj.get("type", "linear")
    if kind not in Subject._types:
        _import_kinds()
    types = Subject._types
    if kind not in types:
        raise SubjectError(f"invalid subject 'type' {kind!r}: expected one of {', '.join(types)}")
    return types[kind].from_dict(obj)


def load_subject(path: str | os.PathLike) -> Subject:
    """Read a subject JSON file."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SubjectError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SubjectError(f"{path}: not a valid subject JSON file ({exc})") from None
    try:
        return subject_from_dict(obj)
    except SubjectError as exc:
        raise SubjectError(f"{path}: {exc}") from None
