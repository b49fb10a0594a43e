"""Issue 25, items 2, 3 and 8: files as real labs have them.

- A Dexterit-E exam is read by its structure: the trials of raw/ in order, not raw/common.c3d (whose link
  lengths stand for the trials'), not analysis/analysis.c3d, exam_info_*.txt or images; its trial files
  store ANALOG:OFFSET as floats, which ezc3d refuses ("OFFSET parameter is not an INT").
- Vicon labels hold colons (Subject:Marker): ``--columns x=Subject:Marker:x``.
- The KINARM reader builds on the C3D reader, never the other way.

No real Dexterit-E exam could be fetched into this project (the public exams found are in a repository the
search tool has no snapshot of), so the exam is built here with ezc3d and then given Dexterit-E's float
ANALOG:OFFSET at the byte level: the exact refusal a real exam met is reproduced before it is read.
"""

import ast
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ident import fit_static
from protocols import RecordingError, read_recording
from protocols.formats.c3d_params import parameter_records, retype

from .test_lab_formats import _close, _kinarm_c3d

C3D_RTOL = 1e-4


def _dexterit_trial(path, rec, **kwargs):
    """A KINARM trial as Dexterit-E writes it: ANALOG:OFFSET stored as floats, no link lengths (common has them)."""
    import ezc3d

    _kinarm_c3d(path, rec, **kwargs)
    c = ezc3d.c3d(str(path))
    del c["parameters"]["RIGHT_KINARM"]
    c.write(str(path))
    path.write_bytes(retype(path.read_bytes(), "ANALOG", "OFFSET", 4, str(path)))
    return path


def _common(path):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [1000.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ()
    c["data"]["points"] = np.zeros((4, 0, 1))
    c.add_parameter("RIGHT_KINARM", "L1_L", [0.31])
    c.add_parameter("RIGHT_KINARM", "L2_L", [0.36])
    c.write(str(path))
    return path


def test_a_float_offset_is_what_ezc3d_refuses_and_what_is_read(tmp_path, recording, csv_K):
    import ezc3d

    path = _dexterit_trial(tmp_path / "01_01_01.c3d", recording)
    offset = [r for r in parameter_records(path.read_bytes(), "t")[2] if r.group == "ANALOG" and r.name == "OFFSET"]
    assert offset[0].dtype == 4  # stored as float
    with pytest.raises((RuntimeError, ValueError), match="OFFSET parameter is not an INT"):
        ezc3d.c3d(str(path))
    before = path.read_bytes()
    rec = read_recording(path)
    assert path.read_bytes() == before  # repaired in a copy, never in the user's file
    assert rec.metadata["c3d_repaired"] == ["01_01_01: ANALOG:OFFSET stored as float, read as int16"]
    _close(fit_static(rec).K, csv_K, C3D_RTOL)


def test_retype_round_trips_to_the_same_bytes(tmp_path, recording):
    path = _kinarm_c3d(tmp_path / "t.c3d", recording)
    data = path.read_bytes()
    grown = retype(data, "ANALOG", "OFFSET", 4, "t")  # int16 -> float: the section grows by a block
    assert len(grown) == len(data) + 512 or len(grown) == len(data)
    assert retype(grown, "ANALOG", "OFFSET", 2, "t") == data


@pytest.fixture
def exam(tmp_path, recording):
    """A Dexterit-E exam zip: two raw/ trials (halves of the recording, listed out of order), common.c3d,
    analysis/analysis.c3d (not a trial), exam_info_5.txt and a screenshot."""
    from protocols import Recording

    cut = int(np.searchsorted(recording.t, recording.epochs[len(recording.epochs) // 2].onset - 0.3))
    halves = [slice(0, cut), slice(cut, None)]
    trials = []
    for k, sl in enumerate(halves):
        part = Recording(t=recording.t[sl] - recording.t[sl][0], position=recording.position[sl],
                         force=recording.force[sl])
        trials.append(_dexterit_trial(tmp_path / f"t{k}.c3d", part))
    _common(tmp_path / "common.c3d")
    zpath = tmp_path / "978270250_2026-11-24_17-33-21.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        zf.write(trials[1], "978270250/raw/01_02_01.c3d")
        zf.write(trials[0], "978270250/raw/01_01_01.c3d")
        zf.write(tmp_path / "common.c3d", "978270250/raw/common.c3d")
        zf.writestr("978270250/analysis/analysis.c3d", b"not a trial file at all")
        zf.writestr("978270250/exam_info_5.txt", "exam_name=stiffness\n")
        zf.writestr("978270250/analysis/screenshot.png", b"\x89PNG")
    return zpath


def test_a_dexterit_exam_is_read_by_its_structure(exam, recording, csv_K):
    rec = read_recording(exam)
    assert [t["name"] for t in rec.metadata["trials"]] == ["01_01_01", "01_02_01"]
    assert rec.metadata["link_lengths_m"] == pytest.approx([0.31, 0.36])  # from common.c3d
    assert len(rec.metadata["c3d_repaired"]) == 2
    assert len(rec.epochs) == len(recording.epochs)
    _close(fit_static(rec).K, csv_K, 0.02)  # two detected baselines instead of one: a slightly other fit


def test_an_exam_without_force_sensor_channels_is_one_clear_line(tmp_path, recording):
    import ezc3d

    path = _kinarm_c3d(tmp_path / "t.c3d", recording)
    c = ezc3d.c3d(str(path))
    labels = [s.rstrip("_") for s in c["parameters"]["ANALOG"]["LABELS"]["value"]]
    keep = [i for i, s in enumerate(labels) if "_FS_" not in s]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(labels[i] for i in keep)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = ["m"] * len(keep)
    c["data"]["analogs"] = np.asarray(c["data"]["analogs"])[:, keep, :]
    c.write(str(path))
    zpath = tmp_path / "exam.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        zf.write(path, "raw/01_01_01.c3d")
    with pytest.raises(RecordingError, match=r"no Right_FS_ForceX, Right_FS_ForceY \(KINARM's right arm\), the force "
                                             r"sensor's: without them no stiffness can be fitted"):
        read_recording(zpath)


def test_an_exam_of_binary_trial_data_is_named(tmp_path):
    zpath = tmp_path / "exam.zip"
    with zipfile.ZipFile(zpath, "w") as zf:
        zf.writestr("raw/01_01_01/hand.position", b"\x00" * 16)
        zf.writestr("exam_info_5.txt", "x")
    with pytest.raises(RecordingError, match="newer Dexterit-E exam of binary trial data: export the exam as C3D"):
        read_recording(zpath)


def test_vicon_labels_with_colons(tmp_path, recording, csv_K):
    """Vicon Nexus labels markers Subject:Marker (ezc3d's own Vicon.c3d: 'boite:gauche_ext'); the
    coordinate is what follows the last colon."""
    import ezc3d

    path = _kinarm_c3d(tmp_path / "v.c3d", recording, marker_mm=True)
    c = ezc3d.c3d(str(path))
    c["parameters"]["POINT"]["LABELS"]["value"] = ("boite:gauche_ext",)
    c.write(str(path))
    cols = {"x": "boite:gauche_ext:x", "y": "boite:gauche_ext:y", "fx": "Right_FS_ForceX", "fy": "Right_FS_ForceY"}
    from protocols import with_epochs

    rec = with_epochs(read_recording(path, columns=cols))
    _close(fit_static(rec).K, csv_K, 0.02)
    with pytest.raises(RecordingError, match=r"no marker 'boite:gauche_int'; the markers are: boite:gauche_ext"):
        read_recording(path, columns={**cols, "x": "boite:gauche_int:x"})


def test_the_kinarm_reader_builds_on_the_c3d_reader_and_not_the_other_way():
    """No import of kinarm in c3d (there was a circle: each imported the other inside functions)."""
    root = Path(__file__).resolve().parents[2] / "protocols" / "formats"
    tree = ast.parse((root / "c3d.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not {m for m in imported if "kinarm" in m}, imported
