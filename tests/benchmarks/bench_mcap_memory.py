"""Peak memory of reading a whole MCAP recording, against the finished Recording's arrays.

Writes a ROS 2 log (WrenchStamped + PoseStamped at 1 kHz, phase markers of a
ramp-and-hold protocol, zstd chunks of 1 MiB), then reads it with
``protocols.read_mcap`` in a fresh process and prints

- the bytes of the finished Recording's arrays (t, position, force, phase, epoch): the baseline;
- the peak of numpy's and Python's allocations during the read (tracemalloc), per sample and as a
  ratio to the baseline; the target is at most 2x the baseline plus one chunk;
- the growth of the process's peak resident set over the read (VmHWM after a reset, Linux), for comparison.

    python tests/benchmarks/bench_mcap_memory.py [--minutes 20]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHUNK_BYTES = 1 << 20

_CHILD = r"""
import json, sys, tracemalloc
from protocols import read_mcap

def status(key):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith(key))

path = sys.argv[1]
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # resets VmHWM, the peak resident set, to the current one
rss0 = status("VmRSS:")
tracemalloc.start()
rec = read_mcap(path)
_, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
arrays = [rec.t, rec.position, rec.force, rec.phase, rec.epoch]
print(json.dumps({"n": rec.n_samples, "finished": sum(a.nbytes for a in arrays if a is not None),
                  "peak": peak, "rss_growth": status("VmHWM:") - rss0}))
"""


def make_log(path: Path, minutes: float) -> int:
    from protocols import Recording, write_mcap

    n = int(minutes * 60 * 1000)
    rng = np.random.default_rng(0)
    cycle = np.array(["ramp"] * 100 + ["hold"] * 400 + ["return"] * 100 + ["rest"] * 400)
    phase = np.concatenate([["baseline"] * 1000, np.resize(cycle, n - 1000)])
    rec = Recording(t=np.arange(n) / 1000.0, position=0.4 + 1e-3 * rng.standard_normal((n, 2)),
                    force=rng.standard_normal((n, 2)), phase=phase)
    write_mcap(rec, path)
    return n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.mcap"
        n = make_log(path, args.minutes)
        out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    budget = 2 * r["finished"] + CHUNK_BYTES
    print(f"{args.minutes:g} min at 1 kHz: {n} samples, {r['n']} read")
    print(f"finished Recording arrays (baseline): {r['finished'] / 2**20:8.1f} MiB  {r['finished'] / n:6.1f} B/sample")
    print(f"peak during the read (tracemalloc):   {r['peak'] / 2**20:8.1f} MiB  {r['peak'] / n:6.1f} B/sample  "
          f"{r['peak'] / r['finished']:.2f}x the baseline")
    print(f"budget, 2x baseline + one chunk:      {budget / 2**20:8.1f} MiB  -> {'met' if r['peak'] <= budget else 'NOT met'}")
    print(f"peak RSS growth over the read:        {r['rss_growth'] / 2**20:8.1f} MiB  {r['rss_growth'] / n:6.1f} B/sample")


if __name__ == "__main__":
    main()
