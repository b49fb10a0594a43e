"""Self-contained HTML pages (jinja2, autoescape on): figures are embedded as PNG data URIs.

Metadata from files (subject names, notes) is untrusted: autoescape makes it text.
"""

from __future__ import annotations

import base64
import io

import jinja2
from matplotlib.figure import Figure

__all__ = ["figure_data_uri", "render_fit_page", "render_batch_page", "render_recording_page", "SECONDARY_COLUMNS"]

_ENV = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1em 1.5em; color: #222; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; }
th { background: #eee; cursor: pointer; }
td.text { text-align: left; }
tr.flagged { background: #fff1e6; }
tr.failed { background: #fde8e8; }
tr.warned { background: #fffbe0; }
#groups tr[data-level="condition"] { font-weight: bold; }
div.scroll { overflow-x: auto; max-width: 100%; }
#results { font-size: 0.75em; }
#results th { white-space: normal; padding: 0.2em 0.25em; }
#results td { padding: 0.1em 0.25em; white-space: nowrap; }
#results td.text { max-width: 7em; overflow: hidden; text-overflow: ellipsis; }
#results td.warn { max-width: none; }
#results .hid { display: none; }
details.columns { margin: 0.5em 0; font-size: 0.85em; }
details.columns label { display: inline-block; margin-right: 0.8em; white-space: nowrap; }
figure img { max-width: 100%; height: auto; }
table.estimates td:first-child, table.flags td:first-child { text-align: left; }
p.error { color: #a00; font-weight: bold; }
span.badge { display: inline-block; background: #b35c00; color: #fff; border-radius: 0.6em; padding: 0 0.5em;
             font-size: 0.8em; font-weight: bold; margin-right: 0.4em; }
figure { display: inline-block; margin: 0.5em; }
img.thumb { width: 56px; display: block; }
"""

# Checks in the browser that every embedded figure decoded; tests read the attribute from the DOM.
_CHECK = """
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  document.body.setAttribute("data-figures", ok + "/" + imgs.length);
});
"""

_SORT = """
function sortTable(col) {
  var table = document.getElementById("results"), body = table.tBodies[0];
  var rows = Array.prototype.slice.call(body.rows);
  var asc = table.getAttribute("data-sort") !== col + "a";
  rows.sort(function (a, b) {
    var x = a.cells[col].getAttribute("data-v"), y = b.cells[col].getAttribute("data-v");
    var nx = parseFloat(x), ny = parseFloat(y);
    var c = (isNaN(nx) || isNaN(ny)) ? String(x).localeCompare(String(y)) : nx - ny;
    return asc ? c : -c;
  });
  rows.forEach(function (r) { body.appendChild(r); });
  table.setAttribute("data-sort", col + (asc ? "a" : "d"));
}
function showColumn(box) {
  var col = +box.getAttribute("data-col"), rows = document.getElementById("results").rows;
  for (var r = 0; r < rows.length; r++) { if (rows[r].cells[col]) rows[r].cells[col].classList.toggle("hid", !box.checked); }
}
"""

_FIT = _ENV.from_string("""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>springlike: {{ source }}</title>
<style>{{ style }}</style><script>{{ check | safe }}</script></head>
<body>
<h1>springlike {{ method }} fit</h1>
<p>Recording <code>{{ source }}</code>{% if subject %}, subject <b>{{ subject }}</b>{% endif %}.</p>
<pre>{{ summary }}</pre>
{% for fig in figures %}<figure><img src="{{ fig.uri }}" alt="{{ fig.caption }}"><figcaption>{{ fig.caption }}</figcaption></figure>
{% endfor %}
</body></html>
""")

_BATCH = _ENV.from_string("""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>springlike batch report</title>
<style>{{ style }}</style><script>{{ check | safe }}{{ sort | safe }}</script></head>
<body>
<h1>springlike batch report</h1>
<p id="summary">{{ n_ok }} of {{ n_total }} recordings fitted ({{ method }});
<b>{{ n_flagged }}</b> flagged for heteronymous feedback (curl p{% if holm %} Holm-corrected{% endif %} &lt; {{ alpha }}
and ||Ka||/||Ks|| &ge; {{ min_ratio }}); {{ n_failed }} failed{% if n_warned %}; <b id="n-warned">{{ n_warned }}</b> with warnings
(see each row's warnings){% endif %}.</p>
{% for fig in figures %}<figure><img src="{{ fig.uri }}" alt="{{ fig.caption }}"><figcaption>{{ fig.caption }}</figcaption></figure>
{% endfor %}
<p>Each recording's page (its figure, estimates with standard errors, flags and warnings) opens from its file name.
Click a column's name to sort.</p>
<details class="columns" id="column-control"><summary>Show or hide columns</summary>
{% for col in columns %}<label><input type="checkbox" data-col="{{ loop.index0 }}" onchange="showColumn(this)"{% if not col.hidden %} checked{% endif %}> {{ col.name }}</label>
{% endfor %}</details>
<div class="scroll"><table id="results">
<thead><tr>{% for col in columns %}<th onclick="sortTable({{ loop.index0 }})"{% if col.hidden %} class="hid"{% endif %}>{% for part in col.name.split("_") %}{% if not loop.first %}_<wbr>{% endif %}{{ part }}{% endfor %}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in rows %}<tr class="{{ row.css }}">{% for cell in row.cells %}<td class="{{ cell.css }}" data-v="{{ cell.sort }}"{% if cell.title %} title="{{ cell.title }}"{% endif %}>{% if cell.badge %}<span class="badge">{{ cell.badge }}</span>{% endif %}{% if cell.href %}<a href="{{ cell.href }}">{{ cell.text }}</a>{% elif cell.thumb %}<img class="thumb" src="{{ cell.thumb }}" alt="figure">{% else %}{{ cell.text }}{% endif %}</td>{% endfor %}</tr>
{% endfor %}</tbody></table></div>
{% if groups %}<h2 id="group-statistics">Group statistics</h2>
<p>Per {{ groups.group_by }} and per subject within it (<code>groups.csv</code>): the number of fitted recordings
(failed ones are excluded and counted: {{ groups.n_failed }}), each quantity's mean and 95 % CI (Student's t, n - 1 df;
none for n &lt; 2), and the curl's test across subjects: a one-sample t on the per-subject mean curls (Hotelling's
T<sup>2</sup> for the 3-D curl vector), MixedLM (curl ~ 1, groups = subject) where a subject has repeated recordings;
p Holm-adjusted across {{ groups.group_by }}s.</p>
<div class="scroll"><table id="groups">
<thead><tr>{% for col in groups.columns %}<th>{{ col }}</th>{% endfor %}</tr></thead>
<tbody>
{% for row in groups.rows %}<tr data-level="{{ row.level }}">{% for cell in row.cells %}<td class="{{ cell.css }}">{{ cell.text }}</td>{% endfor %}</tr>
{% endfor %}</tbody></table></div>{% endif %}
</body></html>
""")


_RECORDING = _ENV.from_string("""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>springlike: {{ name }}</title>
<style>{{ style }}</style><script>{{ check | safe }}</script></head>
<body>
<p><a href="{{ back }}">Study report</a>{% if prev %} &middot; <a href="{{ prev }}" rel="prev">previous recording</a>{% endif %}{% if next %} &middot; <a href="{{ next }}" rel="next">next recording</a>{% endif %}</p>
<h1>{{ name }}</h1>
<p>Recording <code>{{ file }}</code>{% if subject %}, subject <b>{{ subject }}</b>{% endif %}{% if condition %}, condition <b>{{ condition }}</b>{% endif %}{% if posture %}, {{ posture }}{% endif %};
{{ method }} fit{% if options %}, options <code>{{ options }}</code>{% endif %}.</p>
{% if error %}<p class="error" id="error">Not fitted: {{ error }}</p>{% endif %}
<h2>Flags</h2>
<table class="flags" id="flags"><tbody>
{% for f in flags %}<tr><td>{{ f.name }}</td><td data-name="{{ f.key }}" data-v="{{ f.sort }}">{{ f.text }}</td></tr>
{% endfor %}</tbody></table>
<p>Heteronymous feedback is flagged when the curl's p{% if holm %} (Holm-adjusted across the batch){% endif %} is below
alpha = {{ alpha }} and ||Ka||/||Ks|| is at least min_ratio = {{ min_ratio }}.</p>
<h2>Warnings</h2>
{% if warnings %}<ul id="warnings">{% for w in warnings %}<li>{{ w }}</li>{% endfor %}</ul>
{% else %}<p id="warnings">None: reading and fitting this recording raised no warning.</p>{% endif %}
{% if parameters %}<h2>Estimates</h2>
<table class="estimates" id="estimates">
<thead><tr><th>entry</th><th>estimate</th><th>std err</th><th>{{ level }} CI</th><th>unit</th></tr></thead>
<tbody>
{% for p in parameters %}{% for e in p.entries %}<tr data-entry="{{ e.entry }}"><td>{{ e.entry }}</td><td data-v="{{ e.estimate_v }}">{{ e.estimate }}</td><td data-v="{{ e.se_v }}">{{ e.se }}</td><td>{{ e.ci }}</td><td>{{ p.unit }}</td></tr>
{% endfor %}{% endfor %}</tbody></table>{% endif %}
{% if figure %}<figure><img src="{{ figure.uri }}" alt="{{ figure.caption }}"><figcaption>{{ figure.caption }}</figcaption></figure>{% endif %}
{% if summary %}<details><summary>Summary, as <code>springlike fit</code> prints it</summary><pre>{{ summary }}</pre></details>{% endif %}
</body></html>
""")


def _page_value(v) -> tuple[str, str]:
    """(shown, exact) of a number: four significant digits, and repr for the data-v attribute."""
    if v is None or (isinstance(v, float) and v != v):
        return "", ""
    return f"{v:.4g}", repr(float(v))


def render_recording_page(row: dict, *, warnings: list[str], alpha: float, min_ratio: float, holm: bool,
                          back: str = "../report.html", prev: str | None = None, next: str | None = None) -> str:
    """The study's page of one recording from its batch row: its flags (the heteronymous-feedback flag, the
    curl, its SE and p, Holm's p, the ratio), its `warnings` (the row's, one message each) one per line, its
    estimates with standard errors and intervals, its figure and its summary (the row's ``page``,
    `pages.recording_detail`), or its error."""
    from pathlib import PurePath

    detail = row.get("page") or {}
    flags = []
    for key, name in (("flag", "heteronymous feedback"), ("curl", "curl (N/m)"), ("curl_se", "curl std err (N/m)"),
                      ("curl_x", "curl x (N/m)"), ("curl_y", "curl y (N/m)"),
                      ("curl_z", "curl z (N/m)"), ("curl_p", "curl p"),
                      ("curl_p_holm", "curl p (Holm)"), ("antisym_ratio", "||Ka|| / ||Ks||")):
        v = row.get(key)
        if key == "flag":
            text, sort = ("FLAGGED" if v else "not flagged") if not row.get("error") else "not fitted", str(int(bool(v)))
        elif _empty(v):
            continue
        else:
            text, sort = _page_value(v)
        flags.append({"key": key, "name": name, "text": text, "sort": sort})
    given = detail.get("parameters")
    if given is None and not row.get("error"):  # a row of an older batch (resumed): its K, without SEs
        from ident.frames import matrix_entries
        from ident.text import units_of

        unit = units_of(row.get("coordinates") or "endpoint")["K"]
        given = [{"name": "K", "unit": unit, "entries": [{"entry": c, "estimate": row[c], "se": None, "ci": None}
                                                      for c, _, _ in matrix_entries("K") if not _empty(row.get(c))]}]
    parameters = []
    for p in given or []:
        entries = []
        for e in p["entries"]:
            est, est_v = _page_value(e["estimate"])
            se, se_v = _page_value(e["se"])
            ci = e.get("ci")
            entries.append({"entry": e["entry"], "estimate": est, "estimate_v": est_v, "se": se, "se_v": se_v,
                            "ci": f"[{ci[0]:.4g}, {ci[1]:.4g}]" if ci else ""})
        parameters.append({"unit": p["unit"], "entries": entries})
    figure = {"uri": detail["figure"], "caption": detail["caption"]} if detail.get("figure") else None
    file = str(row.get("file") or "")
    return _RECORDING.render(name=PurePath(file).name or file, file=file, subject=row.get("subject"),
                             condition=row.get("condition"), posture=row.get("posture"), method=row.get("method"),
                             options=row.get("options"), error=row.get("error"), flags=flags, warnings=warnings,
                             parameters=parameters, level=detail.get("level", f"{100 * (1 - alpha):g}%"),
                             figure=figure, summary=detail.get("summary"), alpha=alpha, min_ratio=min_ratio,
                             holm=holm, back=back, prev=prev, next=next, style=_STYLE, check=_CHECK)


def figure_data_uri(fig: Figure, *, dpi: int = 100) -> str:
    """PNG data URI of a figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def render_fit_page(*, source: str, method: str, subject: str | None, summary: str,
                    figures: list[tuple[str, Figure]]) -> str:
    figs = [{"uri": figure_data_uri(f), "caption": c} for c, f in figures]
    return _FIT.render(source=source, method=method, subject=subject, summary=summary, figures=figs,
                       style=_STYLE, check=_CHECK)


def _fmt(v) -> tuple[str, str]:
    """(shown, sort key) of a table cell: numbers to three significant digits (the overview's; the exact value
    is the sort key, and on the recording's page and in results.csv)."""
    if v is None or (isinstance(v, float) and v != v):
        return "", ""
    if isinstance(v, bool):
        return ("yes" if v else "no"), str(int(v))
    if isinstance(v, float):
        return f"{v:.3g}", repr(v)
    return str(v), str(v)


def _group_table(groups) -> dict:
    """The group statistics (`reports.groups.group_statistics`' frame) as the page's table: a quantity's mean
    and CI in one cell."""
    import math

    def num(v, fmt="{:.4g}") -> str:
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)

    def text(v) -> str:
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)

    records = groups.astype(object).where(groups.notna(), None).to_dict("records")
    quantities = [c[:-len("_mean")] for c in groups.columns if c.endswith("_mean")]
    columns = ["level", "condition", "subject", "n", "n_failed", "n_subjects", *quantities,
               "curl test", "curl p", "curl p (Holm)", "notes"]
    rows = []
    for r in records:
        cells = [{"text": text(r["level"]), "css": "text"},
                 {"text": text(r["condition"]) or "(none)", "css": "text"},
                 {"text": text(r["subject"]), "css": "text"}]
        cells += [{"text": num(r[c], "{}"), "css": ""} for c in ("n", "n_failed", "n_subjects")]
        for q in quantities:
            m, lo, hi = r[f"{q}_mean"], r[f"{q}_ci_low"], r[f"{q}_ci_high"]
            ci = f" [{num(lo)}, {num(hi)}]" if lo is not None and hi is not None else ""
            cells.append({"text": num(m) + ci, "css": ""})
        cells += [{"text": text(r["curl_test"]), "css": "text"}, {"text": num(r["curl_p"]), "css": ""},
                  {"text": num(r["curl_p_holm"]), "css": ""}, {"text": text(r["notes"]), "css": "text"}]
        rows.append({"cells": cells, "level": text(r["level"])})
    group_by = text(records[0]["group_by"]) if records else "condition"
    return {"columns": columns, "rows": rows, "group_by": group_by,
            "n_failed": int(sum(r["n_failed"] or 0 for r in records if r["level"] == "condition"))}


#: Columns of the results table hidden until asked for (the page's column control shows them): the same for
#: every row of a batch, or derived from the K entries shown.
SECONDARY_COLUMNS = ("method", "options", "dof", "coordinates", "n_epochs", "l1", "l2", "l3", "size", "shape",
                     "orientation_deg", "ka", "curl_se", "springlike_version")
#: Columns hidden at first when they hold one value in every row (the recording's page says it).
_HIDDEN_WHEN_CONSTANT = ("subject", "condition", "posture")


def _empty(v) -> bool:
    return v is None or v == "" or (isinstance(v, float) and v != v)


def _hidden_at_first(columns: list[str], rows: list[dict], holm: bool) -> set[str]:
    """The columns the overview starts with hidden, so that it fits a 1280 px window: `SECONDARY_COLUMNS`,
    columns empty in every row, those of `_HIDDEN_WHEN_CONSTANT` that hold one value, curl_p_holm without
    `holm`, and the apparent mass M where the viscosity B is shown too (each fit's page has them all)."""
    hidden = {c for c in columns if c in SECONDARY_COLUMNS or all(_empty(r.get(c)) for r in rows)}
    hidden |= {c for c in _HIDDEN_WHEN_CONSTANT if len(rows) > 1 and len({str(r.get(c)) for r in rows}) == 1}
    if not holm:
        hidden.add("curl_p_holm")
    from ident.frames import matrix_entries

    if any(c not in hidden for c, _, _ in matrix_entries("B") if c in columns):
        hidden |= {c for c, _, _ in matrix_entries("M")}
    return hidden


def render_batch_page(rows: list[dict], columns: list[str], *, method: str, alpha: float, min_ratio: float,
                      holm: bool, figures: list[tuple[str, Figure]], groups=None,
                      pages: list[str] | None = None) -> str:
    """The batch page: the summary, the figures, the results table and (with `groups`, the frame of
    `reports.groups.group_statistics`) the group statistics. `pages` (one per row: the relative address of
    the recording's page) links each file name to its page.

    The table fits a 1280 px window: its cells are compact, long texts are cut (the whole text is the cell's
    title and on the recording's page), and the columns of `SECONDARY_COLUMNS`, those empty in every row and
    curl_p_holm without `holm` start hidden; a list of check boxes above it shows or hides any column."""
    from pathlib import PurePath

    hidden = _hidden_at_first(columns, rows, holm)
    shown = [{"name": c, "hidden": c in hidden} for c in columns]
    shown.append({"name": "figure", "hidden": not any(r.get("thumbnail") for r in rows)})
    hid = {col["name"] for col in shown if col["hidden"]}
    body = []
    for k, r in enumerate(rows):
        cells = []
        for c in columns:
            text, sort = _fmt(r.get(c))
            cell = {"text": text, "sort": sort, "css": "" if isinstance(r.get(c), (int, float)) else "text",
                    "badge": "", "title": "", "href": "", "thumb": None}
            if c == "warnings" and text:
                n = len(text.split(" | "))
                # the badge in the table; the messages in its title and, one per line, on the recording's page
                cell.update(badge=f"{n} warning{'s' if n > 1 else ''}", css="text warn", title=text, text="")
            elif c == "error" and text:  # its kind in the table; the message in its title and on the page
                cell.update(text=text.split(":")[0] if ":" in text else text, title=text)
            elif c == "file":
                cell.update(text=PurePath(text).name or text, title=text, href=pages[k] if pages else "")
            elif cell["css"] == "text" and len(text) > 16:
                cell["title"] = text
            if c in hid:
                cell["css"] += " hid"
            cells.append(cell)
        cells.append({"text": "", "sort": "", "css": "hid" if "figure" in hid else "", "badge": "", "title": "",
                      "href": "", "thumb": r.get("thumbnail")})
        css = "failed" if r.get("error") else ("flagged" if r.get("flag") else ("warned" if r.get("warnings") else ""))
        body.append({"cells": cells, "css": css})
    n_failed = sum(1 for r in rows if r.get("error"))
    return _BATCH.render(rows=body, columns=shown, n_total=len(rows), n_ok=len(rows) - n_failed, n_failed=n_failed,
                         n_warned=sum(1 for r in rows if r.get("warnings")),
                         n_flagged=sum(1 for r in rows if r.get("flag")), method=method, alpha=alpha,
                         min_ratio=min_ratio, holm=holm, figures=[{"uri": figure_data_uri(f), "caption": c}
                                                                   for c, f in figures],
                         groups=_group_table(groups) if groups is not None and len(groups) else None,
                         style=_STYLE, check=_CHECK, sort=_SORT)
