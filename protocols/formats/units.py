"""Units on the way in: ``--units position=mm,force=N,angle=deg`` for every reader.

Inside springlike everything is SI (s, m, N, rad). A reader learns a file's
units from, in order of precedence:

1. the user (``units={"position": "mm"}``, ``--units position=mm``), with a
   warning where a format declares something else;
2. what the format declares (C3D ``POINT:UNITS`` and ``ANALOG:UNITS``, a
   sidecar's ``units``);
3. the SI default.

The Recording's ``metadata["units"]`` then says SI (what its arrays hold) and
``metadata["units_in_file"]`` what the file held, so a converted recording
written back out is not converted twice.
"""

from __future__ import annotations

import math
import warnings
from typing import Mapping

import numpy as np

from ..errors import DataWarning, RecordingError
from ..recording import MAX_POSITION_M

__all__ = ["UNITS", "QUANTITIES", "METADATA_KEYS", "ANGLE_UNITS", "TORQUE_UNITS", "parse_units", "declared_units",
           "resolve_units", "scale", "si_units", "in_file", "warn_if_mm", "coordinates_of"]

#: Factor to SI of each unit a quantity may be given in.
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    # a position may be a joint's angle (a 1-DOF joint recording: coordinates "joint")
    "position": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180.0},
    # and a force its torque
    "force": {"N": 1.0, "kN": 1e3, "mN": 1e-3, "N*m": 1.0, "N*mm": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
}
#: Position units that make the coordinates a joint's, and force units that are torques.
ANGLE_UNITS = ("rad", "deg")
TORQUE_UNITS = ("N*m", "N*mm")
QUANTITIES = tuple(UNITS)
#: The keys of ``metadata["units"]`` (as the writers have always written them) for each quantity.
METADATA_KEYS = {"time": "t", "position": "position", "force": "force", "angle": "joint_angles"}
_ALIASES = {"t": "time", "joint_angles": "angle", "q": "angle"}
_SPELLINGS = {"sec": "s", "msec": "ms", "millimeters": "mm", "millimetres": "mm", "meters": "m", "metres": "m",
              "newton": "N", "newtons": "N", "n": "N", "degrees": "deg", "degree": "deg", "radians": "rad",
              "radian": "rad", "kn": "kN", "mn": "mN", "µs": "us", "nm": "N*m", "n*m": "N*m", "n.m": "N*m",
              "n m": "N*m", "newton-metre": "N*m", "newton-meter": "N*m", "n*mm": "N*mm", "nmm": "N*mm"}
#: A hand position spanning more than this many "m" is almost surely in mm.
MM_SUSPECT_RANGE_M = 5.0


def _unit(quantity: str, unit: str, where: str) -> str:
    u = str(unit).strip()
    u = _SPELLINGS.get(u.lower(), _SPELLINGS.get(u, u)) if u not in UNITS[quantity] else u
    if u not in UNITS[quantity]:
        raise RecordingError(f"{where}: unknown {quantity} unit {unit!r}; expected one of {', '.join(UNITS[quantity])}")
    return u


def _quantity(name: str, where: str) -> str:
    q = _ALIASES.get(name.strip(), name.strip())
    if q not in UNITS:
        raise RecordingError(f"{where}: unknown quantity {name!r} in the units; expected one of {', '.join(QUANTITIES)}")
    return q


def parse_units(spec: str | Mapping[str, str] | None, where: str = "--units") -> dict[str, str]:
    """``"position=mm,force=N"`` (or a mapping) -> ``{"position": "mm", "force": "N"}``, checked."""
    if not spec:
        return {}
    items = spec.items() if isinstance(spec, Mapping) else []
    if not isinstance(spec, Mapping):
        for item in str(spec).split(","):
            key, sep, value = item.partition("=")
            if not sep or not key.strip() or not value.strip():
                raise RecordingError(f"{where}: expected quantity=unit pairs separated by commas "
                                     f"(e.g. position=mm,force=N), but got {item!r}")
            items.append((key, value))
    out: dict[str, str] = {}
    for key, value in items:
        q = _quantity(str(key), where)
        out[q] = _unit(q, value, where)
    return out


def declared_units(meta_units: object, where: str) -> dict[str, str]:
    """The units a sidecar or metadata record declares (keys as in ``metadata["units"]``); unknown keys ignored."""
    if not isinstance(meta_units, Mapping):
        return {}
    out = {}
    for key, value in meta_units.items():
        q = _ALIASES.get(str(key), str(key))
        if q in UNITS and isinstance(value, str):
            out[q] = _unit(q, value, where)
    return out


def resolve_units(given: Mapping[str, str] | None, declared: Mapping[str, str] | None, source: str) -> dict[str, str]:
    """Each quantity's unit: the user's, else the file's declaration, else SI; warns where the two disagree."""
    given, declared = dict(given or {}), dict(declared or {})
    for q, u in given.items():
        if q in declared and declared[q] != u:
            warnings.warn(f"{source}: the file declares {q} in {declared[q]}, but --units says {u}; using {u}",
                          DataWarning, stacklevel=3)
    return {q: given.get(q, declared.get(q, next(iter(UNITS[q])))) for q in UNITS}


def scale(units: Mapping[str, str], quantity: str) -> float:
    """The factor that takes `quantity` from `units` to SI."""
    return UNITS[quantity][units.get(quantity, next(iter(UNITS[quantity])))]


def coordinates_of(units: Mapping[str, str], source: str) -> str:
    """'joint' when the position is an angle (and then the force must be a torque), else 'endpoint'."""
    angle = units.get("position") in ANGLE_UNITS
    torque = units.get("force") in TORQUE_UNITS
    if angle != torque:
        raise RecordingError(f"{source}: the position is {'an angle' if angle else 'a length'} "
                             f"({units.get('position')}) but the force {'a torque' if torque else 'a force'} "
                             f"({units.get('force')}); a joint recording takes position=rad,force=N*m, an end-point one "
                             "position=m,force=N")
    return "joint" if angle else "endpoint"


def si_units(coordinates: str = "endpoint") -> dict[str, str]:
    """``metadata["units"]`` of a recording held in SI (rad and N*m for joint coordinates)."""
    out = {METADATA_KEYS[q]: next(iter(u)) for q, u in UNITS.items()}
    if coordinates == "joint":
        out.update(position="rad", force="N*m")
    return out


def in_file(units: Mapping[str, str]) -> dict[str, str]:
    """``metadata["units_in_file"]``: the units the file held, under the metadata keys."""
    return {METADATA_KEYS[q]: units[q] for q in UNITS if q in units}


def warn_if_mm(position: np.ndarray, units: Mapping[str, str], source: str) -> None:
    """Warn when a position read as m spans more than 5 m: that is a hand position in mm."""
    if units.get("position", "m") != "m" or position.size == 0:
        return
    finite = position[np.isfinite(position).all(axis=1)] if position.ndim == 2 else position
    if finite.size and np.abs(finite).max() > MAX_POSITION_M:
        return  # the Recording refuses it, with the same hint
    if finite.size and float(np.ptp(finite, axis=0).max()) > MM_SUSPECT_RANGE_M:
        span = float(np.ptp(finite, axis=0).max())
        warnings.warn(f"{source}: the hand position spans {span:.4g} m, which looks like mm read as m; "
                      "if so, pass --units position=mm", DataWarning, stacklevel=3)

