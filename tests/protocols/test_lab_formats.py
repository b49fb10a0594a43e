"""C3D, KINARM (exam .zip, exam_load .mat) and MATLAB v5/v7.3: each file is built by its own writer (ezc3d,
scipy.io.savemat, h5py), never by springlike's, and each reader recovers the K of the same recording as CSV."""

import zipfile

import numpy as np
import pytest

from ident import fit_static
from protocols import RecordingError, read_recording, with_epochs, write_recording

#: C3D stores float32: 0.45 m to 3e-8 m, 8 mm steps to ~4e-6 relative, so K agrees to 1e-4 of its size.
C3D_RTOL = 1e-4
#: CSV keeps 10 significant digits, .mat files all 17.
CSV_RTOL = 1e-8


def _close(K, ref, rel):
    """K equals ref to `rel` of ref's largest entry (an off-diagonal entry has no scale of its own)."""
    assert np.abs(np.asarray(K) - ref).max() <= rel * np.abs(ref).max(), (K, ref)


def _kinarm_c3d(path, rec, arm="Right", events=(), marker_mm=False, point_rate=None):
    """A KINARM-like trial written with ezc3d: padded analog labels, optionally the hand as a marker in mm."""
    import ezc3d

    rate = 1.0 / np.median(np.diff(rec.t))
    c = ezc3d.c3d()
    analog = {f"{arm}_FS_ForceX___": rec.force[:, 0], f"{arm}_FS_ForceY___": rec.force[:, 1]}
    units = ["N", "N"]
    if not marker_mm:
        analog[f"{arm}_HandX___"], analog[f"{arm}_HandY___"] = rec.position[:, 0], rec.position[:, 1]
        units += ["m", "m"]
    prate = point_rate or rate
    n_points = int(round(rec.t.size * prate / rate)) if marker_mm else rec.t.size
    c["parameters"]["POINT"]["RATE"]["value"] = [prate]
    c["parameters"]["ANALOG"]["RATE"]["value"] = [rate]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(analog)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = units
    if marker_mm:
        tp = np.arange(n_points) / prate
        pts = np.ones((4, 1, n_points))
        pts[0, 0] = 1e3 * np.interp(tp, rec.t, rec.position[:, 0])
        pts[1, 0] = 1e3 * np.interp(tp, rec.t, rec.position[:, 1])
        pts[2, 0] = 0.0
        c["parameters"]["POINT"]["LABELS"]["value"] = ("HAND",)
        c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
        c["data"]["points"] = pts
    else:
        c["parameters"]["POINT"]["LABELS"]["value"] = ()
        c["data"]["points"] = np.zeros((4, 0, n_points))
    c["data"]["analogs"] = np.array(list(analog.values()))[None]
    if events:
        c.add_parameter("EVENTS", "LABELS", [e[0] for e in events])
        c.add_parameter("EVENTS", "TIMES", [float(e[1]) for e in events])
    c.add_parameter(f"{arm.upper()}_KINARM", "L1_L", [0.31])
    c.add_parameter(f"{arm.upper()}_KINARM", "L2_L", [0.36])
    c.write(str(path))
    return path


def test_kinarm_c3d_with_padded_labels(tmp_path, recording, csv_K):
    path = _kinarm_c3d(tmp_path / "trial.c3d", recording)
    rec = read_recording(path)
    np.testing.assert_allclose(rec.position, recording.position, atol=1e-7)
    _close(fit_static(rec).K, csv_K, C3D_RTOL)
    assert rec.metadata["link_lengths_m"] == pytest.approx([0.31, 0.36])
    with pytest.raises(RecordingError, match=r"no Left_HandX, .*KINARM's left arm\); the channels are: Right_FS_ForceX"):
        read_recording(path, arm="left")
    with pytest.raises(RecordingError, match=r"no analog channel 'Fz'; the channels are: Right_FS_ForceX, Right_FS_ForceY"):
        read_recording(path, columns={"x": "Right_HandX", "y": "Right_HandY", "fx": "Fz", "fy": "Right_FS_ForceY"})


def test_motion_capture_marker_in_mm_at_another_rate(tmp_path, recording, csv_K):
    """A handle marker in mm at 200 Hz and force on analog channels at 1 kHz: units from POINT:UNITS,
    the marker resampled onto the force's instants."""
    path = _kinarm_c3d(tmp_path / "mocap.c3d", recording, marker_mm=True, point_rate=200.0)
    cols = {"x": "HAND:x", "y": "HAND:y", "fx": "Right_FS_ForceX", "fy": "Right_FS_ForceY"}
    rec = with_epochs(read_recording(path, columns=cols))
    assert rec.metadata["units_in_file"]["position"] == "mm"
    assert rec.t.size == recording.t.size
    # a 200 Hz marker, linearly resampled, keeps the motion but not the 1 kHz encoder noise (20 um SD)
    np.testing.assert_allclose(rec.position, recording.position, atol=2e-4)
    _close(fit_static(rec).K, csv_K, 0.02)
    with pytest.raises(RecordingError, match=r"no marker 'WRIST'; the markers are: HAND"):
        read_recording(path, columns={**cols, "x": "WRIST:x"})


def test_kinarm_exam_zip_joins_trials_with_onset_events(tmp_path, recording, csv_K):
    """Two trials in a Dexterit-E-style zip (the second listed first): joined in trial order, each trial's
    epochs its own, the onset event moving each ramp's start."""
    halves = _split_recording(recording)
    zpath = tmp_path / "exam.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        for k in (2, 1):
            rec = halves[k - 1]
            onsets = [e.onset for e in rec.epochs]
            trial = _kinarm_c3d(tmp_path / f"t{k}.c3d", rec, events=[("E_PERTURBATION_RIGHT", t) for t in onsets])
            zf.write(trial, f"exam/trial_{k}.c3d")
    rec = read_recording(zpath)
    assert [t["name"] for t in rec.metadata["trials"]] == ["trial_1", "trial_2"]
    assert np.all(np.diff(rec.t) > 0)
    assert rec.metadata["epoch_trials"] == ["trial_1"] * len(halves[0].epochs) + ["trial_2"] * len(halves[1].epochs)
    _close(fit_static(rec).K, csv_K, 0.02)
    ev = read_recording(zpath, onset_event="E_PERTURBATION_RIGHT")
    ramp_starts = [e.onset for e in ev.epochs]
    true = [e.onset for e in halves[0].epochs] + [e.onset + ev.metadata["trials"][1]["t_offset_s"] for e in halves[1].epochs]
    np.testing.assert_allclose(ramp_starts, true, atol=1.5e-3)
    with pytest.raises(RecordingError, match=r"trial trial_1 has no event 'E_GO'; its events are: E_PERTURBATION_RIGHT"):
        read_recording(zpath, onset_event="E_GO")


def _split_recording(rec):
    """The recording cut in two at a rest sample, each half starting at t = 0 (two trials)."""
    from protocols import Recording

    mid = np.flatnonzero((rec.phase == "rest") & (np.arange(rec.t.size) > rec.t.size // 2))[0]
    mid = max(mid, int(np.flatnonzero(rec.phase[mid:] != "rest")[0]) + mid - 300)
    out = []
    for sl in (slice(0, mid), slice(mid, None)):
        ph = rec.phase[sl].copy()
        ph[: np.argmax(ph != "rest")] = "baseline"
        out.append(Recording(t=rec.t[sl] - rec.t[sl][0], position=rec.position[sl], force=rec.force[sl], phase=ph,
                             metadata=rec.metadata))
    return out


def _exam_trial(rec, name):
    return {"Right_HandX": rec.position[:, :1], "Right_HandY": rec.position[:, 1:], "Right_FS_ForceX": rec.force[:, :1],
            "Right_FS_ForceY": rec.force[:, 1:], "ANALOG": {"RATE": 1000.0}, "FILE_NAME": name,
            "EVENTS": {"LABELS": ["E_PERTURBATION_RIGHT"] * len(rec.epochs), "TIMES": [e.onset for e in rec.epochs]}}


def test_exam_load_mat_v5(tmp_path, recording, csv_K):
    import scipy.io

    halves = _split_recording(recording)
    trials = np.empty((1, 2), dtype=object)
    trials[0, 0], trials[0, 1] = _exam_trial(halves[0], "a"), _exam_trial(halves[1], "b")
    scipy.io.savemat(tmp_path / "exam.mat", {"data": {"c3d": [_exam_trial(h, n) for h, n in zip(halves, "ab")]}})
    rec = read_recording(tmp_path / "exam.mat")
    assert [t["name"] for t in rec.metadata["trials"]] == ["a", "b"]
    _close(fit_static(rec).K, csv_K, 0.02)


def _h5_write(f, group, name, value, refs):
    """Write `value` as MATLAB v7.3 does: structs as groups, struct arrays as reference fields, column-major."""
    import h5py

    if isinstance(value, list) and value and isinstance(value[0], dict):  # struct array
        g = group.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        for field in value[0]:
            targets = []
            for i, item in enumerate(value):
                key = f"{name}_{field}_{i}_{len(refs)}"
                _h5_write(f, refs, key, item[field], refs)
                targets.append(refs[key].ref)
            g.create_dataset(field, data=np.array(targets, dtype=h5py.ref_dtype).reshape(-1, 1))
    elif isinstance(value, dict):
        g = group.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        for k, v in value.items():
            _h5_write(f, g, k, v, refs)
    elif isinstance(value, str):
        d = group.create_dataset(name, data=np.array([ord(c) for c in value], np.uint16).reshape(-1, 1))
        d.attrs["MATLAB_class"] = np.bytes_("char")
    elif isinstance(value, list):  # cell array of strings
        targets = []
        for i, item in enumerate(value):
            key = f"{name}_cell_{i}_{len(refs)}"
            _h5_write(f, refs, key, item, refs)
            targets.append(refs[key].ref)
        d = group.create_dataset(name, data=np.array(targets, dtype=h5py.ref_dtype).reshape(-1, 1))
        d.attrs["MATLAB_class"] = np.bytes_("cell")
    else:
        arr = np.atleast_2d(np.asarray(value, float))
        d = group.create_dataset(name, data=arr.T)
        d.attrs["MATLAB_class"] = np.bytes_("double")


def test_exam_load_mat_v73(tmp_path, recording, csv_K):
    import h5py

    halves = _split_recording(recording)
    path = tmp_path / "exam73.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")
        _h5_write(f, f, "data", {"c3d": [_exam_trial(h, n) for h, n in zip(halves, "ab")]}, refs)
    with open(path, "r+b") as fh:  # MATLAB's 128-byte header in the user block: text, subsystem offset, version 2, 'IM'
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 15 00:00:00 2026 HDF5 schema 1.00 .".ljust(116)
                 + b"\0" * 8 + b"\x00\x02" + b"IM")
    rec = read_recording(path, onset_event="E_PERTURBATION_RIGHT")
    assert [t["name"] for t in rec.metadata["trials"]] == ["a", "b"]
    _close(fit_static(rec).K, csv_K, 0.02)


def test_generic_mat_paths_v5_and_v73(tmp_path, recording, csv_K):
    import h5py
    import scipy.io

    hand = recording.position
    rig = {"force": recording.force, "time": recording.t}
    scipy.io.savemat(tmp_path / "rig.mat", {"hand": hand, "rig": rig, "phase_unused": 1.0})
    cols = {"t": "rig.time", "x": "hand:0", "y": "hand(:,2)", "fx": "rig.force:0", "fy": "rig.force(:,2)"}
    rec = with_epochs(read_recording(tmp_path / "rig.mat", columns=cols))
    _close(fit_static(rec).K, csv_K, CSV_RTOL)
    with h5py.File(tmp_path / "rig73.mat", "w") as f:
        refs = f.create_group("#refs#")
        _h5_write(f, f, "hand", hand, refs)
        _h5_write(f, f, "rig", rig, refs)
    rec73 = read_recording(tmp_path / "rig73.mat", columns=cols)
    np.testing.assert_array_equal(rec73.force, rec.force)
    with pytest.raises(RecordingError, match=r"no field of rig 'forces' .*its fields are: force, time"):
        read_recording(tmp_path / "rig.mat", columns={**cols, "fx": "rig.forces:0"})
    with pytest.raises(RecordingError, match=r"no variable 'handle' .*the variables are: hand, rig, phase_unused"):
        read_recording(tmp_path / "rig.mat", columns={**cols, "x": "handle:0"})
    with pytest.raises(RecordingError, match=r"'hand' is a \d+x2 matrix; name a column \(hand:0, counting from 0\)"):
        read_recording(tmp_path / "rig.mat", columns={**cols, "x": "hand"})


@pytest.mark.parametrize("suffix", ["c3d", "mat"])
def test_springlike_writes_kinarm_channels_and_reads_them_back(tmp_path, recording, csv_K_cmd, suffix):
    path = write_recording(recording, tmp_path / f"rec.{suffix}")
    rec = read_recording(path)
    assert rec.metadata["truth"] == recording.metadata["truth"]
    assert rec.commanded is not None
    _close(fit_static(rec).K, csv_K_cmd, C3D_RTOL if suffix == "c3d" else CSV_RTOL)
    if suffix == "c3d":
        import ezc3d

        labels = ezc3d.c3d(str(path))["parameters"]["ANALOG"]["LABELS"]["value"]
        assert labels[:4] == ["Right_HandX", "Right_HandY", "Right_FS_ForceX", "Right_FS_ForceY"]
    else:
        import scipy.io

        trial = scipy.io.loadmat(path, simplify_cells=True)["data"]["c3d"]
        assert {"Right_HandX", "Right_FS_ForceY", "ANALOG"} <= set(trial)


def test_damaged_lab_files_are_one_line(tmp_path, recording):
    path = write_recording(recording, tmp_path / "rec.c3d")
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(RecordingError, match="not a readable C3D file") as err:
        read_recording(path)
    assert "\n" not in str(err.value)
    (tmp_path / "bad.mat").write_bytes(b"MATLAB 5.0 MAT-file" + b"\0" * 200)
    with pytest.raises(RecordingError, match="not a readable MATLAB file"):
        read_recording(tmp_path / "bad.mat")
    (tmp_path / "short.mat").write_bytes(b"garbage")  # scipy's MatReadError is no ValueError: was an internal error
    with pytest.raises(RecordingError, match="not a readable MATLAB file"):
        read_recording(tmp_path / "short.mat")
    good = write_recording(recording, tmp_path / "whole.mat").read_bytes()
    (tmp_path / "cut.mat").write_bytes(good[: len(good) // 2])
    with pytest.raises(RecordingError, match="not a readable MATLAB file"):
        read_recording(tmp_path / "cut.mat")
    (tmp_path / "bad.zip").write_bytes(b"PK\3\4 not really")
    with pytest.raises(RecordingError, match="not a readable zip file"):
        read_recording(tmp_path / "bad.zip")


def test_truncated_c3d_keeps_the_frames_before_the_cut(tmp_path, recording):
    """ezc3d shortens a cut file's frame count without a word; the reader says so and keeps what precedes the cut."""
    from protocols import TruncatedFileWarning

    path = write_recording(recording, tmp_path / "rec.c3d")
    whole = read_recording(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.warns(TruncatedFileWarning, match=r"truncated C3D file .*kept its first \d+ of 10100 frames"):
        part = read_recording(path)
    assert 0.4 * whole.t.size < part.t.size < 0.6 * whole.t.size
    np.testing.assert_array_equal(part.force, whole.force[: part.t.size])
    path.write_bytes(data[:1024])  # the parameters, no data
    with pytest.raises(RecordingError, match="ends before its second frame"):
        read_recording(path)


def test_c3d_writer_refuses_more_frames_than_the_header_counts(tmp_path):
    """ezc3d wrote the first 65,535 frames of a 100 s recording and dropped the rest without a word (the C3D
    header's frame count is 16 bits): the writer now refuses, and writes nothing."""
    from protocols import Recording, RecordingError, write_recording

    n = 70_000
    t = np.arange(n) / 1000.0
    rec = Recording(t=t, position=np.column_stack([1e-3 * np.sin(t), 0.45 + 1e-3 * np.cos(t)]),
                    force=np.column_stack([np.sin(3 * t), np.cos(2 * t)]))
    with pytest.raises(RecordingError, match="a C3D file holds at most 65,535 frames"):
        write_recording(rec, tmp_path / "long.c3d")
    assert list(tmp_path.iterdir()) == []
