"""The `Recording`: what a perturbation experiment logs, validated once.

Arrays are SI (s, m, N, rad). ``force`` is the force the hand exerts on the
handle (DESIGN.md's sign convention). Construction checks the data and names
the first bad sample, so nothing downstream sees a malformed recording.

Degrees of freedom: position, force and command have shape (n, d), d = 1 (a
joint: angle in rad, torque in N m), 2 (the plane: x, y) or 3 (space: x, y,
z); ``metadata["coordinates"]`` says ``endpoint`` (the default) or ``joint``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epochs import Epoch, epochs_from_labels, label_epochs
from .errors import RecordingError

__all__ = ["Recording", "MAX_FORCE_N", "MAX_POSITION_M", "MIN_TIME_STEP_S", "AXES", "COORDINATES"]

#: Plausibility bounds: larger magnitudes (or finer time steps) are a damaged file or wrong units.
MAX_FORCE_N = 1e4
MAX_POSITION_M = 10.0
MIN_TIME_STEP_S = 1e-6
#: The coordinates' names, in order: a recording of d degrees of freedom has the first d.
AXES = ("x", "y", "z")
#: What the coordinates are: the hand's (or tool's) end-point, or a joint's angle.
COORDINATES = ("endpoint", "joint")


def _first_bad(mask: NDArray[np.bool_]) -> int:
    return int(np.flatnonzero(mask.reshape(mask.shape[0], -1).any(axis=1))[0])


def _array(name: str, value: ArrayLike, n: int | None, cols: int | None) -> NDArray[np.float64]:
    try:
        if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.flags.owndata \
                and not value.flags.writeable:
            arr = value  # already frozen and nobody else's view: no copy (a reader's large arrays)
        else:
            arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RecordingError(f"'{name}' must be numeric") from None
    if cols == "dof" and arr.ndim == 2:  # the position's: 1, 2 or 3 coordinates
        cols = arr.shape[1] if arr.shape[1] in (1, 2, 3) else "1, 2 or 3"
    expected = (n,) if cols is None else (n, cols)
    if arr.ndim != len(expected) or (cols is not None and arr.shape[1] != cols) or (n is not None and arr.shape[0] != n):
        want = "(n,)" if cols is None else f"(n, {cols})"
        raise RecordingError(f"'{name}' must have shape {want} with n = {n}, but got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise RecordingError(f"'{name}' has a non-finite value at sample {_first_bad(bad)}")
    arr.setflags(write=False)
    return arr


def _plausible(name: str, arr: NDArray[np.float64], limit: float, unit: str, hint: str) -> None:
    big = np.abs(arr) > limit
    if big.any():
        i = _first_bad(big)
        value = float(np.abs(arr[i]).max())
        raise RecordingError(f"'{name}' is implausible at sample {i}: |{name}| = {value:.4g} {unit}, "
                             f"expected at most {limit:g} {unit} ({hint})")


@dataclass(frozen=True, eq=False)
class Recording:
    """A validated perturbation recording.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time, s, strictly increasing.
    position : array_like, shape (n, d)
        Handle (hand) position, m (x; x, y; or x, y, z: d = 1, 2, 3), or a joint's angle, rad (d = 1).
    force : array_like, shape (n, d)
        Force the hand exerts on the handle, N (or the joint's torque, N m).
    commanded : array_like, shape (n, d), optional
        Commanded handle position, m.
    joint_angles : array_like, shape (n, k), optional
        Relative joint angles, rad.
    epoch : array_like of int, shape (n,), optional
        Epoch number per sample, -1 outside epochs. Derived from `phase` when
        only the phase labels are given.
    phase : array_like of str, shape (n,), optional
        One of baseline, ramp, hold, return, rest per sample.
    metadata : dict
        Subject, posture, link lengths, units, force_sign, source, ground truth...

    Raises
    ------
    RecordingError
        On mismatched lengths, non-finite samples, non-increasing time or bad labels.
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64]
    commanded: NDArray[np.float64] | None = None
    joint_angles: NDArray[np.float64] | None = None
    epoch: NDArray[np.int64] | None = None
    phase: NDArray[np.str_] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _array("t", self.t, None, None)
        n = t.shape[0]
        if n < 2:
            raise RecordingError(f"a recording needs at least 2 samples, but got {n}")
        dt = np.diff(t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0]) + 1
            raise RecordingError(
                f"time must be strictly increasing, but t[{i}] = {float(t[i])!r} s follows t[{i - 1}] = {float(t[i - 1])!r} s"
            )
        if np.any(dt < MIN_TIME_STEP_S):
            i = int(np.flatnonzero(dt < MIN_TIME_STEP_S)[0]) + 1
            raise RecordingError(f"implausible time step at sample {i}: {float(dt[i - 1]):.3g} s, expected at least "
                                 f"{MIN_TIME_STEP_S:g} s (is the time in s?)")
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("t", t)
        set_("position", _array("position", self.position, n, "dof"))
        d = self.position.shape[1]
        set_("force", _array("force", self.force, n, d))
        _plausible("position", self.position, MAX_POSITION_M, "m",
                   "a damaged file, or not in m? --units position=mm reads mm")
        _plausible("force", self.force, MAX_FORCE_N, "N", "a damaged file, or not in N?")
        if self.commanded is not None:
            set_("commanded", _array("commanded", self.commanded, n, d))
            _plausible("commanded", self.commanded, MAX_POSITION_M, "m", "a damaged file, or not in m?")
        if self.joint_angles is not None:
            q = np.asarray(self.joint_angles, dtype=float)
            set_("joint_angles", _array("joint_angles", q, n, q.shape[1] if q.ndim == 2 else -1))
        phase = None
        if self.phase is not None:
            phase = np.asarray(self.phase)
            if not (phase.dtype.kind == "U" and phase.flags.owndata and not phase.flags.writeable):
                phase = phase.astype(str)  # a copy, unless the array is already frozen and nobody's view
            if phase.shape != (n,):
                raise RecordingError(f"'phase' must have shape ({n},), but got {phase.shape}")
            phase.setflags(write=False)
            set_("phase", phase)
        if self.epoch is not None:
            try:
                epoch = np.array(self.epoch, dtype=np.int64)
            except (TypeError, ValueError):
                raise RecordingError("'epoch' must be integers (-1 outside epochs)") from None
            if epoch.shape != (n,):
                raise RecordingError(f"'epoch' must have shape ({n},), but got {epoch.shape}")
            if np.any(epoch < -1):
                raise RecordingError(f"'epoch' must be >= -1, but sample {_first_bad(epoch < -1)} is {epoch[epoch < -1][0]}")
        elif phase is not None:
            epoch = label_epochs(phase)
        else:
            epoch = None
        if epoch is not None:
            epoch.setflags(write=False)
        set_("epoch", epoch)
        meta = dict(self.metadata)
        coords = meta.get("coordinates", "endpoint")
        if coords not in COORDINATES:
            raise RecordingError(f"invalid 'coordinates' in the metadata: expected endpoint or joint, but got {coords!r}")
        if coords == "joint" and d != 1:
            raise RecordingError(f"joint coordinates are one angle and its torque, but the position has {d} columns")
        set_("metadata", meta)
        if phase is not None:
            _ = self.epochs  # validate the labels now, not at first use

    @property
    def dof(self) -> int:
        """Degrees of freedom d: the number of position (and force) coordinates, 1 to 3."""
        return int(self.position.shape[1])

    @property
    def coordinates(self) -> str:
        """'endpoint' (m and N) or 'joint' (rad and N m)."""
        return str(self.metadata.get("coordinates", "endpoint"))

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def rate(self) -> float:
        """Median sampling rate, Hz."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def source(self) -> str:
        return str(self.metadata.get("source", "<memory>"))

    @cached_property
    def epochs(self) -> tuple[Epoch, ...]:
        """The epochs, from the phase labels.

        Raises
        ------
        RecordingError
            If the recording has no phase labels.
        """
        if self.phase is None:
            if self.metadata.get("perturbation") == "continuous":
                raise RecordingError(
                    f"{self.source}: a continuous perturbation (stochastic or multisine), without ramp-and-hold "
                    "epochs; fit it with --method dynamic, frf, irf, cascade or timevarying"
                )
            raise RecordingError(
                f"{self.source}: no 'phase' labels, so its epochs are unknown; "
                "add a 'phase' column (baseline, ramp, hold, return, rest)"
            )
        ref = self.commanded if self.commanded is not None else self.position
        base = ref[0] if self.commanded is None else self.commanded[0]
        return epochs_from_labels(self.t, self.epoch, self.phase, ref - base)
