"""JSON helpers: numpy values to plain JSON, sidecar metadata files."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RecordingError
from .metadata import validate_metadata

__all__ = ["to_jsonable", "read_sidecar", "sidecar_path"]


def to_jsonable(obj: Any) -> Any:
    """Convert numpy arrays and scalars (recursively) to lists, floats and ints.

    Non-finite floats become None, so the output is strict JSON.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    return obj


def sidecar_path(path: str | os.PathLike) -> Path:
    """The metadata file beside a data file: same folder and stem, suffix ``.json``."""
    return Path(path).with_suffix(".json")


def read_sidecar(path: str | os.PathLike) -> dict[str, Any]:
    """Read the sidecar metadata of `path` ({} when there is none).

    The file is parsed as plain JSON and never evaluated.
    """
    side = sidecar_path(path)
    if not side.exists():
        return {}
    try:
        text = side.read_text(encoding="utf-8")
    except PermissionError:
        raise RecordingError(f"{side}: sidecar metadata cannot be read (permission denied)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{side}: sidecar metadata cannot be read ({exc})") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{side}: sidecar metadata is not valid JSON ({exc})") from None
    except RecursionError:
        raise RecordingError(f"{side}: sidecar metadata is nested too deeply to read") from None
    if not isinstance(meta, dict):
        raise RecordingError(f"{side}: sidecar metadata must be a JSON object, but got {type(meta).__name__}")
    return validate_metadata(meta, str(side))
