"""Self-contained HTML pages (jinja2, autoescape on): figures are embedded as PNG data URIs.

Metadata from files (subject names, notes) is untrusted: autoescape makes it text.
"""

from __future__ import annotations

import base64
import io

import jinja2
from matplotlib.figure import Figure

__all__ = ["figure_data_uri", "render_fit_page", "render_batch_page"]

_ENV = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; }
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
span.badge { display: inline-block; background: #b35c00; color: #fff; border-radius: 0.6em; padding: 0 0.5em;
             font-size: 0.8em; font-weight: bold; margin-right: 0.4em; }
figure { display: inline-block; margin: 0.5em; }
img.thumb { width: 120px; }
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
<table id="results">
<thead><tr>{% for col in columns %}<th onclick="sortTable({{ loop.index0 }})">{{ col }}</th>{% endfor %}<th>ellipse</th></tr></thead>
<tbody>
{% for row in rows %}<tr class="{{ row.css }}">{% for cell in row.cells %}<td class="{{ cell.css }}" data-v="{{ cell.sort }}">{% if cell.badge %}<span class="badge">{{ cell.badge }}</span>{% endif %}{{ cell.text }}</td>{% endfor %}<td>{% if row.thumb %}<img class="thumb" src="{{ row.thumb }}" alt="ellipse">{% endif %}</td></tr>
{% endfor %}</tbody></table>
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
    if v is None or (isinstance(v, float) and v != v):
        return "", ""
    if isinstance(v, bool):
        return ("yes" if v else "no"), str(int(v))
    if isinstance(v, float):
        return f"{v:.4g}", repr(v)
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


def render_batch_page(rows: list[dict], columns: list[str], *, method: str, alpha: float, min_ratio: float,
                      holm: bool, figures: list[tuple[str, Figure]], groups=None) -> str:
    """The batch page: the summary, the figures, the results table and (with `groups`, the frame of
    `reports.groups.group_statistics`) the group statistics."""
    body = []
    for r in rows:
        cells = []
        for c in columns:
            text, sort = _fmt(r.get(c))
            cell = {"text": text, "sort": sort, "css": "" if isinstance(r.get(c), (int, float)) else "text", "badge": ""}
            if c == "warnings" and text:
                n = len(text.split(" | "))
                cell.update(badge=f"{n} warning{'s' if n > 1 else ''}", css="text warn")
            cells.append(cell)
        css = "failed" if r.get("error") else ("flagged" if r.get("flag") else ("warned" if r.get("warnings") else ""))
        body.append({"cells": cells, "css": css, "thumb": r.get("thumbnail")})
    n_failed = sum(1 for r in rows if r.get("error"))
    return _BATCH.render(rows=body, columns=columns, n_total=len(rows), n_ok=len(rows) - n_failed, n_failed=n_failed,
                         n_warned=sum(1 for r in rows if r.get("warnings")),
                         n_flagged=sum(1 for r in rows if r.get("flag")), method=method, alpha=alpha,
                         min_ratio=min_ratio, holm=holm, figures=[{"uri": figure_data_uri(f), "caption": c}
                                                                   for c, f in figures],
                         groups=_group_table(groups) if groups is not None and len(groups) else None,
                         style=_STYLE, check=_CHECK, sort=_SORT)
