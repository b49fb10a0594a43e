"""The ``springlike`` command line: a thin layer over the library (the composition root).

``main(argv) -> int``: 0 on success, 2 on bad usage or bad input (one line on
stderr), 1 on an internal error. This module parses and dispatches; the
commands (`reports.commands`) and the libraries they use load only after the
arguments are parsed, so ``--help`` and a usage error cost no pandas, cvxpy,
matplotlib or scipy.stats (tests/test_startup.py).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import traceback
import warnings

from protocols.budget import MAX_DESIGN_SECONDS
from protocols.errors import NOT_ABOUT_THE_DATA, SpringlikeError, SpringlikeWarning, one_line
from protocols.version import SPRINGLIKE_VERSION

from .argtypes import ALPHA as _ALPHA
from .argtypes import PROFILES, STOCHASTIC_KINDS, TIME_SOURCES
from .argtypes import Parser as _Parser
from .argtypes import fraction as _fraction
from .argtypes import number as _number
from .argtypes import path as _path
from .argtypes import seed as _seed
from .fitting import add_fit_options

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="springlike", description="Endpoint stiffness from perturbation experiments.")
    parser.add_argument("--version", action="version", version=f"springlike {SPRINGLIKE_VERSION}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("demo", help="synthesise a subject, fit its stiffness and write a report folder")
    p.add_argument("--out", type=_path, default="springlike-demo", help="output folder (default ./springlike-demo)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--dof", type=int, choices=(1, 2, 3), default=2,
                   help="1: an ankle-like joint, 2: the arm in the plane (default), 3: a hand in space")

    p = sub.add_parser("protocol", help="write a perturbation schedule a robot can replay")
    psub = p.add_subparsers(dest="protocol", required=True, parser_class=_Parser)
    rh = psub.add_parser("ramp-hold", help="ramp-and-hold steps in several directions")
    rh.add_argument("--dof", type=int, choices=(1, 2, 3), default=2,
                    help="1: one joint (+ and - steps, amplitude in rad), 2: the plane (default), 3: space")
    rh.add_argument("--directions", type=_directions, default=None,
                    help="the plane: number of directions, evenly spaced (default 8); a joint: 2 (+ and -, default) "
                         "or 1 (+); space: axes (the six half-axes, default), diagonals (the cube's eight) or a "
                         "number of directions spread over the sphere (D-optimal)")
    rh.add_argument("--start-deg", type=_number(-360, 360, unit="deg"), default=0.0, help="angle of the first direction, deg")
    rh.add_argument("--amplitude", type=_number(1e-6, 0.5, unit="m or rad"), default=None,
                    help="step amplitude, m (default 0.008), or rad for a joint (default 0.03)")
    rh.add_argument("--ramp", type=_number(0, 60, lo_open=True, unit="s"), default=0.1, help="ramp duration, s")
    rh.add_argument("--hold", type=_number(0, 600, lo_open=True, unit="s"), default=0.5, help="hold duration, s")
    rh.add_argument("--return-time", type=_number(0, 60, lo_open=True, unit="s"), default=0.1, help="return duration, s")
    rh.add_argument("--rest", type=_number(0, 600, lo_open=True, unit="s"), default=0.5, help="rest between epochs, s")
    rh.add_argument("--baseline", type=_number(0, 600, lo_open=True, unit="s"), default=0.5, help="quiet time before the first epoch, s")
    rh.add_argument("--repetitions", type=_number(1, 1000, integer=True), default=5)
    rh.add_argument("--rate", type=_number(1, 1e5, unit="Hz"), default=1000.0, help="sampling rate, Hz")
    rh.add_argument("--no-randomize", action="store_true", help="keep the directions in order")
    rh.add_argument("--seed", type=_seed, default=0)
    rh.add_argument("-o", "--output", type=_path, required=True, help="schedule.csv or schedule.json")
    rh.add_argument("--force", action="store_true")

    pu = psub.add_parser("pulses", help="one joint: brief position pulses of alternating sign at jittered intervals")
    pu.add_argument("--amplitude", type=_number(1e-6, 0.5, unit="rad"), default=0.03, help="pulse amplitude, rad (default 0.03)")
    pu.add_argument("--width", type=_number(0, 10, lo_open=True, unit="s"), default=0.05, help="pulse width, s (default 0.05)")
    pu.add_argument("--ramp", type=_number(0, 10, lo_open=True, unit="s"), default=0.01, help="ramp each way, s (default 0.01)")
    pu.add_argument("--interval", type=_number(0, 600, lo_open=True, unit="s"), default=1.0,
                    help="mean time between pulse onsets, s (default 1)")
    pu.add_argument("--jitter", type=_number(0, 0.9), default=0.25, help="uniform jitter of the interval, a fraction (default 0.25)")
    pu.add_argument("--count", type=_number(1, 100_000, integer=True), default=40, help="number of pulses (default 40)")
    pu.add_argument("--baseline", type=_number(0, 600, lo_open=True, unit="s"), default=0.5, help="quiet time before, s")
    pu.add_argument("--rate", type=_number(1, 1e5, unit="Hz"), default=1000.0, help="sampling rate, Hz")
    pu.add_argument("--seed", type=_seed, default=0)
    pu.add_argument("-o", "--output", type=_path, required=True, help="schedule.csv or schedule.json")
    pu.add_argument("--force", action="store_true")

    st = psub.add_parser("stochastic", help="band-limited Gaussian noise or PRBS, independent x and y")
    st.add_argument("--kind", choices=STOCHASTIC_KINDS, default="gaussian")
    st.add_argument("--rms", type=_number(1e-6, 0.05, unit="m"), default=0.002, help="RMS displacement per axis, m (default 0.002)")
    st.add_argument("--bandwidth", type=_number(0, 1e4, lo_open=True, unit="Hz"), default=10.0, help="low-pass corner, Hz (default 10)")
    st.add_argument("--duration", type=_number(0, 36000, lo_open=True, unit="s"), default=30.0, help="full-strength duration, s (default 30)")
    ms = psub.add_parser("multisine", help="random-phase multisine, x on odd and y on even harmonics")
    ms.add_argument("--rms", type=_number(1e-6, 0.05, unit="m"), default=0.002, help="RMS displacement per axis, m (default 0.002)")
    ms.add_argument("--f-min", type=_number(0, 1e4, lo_open=True, unit="Hz"), default=0.5, help="lowest frequency, Hz (default 0.5)")
    ms.add_argument("--f-max", type=_number(0, 1e4, lo_open=True, unit="Hz"), default=10.0, help="highest frequency, Hz (default 10)")
    ms.add_argument("--period", type=_number(0, 3600, lo_open=True, unit="s"), default=10.0, help="period, s (default 10)")
    ms.add_argument("--periods", type=_number(1, 1000, integer=True), default=3, help="periods at full strength (default 3)")
    for q in (st, ms):
        q.add_argument("--dof", type=int, choices=(1, 2, 3), default=2,
                       help="coordinates perturbed, each independently (default 2: x and y)")
        q.add_argument("--taper", type=_number(0, 600, lo_open=True, unit="s"), default=0.5, help="fade-in and fade-out, s")
        q.add_argument("--baseline", type=_number(0, 600, lo_open=True, unit="s"), default=1.0, help="quiet time before, s")
        q.add_argument("--rest", type=_number(0, 600, lo_open=True, unit="s"), default=1.0, help="quiet time after, s")
        q.add_argument("--rate", type=_number(1, 1e5, unit="Hz"), default=1000.0, help="sampling rate, Hz")
        q.add_argument("--seed", type=_seed, default=0)
        q.add_argument("-o", "--output", type=_path, required=True, help="schedule.csv or schedule.json")
        q.add_argument("--force", action="store_true")

    p = sub.add_parser("synth", help="simulate a synthetic subject (or a population) under a protocol")
    p.add_argument("what", nargs="?", choices=["population"], help="'population' for a seeded population")
    p.add_argument("--subject", type=_path, help="subject JSON, type linear or arm (default: the linearised default arm)")
    p.add_argument("--protocol", type=_path, help="schedule file (default: the standard ramp-and-hold)")
    p.add_argument("-o", "--output", type=_path, required=True, help="rec.csv, rec.parquet or rec.mcap (population: a folder)")
    p.add_argument("--n", type=_number(1, 100_000, integer=True), default=None, help="population: number of subjects (default 10)")
    p.add_argument("--spread", type=_path, help="population: spread JSON (see synthetic.population)")
    p.add_argument("--format", dest="fmt", choices=["csv", "parquet", "mcap"], default=None,
                   help="population: file format of each recording (default csv)")
    p.add_argument("--batch", type=_number(1, 10_000, integer=True), default=None, help="population: subjects simulated together (default 50)")
    p.add_argument("--profile", choices=PROFILES, help="MCAP profile (default ros2)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--force", action="store_true")

    p = sub.add_parser("fit", help="fit the endpoint stiffness of a recording")
    p.add_argument("recording", type=_path)
    add_fit_options(p)
    p.add_argument("--joint-space", action="store_true",
                   help="also print R = J^T K J and its muscle/reflex split (link lengths and posture from the metadata)")
    p.add_argument("--json", dest="json_out", type=_path, help="write the result object to this file")
    p.add_argument("--format", choices=["text", "json"], default="text")
    p.add_argument("--force", action="store_true", help="overwrite the --json (and --nwb) file")
    p.add_argument("--nwb", type=_path, metavar="OUT.nwb",
                   help="also write the recording and this fit as an NWB file (the fit in processing/stiffness)")
    p.add_argument("--report", type=_path, metavar="DIR", help="also write DIR/report.html with the figures and the summary")
    p.add_argument("--strict", action="store_true", help="treat every warning as an error (exit 2)")
    _reader_options(p)

    p = sub.add_parser("report", help="fit many recordings: one table and one HTML page")
    p.add_argument("recordings", nargs="+", type=_path)
    p.add_argument("--out", type=_path, required=True, help="output folder (results.csv, results.parquet, groups.csv, report.html)")
    add_fit_options(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=_number(1, 256, integer=True), help="local worker processes (default: the number of cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask distributed scheduler (the dask extra)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted batch in the same folder")
    p.add_argument("--holm", action="store_true", help="Holm-correct the curl p-values across the batch")
    p.add_argument("--group-by", metavar="KEY", default="condition",
                   help="the metadata key whose values are the conditions of the group statistics (groups.csv; "
                        "default condition)")
    p.add_argument("--strict", action="store_true",
                   help="a recording whose fit warns becomes an error row (and the command exits 2)")
    p.add_argument("--force", action="store_true", help="start over in a folder that holds an earlier batch")
    _reader_options(p)

    p = sub.add_parser("info", help="what a recording file holds, and the fit command that reads it")
    p.add_argument("files", nargs="+", type=_path, metavar="FILE")
    p.add_argument("--format", choices=["text", "json"], default="text")
    _reader_options(p)

    p = sub.add_parser("export", help="share: NWB files (recording, epochs, fit), one DIR/<stem>.nwb per recording",
                       description="Write each recording as DIR/<stem>.nwb (position, force, command and joint angles "
                                   "as TimeSeries, the epochs as the trials table, the metadata); with --method, its "
                                   "fit as well (processing/stiffness).")
    p.add_argument("recordings", nargs="+", type=_path)
    p.add_argument("--nwb", type=_path, metavar="DIR", required=True, help="output folder of the .nwb files")
    add_fit_options(p)
    p.set_defaults(method=None)  # the recording only, unless --method asks for its fit as well
    p.add_argument("--force", action="store_true", help="overwrite existing .nwb files")
    _reader_options(p)

    p = sub.add_parser("design", help="predicted precision of a protocol and its power to detect curl")
    p.add_argument("--protocol", type=_path, help="a ramp-and-hold schedule file (default: compare candidate protocols)")
    p.add_argument("--directions", type=_number(2, 360, integer=True), help="build the protocol: number of directions")
    p.add_argument("--amplitude", type=_number(1e-6, 0.1, unit="m"), help="build the protocol: amplitude, m (rad for a joint; default 0.008)")
    p.add_argument("--repetitions", type=_number(1, 1000, integer=True), help="build the protocol: repetitions (default 5)")
    p.add_argument("--hold", type=_number(0, 600, lo_open=True, unit="s"), help="build the protocol: hold duration, s (default 0.5)")
    p.add_argument("--stiffness", type=_path, help="JSON with K (1x1 in N m/rad for a joint, 2x2 or 3x3 in N/m), or a subject file (its true K); default the demo arm's K")
    p.add_argument("--force-noise", type=_number(1e-6, 100, unit="N"), default=0.1, help="force noise RMS, N (default 0.1)")
    p.add_argument("--force-bandwidth", type=_number(0, 1e4, lo_open=True, unit="Hz"), help="force noise corner, Hz (default: white)")
    p.add_argument("--position-noise", type=_number(0, 0.01, unit="m"), default=20e-6, help="encoder noise RMS, m (default 2e-5)")
    p.add_argument("--stiffness-cv", type=_number(0, 1), default=0.0, help="trial-to-trial stiffness variability (CV)")
    p.add_argument("--curl-ratio", type=_number(1e-3, 10), default=0.1, help="the antisym_ratio to detect (default 0.1)")
    p.add_argument("--power", type=_fraction, default=0.9, help="the wanted power (default 0.9)")
    p.add_argument("--alpha", type=_ALPHA, default=0.05)
    p.add_argument("--optimal", type=_number(2, 200, integer=True), metavar="N", help="also print D- and curl-optimal directions for N epochs")
    g = p.add_argument_group("cascade design (--cascade: a stochastic protocol, intrinsic and reflex pathways)")
    g.add_argument("--cascade", action="store_true", help="predict the reflex K's SE and the bandwidth that separates a 25-40 ms reflex")
    g.add_argument("--rms", type=_number(1e-6, 0.1, unit="m"), default=0.003, help="cascade: perturbation RMS per axis, m (default 0.003)")
    g.add_argument("--bandwidth", type=_number(0, 200, lo_open=True, unit="Hz"), default=15.0, help="cascade: perturbation bandwidth, Hz (default 15)")
    g.add_argument("--duration", type=_number(0, 3600, lo_open=True, unit="s"), default=30.0, help="cascade: record length, s (default 30)")
    g.add_argument("--kind", choices=STOCHASTIC_KINDS, default="gaussian", help="cascade: the perturbation (default gaussian)")
    g.add_argument("--reflex-delay", type=_number(0.005, 0.2, unit="s"), default=0.030, help="cascade: the reflex delay, s (default 0.03)")
    g.add_argument("--estimate-delay", action="store_true",
                   help="cascade: predict for fits that estimate the delay (the fit's default; slower: 200 simulated fits)")
    g.add_argument("--draws", type=_number(1, 10_000, integer=True),
                   help="cascade: simulated fits the prediction averages (default 200 with --estimate-delay, else 4)")
    g.add_argument("--reflex-stiffness", type=_path, metavar="JSON",
                   help="cascade, --estimate-delay: the nominal reflex K ({\"K\": ...}, N/m); its curl is the one tested "
                        "(default: a pure curl at --curl-ratio)")
    g.add_argument("--max-seconds", type=_number(1, 86400, unit="s"), default=None,
                   help=f"cascade: refuse a design whose simulated fits would take longer, s (default "
                        f"{MAX_DESIGN_SECONDS:g}); one estimated over a minute shows a progress bar on a terminal")
    p.add_argument("--json", dest="json_out", type=_path, help="write the table as JSON")
    p.add_argument("--plot", type=_path, help="draw power against curl ratio for the protocols (PNG)")
    p.add_argument("--force", action="store_true")
    return parser


def _directions(text: str):
    """--directions: a number, or 'axes' / 'diagonals' (directions in space)."""
    if text in ("axes", "diagonals"):
        return text
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 1 <= value <= 360:
        raise argparse.ArgumentTypeError(f"expected an integer in [1, 360] (or axes, diagonals with --dof 3), "
                                         f"got {text!r}")
    return value


def _reader_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("reader options")
    g.add_argument("--columns", help="column/field mapping, e.g. t=time_s,x=HandX,y=HandY,fx=Fx,fy=Fy")
    g.add_argument("--force-sign", type=float, choices=[1.0, -1.0], help="-1 if the sensor reports the force on the hand")
    g.add_argument("--start", type=_number(0, 1e7, unit="s"), help="read from this time, s")
    g.add_argument("--end", type=_number(0, 1e7, lo_open=True, unit="s"), help="read up to this time, s")
    g.add_argument("--force-topic", help="MCAP: the WrenchStamped topic")
    g.add_argument("--pose-topic", help="MCAP: the PoseStamped/PointStamped topic")
    g.add_argument("--joint-topic", help="MCAP: the JointState topic")
    g.add_argument("--phase-topic", help="MCAP: the String phase-marker topic")
    g.add_argument("--time-source", choices=TIME_SOURCES, help="MCAP: header stamps (default) or log time")
    g.add_argument("--no-crc-check", dest="validate_crcs", action="store_const", const=False, default=None,
                   help="MCAP: skip the chunks' CRC-32 check (a damaged chunk then decodes silently)")
    g.add_argument("--schedule", type=_path, help="schedule file giving the epochs of a log without phase labels")
    g.add_argument("--units", help="the file's units, e.g. position=mm,force=N,angle=deg (wins over what the file declares)")
    g.add_argument("--rate", type=_number(0, 1e6, lo_open=True, unit="Hz"), metavar="HZ",
                   help="MATLAB: the sampling rate of arrays without a time vector, Hz")
    g.add_argument("--start-time", type=_number(-1e7, 1e7, unit="s"), metavar="S",
                   help="MATLAB, with --rate: the time of the first sample, s (default 0)")
    g.add_argument("--arm", choices=("right", "left"), help="KINARM (C3D, exam .zip, exam_load .mat): which arm (default right)")
    g.add_argument("--onset-event", metavar="NAME", help="KINARM: the event marking each perturbation's onset")
    g.add_argument("--dof", dest="reader_dof", type=int, choices=(1, 2, 3), default=None,
                   help="bags and MCAP: keep this many coordinates of the pose and wrench (default: those that "
                        "moved, 3 when the handle moved in z, else 2)")
    g.add_argument("--pose-frame", metavar="PARENT:CHILD",
                   help="bags and MCAP: the handle position as CHILD's origin in PARENT, from /tf and /tf_static")


def _failure(exc: BaseException) -> int:
    """The one line and the exit status of a command that raised `exc`."""
    if isinstance(exc, SystemExit):  # --help, or argparse's own usage error
        return int(exc.code or 0)
    if isinstance(exc, (SpringlikeError, OSError)):
        message, code = f"error: {exc}", 2
    elif isinstance(exc, Warning):  # --strict: the warning filter raised it
        message, code = f"error: {exc} (--strict makes every warning an error)", 2
    elif isinstance(exc, MemoryError):
        message, code = "error: out of memory: the input or the options ask for more than this machine holds", 2
    elif isinstance(exc, RecursionError):
        message, code = "error: an input is nested too deeply to read", 2
    elif isinstance(exc, KeyboardInterrupt):
        message, code = "interrupted", 130
    elif isinstance(exc, Exception):  # an internal error: say so, keep the details for a bug report
        message, code = f"internal error: {type(exc).__name__}: {exc}", 1
        if os.environ.get("SPRINGLIKE_DEBUG"):
            traceback.print_exception(exc)
    else:
        raise exc
    print(one_line(f"springlike: {message}"), file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Warnings are held until the command ends: printed (before its output) when it returns, dropped
    when it raises, so that a failing command says one line. Its standard output is held with them.
    """
    held: list[str] = []
    out = io.StringIO()
    try:
        args = build_parser().parse_args(argv)
        with warnings.catch_warnings(), contextlib.redirect_stdout(out):
            warnings.simplefilter("default", SpringlikeWarning)
            if getattr(args, "strict", False) and args.command == "fit":
                warnings.simplefilter("error")
                for category in NOT_ABOUT_THE_DATA:
                    warnings.simplefilter("ignore", category)
            warnings.showwarning = lambda message, category, *a, **k: held.append(
                one_line(f"springlike: warning: {message}"))
            from .commands import COMMANDS  # the libraries load here, after parsing

            code = COMMANDS[args.command](args)
    except BaseException as exc:
        sys.stdout.write(out.getvalue())
        return _failure(exc)
    for line in held:
        print(line, file=sys.stderr)
    sys.stdout.write(out.getvalue())
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
