"""Epochs of a ramp-and-hold recording that has no phase markers.

Where a log has no phase labels, epochs come from a schedule file
(`labels_from_schedule`) or are detected from the displacement itself
(`detect_epochs`), in this way:

1. The reference is the commanded position when logged, else the measured one,
   smoothed by a centred 5-sample moving average. Its rest position is the
   median of the first `baseline` seconds (default 0.2 s) and r(t) is the
   distance from it.
2. A is the 99th percentile of r, the step amplitude. The noise floor s is
   1.4826 * MAD of the smoothed r's sample-to-sample differences divided by
   sqrt(2); the recording has no perturbation when A < 20 s.
3. Excursions are runs with r > 0.2 A (steps smaller than a fifth of the
   largest are not found), merged across gaps under 20 ms and kept when
   longer than 20 ms. Each has its own plateau level r_p, the median of r over
   its samples above 0.9 of its peak.
4. An epoch's end is the first sample after its excursion with
   r <= q = max(0.01 r_p, 5 s) (the quiet threshold). Its onset is the last
   sample before the excursion with r <= q, moved earlier by 15 % of the rise
   time from there to the plateau: a smooth ramp is still under 1 % of its
   amplitude for a tenth of its duration, and the static estimator's baseline
   window, which ends at the onset, must not take in the ramp's inertial force.
5. Its hold (plateau) is the first to last sample of the excursion with
   |r - r_p| <= max(0.005 r_p, 5 s); the hold is then shrunk by a guard of
   20 ms at each end (at most a quarter of the plateau, so a 50 ms pulse keeps
   half of it) so that no ramp samples enter it (a min-jerk ramp of
   0.1 s is within 1 % of its plateau for about 10 ms).
6. Samples before the first onset are ``baseline``, between epochs ``rest``.

Before it cuts epochs, `perturbation_kind` decides whether the recording is a
ramp-and-hold at all (issue 16: a broadband stochastic log was cut into 4-8
false "epochs"). With the excursions of step 3, each excursion is a *hold*
when at least `HOLD_FRACTION` (0.4) of its samples lie on its plateau (step 5's
band) and the displacement keeps its direction there (the mean unit vector of
those samples has length >= `COHERENCE`, 0.9: a 1-D PRBS sits at |x| = a but
flips sign). The recording is ramp-and-hold when at least half its excursions
are holds and, with two or more, the median quiet time between them is at
least `MIN_REST_S` (0.1 s), and the excursions last about as long as each other
(the coefficient of variation of their durations at most `MAX_DURATION_CV`,
0.5: a protocol repeats its ramp, hold and return, where the runs of a
pseudo-random binary sequence are a geometric mixture of its switching
interval: CV 0.85-1.09 over REKLAB's five real ankle records, whose 150 ms and
longer runs at one level read as holds); else it is a continuous perturbation
(stochastic, multisine, PRBS), which has no epochs. Measured over the project's generators: a hold
fraction of 0.73-0.81 for ramp-and-hold (2-16 mm, 20-200 um encoder noise),
at most 0.17 for Gaussian, PRBS and multisine perturbations (5-30 Hz, 1-5 mm),
with quiet times of 0.56 s against at most 0.05 s (tests/protocols/
test_classification.py runs 200 seeded records of each kind).

On the standard protocol (min-jerk ramps of 0.1 s, 8 mm, 20 µm encoder noise)
the onset is found within a few ms before the true ramp start and the hold
inside the true hold, covering more than 90 % of it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import RecordingError
from .recording import Recording
from .schedule import Schedule

__all__ = ["detect_phases", "perturbation_kind", "with_epochs", "with_command", "labels_from_schedule",
           "HOLD_FRACTION", "COHERENCE", "MIN_REST_S", "MAX_DURATION_CV", "PERTURBATION_KINDS"]

#: See the module docstring: the share of an excursion on its plateau, the steadiness of its direction there,
#: and the quiet time between excursions, that make a ramp-and-hold.
HOLD_FRACTION = 0.4
COHERENCE = 0.9
MIN_REST_S = 0.1
MAX_DURATION_CV = 0.5
#: What `perturbation_kind` says of a recording.
PERTURBATION_KINDS = ("ramp-hold", "continuous", "none")


def _moving_average(x: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    if x.shape[0] < k:
        return x.copy()
    kernel = np.ones(k) / k
    out = np.column_stack([np.convolve(x[:, j], kernel, mode="same") for j in range(x.shape[1])])
    h = k // 2
    out[:h], out[-h:] = x[:h], x[-h:]
    return out


def _runs(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(start, stop) index pairs of the True runs of `mask`, stop exclusive."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.column_stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)])


def _excursions(t: NDArray, x: NDArray, baseline: float):
    """(rate, displacement from rest (n, d), distance r, amplitude A, noise floor s, excursions) of steps 1-3."""
    rate = 1.0 / float(np.median(np.diff(t)))
    x = x[:, None] if x.ndim == 1 else x
    xs = _moving_average(x, 5)
    n0 = max(3, int(round(baseline * rate)))
    disp = xs - np.median(xs[:n0], axis=0)
    r = np.sqrt(np.sum(disp**2, axis=1))
    amp = float(np.percentile(r, 99))
    dr = np.diff(r)
    noise = 1.4826 * float(np.median(np.abs(dr - np.median(dr)))) / np.sqrt(2.0)
    runs = _runs(r > 0.2 * amp)
    gap, shortest = int(round(0.02 * rate)), int(round(0.02 * rate))  # an ankle's 50 ms pulse is an excursion
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] < gap:
            merged[-1][1] = b
        else:
            merged.append([int(a), int(b)])
    return rate, disp, r, amp, noise, [m for m in merged if m[1] - m[0] >= shortest]


def _plateau(r_seg: NDArray, noise: float) -> tuple[float, NDArray[np.bool_]]:
    """(plateau level, mask of the excursion's samples on it): steps 3 and 5."""
    level = float(np.median(r_seg[r_seg >= 0.9 * r_seg.max()]))
    return level, np.abs(r_seg - level) <= max(0.005 * level, 5 * noise)


def perturbation_kind(t: ArrayLike, reference: ArrayLike, *, baseline: float = 0.2) -> str:
    """'ramp-hold', 'continuous' (stochastic, multisine) or 'none' (nothing stands out of the noise): see
    the module docstring."""
    t = np.asarray(t, dtype=float)
    rate, disp, r, amp, noise, merged = _excursions(t, np.asarray(reference, dtype=float), baseline)
    if not amp > 20 * noise or amp == 0.0 or not merged:
        return "none"
    holds = []
    for a, b in merged:
        _, flat = _plateau(r[a:b], noise)
        on = disp[a:b][flat]
        unit = on / np.maximum(np.linalg.norm(on, axis=1, keepdims=True), 1e-300)
        coherent = on.shape[0] > 0 and float(np.linalg.norm(unit.mean(axis=0))) >= COHERENCE
        holds.append(flat.mean() >= HOLD_FRACTION and coherent)
    if np.mean(holds) < 0.5:
        return "continuous"
    if len(merged) >= 2:
        gaps = np.array([(merged[k][0] - merged[k - 1][1]) / rate for k in range(1, len(merged))])
        if float(np.median(gaps)) < MIN_REST_S:
            return "continuous"
    if len(merged) >= 4:
        durations = np.array([(b - a) / rate for a, b in merged])
        if float(durations.std() / durations.mean()) > MAX_DURATION_CV:
            return "continuous"
    return "ramp-hold"


def detect_phases(t: ArrayLike, reference: ArrayLike, *, baseline: float = 0.2, guard: float = 0.02,
                  source: str = "<memory>") -> tuple[NDArray[np.str_], NDArray[np.int64]]:
    """Phase labels and epoch numbers of a ramp-and-hold displacement (see the module docstring).

    Raises
    ------
    RecordingError
        If no perturbation stands out of the noise.
    """
    t = np.asarray(t, dtype=float)
    rate, _, r, amp, noise, merged = _excursions(t, np.asarray(reference, dtype=float), baseline)
    if not amp > 20 * noise or amp == 0.0:
        raise RecordingError(f"{source}: no perturbations detected (largest displacement {1e3 * amp:.3g} mm "
                             f"against a noise floor of {1e3 * noise:.3g} mm); give a schedule or phase labels")
    g = int(round(guard * rate))
    n = t.shape[0]
    phase = np.full(n, "rest", dtype="<U8")
    epoch = np.full(n, -1, dtype=np.int64)
    k, first_onset, prev_stop = 0, None, 0
    for m, (a, b) in enumerate(merged):
        seg = r[a:b]
        level, on_plateau = _plateau(seg, noise)
        quiet = max(0.01 * level, 5 * noise)
        before = np.flatnonzero(r[prev_stop:a] <= quiet)
        onset = prev_stop + int(before[-1]) + 1 if before.size else prev_stop
        nxt = merged[m + 1][0] if m + 1 < len(merged) else n
        after = np.flatnonzero(r[b:nxt] <= quiet)
        stop = b + int(after[0]) if after.size else nxt
        flat = np.flatnonzero(on_plateau)
        if flat.size == 0:
            continue
        onset = max(prev_stop, onset - int(round(0.15 * (a + int(flat[0]) - onset))))  # see step 4
        g_ = min(g, (int(flat[-1]) - int(flat[0])) // 4)  # a short pulse's plateau keeps half its length
        h0, h1 = a + int(flat[0]) + g_, a + int(flat[-1]) - g_
        if h1 - h0 < 2:
            continue
        phase[onset:h0] = "ramp"
        phase[h0 : h1 + 1] = "hold"
        phase[h1 + 1 : stop] = "return"
        epoch[onset:stop] = k
        first_onset = onset if first_onset is None else first_onset
        prev_stop = stop
        k += 1
    if k == 0:
        raise RecordingError(f"{source}: displacements found, but none with a hold plateau; give a schedule or phase labels")
    phase[:first_onset] = "baseline"
    return phase, epoch


def labels_from_schedule(recording: Recording, schedule: Schedule) -> tuple[NDArray[np.str_], NDArray[np.int64]]:
    """Phase and epoch labels of the schedule sample nearest in time to each recorded sample.

    The schedule's t = 0 is the recording's t = 0.
    """
    idx = np.clip(np.searchsorted(schedule.t, recording.t - 0.5 / schedule.rate), 0, schedule.t.size - 1)
    outside = (recording.t < schedule.t[0] - 1.0 / schedule.rate) | (recording.t > schedule.t[-1] + 1.0 / schedule.rate)
    phase = np.where(outside, "rest", schedule.phase[idx])
    epoch = np.where(outside, -1, schedule.epoch[idx])
    return phase, epoch


def with_command(recording: Recording, schedule: Schedule) -> Recording:
    """`recording` with the schedule's displacement, interpolated onto its samples, as the commanded position.

    The schedule's t = 0 is the recording's t = 0; outside the schedule the command is its first or last
    value. The command is the displacement plus the recording's first position (only its variation matters
    to its use as an instrument).
    """
    disp = np.column_stack([np.interp(recording.t, schedule.t, schedule.displacement[:, k]) for k in range(2)])
    return Recording(t=recording.t, position=recording.position, force=recording.force,
                     commanded=disp + recording.position[0], joint_angles=recording.joint_angles,
                     epoch=recording.epoch, phase=recording.phase,
                     metadata={**recording.metadata, "command_from": "schedule"})


def with_epochs(recording: Recording, schedule: Schedule | None = None) -> Recording:
    """`recording` with phase labels: its own, else from `schedule`, else detected.

    ``metadata["epochs_from"]`` says which: ``labels``, ``schedule`` or ``detected``. A recording without
    labels that `perturbation_kind` finds continuous (stochastic, multisine) is returned without epochs,
    ``metadata["perturbation"] = "continuous"`` (``epochs_from``: ``none``).
    """
    if recording.phase is not None:
        if "epochs_from" in recording.metadata:
            return recording
        return Recording(t=recording.t, position=recording.position, force=recording.force,
                         commanded=recording.commanded, joint_angles=recording.joint_angles, epoch=recording.epoch,
                         phase=recording.phase, metadata={**recording.metadata, "epochs_from": "labels"})
    if schedule is not None:
        phase, epoch = labels_from_schedule(recording, schedule)
        how = "schedule"
    else:
        ref = recording.commanded if recording.commanded is not None else recording.position
        if recording.metadata.get("perturbation") == "continuous" or perturbation_kind(recording.t, ref) == "continuous":
            if recording.metadata.get("perturbation") == "continuous":
                return recording
            return Recording(t=recording.t, position=recording.position, force=recording.force,
                             commanded=recording.commanded, joint_angles=recording.joint_angles,
                             metadata={**recording.metadata, "perturbation": "continuous", "epochs_from": "none"})
        phase, epoch = detect_phases(recording.t, ref, source=recording.source)
        how = "detected"
    return Recording(t=recording.t, position=recording.position, force=recording.force, commanded=recording.commanded,
                     joint_angles=recording.joint_angles, epoch=epoch, phase=phase,
                     metadata={**recording.metadata, "epochs_from": how})
