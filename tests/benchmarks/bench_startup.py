"""Start-up time of the command line against a named baseline, in one run: `python -c "import numpy,
scipy.linalg"` (the floor any scientific command pays), then `springlike --help`, `springlike fit --help`,
and `springlike fit rec.csv` on a 40-epoch ramp-and-hold CSV (the import of the fit's libraries plus the fit).

    python tests/benchmarks/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _time(cmd: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=False)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "rec.csv"
        code = ("from protocols import ramp_and_hold, write_recording; from synthetic import LinearSubject; "
                f"write_recording(LinearSubject(K=[[300.0, 20.0], [50.0, 200.0]]).simulate(ramp_and_hold(repetitions=5, seed=1), seed=2), {str(rec)!r})")
        subprocess.run([py, "-c", code], check=True)
        base = _time([py, "-c", "import numpy, scipy.linalg"], args.repeats)
        rows = [("import numpy, scipy.linalg (baseline)", base),
                ("springlike --help", _time([py, "-m", "reports.cli", "--help"], args.repeats)),
                ("springlike fit --help", _time([py, "-m", "reports.cli", "fit", "--help"], args.repeats)),
                ("springlike fit rec.csv (40 epochs)", _time([py, "-m", "reports.cli", "fit", str(rec)], args.repeats))]
    print(f"{'command':<40} {'median s':>9} {'- baseline':>11}")
    for name, t in rows:
        print(f"{name:<40} {t:>9.3f} {t - base:>+11.3f}")


if __name__ == "__main__":
    main()
