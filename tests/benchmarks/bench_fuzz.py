"""The long fuzz run: the properties of tests/reports/test_fuzz.py with many fresh random examples.

The suite runs each property on 25 derandomised examples (under a minute in
all). This runs them on `--examples` new random examples each (default 300),
single-process, and prints pytest's summary and the time taken; hypothesis
prints the smallest failing example of any property that fails.

    python tests/benchmarks/bench_fuzz.py [--examples 300] [-k damaged_mcap]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--examples", type=int, default=300)
    ap.add_argument("-k", default=None, help="only the properties matching this pytest expression")
    args = ap.parse_args()
    env = dict(os.environ, SPRINGLIKE_FUZZ_EXAMPLES=str(args.examples), SPRINGLIKE_FUZZ_RANDOM="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider",
           str(ROOT / "tests" / "reports" / "test_fuzz.py"), "--hypothesis-show-statistics"]
    if args.k:
        cmd += ["-k", args.k]
    t0 = time.perf_counter()
    code = subprocess.call(cmd, cwd=ROOT, env=env)
    print(f"{args.examples} random examples per property: pytest exit {code}, {time.perf_counter() - t0:.0f} s")
    sys.exit(code)


if __name__ == "__main__":
    main()
