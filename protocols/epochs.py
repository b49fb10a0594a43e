"""Epochs: the perturbations of an experiment, found from per-sample labels.

Every sample of a recording or schedule carries a ``phase`` (one of
``baseline, ramp, hold, return, rest``) and an ``epoch`` number (0, 1, ... for
samples in an epoch's ramp, hold or return; -1 elsewhere). An `Epoch` keeps the
times of its phase boundaries, so estimators select their windows by time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import warnings

from .errors import DataWarning, RecordingError, plain

__all__ = ["PHASES", "EPOCH_PHASES", "Epoch", "epochs_from_labels", "label_epochs", "drop_leading_partial",
           "drop_trailing_partial"]

PHASES = ("baseline", "ramp", "hold", "return", "rest")
EPOCH_PHASES = ("ramp", "hold", "return")


@dataclass(frozen=True)
class Epoch:
    """One perturbation.

    Attributes
    ----------
    index : int
        Epoch number, counted from 0.
    onset : float
        Time of the first ramp sample, s.
    hold_start, hold_end : float
        Times of the first and last hold samples, s.
    end : float
        Time of the last sample of the epoch (end of the return), s.
    direction_deg : float or None
        Direction of the commanded hold displacement from +x, degrees, if known (in space, its azimuth in
        the x-y plane; for a joint, 0 or 180).
    amplitude : float or None
        Magnitude of the commanded hold displacement, m, if known.
    direction : tuple of float or None
        The hold displacement's unit vector (d components), if known.
    """

    index: int
    onset: float
    hold_start: float
    hold_end: float
    end: float
    direction_deg: float | None = None
    amplitude: float | None = None
    direction: tuple[float, ...] | None = None

    @property
    def hold_duration(self) -> float:
        """Duration of the hold phase, s (first to last hold sample)."""
        return self.hold_end - self.hold_start


def _labels(phase: ArrayLike) -> NDArray[np.str_]:
    """`phase` as a string array (no copy when it already is one)."""
    phase = np.asarray(phase)
    return phase if phase.dtype.kind == "U" else phase.astype(str)


def _check_phases(phase: NDArray) -> NDArray[np.int8]:
    """Each label's index in PHASES; an unknown label is an error naming its sample.

    Built by comparing against each name (one byte per sample), not by np.isin,
    which sorts a copy of the strings.
    """
    codes = np.full(phase.shape, -1, np.int8)
    for i, name in enumerate(PHASES):
        codes[phase == name] = i
    bad = codes < 0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RecordingError(
            f"invalid value for 'phase' at sample {i}: expected one of {', '.join(PHASES)}, "
            f"but got {plain(phase[i])}"
        )
    return codes


_RAMP, _HOLD, _RETURN = (PHASES.index(p) for p in EPOCH_PHASES)


def _inside(codes: NDArray[np.int8]) -> NDArray[np.bool_]:
    return (codes >= _RAMP) & (codes <= _RETURN)


def _shifted(a: NDArray, fill) -> NDArray:
    """a[i - 1] at i, `fill` at 0."""
    out = np.empty_like(a)
    if a.size:
        out[0] = fill
        out[1:] = a[:-1]
    return out


def label_epochs(phase: ArrayLike) -> NDArray[np.int64]:
    """Number the epochs from phase labels alone.

    An epoch is a maximal run of ramp/hold/return samples that starts with a ramp
    sample. Samples outside epochs get -1.
    """
    phase = _labels(phase)
    codes = _check_phases(phase)
    inside = _inside(codes)
    ramp = codes == _RAMP
    bad = inside & ~_shifted(inside, False) & ~ramp
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RecordingError(
            f"phase labels: the epoch at sample {i} begins with {plain(phase[i])}, "
            "expected every epoch to begin with 'ramp'"
        )
    epoch = np.cumsum(ramp & ~_shifted(ramp, False), dtype=np.int64)
    epoch -= 1
    epoch[~inside] = -1
    return epoch


def epochs_from_labels(
    t: ArrayLike,
    epoch: ArrayLike,
    phase: ArrayLike,
    displacement: ArrayLike | None = None,
) -> tuple[Epoch, ...]:
    """Build the epochs of a labelled series.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time, s.
    epoch : array_like of int, shape (n,)
        Epoch number per sample, -1 outside epochs.
    phase : array_like of str, shape (n,)
        Phase label per sample.
    displacement : array_like, shape (n, d), optional
        Commanded displacement, m; when given, each epoch's direction and
        amplitude are its mean hold displacement.

    Raises
    ------
    RecordingError
        If an epoch has no hold samples or its labels are out of order.
    """
    t = np.asarray(t, dtype=float)
    epoch = np.asarray(epoch, dtype=np.int64)
    phase = _labels(phase)
    codes = _check_phases(phase)
    # each epoch's run of samples from one pass (a scan of the whole series per epoch cost 2.7 ms a recording)
    inside = np.flatnonzero(epoch >= 0)
    ids = epoch[inside]
    cut = np.flatnonzero((np.diff(ids) != 0) | (np.diff(inside) != 1)) + 1
    starts, ends = np.r_[0, cut], np.r_[cut, inside.size] - 1
    run_ids = ids[starts] if inside.size else ids[:0]
    order = np.argsort(run_ids, kind="stable")
    if np.any(np.diff(run_ids[order]) == 0):  # an epoch in more than one run: name its first gap
        for k in np.unique(ids):
            idx = np.flatnonzero(epoch == k)
            if np.any(np.diff(idx) != 1):
                raise RecordingError(
                    f"epoch {k}: its samples are not contiguous (gap after sample {idx[np.flatnonzero(np.diff(idx) != 1)[0]]})"
                )
    holds = np.flatnonzero(codes == PHASES.index("hold"))
    d_all = None
    if displacement is not None:
        d_all = np.asarray(displacement, dtype=float)
        d_all = d_all[:, None] if d_all.ndim == 1 else d_all
    out = []
    for r in order:
        k, first, last = run_ids[r], inside[starts[r]], inside[ends[r]]
        hold = holds[np.searchsorted(holds, first) : np.searchsorted(holds, last, side="right")]
        if hold.size == 0:
            raise RecordingError(f"epoch {k} (from t = {t[first]:.3f} s) has no 'hold' samples")
        direction = amplitude = unit = None
        if d_all is not None:
            d = d_all[hold].mean(axis=0)
            amplitude = float(np.linalg.norm(d))
            direction = float(np.degrees(np.arctan2(d[1] if d.size > 1 else 0.0, d[0])))
            unit = tuple(float(v) for v in (d / amplitude if amplitude > 0 else d))
        out.append(
            Epoch(
                index=int(k),
                onset=float(t[first]),
                hold_start=float(t[hold[0]]),
                hold_end=float(t[hold[-1]]),
                end=float(t[last]),
                direction_deg=direction,
                amplitude=amplitude,
                direction=unit,
            )
        )
    return tuple(out)


def drop_leading_partial(phase: ArrayLike, epoch: ArrayLike | None = None) -> tuple[NDArray[np.str_], NDArray[np.int64] | None]:
    """Relabel as ``rest`` an epoch that a time range cut into (epoch samples at sample 0).

    Such an epoch has no baseline before it, so no estimator can use it. Epoch
    numbers are left as they are (-1 for the relabelled samples).
    """
    phase = _labels(phase)
    epoch = None if epoch is None else np.asarray(epoch, dtype=np.int64)
    if phase.size and phase[0] in EPOCH_PHASES:
        inside = _inside(_check_phases(phase))
        stop = int(np.argmin(inside)) if not inside.all() else phase.size
        phase = phase.copy()
        phase[:stop] = "rest"
        if epoch is not None:
            epoch = epoch.copy()
            epoch[:stop] = -1
    return phase, epoch


def drop_trailing_partial(phase: ArrayLike, epoch: ArrayLike | None = None, *, source: str = "<memory>",
                          t: ArrayLike | None = None) -> tuple[NDArray[np.str_], NDArray[np.int64] | None]:
    """Relabel as ``rest``, with a DataWarning, an epoch that the end of the recording cut during its
    ramp or hold (a file cut short): its hold is incomplete, so it is dropped and the others are fitted.

    An epoch cut during its return keeps its whole hold and is left as it is.
    """
    phase = _labels(phase)
    epoch = None if epoch is None else np.asarray(epoch, dtype=np.int64)
    if not phase.size or phase[-1] not in ("ramp", "hold"):
        return phase, epoch
    phase = phase.copy()
    epoch = None if epoch is None else epoch.copy()
    inside = _inside(_check_phases(phase))
    start = phase.size - int(np.argmin(inside[::-1])) if not inside.all() else 0
    which = f"epoch {int(epoch[-1])}" if epoch is not None and epoch[-1] >= 0 else "the last epoch"
    when = f" at t = {float(np.asarray(t)[-1]):.3f} s" if t is not None else ""
    warnings.warn(f"{source}: the recording ends during the {phase[-1]} of {which}{when}; dropped that epoch "
                  "and fitted the others", DataWarning, stacklevel=2)
    phase[start:] = "rest"
    if epoch is not None:
        epoch[start:] = -1
    return phase, epoch
