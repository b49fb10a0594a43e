"""A small schema for recording metadata (the sidecar JSON and the MCAP `springlike` record).

Only the fields springlike reads are checked; others pass through untouched. Each check names the
field ("posture.q_deg") and what it expected. Nesting deeper than `MAX_DEPTH` is refused (a sidecar
nested 100,000 levels deep was a RecursionError).
"""

from __future__ import annotations

import math
from typing import Any

from .errors import RecordingError, plain

__all__ = ["validate_metadata", "MAX_DEPTH"]

MAX_DEPTH = 32


def _depth(obj: Any) -> int:
    deepest, stack = 0, [(obj, 1)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, d)
            if deepest > MAX_DEPTH:
                return deepest
            stack.extend((v, d + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _numbers(v: Any, n: int | None = None, lo: float = -math.inf, hi: float = math.inf) -> bool:
    return (isinstance(v, list) and (n is None or len(v) == n) and len(v) > 0
            and all(_number(x) and lo <= x <= hi for x in v))


def _matrix(v: Any) -> bool:
    """A finite d x d matrix as nested lists, d = 1, 2 or 3."""
    return isinstance(v, list) and len(v) in (1, 2, 3) and all(_numbers(row, len(v)) for row in v)


def _k_rows(v: Any) -> bool:
    """Rows of t and a d x d K row by row: 2, 5 or 10 numbers each, all rows alike."""
    return isinstance(v, list) and len(v) > 0 and isinstance(v[0], list) and len(v[0]) in (2, 5, 10) and _rows(v, len(v[0]))


def _rows(v: Any, width: int) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(_numbers(row, width) for row in v)


#: field -> (check, what was expected)
_FIELDS = {
    "subject": (lambda v: isinstance(v, str), "a string"),
    "force_sign": (lambda v: v in (1, -1) and not isinstance(v, bool), "1 or -1"),
    "sampling_rate_hz": (lambda v: _number(v) and v > 0, "a positive number (Hz)"),
    "seed": (lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool)), "an integer or null"),
    "synthetic": (lambda v: isinstance(v, bool), "true or false"),
    "units": (lambda v: isinstance(v, dict) and all(isinstance(x, str) for x in v.values()), "an object of strings"),
    "protocol": (lambda v: isinstance(v, dict), "an object"),
    "link_lengths_m": (lambda v: _numbers(v, None, 1e-6, 10.0), "a list of link lengths in (0, 10] m"),
    "posture": (lambda v: isinstance(v, dict), "an object"),
    "posture.x": (_number, "a finite number (m)"),
    "posture.y": (_number, "a finite number (m)"),
    "posture.z": (_number, "a finite number (m)"),
    "dof": (lambda v: v in (1, 2, 3) and not isinstance(v, bool), "1, 2 or 3"),
    "posture.q_deg": (lambda v: _numbers(v, None, -720.0, 720.0), "a list of finite joint angles in [-720, 720] deg"),
    "truth": (lambda v: isinstance(v, dict), "an object"),
    "truth.K": (_matrix, "a finite 1x1, 2x2 or 3x3 matrix (N/m, or N m/rad for a joint)"),
    "truth.B": (_matrix, "a finite 1x1, 2x2 or 3x3 matrix (N s/m, or N m s/rad)"),
    "truth.M": (_matrix, "a finite 1x1, 2x2 or 3x3 matrix (kg, or kg m^2)"),
    "truth.K_t": (_k_rows, "rows of finite numbers: t, then K row by row (5 numbers in the plane)"),
}


def validate_metadata(meta: dict[str, Any], where: str) -> dict[str, Any]:
    """Check the fields springlike reads; raise RecordingError naming the first bad one. Returns `meta`."""
    if _depth(meta) > MAX_DEPTH:
        raise RecordingError(f"{where}: metadata is nested more than {MAX_DEPTH} levels deep")
    for name, (ok, expected) in _FIELDS.items():
        head, _, tail = name.partition(".")
        if head not in meta:
            continue
        value = meta[head]
        if tail:
            if not isinstance(value, dict) or tail not in value:
                continue
            value = value[tail]
        if not ok(value):
            raise RecordingError(f"{where}: metadata field '{name}' must be {expected}, but got {plain(value)}")
    return meta
