"""NWB (Neurodata Without Borders) files, through pynwb: a recording, its epochs and a fit, to share and archive.

What `write_nwb` writes (and `read_nwb` reads back to the last bit):

- ``acquisition``: TimeSeries ``position`` (m, or rad for a joint), ``force`` (the force the hand exerts on
  the handle, N, or the joint's torque, N*m), ``commanded_position`` (m or rad, when the recording has one)
  and ``joint_angles`` (rad, when present). One time base: the position's timestamps (s from
  ``timestamps_reference_time``, which is the session start), which the others link to.
- ``intervals/trials``: one row per epoch: ``start_time`` (its onset), ``stop_time`` (the end of its
  return), ``hold_start``, ``hold_end`` (s), ``direction_deg`` (deg from +x), ``amplitude`` (m, or rad) and
  ``direction`` (the unit vector of the hold displacement, d components); NaN where unknown.
- ``processing/springlike``: TimeSeries ``epoch`` (per sample, -1 outside epochs) and ``phase`` (per sample,
  the index into `PHASE_CODES`), and a one-row table ``metadata`` whose ``json`` column holds the recording's
  metadata (ground truth included) as JSON, so that nothing is lost; this module marks a springlike file.
- ``processing/stiffness``, with a fit: a one-row table ``fit`` with ``method``, ``K`` and ``K_se`` (d x d;
  and ``B``, ``M``, ``B_se``, ``M_se`` where the method has them), ``curl``, ``curl_p``, ``springlike_version``
  and ``json``, the object ``springlike fit --json`` writes (method, options, every inference).
- The subject (``subject_id`` from the metadata's ``subject``) and the session: ``session_description``,
  ``identifier`` and ``session_start_time`` (ISO 8601) from the metadata when it has them (an MCAP's
  ``start_time_ns`` gives the start), else deterministic defaults: a description from the subject and the
  degrees of freedom, an identifier hashed from the data, and 2023-11-14T22:13:20Z (the MCAP writer's).

`read_nwb` reads the files springlike wrote; an NWB file without the ``springlike`` module (another tool's)
or a damaged one is a one-line RecordingError.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import uuid
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..epochs import PHASES, drop_leading_partial, drop_trailing_partial
from ..errors import RecordingError, shown
from ..jsonutil import to_jsonable
from ..metadata import validate_metadata
from ..recording import Recording
from ..version import SPRINGLIKE_VERSION

__all__ = ["read_nwb", "write_nwb", "read_nwb_fit", "nwb_summary", "PHASE_CODES", "DEFAULT_START"]

#: The ``phase`` series' codes: index k is PHASES[k].
PHASE_CODES = tuple(PHASES)
#: session_start_time when the metadata gives none (the MCAP writer's default start, 1_700_000_000 s).
DEFAULT_START = _dt.datetime(2023, 11, 14, 22, 13, 20, tzinfo=_dt.timezone.utc)
#: The processing modules springlike writes.
MODULE, FIT_MODULE = "springlike", "stiffness"
#: The fit's matrices stored as arrays, when the fit's object has them.
_MATRICES = ("K", "K_se", "B", "M", "B_se", "M_se")


def _units(recording: Recording) -> tuple[str, str]:
    """(position unit, force unit) of the recording's coordinates, as NWB's ``unit`` attribute says them."""
    return ("rad", "N*m") if recording.coordinates == "joint" else ("m", "N")


def _metadata_json(recording: Recording, path: Path) -> str:
    meta = {k: v for k, v in recording.metadata.items() if k != "source"}  # the reader names the .nwb file
    try:
        return json.dumps(to_jsonable(meta), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{shown(path)}: the recording's metadata cannot be written as JSON ({exc})") from None


def _start_time(meta: Mapping[str, Any], path: Path) -> _dt.datetime:
    value = meta.get("session_start_time")
    if value is not None:
        try:
            text = str(value).strip()
            start = _dt.datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith("Z") else text)  # 3.10: no Z
        except ValueError:
            raise RecordingError(f"{shown(path)}: metadata field 'session_start_time' must be an ISO 8601 date and "
                                 f"time, but got {value!r}") from None
        return start if start.tzinfo is not None else start.replace(tzinfo=_dt.timezone.utc)
    ns = meta.get("start_time_ns")
    if isinstance(ns, int) and not isinstance(ns, bool) and 0 <= ns < 2**63:
        return _dt.datetime.fromtimestamp(ns // 1000 / 1e6, tz=_dt.timezone.utc)
    return DEFAULT_START


def _identifier(recording: Recording, meta_json: str) -> str:
    """A UUID hashed from the data and the metadata: the same recording always gets the same identifier."""
    h = hashlib.sha256(b"springlike nwb\0")
    for a in (recording.t, recording.position, recording.force, recording.commanded, recording.joint_angles,
              recording.epoch):
        h.update(b"\0" if a is None else np.ascontiguousarray(a).tobytes())
    if recording.phase is not None:
        h.update(_phase_codes(recording.phase).tobytes())
    h.update(meta_json.encode())
    return str(uuid.UUID(h.hexdigest()[:32]))


def _phase_codes(phase: np.ndarray) -> np.ndarray:
    codes = np.full(phase.shape, 255, np.uint8)
    for k, name in enumerate(PHASE_CODES):
        codes[phase == name] = k
    return codes


def _text(meta: Mapping[str, Any], key: str) -> str | None:
    value = meta.get(key)
    return value if isinstance(value, str) and value.strip() else None


def _nan_array(value: Any) -> np.ndarray | None:
    """A numeric (nested) list as a float array, None (JSON's non-finite) as NaN; None if it is not one."""
    if value is None or isinstance(value, (str, bool, dict)):
        return None
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr if arr.dtype == np.float64 else None


def _nwbfile(recording: Recording, path: Path, fit: Mapping[str, Any] | None):
    from hdmf.common import DynamicTable, VectorData
    from pynwb import NWBFile, TimeSeries
    from pynwb.file import Subject

    meta = recording.metadata
    meta_json = _metadata_json(recording, path)
    d, pos_unit, force_unit = recording.dof, *_units(recording)
    axes = ", ".join(("x", "y", "z")[:d]) if recording.coordinates == "endpoint" else "the joint's angle"
    subject = _text(meta, "subject")
    description = _text(meta, "session_description") or (
        f"springlike perturbation recording{f' of subject {subject}' if subject else ''}: "
        f"{d} degree(s) of freedom, {recording.coordinates} coordinates, {recording.n_samples} samples")
    nwb = NWBFile(session_description=description, identifier=_text(meta, "identifier") or _identifier(recording, meta_json),
                  session_start_time=_start_time(meta, path), session_id=_text(meta, "session"),
                  experimenter=_text(meta, "experimenter"), lab=_text(meta, "lab"), institution=_text(meta, "institution"),
                  source_script=f"springlike {SPRINGLIKE_VERSION}", source_script_file_name="springlike")
    if subject is not None:
        nwb.subject = Subject(subject_id=subject, species=_text(meta, "species"),
                              description="a synthetic subject (springlike)" if meta.get("synthetic") is True else None)
    position = TimeSeries(name="position", data=recording.position, unit=pos_unit, timestamps=recording.t,
                          description=f"handle (hand) position, {pos_unit}; columns {axes}"
                          if recording.coordinates == "endpoint" else f"the joint's angle, {pos_unit}")
    nwb.add_acquisition(position)
    nwb.add_acquisition(TimeSeries(name="force", data=recording.force, unit=force_unit, timestamps=position,
                                   description=f"the force the hand exerts on the handle, {force_unit}; columns {axes}"
                                   if recording.coordinates == "endpoint" else f"the joint's torque, {force_unit}"))
    if recording.commanded is not None:
        nwb.add_acquisition(TimeSeries(name="commanded_position", data=recording.commanded, unit=pos_unit,
                                       timestamps=position, description=f"the robot's commanded position, {pos_unit}"))
    if recording.joint_angles is not None:
        nwb.add_acquisition(TimeSeries(name="joint_angles", data=recording.joint_angles, unit="rad",
                                       timestamps=position, description="relative joint angles q1, q2, ..., rad"))
    if recording.phase is not None:
        _trials(nwb, recording, pos_unit)
    module = nwb.create_processing_module(MODULE, "springlike's per-sample epoch labels and the recording's "
                                                  "metadata, from which springlike reads the recording back exactly")
    if recording.epoch is not None:
        module.add(TimeSeries(name="epoch", data=recording.epoch, unit="n/a", timestamps=position,
                              description="epoch number of each sample, counted from 0; -1 outside epochs"))
    if recording.phase is not None:
        module.add(TimeSeries(name="phase", data=_phase_codes(recording.phase), unit="n/a", timestamps=position,
                              description="phase of each sample: " + ", ".join(f"{k} {p}" for k, p in
                                                                               enumerate(PHASE_CODES))))
    module.add(DynamicTable(name="metadata", description="the recording's metadata as JSON (ground truth included)",
                            columns=[VectorData(name="json", data=[meta_json], description="JSON object"),
                                     VectorData(name="springlike_version", data=[SPRINGLIKE_VERSION],
                                                description="the springlike that wrote the file")]))
    if fit is not None:
        _fit_table(nwb, fit, path, DynamicTable, VectorData)
    return nwb


def _trials(nwb, recording: Recording, pos_unit: str) -> None:
    epochs = recording.epochs
    if not epochs:
        return
    columns = {"hold_start": "first hold sample, s", "hold_end": "last hold sample, s",
               "direction_deg": "direction of the hold displacement from +x, deg",
               "amplitude": f"magnitude of the hold displacement, {pos_unit}",
               "direction": "unit vector of the hold displacement"}
    for name, text in columns.items():
        nwb.add_trial_column(name=name, description=text)
    nan = float("nan")
    for e in epochs:
        nwb.add_trial(start_time=e.onset, stop_time=e.end, hold_start=e.hold_start, hold_end=e.hold_end,
                      direction_deg=nan if e.direction_deg is None else float(e.direction_deg),
                      amplitude=nan if e.amplitude is None else float(e.amplitude),
                      direction=[nan] * recording.dof if e.direction is None else [float(v) for v in e.direction])


def _fit_table(nwb, fit: Mapping[str, Any], path: Path, DynamicTable, VectorData) -> None:
    try:
        text = json.dumps(to_jsonable(dict(fit)), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{shown(path)}: the fit cannot be written as JSON ({exc})") from None
    plain = json.loads(text)  # what --json writes: lists, floats and None
    columns = [VectorData(name="method", data=[str(plain.get("method", ""))], description="the estimator")]
    for name in _MATRICES:
        arr = _nan_array(plain.get(name))
        if arr is not None and arr.ndim == 2:
            unit = {"K": "N/m (N m/rad for a joint)", "B": "N s/m (N m s/rad)", "M": "kg (kg m^2)"}[name[0]]
            what = "standard error of " + name[0] if name.endswith("_se") else name
            columns.append(VectorData(name=name, data=arr[None], description=f"{what}, {unit}"))
    for name, text_ in (("curl", "the curl of F = -K dx (d = 3: its axial vector), N/m"),
                        ("curl_p", "p-value of the test of no curl")):
        arr = _nan_array(plain.get(name))
        if arr is not None and arr.ndim <= 1:
            columns.append(VectorData(name=name, data=arr[None], description=text_))
    columns += [VectorData(name="springlike_version", data=[str(plain.get("springlike_version", SPRINGLIKE_VERSION))],
                           description="the springlike that fitted"),
                VectorData(name="json", data=[text], description="the fit as `springlike fit --json` writes it")]
    module = nwb.create_processing_module(FIT_MODULE, "the endpoint stiffness fitted by springlike")
    module.add(DynamicTable(name="fit", description="one fit of the recording", columns=columns))


def write_nwb(recording: Recording, path: str | os.PathLike, *, force: bool = False,
              fit: Mapping[str, Any] | None = None) -> Path:
    """Write `recording` (and `fit`, the object ``springlike fit --json`` writes) as an NWB file.

    Parameters
    ----------
    recording : Recording
    path : path-like
        The ``.nwb`` file; written atomically, never overwritten unless `force`.
    force : bool
        Overwrite an existing file.
    fit : mapping, optional
        A fit's JSON object (K, K_se in N/m, ...): stored in the processing module ``stiffness``.

    Returns
    -------
    Path
        `path`.
    """
    from pynwb import NWBHDF5IO

    path = Path(path)
    nwb = _nwbfile(recording, path, fit)
    with atomic_path(path, force=force) as tmp, warnings.catch_warnings():
        # pynwb recommends the .nwb suffix, which the temporary file renamed onto `path` does not have
        warnings.filterwarnings("ignore", message=r"The file path provided: .* does not end in '\.nwb'",
                                category=UserWarning)
        with NWBHDF5IO(str(tmp), "w") as io:
            io.write(nwb)
    return path


class _Opened:
    """An NWB file read with pynwb, its damage and foreignness said in one line naming the file."""

    def __init__(self, path: Path) -> None:
        self.path, self.io, self.nwb = path, None, None

    def __enter__(self):
        from pynwb import NWBHDF5IO

        try:
            with warnings.catch_warnings():
                # pynwb says so when a file caches another version of the NWB schema than the one it has loaded:
                # about the software that wrote the file, not about the data
                warnings.filterwarnings("ignore", message=r"Ignoring (the )?cached namespace", category=UserWarning)
                self.io = NWBHDF5IO(str(self.path), "r")
                self.nwb = self.io.read()
        except RecordingError:
            raise
        except MemoryError:
            raise
        except Exception as exc:  # noqa: BLE001 - h5py and hdmf raise many kinds on a damaged file
            self.close()
            raise RecordingError(f"{shown(self.path)}: damaged or not a valid NWB file ({_reason(exc)})") from None
        return self.nwb

    def close(self) -> None:
        if self.io is not None:
            try:
                self.io.close()
            except Exception:  # noqa: BLE001 - closing a damaged file
                pass
            self.io = None

    def __exit__(self, *exc) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if "truncated file" in text:
        return "the file is truncated"
    if "file signature not found" in text:
        return "not an HDF5 file"
    return (text[:120] + "...") if len(text) > 120 else (text or type(exc).__name__)


def _springlike(nwb, path: Path):
    """The ``springlike`` processing module, or the one-line error of a file another tool wrote."""
    modules = nwb.processing
    if MODULE not in modules or "metadata" not in modules[MODULE].data_interfaces:
        raise RecordingError(f"{shown(path)}: an NWB file that springlike did not write (no processing module "
                             f"'{MODULE}' with the recording's metadata); springlike reads the NWB files of "
                             "`springlike export` and `springlike fit --nwb`")
    for name in ("position", "force"):
        if name not in nwb.acquisition:
            raise RecordingError(f"{shown(path)}: no '{name}' TimeSeries in the NWB file's acquisition")
    return modules[MODULE]


def _timestamps(series, path: Path) -> np.ndarray:
    if series.timestamps is not None:
        return np.asarray(series.timestamps[:], dtype=np.float64)
    n = len(series.data)
    return float(series.starting_time) + np.arange(n, dtype=np.float64) / float(series.rate)


def read_nwb(path: str | os.PathLike, *, start: float | None = None, end: float | None = None) -> Recording:
    """Read a recording from an NWB file springlike wrote (see the module docstring for the layout).

    Parameters
    ----------
    path : path-like
    start, end : float, optional
        Keep only samples with start <= t <= end, s (only those rows are read from the file).

    Raises
    ------
    RecordingError
        For a damaged file, or an NWB file without springlike's recording.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    with _Opened(path) as nwb:
        module = _springlike(nwb, path)
        try:
            table = module["metadata"]
            meta = json.loads(str(table["json"].data[0]))
        except (KeyError, IndexError, ValueError, TypeError) as exc:
            raise RecordingError(f"{shown(path)}: the springlike metadata in it cannot be read ({exc})") from None
        if not isinstance(meta, dict):
            raise RecordingError(f"{shown(path)}: the springlike metadata in it is not a JSON object")
        meta = validate_metadata(meta, shown(path))
        position = nwb.acquisition["position"]
        t = _timestamps(position, path)
        keep = slice(0, t.size)
        if start is not None or end is not None:
            lo = 0 if start is None else int(np.searchsorted(t, start, side="left"))
            hi = t.size if end is None else int(np.searchsorted(t, end, side="right"))
            keep = slice(lo, max(lo, hi))
        arrays: dict[str, Any] = {"t": t[keep].copy()}
        acquired, labels = nwb.acquisition, module.data_interfaces
        for ours, name, group in (("position", "position", acquired), ("force", "force", acquired),
                                  ("commanded", "commanded_position", acquired),
                                  ("joint_angles", "joint_angles", acquired), ("epoch", "epoch", labels),
                                  ("phase", "phase", labels)):
            if name not in group:
                continue
            data = group[name].data
            if len(data) != t.size:
                raise RecordingError(f"{shown(path)}: the '{name}' series has {len(data)} samples, the position "
                                     f"{t.size}")
            values = np.asarray(data[keep])
            if ours == "phase":
                values = _phase_labels(values, path)
            elif ours == "epoch":
                values = values.astype(np.int64, copy=False)
            else:
                values = values.astype(np.float64, copy=False)
                if values.ndim == 1:
                    values = values[:, None]
            arrays[ours] = values
    if start is not None or end is not None:
        if "phase" in arrays:
            phase, epoch = arrays["phase"], arrays.get("epoch")
            if start is not None:
                phase, epoch = drop_leading_partial(phase, epoch)
            phase, epoch = drop_trailing_partial(phase, epoch, source=str(path), t=arrays["t"])
            arrays["phase"] = phase
            if epoch is not None:
                arrays["epoch"] = epoch
    meta["source"] = str(path)
    try:
        return Recording(**arrays, metadata=meta)
    except RecordingError as exc:
        raise RecordingError(f"{shown(path)}: {exc}") from None


def _phase_labels(codes: np.ndarray, path: Path) -> np.ndarray:
    codes = np.asarray(codes)
    bad = (codes < 0) | (codes >= len(PHASE_CODES)) if codes.size else np.zeros(0, bool)
    if codes.dtype.kind not in "iu" or bad.any():
        i = int(np.flatnonzero(bad)[0]) if codes.dtype.kind in "iu" else 0
        raise RecordingError(f"{shown(path)}: the 'phase' series must hold codes 0-{len(PHASE_CODES) - 1}, but "
                             f"sample {i} is {codes.ravel()[i]!r}")
    return np.array(PHASE_CODES)[codes.astype(np.intp)]


def read_nwb_fit(path: str | os.PathLike) -> dict[str, Any] | None:
    """The fit stored in an NWB file springlike wrote (the object ``fit --json`` writes), or None without one."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    with _Opened(path) as nwb:
        _springlike(nwb, path)
        if FIT_MODULE not in nwb.processing or "fit" not in nwb.processing[FIT_MODULE].data_interfaces:
            return None
        try:
            return json.loads(str(nwb.processing[FIT_MODULE]["fit"]["json"].data[0]))
        except (KeyError, IndexError, ValueError, TypeError) as exc:
            raise RecordingError(f"{shown(path)}: the fit in it cannot be read ({exc})") from None


def nwb_summary(path: str | os.PathLike) -> dict[str, Any]:
    """What an NWB file holds, for ``springlike info``: its TimeSeries (name, unit, shape), the trials and
    processing modules, the session start and the duration."""
    path = Path(path)
    with _Opened(path) as nwb:
        channels = []
        duration = rate = None
        for where, group in (("acquisition", nwb.acquisition), *((f"processing/{m}", nwb.processing[m].data_interfaces)
                                                                  for m in nwb.processing)):
            for name, obj in group.items():
                shape = list(getattr(getattr(obj, "data", None), "shape", []) or [])
                unit = getattr(obj, "unit", "") or ""
                channels.append({"name": f"{where}/{name}", "kind": type(obj).__name__, "unit": unit, "shape": shape})
        if "position" in nwb.acquisition:
            t = _timestamps(nwb.acquisition["position"], path)
            if t.size >= 2:
                duration, rate = float(t[-1] - t[0]), float(1.0 / np.median(np.diff(t)))
        return {"channels": channels, "duration_s": duration, "rate_hz": rate,
                "trials": 0 if nwb.trials is None else len(nwb.trials),
                "session_start_time": nwb.session_start_time.isoformat(), "springlike": MODULE in nwb.processing,
                "fit": FIT_MODULE in nwb.processing}
