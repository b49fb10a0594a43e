"""Issue 24, items 2-4: every output is checked before any work, --force replaces regular files only, and an
error always names its file on one line.

Each case: exit status 2, one line on stderr naming what is wrong, and nothing written.
"""

import errno
import os

import pytest

from reports import main

from .test_cli import _one_line_error

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("outputs")


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rec")
    path = folder / "rec.csv"
    assert main(["synth", "-o", str(path), "--seed", "2"]) == 0
    return path


def _listing(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


def test_an_unwritable_report_folder_is_refused_before_the_json_is_written(tmp_path, rec, capsys):
    (tmp_path / "afile").write_text("not a folder")
    before = _listing(tmp_path)
    assert main(["fit", str(rec), "--json", str(tmp_path / "ok.json"), "--report", str(tmp_path / "afile" / "rep")]) == 2
    _one_line_error(capsys, "afile is not a folder")
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("json_name, report", [("rep/report.html", "rep"), ("rep", "rep")])
def test_outputs_that_are_one_path_or_nested_are_refused(tmp_path, rec, capsys, json_name, report):
    assert main(["fit", str(rec), "--json", str(tmp_path / json_name), "--report", str(tmp_path / report)]) == 2
    line = _one_line_error(capsys, "rep")
    assert "given for two outputs" in line or "lies inside the output" in line
    assert _listing(tmp_path) == []


def test_design_refuses_one_path_for_two_outputs(tmp_path, capsys):
    same = tmp_path / "same.png"
    assert main(["design", "--json", str(same), "--plot", str(same)]) == 2
    _one_line_error(capsys, "same.png: given for two outputs")
    assert not same.exists()


def test_a_population_into_a_device_is_refused_before_simulating(capsys):
    assert main(["synth", "population", "-o", "/dev/full", "--n", "2"]) == 2
    _one_line_error(capsys, "/dev/full is not a folder")


@pytest.mark.parametrize("argv", [
    ["fit", "REC", "--json", ""],
    ["report", "REC", "--out", ""],
    ["synth", "-o", ""],
    ["protocol", "ramp-hold", "-o", ""],
    ["design", "--plot", ""],
    ["demo", "--out", ""],
])
def test_empty_paths_are_refused(tmp_path, rec, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    argv = [str(rec) if a == "REC" else a for a in argv]
    assert main(argv) == 2
    _one_line_error(capsys, "expected a path, got an empty string")
    assert _listing(tmp_path) == []


def test_force_replaces_a_regular_file_only(tmp_path, rec, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    assert main(["fit", str(rec), "--json", str(fifo), "--force"]) == 2
    _one_line_error(capsys, "fifo: is not a regular file; --force replaces regular files only")
    assert fifo.is_fifo()
    assert main(["fit", str(rec), "--json", "/dev/null", "--force"]) == 2
    _one_line_error(capsys, "/dev/null: is not a regular file")
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")
    # a regular file, and a symbolic link to one, are replaced
    target = tmp_path / "fit.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert main(["fit", str(rec), "--json", str(target), "--force"]) == 0
    assert main(["fit", str(rec), "--json", str(link), "--force"]) == 0
    capsys.readouterr()
    assert target.read_text().startswith("{") and link.read_text().startswith("{")


def test_force_never_overwrites_an_input(tmp_path, rec, capsys):
    import shutil

    local = tmp_path / "r.csv"
    shutil.copy(rec, local)
    shutil.copy(rec.with_suffix(".json"), tmp_path / "r.json")
    data = local.read_bytes()
    os.link(local, tmp_path / "hard.csv")
    for out, named in (("r.csv", "r.csv"), ("r.json", "r.json"), ("hard.csv", "r.csv")):
        assert main(["fit", str(local), "--json", str(tmp_path / out), "--force"]) == 2
        _one_line_error(capsys, f"is this command's input {local.parent / named}")
    assert local.read_bytes() == data
    # synth: the subject file is an input
    subject = tmp_path / "subject.json"
    subject.write_text('{"type": "linear", "K": [[300, 0], [0, 200]]}')
    assert main(["synth", "--subject", str(subject), "-o", str(tmp_path / "subject.csv"), "--force"]) == 2
    _one_line_error(capsys, "subject.json: is this command's input")
    assert subject.read_text().startswith('{"type"')


def test_a_full_disk_names_the_file(tmp_path, rec, capsys, monkeypatch):
    import pathlib

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    out = tmp_path / "fit.json"
    assert main(["fit", str(rec), "--json", str(out)]) == 2
    _one_line_error(capsys, f"{out}: cannot be written (No space left on device)")
    assert _listing(tmp_path) == []  # the temporary file is gone too


def test_a_file_name_with_a_newline_is_one_quoted_line(tmp_path, capsys):
    odd = tmp_path / "two\nlines.csv"
    odd.write_text("t,x\n0,1\n")
    assert main(["fit", str(odd)]) == 2
    line = _one_line_error(capsys, "two\\nlines.csv")
    assert line.startswith("springlike: error: ")
