"""Perturbation schedules: the commanded displacement of the handle.

A `Schedule` is a displacement relative to the posture, sampled at the robot's
rate, with per-sample epoch and phase labels. `ramp_and_hold` builds the
standard protocol of Mussa-Ivaldi, Hogan & Bizzi (1985): ramp-and-hold steps in
several directions, each a smooth (minimum-jerk) ramp to the amplitude, a hold,
a return ramp and a rest. The order of the directions is randomised by seed
within each repetition (block randomisation), so every direction occurs once
per repetition.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .atomic import atomic_path
from .epochs import Epoch, epochs_from_labels, label_epochs
from .errors import ScheduleError

__all__ = ["Schedule", "ramp_and_hold", "pulses", "sphere_directions", "SPACE_DIRECTIONS", "min_jerk", "read_schedule",
           "write_schedule", "schedule_files"]


def min_jerk(tau: ArrayLike, order: int = 0) -> NDArray[np.float64]:
    """Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1], or its `order`-th derivative in tau."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    if order == 0:
        return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    if order == 1:
        return 30.0 * tau**2 * (1.0 - tau) ** 2
    if order == 2:
        return 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    raise ValueError(f"order must be 0, 1 or 2, but got {order!r}")


@dataclass(frozen=True)
class Schedule:
    """A commanded displacement time series with its epochs.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time from the start, s.
    displacement : ndarray, shape (n, d)
        Commanded handle displacement from the posture, m (d = 1, 2 or 3; rad for a joint).
    epoch : ndarray of int, shape (n,)
        Epoch number per sample, -1 outside epochs.
    phase : ndarray of str, shape (n,)
        Phase label per sample.
    epochs : tuple of Epoch
        The epochs, in time order.
    rate : float
        Sampling rate, Hz.
    options : dict
        The generator and its options (seed included), echoed into files.
    velocity, acceleration : ndarray (n, d) or None
        Exact derivatives of the displacement, m/s and m/s^2, when the generator
        knows them (None for a schedule read from a file).
    """

    t: NDArray[np.float64]
    displacement: NDArray[np.float64]
    epoch: NDArray[np.int64]
    phase: NDArray[np.str_]
    epochs: tuple[Epoch, ...]
    rate: float
    options: dict[str, Any] = field(default_factory=dict)
    velocity: NDArray[np.float64] | None = None
    acceleration: NDArray[np.float64] | None = None

    def derivatives(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Velocity and acceleration of the displacement: exact when known (generated schedules), else
        fourth-order central differences (second-order ones at the two samples next to each end)."""
        if self.velocity is not None and self.acceleration is not None:
            return self.velocity, self.acceleration
        x, t = self.displacement, self.t
        v = np.gradient(x, t, axis=0, edge_order=2)
        a = np.gradient(v, t, axis=0, edge_order=2)
        if t.size >= 5:
            dt = (t[-1] - t[0]) / (t.size - 1)
            v[2:-2] = (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12 * dt)
            a[2:-2] = (-x[:-4] + 16 * x[1:-3] - 30 * x[2:-2] + 16 * x[3:-1] - x[4:]) / (12 * dt * dt)
        return v, a

    @property
    def duration(self) -> float:
        """Duration, s."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    @property
    def n_epochs(self) -> int:
        return len(self.epochs)

    @property
    def dof(self) -> int:
        """Degrees of freedom of the displacement."""
        return int(self.displacement.shape[1])


def _as_angles(directions: int | ArrayLike, start_deg: float) -> NDArray[np.float64]:
    if np.ndim(directions) == 0:
        n = int(directions)
        if n != directions or n < 1:
            raise ScheduleError(
                f"invalid value for the 'directions' parameter: expected a positive integer "
                f"or a list of angles in degrees, but got {directions!r}"
            )
        return start_deg + 360.0 * np.arange(n) / n
    angles = np.asarray(directions, dtype=float).ravel()
    if angles.size == 0 or not np.all(np.isfinite(angles)):
        raise ScheduleError(f"invalid value for the 'directions' parameter: got {directions!r}")
    return angles


#: Named direction sets in space: the six axis directions, the eight cube diagonals (each set isotropic:
#: D^T D is proportional to I).
SPACE_DIRECTIONS = ("axes", "diagonals")


def sphere_directions(directions: int | str | ArrayLike, seed: int | None = 0) -> NDArray[np.float64]:
    """Unit vectors in space: 'axes' (6), 'diagonals' (8), a list of vectors (normalised), or a count n >= 3:
    n directions whose sum of u u^T is as near to (n/3) I as a few hundred gradient steps on log det from a
    Fibonacci lattice bring them (D-optimal for equal steps; exact for 'axes' and 'diagonals')."""
    if isinstance(directions, str):
        if directions == "axes":
            return np.vstack([np.eye(3), -np.eye(3)])
        if directions == "diagonals":
            return np.array([[x, y, z] for x in (1, -1) for y in (1, -1) for z in (1, -1)]) / np.sqrt(3.0)
        raise ScheduleError(f"invalid value for the 'directions' parameter: expected a count, 'axes', 'diagonals' or "
                            f"a list of vectors, but got {directions!r}")
    if np.ndim(directions) == 0:
        n = int(directions)
        if n != directions or n < 3:
            raise ScheduleError(f"invalid value for the 'directions' parameter: in space at least 3 directions, but "
                                f"got {directions!r}")
        k = np.arange(n) + 0.5
        z = 1.0 - 2.0 * k / n
        phi = np.pi * (1.0 + 5.0**0.5) * k
        u = np.column_stack([np.sqrt(1.0 - z**2) * np.cos(phi), np.sqrt(1.0 - z**2) * np.sin(phi), z])
        for _ in range(300):  # ascend log det(U^T U) on the sphere: the gradient of u_i is 2 M^-1 u_i
            grad = u @ np.linalg.inv(u.T @ u)
            grad -= np.sum(grad * u, axis=1, keepdims=True) * u
            u = u + 0.2 * grad
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        return u
    u = np.asarray(directions, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3 or not np.all(np.isfinite(u)) or np.any(np.linalg.norm(u, axis=1) == 0):
        raise ScheduleError(f"invalid value for the 'directions' parameter: expected (n, 3) non-zero vectors, but got "
                            f"{directions!r}")
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _unit_vectors(directions, dof: int, start_deg: float, seed) -> tuple[NDArray[np.float64], list]:
    """(unit vectors (n, dof), what the options echo) of the requested directions."""
    if dof == 2:
        angles = _as_angles(directions, start_deg)
        return np.column_stack([np.cos(np.radians(angles)), np.sin(np.radians(angles))]), [float(a) for a in angles]
    if dof == 1:  # + and -: 'directions' counts them (1: + only, 2: + and -) or lists angles (0 or 180)
        if np.ndim(directions) == 0 and not isinstance(directions, str):
            n = int(directions)
            if n not in (1, 2) or n != directions:
                raise ScheduleError(f"invalid value for the 'directions' parameter: a joint has 1 (+) or 2 (+ and -) "
                                    f"directions, but got {directions!r}")
            signs = [1.0, -1.0][:n]
        else:
            signs = [1.0 if np.cos(np.radians(a)) > 0 else -1.0 for a in _as_angles(directions, 0.0)]
        return np.array(signs)[:, None], [0.0 if v > 0 else 180.0 for v in signs]
    if dof == 3:
        u = sphere_directions(directions, seed)
        return u, u.tolist()
    raise ScheduleError(f"invalid value for the 'dof' parameter: expected 1, 2 or 3, but got {dof!r}")


#: Largest schedule (samples) built: 10 h at 1 kHz. Larger asks are refused before any allocation.
MAX_SCHEDULE_SAMPLES = 36_000_000
#: Largest ramp-and-hold amplitude, m: stiffness perturbations are a few millimetres.
MAX_AMPLITUDE_M = 0.1
MIN_AMPLITUDE_M = 1e-6  # below an encoder's resolution: nothing to identify


def check_samples(n: float, what: str) -> None:
    """Refuse a schedule of more than `MAX_SCHEDULE_SAMPLES` samples, naming what made it so large."""
    if not n <= MAX_SCHEDULE_SAMPLES:
        raise ScheduleError(f"{what} would make {n:.3g} samples, more than the limit of {MAX_SCHEDULE_SAMPLES:,} "
                            "(10 h at 1 kHz); shorten it or lower the rate")


def _n_samples(name: str, seconds: float, rate: float, minimum: int) -> int:
    n = int(round(seconds * rate))
    if not np.isfinite(seconds) or n < minimum:
        raise ScheduleError(
            f"invalid value for the '{name}' parameter: expected at least {minimum / rate:g} s "
            f"at {rate:g} Hz, but got {seconds!r}"
        )
    return n


def ramp_and_hold(
    directions: int | ArrayLike = 8,
    amplitude: float | ArrayLike = 0.008,
    *,
    ramp: float = 0.1,
    hold: float = 0.5,
    return_time: float = 0.1,
    rest: float = 0.5,
    repetitions: int = 5,
    baseline: float = 0.5,
    rate: float = 1000.0,
    start_deg: float = 0.0,
    randomize: bool = True,
    seed: int | None = 0,
    dof: int = 2,
) -> Schedule:
    """Ramp-and-hold displacement steps in several directions, in 1, 2 or 3 dimensions.

    Parameters
    ----------
    directions : int, str or sequence
        In the plane (``dof=2``): the number of directions evenly spaced from `start_deg` (default 8,
        every 45 degrees), or the directions themselves in degrees from +x. For a joint (``dof=1``): 2
        (+ and -, the default there) or 1 (+). In space (``dof=3``): 'axes' (6, the default there),
        'diagonals' (8), a count (D-optimal on the sphere, `sphere_directions`) or unit vectors.
    amplitude : float or sequence of float
        Step amplitude(s), m (default 0.008). Every direction is used with every
        amplitude.
    ramp, hold, return_time, rest : float
        Phase durations, s (defaults 0.1, 0.5, 0.1, 0.5).
    repetitions : int
        Repetitions of the whole set (default 5).
    baseline : float
        Quiet time before the first epoch, s (default 0.5). It must be at least
        the static estimator's 0.2 s baseline window.
    rate : float
        Sampling rate, Hz (default 1000).
    start_deg : float
        Angle of the first direction when `directions` is a count, degrees.
    randomize : bool
        Shuffle the order within each repetition (default True).
    seed : int or None
        Seed of ``numpy.random.default_rng`` for the order.
    dof : {1, 2, 3}
        Degrees of freedom of the displacement (default 2, the plane).

    Returns
    -------
    Schedule

    Examples
    --------
    >>> s = ramp_and_hold()
    >>> s.n_epochs, round(s.duration, 3)
    (40, 48.499)
    """
    if not (np.isfinite(rate) and rate > 0):
        raise ScheduleError(f"invalid value for the 'rate' parameter: expected > 0 Hz, but got {rate!r}")
    if not np.isfinite(start_deg):
        raise ScheduleError(f"invalid value for the 'start_deg' parameter: expected a finite angle, but got {start_deg!r}")
    if dof != 2 and isinstance(directions, int) and directions == 8:  # the plane's default: each space its own
        directions = {1: 2, 3: "axes"}.get(dof, directions)
    units, echoed = _unit_vectors(directions, dof, start_deg, seed)
    angles = np.arange(units.shape[0])  # indexes into `units`
    amps = np.atleast_1d(np.asarray(amplitude, dtype=float)).ravel()
    if amps.size == 0 or not np.all(np.isfinite(amps)) or np.any(amps < MIN_AMPLITUDE_M) or np.any(amps > MAX_AMPLITUDE_M):
        raise ScheduleError(
            f"invalid value for the 'amplitude' parameter: expected metres in [{MIN_AMPLITUDE_M:g}, {MAX_AMPLITUDE_M:g}], "
            f"but got {amplitude!r}"
        )
    if int(repetitions) != repetitions or repetitions < 1:
        raise ScheduleError(
            f"invalid value for the 'repetitions' parameter: expected a positive integer, but got {repetitions!r}"
        )
    check_samples(rate * (baseline + float(repetitions) * angles.size * amps.size * (ramp + hold + return_time + rest)),
                  "this ramp-and-hold protocol")
    n_ramp = _n_samples("ramp", ramp, rate, 2)
    n_hold = _n_samples("hold", hold, rate, 2)
    n_ret = _n_samples("return_time", return_time, rate, 2)
    n_rest = _n_samples("rest", rest, rate, 0)
    n_base = _n_samples("baseline", baseline, rate, 1)

    combos = [(a, m) for m in amps for a in angles]
    rng = np.random.default_rng(seed)
    order = []
    for _ in range(int(repetitions)):
        perm = rng.permutation(len(combos)) if randomize else np.arange(len(combos))
        order.extend(combos[i] for i in perm)

    n_epoch = n_ramp + n_hold + n_ret
    n = n_base + len(order) * (n_epoch + n_rest)
    disp = np.zeros((n, dof))
    epoch = np.full(n, -1, dtype=np.int64)
    phase = np.full(n, "rest", dtype="<U8")
    phase[:n_base] = "baseline"
    tau_up, tau_down = np.arange(n_ramp) / n_ramp, np.arange(n_ret) / n_ret
    t_up, t_down = n_ramp / rate, n_ret / rate  # ramp durations on the sample grid, s
    profile = np.concatenate([min_jerk(tau_up), np.ones(n_hold), 1.0 - min_jerk(tau_down)])
    profile_v = np.concatenate([min_jerk(tau_up, 1) / t_up, np.zeros(n_hold), -min_jerk(tau_down, 1) / t_down])
    profile_a = np.concatenate([min_jerk(tau_up, 2) / t_up**2, np.zeros(n_hold), -min_jerk(tau_down, 2) / t_down**2])
    vel = np.zeros((n, dof))
    acc = np.zeros((n, dof))
    labels = np.array(["ramp"] * n_ramp + ["hold"] * n_hold + ["return"] * n_ret)
    for k, (angle, amp) in enumerate(order):
        on = n_base + k * (n_epoch + n_rest)
        u = units[int(angle)]
        disp[on : on + n_epoch] = amp * profile[:, None] * u
        vel[on : on + n_epoch] = amp * profile_v[:, None] * u
        acc[on : on + n_epoch] = amp * profile_a[:, None] * u
        epoch[on : on + n_epoch] = k
        phase[on : on + n_epoch] = labels
    t = np.arange(n) / rate
    def azimuth(u):
        deg = float(np.degrees(np.arctan2(u[1] if u.size > 1 else 0.0, u[0])))
        return float(180.0 - ((180.0 - deg) % 360.0))

    epochs = tuple(
        Epoch(
            index=e.index,
            onset=e.onset,
            hold_start=e.hold_start,
            hold_end=e.hold_end,
            end=e.end,
            direction_deg=(float(180.0 - ((180.0 - echoed[order[e.index][0]]) % 360.0)) if dof == 2
                           else azimuth(units[order[e.index][0]])),
            amplitude=float(order[e.index][1]),
            direction=tuple(float(v) for v in units[order[e.index][0]]),
        )
        for e in epochs_from_labels(t, epoch, phase)
    )
    options = {
        "protocol": "ramp-hold",
        "dof": dof,
        ("directions_deg" if dof != 3 else "directions"): echoed,
        "amplitude_m": [float(a) for a in amps],
        "ramp_s": ramp,
        "hold_s": hold,
        "return_s": return_time,
        "rest_s": rest,
        "repetitions": int(repetitions),
        "baseline_s": baseline,
        "rate_hz": rate,
        "randomize": bool(randomize),
        "seed": seed,
    }
    return Schedule(t=t, displacement=disp, epoch=epoch, phase=phase, epochs=epochs, rate=float(rate), options=options,
                    velocity=vel, acceleration=acc)


#: The command columns of a schedule file, in order.
_COMMANDS = ("x_cmd", "y_cmd", "z_cmd")


def pulses(amplitude: float = 0.03, *, width: float = 0.05, ramp: float = 0.01, interval: float = 1.0,
           jitter: float = 0.25, count: int = 40, baseline: float = 0.5, rate: float = 1000.0,
           seed: int | None = 0) -> Schedule:
    """Position pulses of one joint (the classic ankle protocol, e.g. 0.03 rad for 50 ms): ramp-and-hold
    steps of alternating sign, `width` s long (ramps of `ramp` s each way), `count` of them, the rest
    between them `interval` s on average with a uniform `jitter` (a fraction of it) so that a reflex cannot
    anticipate them. A `Schedule` of one degree of freedom (``dof=1``)."""
    if not (0 < jitter < 1):
        raise ScheduleError(f"invalid value for the 'jitter' parameter: expected in (0, 1), but got {jitter!r}")
    hold = width - 2 * ramp
    if not hold > 0:
        raise ScheduleError(f"invalid value for the 'width' parameter: must exceed the two ramps ({2 * ramp:g} s), "
                            f"but got {width!r}")
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(int(count)):
        rest = interval * (1.0 + jitter * (2.0 * rng.random() - 1.0))
        one = ramp_and_hold([0.0 if k % 2 == 0 else 180.0], amplitude, ramp=ramp, hold=hold, return_time=ramp,
                            rest=rest, repetitions=1, baseline=baseline if k == 0 else 1.0 / rate, rate=rate,
                            randomize=False, seed=None, dof=1)
        parts.append(one)
    n = sum(p.t.size for p in parts)
    disp, vel, acc = (np.concatenate([getattr(p, a) for p in parts]) for a in ("displacement", "velocity", "acceleration"))
    phase = np.concatenate([p.phase for p in parts])
    phase[phase == "baseline"] = "rest"
    phase[: parts[0].t.size][parts[0].phase == "baseline"] = "baseline"
    epoch = label_epochs(phase)
    t = np.arange(n) / rate
    epochs = epochs_from_labels(t, epoch, phase, disp)
    options = {"protocol": "pulses", "dof": 1, "amplitude_m": float(amplitude), "width_s": width, "ramp_s": ramp,
               "interval_s": interval, "jitter": jitter, "count": int(count), "baseline_s": baseline, "rate_hz": rate,
               "seed": seed}
    return Schedule(t=t, displacement=disp, epoch=epoch, phase=phase, epochs=epochs, rate=float(rate), options=options,
                    velocity=vel, acceleration=acc)


def write_schedule(schedule: Schedule, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Write a schedule a robot controller can replay.

    ``.csv`` gets columns ``t, x_cmd[, y_cmd[, z_cmd]], epoch, phase`` (s, m; as many commands as the
    schedule has degrees of freedom) and a sidecar JSON with the same stem holding the generator's options;
    ``.json`` holds both in one object.
    """
    import pandas as pd  # loaded by the commands that write or read schedules

    path = Path(path)
    names = _COMMANDS[: schedule.dof]
    frame = pd.DataFrame({"t": schedule.t, **{c: schedule.displacement[:, k] for k, c in enumerate(names)},
                          "epoch": schedule.epoch, "phase": schedule.phase})
    meta = {"units": {"t": "s", **{c: "m" for c in names}}, "rate_hz": schedule.rate, "options": schedule.options}
    if path.suffix.lower() == ".json":
        with atomic_path(path, force=force) as tmp:
            tmp.write_text(json.dumps({**meta, "samples": frame.to_dict(orient="list")}))
        return path
    if path.suffix.lower() != ".csv":
        raise ScheduleError(f"{path}: unsupported schedule format {path.suffix!r}; expected .csv or .json")
    side = path.with_suffix(".json")
    with atomic_path(path, force=force) as tmp, atomic_path(side, force=force) as tmp_side:
        frame.to_csv(tmp, index=False, float_format="%.10g")
        tmp_side.write_text(json.dumps(meta, indent=2))
    return path


def schedule_files(path: str | os.PathLike) -> list[Path]:
    """Every file `write_schedule(schedule, path)` writes: a .json alone, or a .csv and its sidecar JSON."""
    path = Path(path)
    return [path] if path.suffix.lower() == ".json" else [path, path.with_suffix(".json")]


def read_schedule(path: str | os.PathLike) -> Schedule:
    """Read a schedule written by `write_schedule` (or any CSV with its columns)."""
    import pandas as pd

    path = Path(path)
    try:
        if path.suffix.lower() == ".json":
            obj = json.loads(path.read_text())
            frame = pd.DataFrame(obj["samples"])
            options = obj.get("options", {})
        else:
            frame = pd.read_csv(path)
            side = path.with_suffix(".json")
            options = json.loads(side.read_text()).get("options", {}) if side.exists() else {}
    except FileNotFoundError:
        raise ScheduleError(f"{path}: no such file") from None
    except (OSError, ValueError, KeyError, pd.errors.ParserError) as exc:
        raise ScheduleError(f"{path}: not a readable schedule ({exc})") from None
    missing = [c for c in ("t", "x_cmd") if c not in frame.columns]
    if missing:
        raise ScheduleError(f"{path}: missing column(s) {', '.join(missing)}; expected t, x_cmd[, y_cmd[, z_cmd]][, "
                            "epoch, phase]")
    names = [c for c in _COMMANDS if c in frame.columns]
    if names != list(_COMMANDS[: len(names)]):
        raise ScheduleError(f"{path}: command columns {', '.join(names)}: expected x_cmd, then y_cmd, then z_cmd")
    if "phase" not in frame.columns:
        raise ScheduleError(f"{path}: no 'phase' column; a schedule needs its phase labels")
    t = frame["t"].to_numpy(float)
    if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ScheduleError(f"{path}: column 't' must be finite and strictly increasing")
    disp = frame[names].to_numpy(float)
    if not np.all(np.isfinite(disp)):
        raise ScheduleError(f"{path}: {'/'.join(names)} contain non-finite values")
    phase = frame["phase"].astype(str).to_numpy()
    try:
        epoch = frame["epoch"].fillna(-1).to_numpy(np.int64) if "epoch" in frame.columns else label_epochs(phase)
        epochs = epochs_from_labels(t, epoch, phase, disp)
    except ValueError as exc:
        raise ScheduleError(f"{path}: {exc}") from None
    rate = float(1.0 / np.median(np.diff(t)))
    return Schedule(t=t, displacement=disp, epoch=epoch, phase=phase, epochs=epochs, rate=rate, options=options)
