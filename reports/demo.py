"""``springlike demo``: synthesise a subject, run the standard protocol, fit K, write a report folder."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident import fit_static
from protocols import atomic_path, check_outputs, ramp_and_hold, to_jsonable, write_csv, write_text
from synthetic import LinearSubject

from .plots import plot_stiffness_ellipse

__all__ = ["run_demo", "DemoResult", "DEMO_POSTURE_DEG"]

#: Joint angles of the demo posture (shoulder, elbow), degrees.
DEMO_POSTURE_DEG = (45.0, 90.0)
_FILES = ("recording.csv", "recording.json", "fit.json", "summary.txt", "ellipse.png")


@dataclass(frozen=True)
class DemoResult:
    summary: str
    files: tuple[Path, ...]


def run_demo(out: str | Path = "springlike-demo", *, seed: int = 0, force: bool = False) -> DemoResult:
    """Run the demo into folder `out`; existing files there are kept unless `force`.

    The subject is DESIGN.md's default two-link arm (joint stiffness
    [[15, 6], [6, 16]] N m/rad) linearised at q = (45, 90) deg, logged with
    0.1 N force noise and 20 micrometres encoder noise, under 40 ramp-and-hold
    epochs (8 directions, 8 mm, 5 repetitions).
    """
    out = Path(out)
    paths = tuple(out / name for name in _FILES)
    check_outputs(paths, force=force)  # fail before any work, so nothing is half-written
    subject = LinearSubject.from_arm(np.radians(DEMO_POSTURE_DEG), name="demo-arm")
    schedule = ramp_and_hold(seed=seed)
    recording = subject.simulate(schedule, seed=seed)
    rec_path = out / "recording.csv"
    write_csv(recording, rec_path, force=force)
    fit = fit_static(recording)
    obj = fit.to_dict()
    obj["source"] = str(rec_path)
    write_text(out / "fit.json", json.dumps(to_jsonable(obj), indent=2) + "\n", force=force)
    summary = fit.summary().replace(fit.source, str(rec_path), 1)
    write_text(out / "summary.txt", summary + "\n", force=force)
    _, ci = fit.curl_test()
    fig = plot_stiffness_ellipse(fit.stiffness, title=f"Demo arm, q = {DEMO_POSTURE_DEG} deg", curl_ci=ci)
    with atomic_path(out / "ellipse.png", force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return DemoResult(summary=summary, files=paths)
