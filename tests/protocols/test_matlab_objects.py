"""Issue 25, item 4: MATLAB objects and arrays without time.

REKLAB's nldat objects (classdef objects in a v5 file's MCOS subsystem) and MATLAB tables came back as
"None" through scipy.io. They are written here with mat-io, as REKLAB's files are laid out (chanNames,
chanUnits, domainIncr, domainStart, dataSet, ...), in v5 and v7.3, and read as recordings; plain arrays
without a time vector take --rate.
"""

import numpy as np
import pandas as pd
import pytest

from ident import fit_static
from protocols import RecordingError, read_recording, with_epochs, write_csv
from reports import main

from .test_lab_formats import _close
from tests.reports.test_cli import _one_line_error

#: A time base of 2.0 + 0.001 i, not i / 1000: a detected window's edge may move by one sample.
C3D_LIKE = 1e-4


def _nldat(data: np.ndarray, names: list[str], incr: float, start: float = 0.0):
    """An nldat object as REKLAB's NLID toolbox saves it (property names and shapes of its classdef)."""
    from matio.utils.matclass import MatlabOpaque

    cell = lambda items: np.array([[np.array([s]) for s in items]], dtype=object)  # noqa: E731
    props = {"chanNames": cell(names), "chanUnits": cell(["Default Units"]), "domainIncr": np.array([[incr]]),
             "domainName": np.array(["Time (s)"]), "domainStart": np.array([[start]]),
             "domainValues": np.array([[np.nan]]), "dataSet": np.asarray(data, float),
             "dataSize": np.array([list(np.shape(data))], float), "comment": np.array(["cat4"]),
             "version": np.array(["2.01"])}
    return MatlabOpaque(props, "nldat")


@pytest.mark.parametrize("version", ["v7", "v7.3"])
def test_an_nldat_object_is_a_recording_with_its_own_sampling(tmp_path, recording, csv_K, version):
    import matio
    import scipy.io

    data = np.column_stack([recording.position, recording.force])
    path = tmp_path / "rec.mat"
    matio.save_to_mat(str(path), {"z_pf2": _nldat(data, ["px", "py", "tqx", "tqy"], 0.001, 2.0), "other": 3.0},
                      version=version)
    if version == "v7":  # what scipy.io makes of it: the objects are one opaque 'None'
        assert "None" in scipy.io.loadmat(str(path))
    cols = {"x": "z_pf2:px", "y": "z_pf2:py", "fx": "z_pf2:tqx", "fy": "z_pf2(:,4)"}
    rec = with_epochs(read_recording(path, columns=cols))
    np.testing.assert_allclose(rec.t, 2.0 + 0.001 * np.arange(recording.n_samples), atol=1e-12)
    assert rec.metadata["time_from"].startswith("nldat z_pf2 (domainStart 2 s, domainIncr 0.001 s)")
    np.testing.assert_array_equal(rec.force, recording.force)
    np.testing.assert_array_equal(rec.position, recording.position)
    _close(fit_static(rec).K, csv_K, C3D_LIKE)  # epochs detected on a time base shifted by 2 s
    with pytest.raises(RecordingError, match=r"'z_pf2' has no channel 'tq9' .*its channels are: px, py, tqx, tqy"):
        read_recording(path, columns={**cols, "fx": "z_pf2:tq9"})
    with pytest.raises(RecordingError, match="nldat 'z_pf2' carries its own"):
        read_recording(path, columns=cols, rate=1000.0)


def test_a_table_and_a_plain_array_without_time(tmp_path, recording, csv_K, capsys):
    import matio

    frame = pd.DataFrame({"x": recording.position[:, 0], "y": recording.position[:, 1],
                          "fx": recording.force[:, 0], "fy": recording.force[:, 1]})
    matio.save_to_mat(str(tmp_path / "tbl.mat"), {"trial": frame, "z": frame.to_numpy()}, version="v7")
    by_name = {"x": "trial:x", "y": "trial.y", "fx": "trial:fx", "fy": "trial:fy"}
    with pytest.raises(RecordingError, match=r"no time variable 't'; map one .* or give the sampling rate .*--rate HZ"):
        read_recording(tmp_path / "tbl.mat", columns=by_name)
    rec = with_epochs(read_recording(tmp_path / "tbl.mat", columns=by_name, rate=1000.0))
    _close(fit_static(rec).K, csv_K, 1e-8)
    # the issue's own form: numpy's 0-based columns of a plain array, and --rate
    out = tmp_path / "fit.json"
    assert main(["fit", str(tmp_path / "tbl.mat"), "--columns", "x=z:0,y=z:1,fx=z:2,fy=z:3", "--rate", "1000",
                 "--json", str(out)]) == 0
    import json

    _close(json.loads(out.read_text())["K"], csv_K, 1e-8)
    capsys.readouterr()
    bare = write_csv(recording, tmp_path / "r.csv")
    assert main(["fit", str(bare), "--rate", "1000"]) == 2
    _one_line_error(capsys, "option(s) rate do not apply to .csv files")


def test_rate_is_refused_when_the_file_has_time(tmp_path, recording):
    import scipy.io

    scipy.io.savemat(tmp_path / "rig.mat", {"t": recording.t, "x": recording.position[:, 0], "y": recording.position[:, 1],
                                            "fx": recording.force[:, 0], "fy": recording.force[:, 1]})
    with pytest.raises(RecordingError, match=r"--rate and --start-time are for arrays without a time vector; this "
                                             r"mapping takes time from 't'"):
        read_recording(tmp_path / "rig.mat", rate=1000.0)


def test_the_real_reklab_file_when_it_is_present():
    """REKLAB's experimental_data.mat (reklab/reklab_public, stiffnessID/; GPL v2, so not shipped here): its
    five nldat objects, 60 s at 1 kHz, channels pos1 (rad) and tq1 (N m)."""
    import os
    from pathlib import Path

    from protocols.formats.matlab import load_mat, resolve

    path = Path(os.environ.get("SPRINGLIKE_REKLAB", "/work/realdata/reklab")) / "experimental_data.mat"
    if not path.is_file():
        pytest.skip(f"{path} is absent: REKLAB's data are GPL v2 and not shipped; set SPRINGLIKE_REKLAB to its folder")
    tree = load_mat(path)
    assert sorted(tree) == ["z_df", "z_df2", "z_df3", "z_pf", "z_pf2"]
    angle = resolve(tree, "z_pf2:pos1", str(path))
    torque = resolve(tree, "z_pf2:tq1", str(path))
    assert angle.shape == torque.shape == (60000,)
    assert 0.0 < angle.mean() < 0.2 and -30 < torque.min() < torque.max() < 15
