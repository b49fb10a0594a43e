"""MATLAB objects (classdef objects saved in a file's MCOS subsystem, ``table``, ``string``) through mat-io.

scipy.io reads a v5 file holding objects as one opaque entry named ``None`` (and warns of a duplicate
variable name), so REKLAB's ``nldat`` objects and MATLAB tables were lost. mat-io reads them; here its
values are turned into the tree `matlab.resolve` walks, as scipy's ``simplify_cells`` gives for plain
files: structs as dicts, struct and cell arrays as lists, text as str, numeric arrays squeezed. An
object becomes a dict of its properties with ``"__class__"`` naming its class (a table: its columns).

An ``nldat`` (REKLAB's NLID toolbox: ``dataSet`` (samples, channels), ``chanNames``, ``domainStart`` and
``domainIncr`` in s) is a recording with its own sampling: `nldat_channels` gives its channels and time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RecordingError

__all__ = ["load_with_matio", "has_mcos", "is_nldat", "nldat_channels", "CLASS_KEY"]

#: The key under which a converted object names its MATLAB class.
CLASS_KEY = "__class__"


def has_mcos(loaded: dict[str, Any]) -> bool:
    """Whether scipy.io's result of a v5 file says the file holds objects it could not read."""
    ws = loaded.get("__function_workspace__")
    return "None" in loaded or (isinstance(ws, np.ndarray) and ws.size > 0)


def load_with_matio(path: Path) -> dict[str, Any]:
    """Every variable of a .mat file (v5 or v7.3) through mat-io, as a plain tree (module docstring)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mat-io sets a pandas option that pandas 3 deprecates, on import
        try:
            import matio
        except ImportError:  # pragma: no cover - a dependency; named for an installation that lacks it
            raise RecordingError(f"{path}: holds MATLAB objects, which need the mat-io package "
                                 "(pip install mat-io)") from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # mat-io's notes on datetime formats are not about the data
            raw = matio.load_from_mat(str(path))
    except Exception as exc:  # noqa: BLE001 - mat-io's errors for a damaged file are its own
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordingError(f"{path}: not a readable MATLAB file ({text})") from None
    return {str(k): _plain(v) for k, v in raw.items() if not str(k).startswith("__")}


#: How deep objects are unpacked; deeper (function handles' workspaces refer back to themselves) is a marker.
_MAX_DEPTH = 32


def _plain(value: Any, depth: int = 0) -> Any:
    import pandas as pd
    from matio.utils.matclass import MatlabOpaque

    if depth > _MAX_DEPTH:
        return "<nested too deeply>"
    down = depth + 1
    if isinstance(value, MatlabOpaque):
        props = value.properties
        out = ({str(k): _plain(v, down) for k, v in props.items()} if isinstance(props, dict)
               else {"value": _plain(props, down)})  # Java and COM objects: an opaque array, not properties
        out[CLASS_KEY] = str(value.classname)
        return out
    if isinstance(value, pd.DataFrame):
        out = {str(c): _plain(np.asarray(value[c]), down) for c in value.columns}
        out[CLASS_KEY] = "table"
        return out
    if isinstance(value, dict):
        return {str(k): _plain(v, down) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.names:  # a struct or struct array
            items = [{n: _plain(e[n], down) for n in value.dtype.names} for e in value.ravel(order="F")]
            return items[0] if len(items) == 1 else items
        if value.dtype == object:  # a cell array
            items = [_plain(e, down) for e in value.ravel(order="F")]
            return items[0] if len(items) == 1 else items
        if value.dtype.kind in "USOT":  # char and string arrays
            texts = [str(s) for s in value.ravel(order="F")]
            return texts[0] if len(texts) == 1 else texts
        return np.squeeze(value) if value.ndim > 1 and 1 in value.shape[:2] else value
    return value


def is_nldat(node: Any) -> bool:
    return isinstance(node, dict) and node.get(CLASS_KEY) == "nldat"


def nldat_channels(node: dict[str, Any], name: str, source: str) -> tuple[list[str], np.ndarray, float, float]:
    """(channel names, data (samples, channels), domainStart s, domainIncr s) of an nldat object."""
    data = np.asarray(node.get("dataSet"), dtype=float)
    if data.ndim == 1:
        data = data[:, None]
    if data.ndim != 2 or data.shape[0] < 2:
        raise RecordingError(f"{source}: nldat {name!r} holds no data (dataSet has shape {data.shape})")
    names = node.get("chanNames")
    names = [names] if isinstance(names, str) else [str(n) for n in (names or [])]
    if len(names) != data.shape[1]:
        names = [f"x{j + 1}" for j in range(data.shape[1])]
    try:
        start = float(np.asarray(node.get("domainStart", 0.0), dtype=float).ravel()[0])
        incr = float(np.asarray(node.get("domainIncr"), dtype=float).ravel()[0])
    except (TypeError, ValueError, IndexError):
        raise RecordingError(f"{source}: nldat {name!r} has no sampling increment (domainIncr)") from None
    if not (np.isfinite(incr) and incr > 0 and np.isfinite(start)):
        raise RecordingError(f"{source}: nldat {name!r} has an invalid sampling increment domainIncr = {incr!r}")
    return names, data, start, incr
