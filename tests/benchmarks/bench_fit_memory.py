"""Peak memory of a whole `springlike fit` (read and fit), against the recording's arrays (issue 24, item 6).

For each reader and the dynamic, frf and static methods: a 10-minute 1 kHz recording and a 20 s one are
written in the format, `springlike fit FILE --method M` runs in a fresh process for each, and the process's
peak resident set (VmHWM) is read at the end. Printed: the peak of the long fit above the short one's (which
holds the interpreter, the imports and a small fit), divided by the long recording's arrays (t, position,
force, commanded, phase, epoch as the reader returns them). Target: at most 3x, for every reader and method.

    python tests/benchmarks/bench_fit_memory.py [--minutes 10] [--formats csv,parquet,mcap,mat,c3d,db3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_CHILD = r"""
import json, sys
from reports import main
from protocols import read_recording

code = main(["fit", sys.argv[1], "--method", sys.argv[2], "--format", "json"] + sys.argv[3:])
with open("/proc/self/status") as f:
    peak = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM:"))
print(json.dumps({"code": code, "peak": peak}), file=sys.stderr)
"""


def _arrays(path: str) -> int:
    from protocols import read_recording

    rec = read_recording(path)
    arrays = [rec.t, rec.position, rec.force, rec.commanded, rec.phase, rec.epoch, rec.joint_angles]
    return sum(a.nbytes for a in arrays if a is not None)


def _recordings(folder: Path, seconds: float, fmt: str) -> dict[str, str]:
    """A stochastic recording (dynamic, frf) and a ramp-and-hold one (static) of about `seconds`, in `fmt`."""
    from protocols import ramp_and_hold, stochastic, write_recording
    from synthetic import LinearSubject

    subject = LinearSubject(K=[[300.0, 20.0], [50.0, 200.0]], B=[[6.0, 0.0], [0.0, 5.0]], M=[[1.2, 0.0], [0.0, 1.1]])
    reps = max(1, int(round(seconds / 9.7)))  # 8 directions x 1.2 s per repetition, plus the baseline
    recs = {"stochastic": subject.simulate(stochastic(0.002, 10.0, seconds, seed=1), seed=1),
            "ramp": subject.simulate(ramp_and_hold(repetitions=reps, seed=1), seed=1)}
    out = {}
    for kind, rec in recs.items():
        if fmt == "db3":
            sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
            from tests.protocols.bag_helpers import messages, write_rosbag2

            bag = folder / f"{kind}_{seconds:g}"
            write_rosbag2(messages(rec), bag)
            out[kind] = str(next(bag.glob("*.db3")))
        else:
            out[kind] = str(write_recording(rec, folder / f"{kind}_{seconds:g}.{fmt}"))
    return out


def _peak(path: str, method: str) -> int:
    proc = subprocess.run([sys.executable, "-c", _CHILD, path, method], capture_output=True, text=True)
    last = json.loads(proc.stderr.strip().splitlines()[-1])
    if last["code"] != 0:
        raise SystemExit(f"fit {path} --method {method} failed: {proc.stderr}")
    return last["peak"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--formats", default="csv,parquet,mcap,mat,c3d,db3")
    args = parser.parse_args()
    print(f"{'format':<8} {'method':<8} {'arrays MiB':>10} {'peak 20 s':>10} {'peak long':>10} {'above':>8} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in args.formats.split(","):
            folder = Path(tmp) / fmt
            folder.mkdir()
            short, long_ = _recordings(folder, 20.0, fmt), _recordings(folder, 60.0 * args.minutes, fmt)
            for method, kind in (("dynamic", "stochastic"), ("frf", "stochastic"), ("static", "ramp")):
                arrays = _arrays(long_[kind])
                p0, p1 = _peak(short[kind], method), _peak(long_[kind], method)
                mib = 2.0**20
                print(f"{fmt:<8} {method:<8} {arrays / mib:>10.1f} {p0 / mib:>10.1f} {p1 / mib:>10.1f} "
                      f"{(p1 - p0) / mib:>8.1f} {(p1 - p0) / arrays:>6.2f}", flush=True)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
