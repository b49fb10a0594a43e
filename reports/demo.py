"""``springlike demo``: synthesise a subject, run the standard protocol, fit K, write a report folder."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident import fit_static
from protocols import atomic_path, check_outputs, ramp_and_hold, to_jsonable, write_csv, write_text
from synthetic import LinearSubject, Noise

from .plots import plot_stiffness_ellipse
from .plots_space import plot_joint_stiffness, plot_stiffness_ellipsoid

__all__ = ["run_demo", "DemoResult", "DEMO_POSTURE_DEG", "DEMO_JOINT", "DEMO_SPACE_K"]

#: Joint angles of the demo posture (shoulder, elbow), degrees.
DEMO_POSTURE_DEG = (45.0, 90.0)
#: The one-joint demo: an ankle-like joint (K N m/rad, B N m s/rad, I kg m^2) under 0.03 rad steps.
DEMO_JOINT = {"K": 150.0, "B": 1.5, "I": 0.02, "amplitude_rad": 0.03}
#: The 3-D demo: a hand's stiffness in space (N/m, symmetric), principal stiffnesses about 490, 290 and 170.
DEMO_SPACE_K = ((300.0, 60.0, 20.0), (60.0, 450.0, -30.0), (20.0, -30.0, 200.0))
_FIGURE = {1: "stiffness.png", 2: "ellipse.png", 3: "ellipsoid.png"}


def _files(dof: int) -> tuple[str, ...]:
    return ("recording.csv", "recording.json", "fit.json", "summary.txt", _FIGURE[dof])


@dataclass(frozen=True)
class DemoResult:
    summary: str
    files: tuple[Path, ...]


def run_demo(out: str | Path = "springlike-demo", *, seed: int = 0, force: bool = False, dof: int = 2) -> DemoResult:
    """Run the demo into folder `out`; existing files there are kept unless `force`.

    In the plane (``dof=2``, the default) the subject is DESIGN.md's default two-link arm (joint stiffness
    [[15, 6], [6, 16]] N m/rad) linearised at q = (45, 90) deg, logged with 0.1 N force noise and 20
    micrometres encoder noise, under 40 ramp-and-hold epochs (8 directions, 8 mm, 5 repetitions). With
    ``dof=1`` an ankle-like joint (`DEMO_JOINT`: 0.05 N m torque noise, 10 microradians encoder noise) under
    0.03 rad steps, + and -, 5 repetitions; with ``dof=3`` a hand in space (`DEMO_SPACE_K`, B 5 N s/m, M
    1.5 kg on each axis) under 8 mm steps along the six half-axes, 5 repetitions.
    """
    if dof not in (1, 2, 3):
        raise ValueError(f"invalid value for the 'dof' parameter: expected 1, 2 or 3, but got {dof!r}")
    out = Path(out)
    paths = tuple(out / name for name in _files(dof))
    check_outputs(paths, force=force)  # fail before any work, so nothing is half-written
    if dof == 1:
        j = DEMO_JOINT
        subject = LinearSubject(K=[[j["K"]]], B=[[j["B"]]], M=[[j["I"]]], coordinates="joint", name="demo-joint",
                                noise=Noise(force_rms=0.05, position_rms=1e-5))
        schedule = ramp_and_hold(dof=1, amplitude=j["amplitude_rad"], seed=seed)
    elif dof == 3:
        subject = LinearSubject(K=DEMO_SPACE_K, B=5.0 * np.eye(3), M=1.5 * np.eye(3), name="demo-hand-3d")
        schedule = ramp_and_hold(dof=3, seed=seed)
    else:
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
    if dof == 1:
        k_ci = fit.conf_int()[0, 0]
        fig = plot_joint_stiffness(fit.stiffness, ci=(float(k_ci[0]), float(k_ci[1])),
                                   units={"position": "rad", "force": "N m", "K": "N m/rad"},
                                   title="Demo joint: the torque of a displacement")
    elif dof == 3:
        fig = plot_stiffness_ellipsoid(fit.stiffness, title="Demo hand in space: the stiffness ellipsoid")
    else:
        fig = plot_stiffness_ellipse(fit.stiffness, title=f"Demo arm, q = {DEMO_POSTURE_DEG} deg", curl_ci=ci)
    with atomic_path(out / _FIGURE[dof], force=force) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return DemoResult(summary=summary, files=paths)
