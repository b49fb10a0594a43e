"""Issue 29, item 2: `springlike report` writes a page per recording (its figure, its estimates with standard
errors, its flags and warnings, or its error), linked from the overview's table, and the table fits a
1280 px window with columns that can be hidden. Checked against results.csv, and against a fit of each
recording made here."""

import dataclasses
import re
import shutil
import subprocess
import tempfile
import warnings as warnings_module
from html import unescape
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ident import fit_static
from protocols import ramp_and_hold, read_recording, write_recording
from reports import main
from reports.batch import COLUMNS, WARNING_SEPARATOR, recording_pages
from synthetic import LinearSubject
from tests.reports.test_batch_warnings import _spiked

pytestmark = pytest.mark.xdist_group("study_pages")

SCHED = ramp_and_hold(repetitions=2, seed=1)
NASTY = "<b>S1</b> & co"  # untrusted metadata: text on every page


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Four plane recordings (two subjects, two conditions; one with a curl, one with a damaged force sample,
    so it warns), a 3-D one, a joint's, and a corrupt file."""
    folder = tmp_path_factory.mktemp("pages")
    paths = []
    for i in range(4):
        K = np.array([[300.0, -10.0], [10.0, 200.0]]) + (np.array([[0, -25.0], [25.0, 0]]) if i == 1 else 0)
        rec = LinearSubject(K=K, name=NASTY if i % 2 else "S0").simulate(SCHED, seed=i)
        rec = dataclasses.replace(rec, metadata={**rec.metadata, "condition": "pre" if i < 2 else "post"})
        paths.append(write_recording(_spiked(rec) if i == 2 else rec, folder / f"rec {i}.csv"))
    space = LinearSubject(K=[[400.0, 30.0, -20.0], [40.0, 300.0, 25.0], [-20.0, 5.0, 250.0]], name="S0").simulate(
        ramp_and_hold(repetitions=1, seed=1, dof=3), seed=7)
    paths.append(write_recording(space, folder / "space.csv"))
    joint = LinearSubject(K=[[40.0]], coordinates="joint", name="S0").simulate(
        ramp_and_hold(amplitude=0.05, repetitions=2, seed=1, dof=1), seed=8)
    paths.append(write_recording(joint, folder / "ankle.csv"))
    bad = folder / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    paths.append(bad)
    out = folder / "study"
    code = main(["report", *map(str, paths), "--out", str(out), "--workers", "1"])
    return {"paths": [str(p) for p in paths], "out": out, "code": code}


class _Page(HTMLParser):
    """What a recording's page says: its estimates (entry -> (estimate, std err) as the exact data-v), its
    flags (name -> (text, data-v)), its warnings, its error, its figures."""

    def __init__(self, text: str):
        super().__init__()
        self.estimates, self.flags, self.warnings, self.error, self.images = {}, {}, [], None, []
        self._entry, self._cells, self._flag, self._in_li, self._in_error, self._in_warnings = None, [], None, False, False, False
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and "data-entry" in a:
            self._entry, self._cells = a["data-entry"], []
        elif tag == "td" and self._entry is not None and "data-v" in a:
            self._cells.append(a["data-v"])
        elif tag == "td" and "data-name" in a:
            self._flag = (a["data-name"], a.get("data-v"))
        elif tag == "ul" and a.get("id") == "warnings":
            self._in_warnings = True
        elif tag == "li" and self._in_warnings:
            self._in_li = True
            self.warnings.append("")
        elif tag == "p" and a.get("id") == "error":
            self._in_error, self.error = True, ""
        elif tag == "img":
            self.images.append(a)

    def handle_endtag(self, tag):
        if tag == "tr" and self._entry is not None:
            self.estimates[self._entry] = tuple(self._cells)
            self._entry = None
        elif tag == "li":
            self._in_li = False
        elif tag == "ul":
            self._in_warnings = False
        elif tag == "p":
            self._in_error = False

    def handle_data(self, data):
        if self._flag is not None:
            self.flags[self._flag[0]] = (data, self._flag[1])
            self._flag = None
        if self._in_li:
            self.warnings[-1] += data
        if self._in_error:
            self.error += data


def _number(v) -> float | None:
    return None if v in (None, "") or (isinstance(v, float) and np.isnan(v)) else float(v)


def test_every_recording_has_its_page_with_its_estimates_flags_and_warnings(study):
    out = study["out"]
    assert study["code"] == 2  # the corrupt file
    results = pd.read_csv(out / "results.csv", keep_default_na=False, na_values=[""])
    overview = (out / "report.html").read_text()
    pages = recording_pages(study["paths"])
    assert pages[0] == "recordings/001-rec_0.html" and len(set(pages)) == len(pages) == len(results)
    assert sorted(p.name for p in (out / "recordings").iterdir()) == sorted(Path(p).name for p in pages)
    k_columns = [c for c in COLUMNS if re.fullmatch(r"K[xyz]{2}", c)]
    n_warned = 0
    for (_, row), path, page in zip(results.iterrows(), study["paths"], pages):
        assert row["file"] == path
        assert f'href="{page}"' in overview  # the overview's file name opens the page
        text = (out / page).read_text()
        parsed = _Page(text)
        assert '<a href="../report.html">' in text
        warnings = [w for w in (row["warnings"] if isinstance(row["warnings"], str) else "").split(WARNING_SEPARATOR) if w]
        assert [unescape(w) for w in parsed.warnings] == warnings, page
        n_warned += bool(warnings)
        if isinstance(row["error"], str):
            assert parsed.error is not None and row["error"] in parsed.error and not parsed.estimates
            assert parsed.flags["flag"][0] == "not fitted"
            continue
        assert parsed.error is None
        # every K entry of the row, to the last bit, and nothing else
        entries = {c: row[c] for c in k_columns if _number(row[c]) is not None}
        assert set(parsed.estimates) >= set(entries), page
        assert {c: float(parsed.estimates[c][0]) for c in entries} == {c: float(v) for c, v in entries.items()}
        # the standard errors are the fit's own (a fit of the file made here)
        with warnings_module.catch_warnings():
            warnings_module.simplefilter("ignore")  # the damaged recording's spike: in its row, on its page
            se = np.asarray(fit_static(read_recording(path)).to_dict()["K_se"], dtype=float)
        dof = int(row["dof"])
        got = np.array([[float(parsed.estimates[f"K{'xyz'[i]}{'xyz'[j]}"][1]) for j in range(dof)] for i in range(dof)])
        np.testing.assert_allclose(got, se, rtol=1e-12)
        assert parsed.flags["flag"][0] == ("FLAGGED" if row["flag"] else "not flagged")
        for key in ("curl", "curl_p", "curl_p_holm", "antisym_ratio"):
            if _number(row[key]) is None:
                assert key not in parsed.flags
            else:
                assert float(parsed.flags[key][1]) == float(row[key]), (page, key)
        assert len(parsed.images) == 1 and parsed.images[0]["src"].startswith("data:image/png;base64,")
    assert n_warned >= 1 and results["flag"].sum() >= 1  # the batch has what the pages must show
    captions = {Path(p).stem: _Page((out / p).read_text()).images for p in pages[:-1]}
    assert "ellipsoid" in captions["005-space"][0]["alt"] and "torque-angle" in captions["006-ankle"][0]["alt"]
    assert "ellipse" in captions["001-rec_0"][0]["alt"]


def test_untrusted_metadata_is_text_on_the_pages(study):
    out = study["out"]
    page = (out / recording_pages(study["paths"])[1]).read_text()
    assert "&lt;b&gt;S1&lt;/b&gt; &amp; co" in page and NASTY not in page
    assert NASTY not in (out / "report.html").read_text()


def test_the_table_has_a_hide_columns_control(study):
    html = (study["out"] / "report.html").read_text()
    table = html[html.index('<table id="results">'):html.index("</table>", html.index('<table id="results">'))]
    control = html[html.index('<details class="columns" id="column-control">'):html.index("</details>")]
    heads = re.findall(r"<th onclick=\"sortTable\((\d+)\)\"( class=\"hid\")?>(.*?)</th>", table)
    boxes = re.findall(r'<input type="checkbox" data-col="(\d+)" onchange="showColumn\(this\)"( checked)?> ([\w_]+)', control)
    assert [int(i) for i, _, _ in heads] == list(range(len(COLUMNS) + 1))  # every column and the figure
    assert [int(i) for i, _, _ in boxes] == list(range(len(COLUMNS) + 1))
    names = [name for _, _, name in boxes]
    assert names == COLUMNS + ["figure"]
    assert [h.replace("_<wbr>", "_") for _, _, h in heads] == names
    hidden = {name for (_, checked, name), (_, cls, _) in zip(boxes, heads) if not checked}
    assert hidden == {name for (_, _, name), (_, cls, _) in zip(boxes, heads) if cls}  # box and header agree
    assert {"options", "springlike_version", "curl_p_holm", "Bxx", "Mxx"} <= hidden  # secondary, or empty
    assert not {"file", "Kxx", "Kyy", "curl", "curl_p", "flag", "warnings", "error", "subject", "condition"} & hidden
    for row in re.findall(r'<tr class="[^"]*">(.*?)</tr>', table, flags=re.S):
        cells = re.findall(r'<td class="([^"]*)"', row)
        assert len(cells) == len(names)
        assert {n for n, css in zip(names, cells) if "hid" in css.split()} == hidden
    assert "function showColumn(box)" in html


def _chromium() -> str | None:
    return next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)


_PROBE = """<script>window.addEventListener("load", function () {
  var box = document.getElementById("results").parentNode, b = document.body;
  b.setAttribute("data-fit", box.scrollWidth + "/" + box.clientWidth + "/" + document.documentElement.scrollWidth);
  var boxes = document.querySelectorAll("#column-control input"), kxx = null, options = null;
  for (var i = 0; i < boxes.length; i++) { var n = boxes[i].parentNode.textContent.trim();
    if (n === "Kxx") kxx = boxes[i]; if (n === "options") options = boxes[i]; }
  var col = +kxx.getAttribute("data-col"), first = document.getElementById("results").tBodies[0].rows[0];
  var before = first.cells[col].offsetWidth > 0;
  kxx.checked = false; kxx.dispatchEvent(new Event("change"));
  options.checked = true; options.dispatchEvent(new Event("change"));
  var ocol = +options.getAttribute("data-col");
  b.setAttribute("data-toggle", before + "/" + (first.cells[col].offsetWidth > 0) + "/" + (first.cells[ocol].offsetWidth > 0));
});</script></body>"""


def _dom(browser: str, page: Path) -> str:
    return subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                           "--disable-background-networking", "--disable-component-update", "--disable-sync",
                           f"--user-data-dir={tempfile.mkdtemp()}", "--window-size=1280,900",
                           "--virtual-time-budget=3000", "--dump-dom", page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=120).stdout


def test_in_a_1280_px_browser_the_table_fits_and_columns_hide(study, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("headless Chromium is not installed (.ci/run installs Debian's chromium when it can)")
    out = study["out"]
    probe = out / "probe.html"  # the report with a script that measures it and clicks two check boxes
    probe.write_text((out / "report.html").read_text().replace("</body>", _PROBE))
    dom = _dom(browser, probe)
    probe.unlink()
    scroll, client, page = map(float, re.search(r'data-fit="([^"]+)"', dom).group(1).split("/"))
    assert scroll <= client and page <= 1280, (scroll, client, page)  # no horizontal scrolling at 1280 px
    assert re.search(r'data-toggle="([^"]+)"', dom).group(1) == "true/false/true"
    recording = _dom(browser, out / recording_pages(study["paths"])[0])
    assert 'data-figures="1/1"' in recording  # the page's figure decodes


def test_pages_are_modest_in_size(study):
    out = study["out"]
    sizes = {p.name: p.stat().st_size for p in (out / "recordings").iterdir()}
    assert max(sizes.values()) < 120_000, sizes  # a figure at 72 dpi, no more
    assert (out / "report.html").stat().st_size < 60_000 + 15_000 * len(sizes)


def test_a_resumed_row_without_its_detail_still_has_a_page(study, tmp_path):
    """A row of a batch written before pages existed (resumed) has no `page`: its page shows its K from the
    row, no figure."""
    from reports.html import render_recording_page

    row = {c: None for c in COLUMNS}
    row.update(file="old.csv", method="static", dof=2, coordinates="endpoint", Kxx=301.5, Kxy=-2.0, Kyx=1.0,
               Kyy=199.0, flag=False, warnings="")
    parsed = _Page(render_recording_page(row, warnings=[], alpha=0.05, min_ratio=0.05, holm=False))
    assert {k: float(v[0]) for k, v in parsed.estimates.items()} == {"Kxx": 301.5, "Kxy": -2.0, "Kyx": 1.0, "Kyy": 199.0}
    assert parsed.images == [] and parsed.error is None


def test_a_batch_started_over_with_fewer_recordings_leaves_no_stale_pages(study, tmp_path):
    """--force with two of the study's recordings: recordings/ holds their two pages, not the earlier seven,
    and a file of the user's own there is left alone."""
    import shutil as _shutil

    out = tmp_path / "study"
    _shutil.copytree(study["out"], out)
    assert len(list((out / "recordings").glob("*.html"))) == len(study["paths"])
    (out / "recordings" / "notes.html").write_text("mine")
    assert main(["report", *study["paths"][:2], "--out", str(out), "--workers", "1", "--force"]) == 0
    left = sorted(p.name for p in (out / "recordings").glob("*.html"))
    assert left == sorted(["notes.html", *(Path(p).name for p in recording_pages(study["paths"][:2]))])
