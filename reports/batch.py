"""Batches: many recordings to one table and one HTML page, locally or on a Dask cluster.

Each recording is fitted in a worker process (`fit_one`, which never raises:
a failure becomes its row's `error`). Every warning its reading and fitting
raise is kept in the row's `warnings` column (the messages joined by " | "),
so a batch never hides what `fit` would have said; with `strict` a warning
makes the row an error row. Rows are appended to
``DIR/progress.jsonl`` as each recording finishes, so an interrupted batch
resumes (``resume=True``) without refitting what is done; ``results.csv``,
``results.parquet``, ``groups.csv`` (the group statistics per condition and
subject, `reports.groups`), ``report.html`` (the overview) and a page per
recording, ``recordings/<n>-<stem>.html`` (its figure, estimates with standard
errors, flags and warnings; made from the row's ``page``, which the worker
fills), are then written atomically from all rows. The flag rule's `alpha` and `min_ratio` are options; with `holm` the
curl p-values are Holm-corrected across the batch before flagging.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from protocols.errors import NOT_ABOUT_THE_DATA, one_line, shown

__all__ = ["fit_one", "run_batch", "holm", "recording_pages", "COLUMNS", "BatchResult", "WARNING_SEPARATOR"]

def _entries(name: str) -> list[str]:
    from ident.frames import matrix_entries

    return [c for c, _, _ in matrix_entries(name)]


#: The table's columns. A fit of any number of coordinates has a row: a joint's K is Kxx (dof 1, no curl),
#: the plane's fills the x-y entries, space's the z ones and the curl vector curl_x, curl_y, curl_z too.
COLUMNS = (["file", "subject", "condition", "posture", "method", "options", "dof", "coordinates", "n_epochs"] + _entries("K")
           + ["l1", "l2", "l3", "size", "shape", "orientation_deg", "ka", "curl", "curl_se", "curl_x", "curl_y", "curl_z",
              "curl_p", "curl_p_holm", "antisym_ratio", "flag"] + _entries("B") + _entries("M")
           + ["mean_coherence", "warnings", "error", "springlike_version"])
#: How the warnings of one recording are joined in its row.
WARNING_SEPARATOR = " | "
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def holm(p: Sequence[float | None]) -> list[float | None]:
    """Holm's step-down adjustment; None (no test) stays None."""
    idx = [i for i, v in enumerate(p) if v is not None and v == v]
    vals = np.array([p[i] for i in idx], dtype=float)
    out: list[float | None] = [None] * len(p)
    if not idx:
        return out
    order = np.argsort(vals)
    m = len(vals)
    adj = np.maximum.accumulate((m - np.arange(m)) * vals[order])
    adj = np.minimum(adj, 1.0)
    for rank, j in enumerate(order):
        out[idx[j]] = float(adj[rank])
    return out


def _labels(meta: dict) -> dict[str, str]:
    """The metadata's scalar entries as text: the keys a batch's conditions may be grouped by (``--group-by``)."""
    return {str(k): str(v) for k, v in meta.items() if isinstance(v, (str, int, float, bool)) and str(v) != ""}


def _condition(row: dict, group_by: str) -> str | None:
    """The row's condition: its recording's metadata `group_by`, else (a key such as posture) that column."""
    labels = row.get("labels")
    if labels is None:  # a row of an older batch: the condition it has
        return row.get("condition")
    if group_by in labels:
        return labels[group_by]
    value = row.get(group_by) if group_by in COLUMNS and group_by != "condition" else None
    return None if value is None else str(value)


def _posture_text(meta: dict) -> str | None:
    """'q = (45.0, 90.0) deg' or 'x = (0.000, 0.450) m' (a joint: 'q = 0.152 rad'), as the summaries say it."""
    from ident.text import posture_text

    text = posture_text({"posture": meta.get("posture"), "coordinates": meta.get("coordinates", "endpoint")})
    return text.removeprefix("posture ") or None


def _plain_options(options: dict) -> dict:
    """The options as JSON values (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()}


def _without_file(message: str, path: str) -> str:
    """`message` without a leading file name: the file column names the file already."""
    for prefix in (f"{path}: ", f"{Path(path).name}: ", f"{shown(path)}: "):
        if message.startswith(prefix):
            return message[len(prefix):]
    return message


def _kept(caught, path: str) -> list[str]:
    """The distinct messages of the warnings `caught` about the data or the fit, in order, one line each."""
    out: list[str] = []
    for w in caught:
        if issubclass(w.category, NOT_ABOUT_THE_DATA):
            continue
        text = one_line(_without_file(str(w.message), path))
        if text not in out:
            out.append(text)
    return out


def _read(path: str, reader: dict):
    """A recording as `fit` reads it: the reader options, a schedule's command and epochs, else detected."""
    from protocols import read_recording, read_schedule, with_command, with_epochs

    reader = dict(reader)
    schedule = read_schedule(reader.pop("schedule")) if reader.get("schedule") else None
    rec = read_recording(path, **reader)
    if schedule is not None and rec.commanded is None:
        rec = with_command(rec, schedule)
    return with_epochs(rec, schedule if rec.phase is None else None)


def fit_one(path: str, method: str = "static", options: dict | None = None, alpha: float = 0.05,
            min_ratio: float = 0.05, thumbnail: bool = True, reader: dict | None = None,
            strict: bool = False, request=None, page: bool = True) -> dict[str, Any]:
    """Read and fit one recording; return its table row (never raises).

    `reader`: the reader options (``read_recording``'s, plus ``schedule``, a schedule file for logs
    without phase labels), as ``springlike report`` takes them from its command line. `request` (a
    `fitting.FitRequest`, as the command line builds it) is the fit, calibration and handle mass included;
    without it, `method` and its keyword `options`. Every warning of the reading and the fit goes into the
    row's ``warnings``; with `strict` a warning makes the row an error row. With `page`, the row's ``page``
    holds what the study's page of this recording shows (`pages.recording_detail`: its figure, estimates with
    standard errors, summary), made here, where the fit is.
    """
    import warnings

    from protocols import SPRINGLIKE_VERSION, SpringlikeError

    from .fitting import FitRequest, run_request

    if request is None:
        request = FitRequest(method, dict(options or {}), options={"method": method, **(options or {})})
    row: dict[str, Any] = {c: None for c in COLUMNS}
    row.update(file=str(path), method=request.method, flag=False, warnings="", springlike_version=SPRINGLIKE_VERSION,
               options=json.dumps(_plain_options(request.options), sort_keys=True))
    caught: list = []
    reader = dict(reader or {})
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rec = _read(path, reader)
            labels = _labels(rec.metadata)  # before the fit: a recording whose fit fails still has its group
            row.update(subject=rec.metadata.get("subject"), condition=labels.get("condition"), labels=labels)
            fit = run_request(request, rec, lambda other: _read(other, reader))
            d = fit.to_dict(alpha=alpha, min_ratio=min_ratio)
        kept = _kept(caught, str(path))
        row["warnings"] = WARNING_SEPARATOR.join(kept)
        if strict and kept:
            row["error"] = f"warning (--strict): {kept[0]}"
            return row
        meta = rec.metadata
        from ident.frames import matrix_entries, stiffness_columns

        row.update(subject=meta.get("subject"), posture=_posture_text(meta), n_epochs=d["n_epochs"],
                   **stiffness_columns(d, fit.stiffness))
        dof = fit.stiffness.dof
        for name in ("B", "M"):  # the dynamic, frf and irf fits' viscosity and mass
            if isinstance(d.get(name), list):
                row.update({c: d[name][i][j] for c, i, j in matrix_entries(name) if i < dof and j < dof})
        if "coherence" in d:  # frf: the mean multiple coherence over the fitting band, both force rows
            f_hz, coh = np.asarray(d["frequencies_hz"]), np.asarray(d["coherence"])
            band = (f_hz >= d["band_hz"][0]) & (f_hz <= d["band_hz"][1])
            row["mean_coherence"] = float(coh[band].mean()) if band.any() else None
        if thumbnail:
            from matplotlib.figure import Figure

            from .html import figure_data_uri
            from .plots_space import plot_stiffness_any

            fig = Figure(figsize=(2.4, 2.4), layout="constrained")
            if request.method in ("frf", "irf"):  # the nonparametric estimate itself: |Z| or h of the diagonal
                from .plots_impedance import plot_compact

                plot_compact(fit, fig.add_subplot())
            else:
                plot_stiffness_any(fit.stiffness, ax=fig.add_subplot(), compact=True)
            row["thumbnail"] = figure_data_uri(fig, dpi=60)
        if page:
            from .pages import recording_detail

            row["page"] = recording_detail(fit, d, alpha=alpha, min_ratio=min_ratio)
    except (SpringlikeError, OSError, ValueError, np.linalg.LinAlgError) as exc:
        message = _without_file(str(exc).splitlines()[0] if str(exc) else "", str(path))
        row["error"] = f"{type(exc).__name__}: {one_line(message)}"
        row["warnings"] = WARNING_SEPARATOR.join(_kept(caught, str(path)))
    except Exception as exc:  # an internal error still must not stop the batch
        row["error"] = f"internal error: {type(exc).__name__}: {one_line(str(exc))}"
        row["warnings"] = WARNING_SEPARATOR.join(_kept(caught, str(path)))
    return row


@contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Pin BLAS threads to 1 in the worker processes started inside this block (they copy os.environ)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def recording_pages(paths: Sequence[str | os.PathLike]) -> list[str]:
    """Each recording's page, relative to the batch's folder: ``recordings/<n>-<stem>.html``, numbered in the
    batch's order (two recordings of one name in different folders get two pages); the stem keeps letters,
    digits, '.', '-' and '_' (a file's name is untrusted)."""
    width = max(3, len(str(len(paths))))
    return [f"recordings/{k + 1:0{width}d}-{re.sub(r'[^A-Za-z0-9._-]+', '_', Path(p).stem)[:60] or 'recording'}.html"
            for k, p in enumerate(paths)]


def _key(path: str, method: str) -> str:
    return f"{os.path.abspath(path)}|{method}"


class BatchResult:
    """Rows of a finished batch and where they were written."""

    def __init__(self, rows: list[dict], out: Path):
        self.rows, self.out = rows, out

    @property
    def n_failed(self) -> int:
        return sum(1 for r in self.rows if r.get("error"))

    @property
    def n_flagged(self) -> int:
        return sum(1 for r in self.rows if r.get("flag"))

    @property
    def n_warned(self) -> int:
        """Recordings whose reading or fit warned (their rows' `warnings` are not empty)."""
        return sum(1 for r in self.rows if r.get("warnings"))


def _connect(scheduler: str, timeout_s: float = 5.0):
    """A Dask client of `scheduler`, or one line saying why there is none (before the batch makes anything)."""
    try:
        from dask.distributed import Client
    except ImportError:
        from protocols import SpringlikeError

        raise SpringlikeError("--scheduler needs the dask extra: pip install 'springlike[dask]'") from None
    from protocols import SpringlikeError

    try:
        return Client(scheduler, timeout=f"{timeout_s:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SpringlikeError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout_s:g} s "
                              f"({type(exc).__name__}); is it running at that address?") from None


def _iter_rows(paths, request, alpha, min_ratio, workers, client, reader=None, strict=False):
    args = dict(request=request, alpha=alpha, min_ratio=min_ratio, reader=reader or {}, strict=strict)
    if client is not None:
        from dask.distributed import as_completed

        futures = client.map(fit_one, paths, **args, pure=False)
        for fut in as_completed(futures):
            yield fut.result()
        return
    if workers <= 1:
        for p in paths:
            yield fit_one(p, **args)
        return
    yield from _pool_rows(paths, args, workers)


def _die_with_parent(parent: int) -> None:
    """Worker initializer: exit when the batch's process dies, even by SIGKILL (workers and the resource
    tracker used to run on for over 13 minutes, holding the terminal's stdout)."""
    import signal
    import threading

    try:  # Linux: the kernel signals us when the parent exits
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:  # everywhere else (and a parent that died before prctl): poll it
        import time

        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _pool_rows(paths, args, workers, fit=None):
    """Rows from a process pool. A worker that dies costs only its recording an error row: the pool is
    rebuilt and the unfinished recordings are retried one per process, so the culprit is found."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed as done
    from concurrent.futures.process import BrokenProcessPool

    fit = fit or fit_one
    context = multiprocessing.get_context("spawn")

    def pool(n):
        return ProcessPoolExecutor(max_workers=n, mp_context=context, initializer=_die_with_parent,
                                   initargs=(os.getpid(),))

    remaining = list(paths)
    with _single_threaded_blas():
        with pool(workers) as ex:
            futures = {ex.submit(fit, p, **args): p for p in remaining}
            for fut in done(futures):
                try:
                    row = fut.result()
                except BrokenProcessPool:
                    continue
                remaining.remove(futures[fut])
                yield row
        for p in list(remaining):  # only after a worker died: isolate each unfinished recording
            with pool(1) as ex:
                try:
                    row = ex.submit(fit, p, **args).result()
                except BrokenProcessPool:
                    row = {c: None for c in COLUMNS}
                    req = args.get("request")
                    row.update(file=str(p), method=req.method if req is not None else args.get("method"), flag=False,
                               error="the worker process died while fitting this recording")
            remaining.remove(p)
            yield row


def run_batch(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *, method: str = "static",
              options: dict | None = None, workers: int | None = None, scheduler: str | None = None,
              resume: bool = False, force: bool = False, use_holm: bool = False, alpha: float = 0.05,
              min_ratio: float = 0.05, progress: bool | None = None, reader: dict | None = None,
              strict: bool = False, request=None, group_by: str = "condition") -> BatchResult:
    """Fit every recording and write DIR/results.csv, DIR/results.parquet, DIR/groups.csv and DIR/report.html.

    Each row's ``condition`` is its recording's metadata `group_by` (``--group-by``; default
    ``condition``); ``groups.csv`` and the page's group statistics are per condition and subject
    (`reports.groups`).

    `reader` holds the reader options every recording is read with (see `fit_one`); `request` (a
    `fitting.FitRequest`) is the fit, else `method` and its keyword `options`; with `strict` a recording
    whose fit warns is an error row. Everything is checked (the outputs, the Dask scheduler)
    before anything is made, so a refused batch leaves nothing behind.
    """
    from tqdm import tqdm

    from protocols import SpringlikeError, check_outputs

    from .fitting import FitRequest

    if request is None:
        request = FitRequest(method, dict(options or {}), options={"method": method, **(options or {})})
    method = request.method
    out = Path(out)
    log = out / "progress.jsonl"
    paths = [str(p) for p in paths]
    finals = [out / "results.csv", out / "results.parquet", out / "groups.csv", out / "report.html",
              *(out / page for page in recording_pages(paths))]
    if log.exists() and not (resume or force):
        raise SpringlikeError(f"{shown(out)}: holds an earlier batch; pass --resume to continue it or --force to start over")
    check_outputs(finals + [log], inputs=[q for p in paths for q in (Path(p), Path(p).with_suffix(".json"))],
                  force=force or resume)
    client = _connect(scheduler) if scheduler else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        done: dict[str, dict] = {}
        if log.exists():
            if resume:
                for line in log.read_text(encoding="utf-8").splitlines():
                    try:
                        row = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a line cut by an interruption: that recording is refitted
                    done[_key(row["file"], row["method"])] = row
            else:
                log.unlink()
        todo = [p for p in paths if _key(p, method) not in done]
        workers = (os.cpu_count() or 1) if workers is None else int(workers)
        show = sys.stderr.isatty() if progress is None else progress
        with open(log, "a", encoding="utf-8") as fh, tqdm(total=len(paths), initial=len(paths) - len(todo),
                                                          unit="rec", disable=not show, file=sys.stderr) as bar:
            for row in _iter_rows(todo, request, alpha, min_ratio, workers, client, reader, strict):
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
                done[_key(row["file"], row["method"])] = row
                bar.update(1)
    finally:
        if client is not None:
            client.close()
    rows = [done[_key(p, method)] for p in paths]
    adjusted = holm([r.get("curl_p") for r in rows])
    for r, p_adj in zip(rows, adjusted):
        r["curl_p_holm"] = p_adj
        r["condition"] = _condition(r, group_by)
        if use_holm and not r.get("error"):
            ratio = r.get("antisym_ratio")
            r["flag"] = bool(p_adj is not None and p_adj < alpha and ratio is not None and ratio >= min_ratio)
    _write_outputs(rows, out, method=method, alpha=alpha, min_ratio=min_ratio, use_holm=use_holm, group_by=group_by)
    return BatchResult(rows, out)


def _write_outputs(rows, out: Path, *, method, alpha, min_ratio, use_holm, group_by="condition") -> None:
    from protocols import atomic_path, write_text

    from .groups import group_statistics, write_groups
    from .html import render_batch_page, render_recording_page

    table = pd.DataFrame([{c: r.get(c) for c in COLUMNS} for r in rows], columns=COLUMNS)
    for col in ("subject", "condition", "posture", "options", "warnings", "error", "file", "method"):
        table[col] = table[col].astype("string")
    with atomic_path(out / "results.csv", force=True) as tmp:
        table.to_csv(tmp, index=False)
    with atomic_path(out / "results.parquet", force=True) as tmp:
        table.to_parquet(tmp, index=False)
    groups = group_statistics(table, group_by=group_by)
    write_groups(groups, out / "groups.csv", force=True)
    ok = [r for r in rows if not r.get("error")]
    figures = []
    if ok:
        from .plots import plot_curl_significance, plot_ellipses_by_posture

        fig = plot_curl_significance(ok, alpha=alpha, min_ratio=min_ratio, holm=use_holm)
        figures.append(("Curl effect size against its significance; dashed: alpha, dotted: min_ratio", fig))

        overlay = plot_ellipses_by_posture(ok)
        if overlay is not None:
            figures.append(("Stiffness ellipses (the image of the unit circle under Ks) of every recording, one panel "
                            "per posture on common axes, coloured by condition", overlay))
    pages = recording_pages([r["file"] for r in rows])
    (out / "recordings").mkdir(exist_ok=True)
    for k, (row, page) in enumerate(zip(rows, pages)):
        neighbour = lambda j: Path(pages[j]).name if 0 <= j < len(pages) else None  # noqa: E731
        messages = [w for w in (row.get("warnings") or "").split(WARNING_SEPARATOR) if w]
        write_text(out / page, render_recording_page(row, warnings=messages, alpha=alpha, min_ratio=min_ratio,
                                                     holm=use_holm, prev=neighbour(k - 1), next=neighbour(k + 1)),
                   force=True)
    current = {Path(page).name for page in pages}
    for stale in (out / "recordings").glob("*.html"):  # an earlier batch's (--force with fewer recordings)
        if stale.name not in current and re.fullmatch(r"\d+-.+\.html", stale.name):
            stale.unlink()
    html = render_batch_page(rows, COLUMNS, method=method, alpha=alpha, min_ratio=min_ratio, holm=use_holm,
                             figures=figures, groups=groups, pages=pages)
    write_text(out / "report.html", html, force=True)
