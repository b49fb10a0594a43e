"""Subject descriptions in JSON: ``{"type": "linear", ...}``.

The ``linear`` type is `LinearSubject` (keys K, B, M in SI, posture in m,
background_force in N, noise {force_rms N, position_rms m}, name).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from protocols.errors import SubjectError

from .linear import LinearSubject

__all__ = ["subject_from_dict", "load_subject", "SUBJECT_TYPES"]

SUBJECT_TYPES = {"linear": LinearSubject}


def subject_from_dict(obj: Any) -> LinearSubject:
    """Build a subject from its JSON object, dispatching on ``"type"``."""
    if not isinstance(obj, dict):
        raise SubjectError(f"a subject must be a JSON object, but got {type(obj).__name__}")
    kind = obj.get("type", "linear")
    if kind not in SUBJECT_TYPES:
        raise SubjectError(f"invalid subject 'type' {kind!r}: expected one of {', '.join(SUBJECT_TYPES)}")
    return SUBJECT_TYPES[kind].from_dict(obj)


def load_subject(path: str | os.PathLike) -> LinearSubject:
    """Read a subject JSON file (parsed, never evaluated)."""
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
