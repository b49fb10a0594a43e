"""What `fit` and `report` share: the options of each method, their checks, and the fit they ask for.

`add_fit_options` puts the same options, with the same validation and defaults, on both commands;
`check_fit_options` refuses what does not apply to the method; `fit_request` turns the parsed options into
a picklable `FitRequest` (the method, its keyword arguments, a calibration recording and a handle mass),
which `run_request` carries out on a recording, in the command's process or in a batch's worker.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any

from .argtypes import ALPHA, UsageError, band, number, path

__all__ = ["METHODS", "STATIC_VARIANTS", "DYNAMIC_VARIANTS", "REFLEX_NONLINEARITIES", "FitRequest", "add_fit_options", "check_fit_options", "fit_request", "run_request", "run_fit"]

METHODS = ("static", "dynamic", "frf", "irf", "cascade", "timevarying")
#: ident's VARIANTS, DYNAMIC_VARIANTS and REFLEX_NONLINEARITIES, written out so that building the parser
#: imports no estimator (a test checks they agree).
STATIC_VARIANTS = ("unconstrained", "symmetric", "pd", "tls", "huber")
DYNAMIC_VARIANTS = ("unconstrained", "constrained", "robust")
REFLEX_NONLINEARITIES = ("linear", "rectify", "poly3")
REFLEX_DYNAMICS = ("auto", "static", "lowpass")
REFLEX_TERMS = ("auto", "position", "velocity", "both")
#: The options of each method (argparse dest names) that reach its fit, in the fit's JSON "options".
_METHOD_OPTIONS = {"static": ("variant", "cov", "baseline_window", "hold_fraction"),
                   "dynamic": ("variant", "cutoff", "delay", "instrument"),
                   "frf": ("band", "segment", "instrument", "spectrum", "delay"),
                   "irf": ("max_lag", "instrument", "delay"),
                   "cascade": ("reflex_nonlinearity", "reflex_delay", "reflex_dynamics", "reflex_terms", "cutoff",
                               "instrument", "delay"),
                   "timevarying": ("tv_method", "cutoff", "process_noise")}


def add_fit_options(p: argparse.ArgumentParser) -> None:
    """The method and its options, as `fit` and `report` take them."""
    p.add_argument("--method", choices=METHODS, default="static")
    p.add_argument("--variant", choices=sorted(set(STATIC_VARIANTS) | set(DYNAMIC_VARIANTS)), default="unconstrained",
                   help=f"static: {', '.join(STATIC_VARIANTS)}; dynamic: {', '.join(DYNAMIC_VARIANTS)}")
    p.add_argument("--cutoff", type=number(0.1, 500, unit="Hz"), default=30.0,
                   help="dynamic/timevarying: low-pass on position and force, Hz")
    p.add_argument("--delay", type=number(-1, 1, unit="s"), default=0.0,
                   help="dynamic, frf, irf, cascade: the force lags the position by this much (an F/T sensor's "
                        "filter), s; negative: it leads (default 0; a lag left in the data is warned of with its "
                        "estimate)")
    p.add_argument("--cov", choices=["robust", "classical"], default="robust",
                   help="static: the CR2 sandwich over epochs with its exact reference distribution (default), or "
                        "Sigma (x) (D^T D)^-1 with Satterthwaite df")
    p.add_argument("--instrument", choices=["auto", "command", "none"], default="auto",
                   help="dynamic, frf, irf, cascade: the commanded position (x_cmd, y_cmd or --schedule) as "
                        "instrument against encoder noise and servo feedback (auto: when there is one), or none")
    p.add_argument("--calibration", type=path, metavar="FILE",
                   help="an empty-handle recording with the same protocol: its fit is subtracted, covariances added")
    p.add_argument("--handle-mass", type=number(0, 100, unit="kg"), metavar="KG",
                   help="mass of the handle between the force sensor and the hand, removed from M (dynamic, frf, irf)")
    p.add_argument("--band", type=band, default=(0.5, 10.0), metavar="LO,HI",
                   help="frf: frequencies over which K, B, M are fitted, Hz (default 0.5,10)")
    p.add_argument("--max-lag", type=number(0.001, 1.0, unit="s"), default=0.05,
                   help="irf: the two-sided IRF's lags, -L to +L, s (default 0.05)")
    p.add_argument("--segment", type=number(0.1, 600, unit="s"), default=4.0,
                   help="frf: Welch segment length, s (default 4)")
    p.add_argument("--spectrum", choices=["auto", "welch", "lines"], default="auto",
                   help="frf: a multisine's excited lines, or Welch's averaged segments (default auto: lines for a "
                        "multisine)")
    p.add_argument("--reflex-nonlinearity", choices=REFLEX_NONLINEARITIES, default=None,
                   help="cascade: the reflex's static nonlinearity on the delayed velocity (default linear)")
    p.add_argument("--reflex-delay", type=number(0.001, 0.5, unit="s"), default=None, metavar="S",
                   help="cascade: the reflex delay, s (default: profile likelihood over 10-100 ms)")
    p.add_argument("--reflex-dynamics", choices=REFLEX_DYNAMICS, default=None,
                   help="cascade: the reflex as a delayed gain (static: K_r and B_r), or through a second-order "
                        "low-pass whose corner and damping are fitted (lowpass; Kearney's parallel cascade); "
                        "default auto: lowpass for one joint with --reflex-nonlinearity rectify, else static")
    p.add_argument("--reflex-terms", choices=REFLEX_TERMS, default=None,
                   help="cascade: the static reflex's terms, its delayed displacement (position: K_r), its delayed "
                        "velocity (velocity: B_r) or both; default auto: chosen by the data (the single term of the "
                        "larger likelihood, the other added when its Wald test rejects at 0.01)")
    p.add_argument("--tv-method", choices=["kalman", "ensemble"], default=None,
                   help="timevarying: Kalman filter + RTS smoother, or ensemble regression across the epochs")
    p.add_argument("--process-noise", type=number(1e-4, 3),
                   help="timevarying kalman: one q per sqrt(s) for every drifting group (default: each group's q "
                        "and the 2x2 noise covariance by maximum likelihood)")
    p.add_argument("--alpha", type=ALPHA, default=0.05, help="level of the curl test, in [1e-12, 0.5] (default 0.05)")
    p.add_argument("--min-ratio", type=number(0, 10), default=0.05, help="smallest ||Ka||/||Ks|| to flag (default 0.05)")
    p.add_argument("--baseline-window", type=number(0.001, 60, unit="s"), default=0.2,
                   help="static: s before each onset (default 0.2)")
    p.add_argument("--hold-fraction", type=number(0, 1, lo_open=True), default=0.5,
                   help="static: trailing fraction of the hold (default 0.5)")


def check_fit_options(args) -> None:
    """Refuse options that do not apply to the method (they would be ignored); settle --tv-method."""
    allowed = {"static": STATIC_VARIANTS, "dynamic": DYNAMIC_VARIANTS}.get(args.method, ("unconstrained",))
    if args.variant not in allowed:
        raise UsageError(f"--variant {args.variant} does not apply to --method {args.method}; expected one of "
                         f"{', '.join(allowed)}")
    if args.tv_method is not None and args.method != "timevarying":
        raise UsageError(f"--tv-method applies to --method timevarying only, not {args.method}")
    args.tv_method = args.tv_method or "kalman"
    if (args.reflex_nonlinearity is not None or args.reflex_delay is not None
            or getattr(args, "reflex_dynamics", None) is not None
            or getattr(args, "reflex_terms", None) is not None) and args.method != "cascade":
        raise UsageError("--reflex-nonlinearity, --reflex-dynamics, --reflex-terms and --reflex-delay apply to "
                         "--method cascade only")
    if args.delay and args.method in ("static", "timevarying"):
        raise UsageError(f"--delay applies to the dynamic, frf, irf and cascade methods, not {args.method}")
    if args.method == "cascade" and (args.calibration or args.handle_mass is not None):
        raise UsageError("--calibration and --handle-mass do not apply to --method cascade yet")
    if args.calibration and args.method == "timevarying":
        raise UsageError("--calibration applies to the static, dynamic, frf and irf methods")
    if args.handle_mass is not None and args.method not in ("dynamic", "frf", "irf"):
        raise UsageError(f"--handle-mass applies to the dynamic, frf and irf methods (the {args.method} fit has no M)")
    if args.process_noise is not None and not (args.method == "timevarying" and args.tv_method == "kalman"):
        raise UsageError("--process-noise applies to --method timevarying --tv-method kalman only")


@dataclass(frozen=True)
class FitRequest:
    """A fit as the command line asks for it: picklable, so a batch's workers carry it out the same way."""

    method: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    calibration: str | None = None
    handle_mass: float | None = None
    options: dict[str, Any] = field(default_factory=dict)  # what the fit's JSON records


def fit_request(args, reader_record: dict[str, Any] | None = None) -> FitRequest:
    """The `FitRequest` of parsed options (after `check_fit_options`)."""
    m = args.method
    if m == "static":
        kwargs = dict(variant=args.variant, cov=args.cov, baseline_window=args.baseline_window,
                      hold_fraction=args.hold_fraction)
    elif m == "dynamic":
        kwargs = dict(variant=args.variant, cutoff=args.cutoff, delay=args.delay, instrument=args.instrument)
    elif m == "frf":
        kwargs = dict(band=tuple(args.band), segment=args.segment, instrument=args.instrument, spectrum=args.spectrum,
                      force_lag=args.delay)
    elif m == "irf":
        kwargs = dict(max_lag=args.max_lag, instrument=args.instrument, force_lag=args.delay)
    elif m == "cascade":
        kwargs = dict(nonlinearity=args.reflex_nonlinearity or "linear", delay=args.reflex_delay, cutoff=args.cutoff,
                      instrument=args.instrument, reflex_dynamics=args.reflex_dynamics or "auto",
                      reflex_terms=args.reflex_terms or "auto", force_lag=args.delay)
    elif args.tv_method == "kalman":
        kwargs = dict(tv_method="kalman", process_noise=args.process_noise, cutoff=args.cutoff)
    else:
        kwargs = dict(tv_method="ensemble", cutoff=args.cutoff)
    options = {"method": m, **{n: getattr(args, n) for n in _METHOD_OPTIONS[m]}, **(reader_record or {}),
               "alpha": args.alpha, "min_ratio": args.min_ratio}
    return FitRequest(m, kwargs, args.calibration, args.handle_mass, options)


def run_fit(recording, method: str = "static", **options: Any):
    """Fit `recording` with the named method ('static', 'dynamic', 'frf', 'irf', 'cascade', 'timevarying'/'kalman',
    'ensemble'); only that estimator's family is imported (`ident`'s names load lazily)."""
    import ident

    if method == "timevarying":  # tv_method: "kalman" (default) or "ensemble"
        method = options.pop("tv_method", "kalman")
    name = {"frf": "fit_frf", "irf": "fit_irf", "cascade": "fit_cascade", "static": "fit_static",
            "dynamic": "fit_dynamic", "kalman": "fit_kalman", "ensemble": "fit_ensemble"}.get(method)
    if name is None:
        raise ValueError(f"unknown method {method!r}")
    lag = options.pop("force_lag", 0.0)
    if lag:  # frf, irf, cascade: the force moved back by the lag before the fit (the dynamic fit takes its own)
        from ident.lag import shift_force

        recording = shift_force(recording, lag)
    return getattr(ident, name)(recording, **options)


def run_request(request: FitRequest, recording, read_other=None):
    """The fit `request` asks for, of `recording`; `read_other(path)` reads the calibration recording."""
    from ident import remove_handle_mass, subtract_calibration

    fit = run_fit(recording, request.method, **request.kwargs)
    if request.calibration:
        if read_other is None:
            raise UsageError("a calibration recording needs a reader")
        fit = subtract_calibration(fit, run_fit(read_other(request.calibration), request.method, **request.kwargs))
    if request.handle_mass is not None:
        fit = remove_handle_mass(fit, request.handle_mass)
    return fit
