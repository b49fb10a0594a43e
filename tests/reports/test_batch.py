import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from protocols import ramp_and_hold, write_recording
from reports import main
from reports.batch import COLUMNS, holm, run_batch
from synthetic import LinearSubject

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("batch")

SCHED = ramp_and_hold(repetitions=2, seed=1)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recs")
    paths = []
    for i in range(4):
        K = np.array([[300.0, 0.0], [0.0, 200.0]]) + (np.array([[0, 20.0], [-20.0, 0]]) if i == 3 else 0)
        rec = LinearSubject(K=K, name=f"S{i}" if i else "<script>alert('x')</script>").simulate(SCHED, seed=i)
        paths.append(write_recording(rec, folder / f"r{i}.csv"))
    bad = folder / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    return paths + [bad]


def test_holm_adjustment():
    assert holm([0.01, 0.04, 0.03, None]) == pytest.approx([0.03, 0.06, 0.06, None], abs=1e-12)
    assert holm([0.5, 0.9]) == [1.0, 1.0]


def test_batch_table_and_page(tmp_path, recordings):
    out = tmp_path / "batch"
    res = run_batch(recordings, out, workers=1)
    table = pd.read_csv(out / "results.csv")
    assert list(table.columns) == COLUMNS
    assert len(table) == 5 and res.n_failed == 1
    assert table["error"].notna().sum() == 1 and "broken.mcap" in table.loc[table["error"].notna(), "file"].item()
    # the error names the file once: in the file column, not again in the message
    assert "broken.mcap" not in table.loc[table["error"].notna(), "error"].item()
    from protocols import SPRINGLIKE_VERSION

    assert set(table["springlike_version"]) == {SPRINGLIKE_VERSION}
    assert table.loc[3, "flag"] and not table.loc[1, "flag"]
    pq = pd.read_parquet(out / "results.parquet")
    assert list(pq.columns) == COLUMNS and len(pq) == 5
    html = (out / "report.html").read_text()
    assert "<script>alert('x')</script>" not in html
    assert "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;" in html
    assert "1</b> flagged" in html and "4 of 5 recordings fitted" in html


def test_holm_flag_and_options(tmp_path, recordings):
    res = run_batch(recordings[:4], tmp_path / "h", workers=1, use_holm=True, alpha=0.01, min_ratio=0.2)
    rows = res.rows
    assert all(r["curl_p_holm"] >= r["curl_p"] for r in rows)
    assert not rows[3]["flag"]  # ratio 0.08 < min_ratio 0.2
    assert "&lt; 0.01" in (tmp_path / "h" / "report.html").read_text()


def test_interrupted_batch_resumes_without_refitting(tmp_path, recordings, monkeypatch):
    out = tmp_path / "r"
    run_batch(recordings[:2], out, workers=1)
    lines = (out / "progress.jsonl").read_text().splitlines()
    (out / "progress.jsonl").write_text("\n".join(lines[:1]) + "\n" + lines[1][:20])  # killed mid-write
    import reports.batch as batch

    fitted = []
    real = batch.fit_one
    monkeypatch.setattr(batch, "fit_one", lambda p, **k: fitted.append(p) or real(p, **k))
    with pytest.raises(Exception, match="--resume"):
        run_batch(recordings[:3], out, workers=1)
    res = run_batch(recordings[:3], out, workers=1, resume=True)
    assert fitted == [str(recordings[1]), str(recordings[2])]
    assert len(res.rows) == 3 and len(pd.read_csv(out / "results.csv")) == 3


def test_process_pool(tmp_path, recordings):
    res = run_batch(recordings, tmp_path / "pool", workers=2)
    serial = run_batch(recordings, tmp_path / "serial", workers=1)
    for a, b in zip(res.rows, serial.rows):
        assert a["file"] == b["file"] and a["Kxx"] == b["Kxx"] and a["error"] == b["error"]


def test_report_command(tmp_path, recordings, capsys):
    out = tmp_path / "cli"
    assert main(["report", *map(str, recordings), "--out", str(out), "--workers", "1", "--holm"]) == 2
    captured = capsys.readouterr()
    assert "4 of 5 recordings fitted" in captured.out and "broken.mcap" in captured.err
    assert main(["report", *map(str, recordings[:4]), "--out", str(tmp_path / "ok"), "--workers", "1"]) == 0


def test_fit_report_page(tmp_path, recordings, capsys):
    assert main(["fit", str(recordings[0]), "--report", str(tmp_path / "one")]) == 0
    html = (tmp_path / "one" / "report.html").read_text()
    assert html.count("<img") >= 6 and "&lt;script&gt;" in html and "<script>alert" not in html


def test_dask_cluster_on_loopback(tmp_path, recordings):
    """The cluster's rows equal the local ones, the warnings column included (issue 24: a damaged sample's
    warning is kept on Dask too)."""
    from protocols import read_recording

    from .test_batch_warnings import _spiked

    distributed = pytest.importorskip("dask.distributed")
    damaged = write_recording(_spiked(read_recording(recordings[1])), tmp_path / "damaged.csv")
    paths = recordings + [damaged]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", processes=True,
                                  dashboard_address=None) as cluster:
        res = run_batch(paths, tmp_path / "dask", scheduler=cluster.scheduler_address)
    local = run_batch(paths, tmp_path / "local", workers=1)
    assert [r["Kxx"] for r in res.rows] == [r["Kxx"] for r in local.rows]
    assert [r["warnings"] for r in res.rows] == [r["warnings"] for r in local.rows]
    assert "isolated spike" in res.rows[-1]["warnings"] and res.n_warned >= 1
    assert res.n_failed == 1


def test_an_unreachable_scheduler_is_refused_before_anything_is_made(tmp_path, recordings, capsys, monkeypatch):
    """Issue 24: `--scheduler tcp://127.0.0.1:1` (nobody listening) left progress.jsonl behind, so the next
    run was refused as 'holds an earlier batch'. (The wait for an answer is 0.5 s here, not the command's 5 s:
    what is checked does not depend on it.)"""
    pytest.importorskip("dask.distributed")
    import reports.batch as batch

    monkeypatch.setattr(batch._connect, "__defaults__", (0.5,))
    out = tmp_path / "never"
    assert main(["report", str(recordings[0]), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:1: no Dask scheduler answered within 0.5 s" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def test_report_renders_in_headless_chromium(tmp_path, recordings):
    browser = _chromium()
    if browser is None:
        pytest.skip("headless Chromium is not installed (.ci/run installs Debian's chromium when it can)")
    out = tmp_path / "view"
    run_batch(recordings, out, workers=1)
    profile = tempfile.mkdtemp()
    dom = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                          "--disable-background-networking", "--disable-component-update", "--disable-sync",
                          f"--user-data-dir={profile}", "--virtual-time-budget=3000", "--dump-dom",
                          (out / "report.html").resolve().as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    assert dom.count("<tr class") == 5  # one rendered row per recording
    n_img = (out / "report.html").read_text().count("<img")
    assert f'data-figures="{n_img}/{n_img}"' in dom  # every embedded figure decoded
    assert "<script>alert" not in dom


def _fit_or_die(path, **kwargs):
    """A worker function that kills its own process on one recording (as a crash in a C extension would)."""
    import os

    if str(path).endswith("r2.csv"):
        os._exit(3)
    from reports.batch import fit_one

    return fit_one(path, thumbnail=False, **kwargs)


def test_a_dead_worker_costs_only_its_recording(tmp_path, recordings):
    """One dead worker used to end the whole batch (BrokenProcessPool, no results.csv)."""
    from reports.batch import _pool_rows

    args = dict(method="static", options={}, alpha=0.05, min_ratio=0.05)
    rows = list(_pool_rows([str(p) for p in recordings], args, 2, fit=_fit_or_die))
    assert sorted(r["file"] for r in rows) == sorted(str(p) for p in recordings)
    died = [r for r in rows if r["error"] == "the worker process died while fitting this recording"]
    assert [Path(r["file"]).name for r in died] == ["r2.csv"]
    assert sum(1 for r in rows if r["error"] is None) == len(recordings) - 2  # r2 and the broken file


def _sleepy(path, **kwargs):
    import time

    time.sleep(60)


def _state(pid):
    """(parent pid, state letter) of a process from /proc, or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), fields[0]


def _children(pid):
    return [int(e) for e in os.listdir("/proc") if e.isdigit() and (_state(e) or (None,))[0] == pid]


def _alive(pid):
    st = _state(pid)
    return st is not None and st[1] != "Z"


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the worker processes")
def test_workers_die_with_a_killed_batch(tmp_path):
    """SIGKILL of the batch used to leave its workers running for over 13 minutes."""
    import signal
    import sys
    import time

    code = ("from reports.batch import _pool_rows; from tests.reports.test_batch import _sleepy; "
            "list(_pool_rows(['a', 'b', 'c'], dict(method='static'), 2, fit=_sleepy))")
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(_children(proc.pid)) < 3:  # two workers and the resource tracker
            time.sleep(0.2)
        kids = _children(proc.pid)
        assert len(kids) >= 2, kids
        time.sleep(3.0)  # let the workers finish starting up
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.2)
        assert not [k for k in kids if _alive(k)]
    finally:
        if proc.poll() is None:
            proc.kill()


def test_report_takes_reader_options(tmp_path, recordings, capsys):
    """`report` reads every recording with the reader options, as `fit` does: two files in mm with --units."""
    from protocols import read_recording

    mm = []
    for k, path in enumerate(recordings[:2]):
        frame = pd.read_csv(path)
        frame[["x", "y"]] *= 1e3
        frame.to_csv(tmp_path / f"mm{k}.csv", index=False, float_format="%.12g")
        mm.append(str(tmp_path / f"mm{k}.csv"))
    assert main(["report", *mm, "--out", str(tmp_path / "a"), "--workers", "1"]) == 2  # read as m: implausible
    capsys.readouterr()
    assert main(["report", *mm, "--out", str(tmp_path / "b"), "--workers", "1", "--units", "position=mm"]) == 0
    table = pd.read_csv(tmp_path / "b" / "results.csv")
    from ident import fit_static

    want = [fit_static(read_recording(p)).K[0, 0] for p in recordings[:2]]
    np.testing.assert_allclose(table["Kxx"], want, rtol=1e-6)
    assert main(["report", *mm, "--out", str(tmp_path / "c"), "--units", "position=parsec"]) == 2
    assert "unknown position unit 'parsec'" in capsys.readouterr().err
    assert not (tmp_path / "c" / "results.csv").exists()


@pytest.mark.parametrize("method", ["frf", "irf", "cascade"])
def test_report_runs_the_nonparametric_and_cascade_methods(tmp_path, method):
    """`report --method frf|irf|cascade`: one row per stochastic recording, equal to the single fit."""
    from ident import fit_cascade, fit_frf, fit_irf
    from tests.ident.cascade_cases import cascade_recording

    paths = [write_recording(cascade_recording(s, duration=20.0), tmp_path / f"st{s}.csv") for s in (0, 1)]
    assert main(["report", *map(str, paths), "--out", str(tmp_path / "out"), "--method", method, "--workers", "1"]) == 0
    table = pd.read_csv(tmp_path / "out" / "results.csv")
    assert list(table["method"]) == [method, method] and table["error"].isna().all()
    from protocols import read_recording

    single = {"frf": fit_frf, "irf": fit_irf, "cascade": fit_cascade}[method](read_recording(paths[0]))
    assert table["Kxx"][0] == pytest.approx(single.K[0, 0], rel=1e-9)
    if method in ("frf", "irf"):  # issue 12: the rows carry B, M and (frf) the mean coherence in the band
        assert table["Mxx"][0] == pytest.approx(single.M[0, 0], rel=1e-9)
        assert table["Byx"][0] == pytest.approx(single.B[1, 0], rel=1e-9)
    if method == "frf":
        band = (single.frequencies_hz >= single.band_hz[0]) & (single.frequencies_hz <= single.band_hz[1])
        assert table["mean_coherence"][0] == pytest.approx(single.coherence[band].mean(), rel=1e-9)
    else:
        assert table["mean_coherence"].isna().all()
