"""Size budgets: what a command is about to make, worked out before it allocates or writes anything.

Each limit is documented here and in the docs (docs/index.md); a request above it is one
line naming the option to change, not a MemoryError, a full disk or an
hours-long run discovered at the end.

- `MAX_SIMULATION_BYTES`: the memory a simulation is about to take
  (``synth``, ``synth population --batch``, `synthetic.simulate`). The
  simulator keeps every subject's states, commands and outputs in memory;
  measured with tracemalloc: 1250 B per sample for one arm subject, 312 B
  per sample and subject in a batch of 4, 643 B for a linear subject. The
  estimate, `simulation_bytes`, is 320 B x samples x (subjects + 3).
- `MAX_POPULATION_SAMPLES`: samples written by one ``synth population``
  (``--n`` x the protocol's samples).
- `MAX_DESIGN_SECONDS`: the default time budget of a ``design`` that simulates
  fits (``--cascade``), estimated from its number of simulated samples at the
  cost per sample measured on the CI machine size (``--max-seconds`` raises
  it). A design estimated above a minute shows a progress bar on a terminal.
- The estimated output of ``synth population`` must fit in the free space of
  the output's file system, at `BYTES_PER_SAMPLE` of the chosen format (upper
  bounds: measured 99-170 B for CSV, 46-80 for Parquet, 80-111 for MCAP,
  without and with joint angles).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from .errors import SpringlikeError

__all__ = ["BudgetError", "MAX_SIMULATION_BYTES", "MAX_POPULATION_SAMPLES", "BYTES_PER_SAMPLE", "MAX_DESIGN_SECONDS",
           "check_budget", "check_free_space", "check_simulation", "check_seconds", "largest_batch", "simulation_bytes"]

MAX_SIMULATION_BYTES = 8 << 30
MAX_POPULATION_SAMPLES = 1_000_000_000
BYTES_PER_SAMPLE = {"csv": 200, "parquet": 100, "mcap": 150}
MAX_DESIGN_SECONDS = 600.0


class BudgetError(SpringlikeError, ValueError):
    """A request larger than a documented size limit."""


def check_budget(what: str, amount: float, limit: float, hint: str) -> None:
    """Refuse `amount` of `what` above `limit`; `hint` says which option to change."""
    if not amount <= limit:
        raise BudgetError(f"{what}: {amount:,.0f} is more than the limit of {limit:,.0f}; {hint}")


def simulation_bytes(n_samples: int, n_subjects: int) -> float:
    """Estimated peak memory of simulating `n_subjects` together over `n_samples` schedule samples."""
    return 320.0 * n_samples * (n_subjects + 3)


def largest_batch(n_samples: int) -> int:
    """The most subjects `simulation_bytes` lets one simulation over `n_samples` take (at least 1)."""
    return max(1, int(MAX_SIMULATION_BYTES // (320.0 * n_samples)) - 3)


def check_simulation(n_samples: int, n_subjects: int, hint: str) -> None:
    """Refuse a simulation whose estimated memory exceeds `MAX_SIMULATION_BYTES`."""
    need = simulation_bytes(n_samples, n_subjects)
    if need > MAX_SIMULATION_BYTES:
        raise BudgetError(f"simulating {n_subjects:,} subject(s) over {n_samples:,} samples would take about "
                          f"{need / 2**30:,.1f} GiB of memory, more than the limit of "
                          f"{MAX_SIMULATION_BYTES / 2**30:g} GiB; {hint}")


def check_free_space(folder: str | Path, n_bytes: float, hint: str) -> None:
    """Refuse to write an estimated `n_bytes` into `folder` when its file system has less free space."""
    p = Path(folder).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        free = shutil.disk_usage(p).free
    except OSError:
        return  # the write itself will say what is wrong
    if n_bytes > free:
        raise BudgetError(f"{folder}: the output would take about {n_bytes / 2**30:,.1f} GiB and the disk has "
                          f"{free / 2**30:,.1f} GiB free; {hint}")


def check_seconds(what: str, seconds: float, limit: float, hint: str) -> None:
    """Refuse work estimated at `seconds` above `limit` s; `hint` names the largest request that fits."""
    if not seconds <= limit:
        raise BudgetError(f"{what} would take about {seconds:,.0f} s, more than the limit of {limit:,.0f} s "
                          f"(--max-seconds); {hint}")
