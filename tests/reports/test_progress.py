"""Issue 29, item 3: the long commands show a progress bar (tqdm, on stderr: the count, the rate, the time
left) when stderr is a terminal, and nothing when it is not (a log file, a pipe, CI)."""

import os
import shutil
import struct
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")


def _springlike():
    exe = shutil.which("springlike")
    return [exe] if exe else [sys.executable, "-c", "import sys; from reports import main; sys.exit(main())"]


def _run(argv, cwd, *, terminal: bool) -> tuple[int, str]:
    """Run springlike with stderr on a pseudo-terminal (`terminal`) or a pipe; return (status, stderr)."""
    if not terminal:
        proc = subprocess.run(_springlike() + argv, cwd=cwd, capture_output=True, text=True, timeout=300)
        return proc.returncode, proc.stderr
    import fcntl
    import pty
    import termios

    main, child = pty.openpty()
    fcntl.ioctl(child, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal 100 columns wide
    proc = subprocess.Popen(_springlike() + argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=child)
    os.close(child)
    chunks = []
    while True:
        try:
            data = os.read(main, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(main)
    return proc.wait(timeout=300), b"".join(chunks).decode("utf-8", "replace")


@pytest.mark.parametrize("terminal", [True, False], ids=["terminal", "pipe"])
def test_population_and_report_show_progress_on_a_terminal_only(tmp_path, terminal):
    # a short ramp-and-hold (4 directions, 3.4 s) so that the two simulations and fits take seconds
    status, err = _run(["protocol", "ramp-hold", "--directions", "4", "--repetitions", "1", "--rest", "0.2",
                        "--hold", "0.4", "--ramp", "0.1", "--return-time", "0.1", "--baseline", "0.2", "-o", "short.csv"],
                       tmp_path, terminal=False)
    assert status == 0, err
    status, err = _run(["synth", "population", "--n", "2", "--protocol", "short.csv", "-o", "pop", "--seed", "1"],
                       tmp_path, terminal=terminal)
    assert status == 0, err
    bar = "2/2" in err and "subject" in err
    assert bar == terminal, err
    recs = sorted(str(p) for p in (tmp_path / "pop").glob("*.csv"))
    status, err = _run(["report", *recs, "--out", "study", "--workers", "1"], tmp_path, terminal=terminal)
    assert status == 0, err
    assert ("2/2" in err and "rec" in err) == terminal, err
    if terminal:
        assert "it/s" in err or "s/rec" in err or "rec/s" in err  # the rate
