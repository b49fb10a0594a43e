"""KINARM exports: a Dexterit-E exam ``.zip`` of per-trial C3D files, and ``exam_load``-style ``.mat`` files.

Channels: ``{Arm}_HandX/Y`` (m), ``{Arm}_FS_ForceX/Y`` (N) and, when present,
``{Arm}_L1Ang/L2Ang`` (rad), with ``arm="right"`` (default) or ``"left"``; link
lengths from ``{ARM}_KINARM:L1_L/L2_L`` when the file has them.

Force sign and frame. The ``*_FS_Force*`` channels are the force/torque
sensor's reading expressed in KINARM's global frame (x to the subject's right,
y away from the subject, the same frame as ``*_HandX/Y``). KINARM's public
documentation that this reader could consult does not state the sign, so the
reader assumes the sensor reports the force the hand applies to the handle,
springlike's own convention (force_sign 1). If your rig reports the force the
handle applies to the hand, pass ``--force-sign -1``: a static fit then shows
a positive-definite K instead of a negative one, which is the check to make.

A Dexterit-E exam zip is read by its structure: the trial files are the
``.c3d`` files of its ``raw/`` folder (``NN_MM_KK.c3d``, in natural order),
without ``raw/common.c3d``, which holds the parameters the trials share (its
link lengths stand for a trial's own when the trial has none), and without
``analysis/``, images, ``.dat`` and ``exam_info_*.txt``. A zip without a
``raw/`` folder has its ``.c3d`` files read, again without ``common.c3d`` and
``analysis/``. Parameters that ezc3d refuses for their type (Dexterit-E writes
ANALOG:OFFSET as floats) are converted in a copy (`c3d.open_c3d`), and named
in ``metadata["c3d_repaired"]``.

Trials are joined in that order into
one Recording. Each trial's epochs are found within the trial (so every
trial's baseline stays whole): from the displacement detector, or with
``onset_event`` at each event of that name (e.g. ``E_PERTURBATION_RIGHT``),
the detected epoch's ramp starting at the event. Trial k starts one sample
step after trial k - 1 ends, so t is strictly increasing;
``metadata["trials"]`` holds each trial's name, time offset and epoch count,
and ``metadata["epoch_trials"]`` the trial of each epoch.
"""

from __future__ import annotations

import os
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..detect import with_epochs
from ..epochs import label_epochs
from ..errors import RecordingError, shown
from ..jsonutil import read_sidecar
from ..recording import Recording
from .c3d import c3d_frame, events, label, open_c3d, parameter, read_c3d_channels
from .csvfile import frame_to_recording

__all__ = ["ARMS", "kinarm_columns", "read_c3d", "read_kinarm_zip", "read_kinarm_trials", "exam_members", "Trial"]

ARMS = ("right", "left")


def _arm(arm: str) -> str:
    if str(arm).lower() not in ARMS:
        raise RecordingError(f"invalid value for --arm: expected right or left, but got {arm!r}")
    return str(arm).capitalize()


def kinarm_columns(labels: list[str], arm: str, source: str) -> dict[str, str]:
    """The column mapping of KINARM's channels for `arm` (joint angles when present)."""
    side = _arm(arm)
    want = {"x": f"{side}_HandX", "y": f"{side}_HandY", "fx": f"{side}_FS_ForceX", "fy": f"{side}_FS_ForceY"}
    missing = [v for v in want.values() if v not in labels]
    if missing:
        why = (", the force sensor's: without them no stiffness can be fitted" if all("_FS_" in m for m in missing)
               else "")
        raise RecordingError(f"{source}: no {', '.join(missing)} (KINARM's {arm} arm){why}; the channels are: "
                             f"{', '.join(labels) or 'none'} (name others with --columns x=...,fx=...)")
    for ours, name in (("x_cmd", f"{side}_HandX_cmd"), ("y_cmd", f"{side}_HandY_cmd"),
                       ("q1", f"{side}_L1Ang"), ("q2", f"{side}_L2Ang")):
        if name in labels:
            want[ours] = name
    if ("q1" in want) != ("q2" in want):
        want.pop("q1", None), want.pop("q2", None)
    if ("x_cmd" in want) != ("y_cmd" in want):
        want.pop("x_cmd", None), want.pop("y_cmd", None)
    return want


class Trial:
    """One trial: its table (our column names, t from the trial's start), declared units, events, links."""

    def __init__(self, name: str, frame: pd.DataFrame, declared: dict[str, str], events: list[tuple[str, float]],
                 links: list[float] | None = None) -> None:
        self.name, self.frame, self.declared, self.events, self.links = name, frame, declared, events, links


def _natural(name: str):
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def _links(c, arm: str) -> list[float] | None:
    group = f"{_arm(arm).upper()}_KINARM"
    l1, l2 = parameter(c, group, "L1_L"), parameter(c, group, "L2_L")
    if l1 is not None and l2 is not None and len(l1) and len(l2):
        return [float(l1[0]), float(l2[0])]
    return None


def _c3d_trial(name: str, c, source: str, mapping: dict[str, str], arm: str, common=None) -> Trial:
    frame, declared = c3d_frame(c, source, mapping)
    links = _links(c, arm) or (_links(common, arm) if common is not None else None)
    return Trial(name, frame, declared, events(c), links)


def _onsets(rec: Recording, times: list[float], trial: str, event: str) -> Recording:
    """Move each detected epoch's start to the event before it: the ramp starts at the event."""
    phase = rec.phase.astype(str).copy()
    for te in times:
        i = int(np.searchsorted(rec.t, te))
        starts = np.flatnonzero((phase == "ramp") & np.r_[True, phase[:-1] != "ramp"])
        after = starts[starts >= i - int(0.2 / max(np.median(np.diff(rec.t)), 1e-9))]
        if not after.size:
            raise RecordingError(f"{rec.source}: trial {trial}: event {event} at {te:.3f} s is followed by no perturbation")
        s = int(after[0])
        if i < s:
            phase[i:s] = "ramp"
        elif i > s:
            phase[s:i] = "rest" if s > 0 and phase[s - 1] == "rest" else "baseline"
    return Recording(t=rec.t, position=rec.position, force=rec.force, commanded=rec.commanded,
                     joint_angles=rec.joint_angles, phase=phase, epoch=label_epochs(phase),
                     metadata={**rec.metadata, "epochs_from": f"event {event}"})


def read_kinarm_trials(trials: list, source: str, *, mapping: dict[str, str] | None = None, arm: str = "right",
                       force_sign: float | None = None, units: dict[str, str] | None = None,
                       start: float | None = None, end: float | None = None, onset_event: str | None = None,
                       meta: dict[str, Any] | None = None, common=None) -> Recording:
    """Join trials (`Trial`, or (name, ezc3d object) pairs) into one Recording (see the module docstring).
    `common`: the exam's common.c3d (its link lengths stand for a trial's own)."""
    built: list[Trial] = []
    repaired: list[str] = []
    for item in trials:
        if isinstance(item, Trial):
            built.append(item)
            continue
        name, c = item
        m = mapping or kinarm_columns([label(s) for s in (parameter(c, "ANALOG", "LABELS") or [])], arm,
                                      f"{source}: {name}")
        built.append(_c3d_trial(name, c, f"{source}: {name}", m, arm, common))
        repaired += [f"{name}: {r}" for r in getattr(c, "springlike_repaired", [])]
    if not built:
        raise RecordingError(f"{source}: no trials found")
    meta = dict(meta or {})
    if repaired:
        meta["c3d_repaired"] = repaired
    parts, infos, epoch_trials, all_events = [], [], [], []
    offset = 0.0
    for tr in built:
        rec = frame_to_recording(tr.frame, {**meta, "source": source}, f"{source}: {tr.name}", force_sign=force_sign,
                                 units=units, declared_units=tr.declared)
        rec = with_epochs(rec)
        if onset_event is not None:
            times = [t for lab, t in tr.events if lab == onset_event]
            if not times:
                labels = sorted({lab for lab, _ in tr.events})
                raise RecordingError(f"{source}: trial {tr.name} has no event {onset_event!r}; its events are: "
                                     f"{', '.join(labels) or 'none'}")
            rec = _onsets(rec, times, tr.name, onset_event)
        shift = offset - rec.t[0]
        n_ep = len(rec.epochs)
        infos.append({"name": tr.name, "t_offset_s": float(shift), "samples": int(rec.t.size), "epochs": n_ep})
        epoch_trials += [tr.name] * n_ep
        all_events += [[tr.name, lab, float(t + shift)] for lab, t in tr.events]
        parts.append((rec, shift))
        step = float(np.median(np.diff(rec.t)))
        offset = rec.t[-1] + shift + step
        if tr.links is not None:
            meta.setdefault("link_lengths_m", tr.links)
    first = parts[0][0]

    def cat(get):  # one trial's arrays are kept as they are (frozen: the Recording does not copy them)
        if any(get(r) is None for r, _ in parts):
            return None
        return get(first) if len(parts) == 1 else np.concatenate([get(r) for r, _ in parts])

    epoch, base = [], 0
    for r, _ in parts:
        epoch.append(np.where(r.epoch >= 0, r.epoch + base, -1))
        base += len(r.epochs)
    phase = cat(lambda r: r.phase)
    meta = {**first.metadata, **{k: v for k, v in meta.items() if k not in ("source", "units", "units_in_file")}}
    meta.update(source=source, trials=infos, epoch_trials=epoch_trials, events=all_events)
    if len(parts) > 1:
        meta["epochs_from"] = first.metadata.get("epochs_from", "detected") + " per trial"
    t = first.t if len(parts) == 1 and parts[0][1] == 0 else np.concatenate([r.t + s for r, s in parts])
    rec = Recording(t=t, position=cat(lambda r: r.position),
                    force=cat(lambda r: r.force), commanded=cat(lambda r: r.commanded),
                    joint_angles=cat(lambda r: r.joint_angles), epoch=np.concatenate(epoch), phase=phase,
                    metadata=meta)
    if start is not None or end is not None:
        keep = np.ones(rec.t.size, bool)
        keep &= rec.t >= start if start is not None else True
        keep &= rec.t <= end if end is not None else True
        from ..epochs import drop_leading_partial, drop_trailing_partial

        ph, _ = drop_leading_partial(rec.phase[keep]) if start is not None else (rec.phase[keep], None)
        ph, _ = drop_trailing_partial(ph, source=source, t=rec.t[keep])
        rec = Recording(t=rec.t[keep], position=rec.position[keep], force=rec.force[keep],
                        commanded=None if rec.commanded is None else rec.commanded[keep],
                        joint_angles=None if rec.joint_angles is None else rec.joint_angles[keep],
                        phase=ph, metadata=meta)
    return rec


def exam_members(names: list[str]) -> tuple[list[str], str | None]:
    """(trial files in order, common.c3d or None) of a Dexterit-E exam zip's member names (module docstring)."""
    from pathlib import PurePosixPath

    c3ds = [n for n in names if n.lower().endswith(".c3d") and not n.endswith("/")]
    parts = {n: [p.lower() for p in PurePosixPath(n).parts] for n in c3ds}
    common = next((n for n in c3ds if parts[n][-1] == "common.c3d"), None)
    trials = [n for n in c3ds if n != common and "analysis" not in parts[n][:-1]]
    raw = [n for n in trials if "raw" in parts[n][:-1]]
    return sorted(raw or trials, key=_natural), common


def read_kinarm_zip(path: str | os.PathLike, *, arm: str = "right", columns: dict[str, str] | None = None,
                    force_sign: float | None = None, units: dict[str, str] | None = None,
                    start: float | None = None, end: float | None = None, onset_event: str | None = None) -> Recording:
    """Read a Dexterit-E exam ``.zip``: its trial files (`exam_members`), joined in trial order."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise RecordingError(f"{path}: not a readable zip file ({exc})") from None
    with zf, tempfile.TemporaryDirectory(prefix="springlike-kinarm-") as tmp:
        all_names = zf.namelist()
        names, common_name = exam_members(all_names)
        if not names:
            binary = any(n.lower().endswith((".position", ".kinematics")) for n in all_names)
            hint = ("; it looks like a newer Dexterit-E exam of binary trial data: export the exam as C3D"
                    if binary else "")
            raise RecordingError(f"{shown(path)}: the zip holds no .c3d trial files{hint}; it has: "
                                 f"{', '.join(all_names[:10]) or 'nothing'}")

        def extract(name: str, k: int):
            target = Path(tmp) / f"{k}.c3d"
            try:
                target.write_bytes(zf.read(name))
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise RecordingError(f"{shown(path)}: {name}: cannot be extracted ({exc})") from None
            return open_c3d(target, f"{path}: {name}")

        common = extract(common_name, -1) if common_name else None
        trials = [(Path(name).stem, extract(name, k)) for k, name in enumerate(names)]
        return read_kinarm_trials(trials, str(path), mapping=columns, arm=arm, force_sign=force_sign, units=units,
                                  start=start, end=end, onset_event=onset_event, meta=read_sidecar(path),
                                  common=common)


def read_c3d(path: str | os.PathLike, *, columns: dict[str, str] | None = None, arm: str = "right",
             force_sign: float | None = None, units: dict[str, str] | None = None, start: float | None = None,
             end: float | None = None, onset_event: str | None = None) -> Recording:
    """Read a C3D file: the channels `columns` names (`c3d.read_c3d_channels`), or without a mapping (or with
    `onset_event`) a KINARM trial, its epochs, events and link lengths (`arm` picks the side)."""
    path = Path(path)
    if columns and onset_event is None:
        return read_c3d_channels(path, columns=columns, force_sign=force_sign, units=units, start=start, end=end)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    c = open_c3d(path)
    labels = [label(s) for s in (parameter(c, "ANALOG", "LABELS") or [])]
    mapping = columns or kinarm_columns(labels, arm, str(path))
    return read_kinarm_trials([(path.stem, c)], str(path), mapping=mapping, arm=arm, force_sign=force_sign,
                              units=units, start=start, end=end, onset_event=onset_event, meta=read_sidecar(path))
