"""``springlike design``: predicted precision and power of protocols, as a table, JSON and a plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ident.design import (NoiseModel, compare_protocols, default_candidates, dynamic_power, optimal_directions,
                          power, predict_dynamic, predict_static, repetitions_needed)
from ident.stiffness import Stiffness
from ident.text import ONE_COORDINATE, units_of
from protocols import SpringlikeError, atomic_path, check_outputs, ramp_and_hold, read_schedule, to_jsonable, write_text

__all__ = ["run_design", "run_cascade_design", "load_stiffness"]


def load_stiffness(path: str | None, *, only_k: bool = False) -> np.ndarray:
    """K from {"K": ...}, from a subject file (its true K; not when `only_k`), or the demo arm's K when `path` is None.
    K is 1x1 (a joint), 2x2 (the plane) or 3x3 (space)."""
    return _read_stiffness(path, only_k=only_k)[0]


def _read_stiffness(path: str | None, *, only_k: bool = False) -> tuple[np.ndarray, str]:
    """(K, coordinates) of `load_stiffness`: 'joint' for a 1x1 K unless the file says 'endpoint'."""
    from synthetic import LinearSubject, Subject

    if path is None:
        return LinearSubject.from_arm(np.radians([45.0, 90.0])).K, "endpoint"
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpringlikeError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SpringlikeError(f"{path}: not valid JSON ({exc})") from None
    if isinstance(obj, dict) and "K" in obj and set(obj) <= {"K", "coordinates"}:
        K = _square(obj["K"]) if isinstance(obj["K"], list) else None
        if K is None:
            raise SpringlikeError(f"{path}: 'K' must be a finite 1x1, 2x2 or 3x3 matrix (N m/rad for a joint, N/m "
                                  "for the plane or space)")
        coords = obj.get("coordinates", "joint" if K.shape[0] == 1 else "endpoint")
        if coords not in ("endpoint", "joint") or (coords == "joint" and K.shape[0] != 1):
            raise SpringlikeError(f"{path}: 'coordinates' must be 'endpoint', or 'joint' with a 1x1 K, but got "
                                  f"{coords!r} with a {K.shape[0]}x{K.shape[0]} K")
        return K, coords
    if only_k:
        raise SpringlikeError(f"{path}: expected {{\"K\": [[Kxx, Kxy], [Kyx, Kyy]]}} (N/m)")
    try:
        subject = Subject.from_dict(obj)
    except SpringlikeError as exc:
        raise SpringlikeError(f"{path}: {exc}") from None
    K = _square(np.asarray(subject.endpoint_stiffness() if hasattr(subject, "endpoint_stiffness") else subject.K,
                           dtype=float).tolist())
    if K is None:
        raise SpringlikeError(f"{path}: the subject's K is not a finite 1x1, 2x2 or 3x3 matrix")
    return K, getattr(subject, "coordinates", "joint" if K.shape[0] == 1 else "endpoint")


def _square(value) -> np.ndarray | None:
    """A finite d x d array (d = 1, 2, 3) from nested lists (a number is 1x1), else None."""
    try:
        K = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    if K.ndim == 0:
        K = K.reshape(1, 1)
    if K.ndim != 2 or K.shape[0] != K.shape[1] or K.shape[0] not in (1, 2, 3) or not np.all(np.isfinite(K)):
        return None
    return K


#: A design estimated to take longer than this shows a progress bar (on a terminal), s.
_PROGRESS_AFTER_S = 60.0


def _check_time(args, draws: int) -> None:
    """Refuse a cascade design whose simulated fits would take longer than --max-seconds, naming the largest
    --draws (or --duration) that fits."""
    from ident.timedomain.cascade_design import TABLE_FITS, design_seconds
    from protocols.budget import MAX_DESIGN_SECONDS, check_seconds

    limit = MAX_DESIGN_SECONDS if args.max_seconds is None else args.max_seconds
    est = lambda dur, n: design_seconds(dur, n, estimate_delay=args.estimate_delay, table=not args.estimate_delay)  # noqa: E731
    seconds = est(args.duration, draws)
    if seconds <= limit:
        return
    fit_draws = int(draws * limit / seconds) if args.estimate_delay else 0
    if args.estimate_delay and fit_draws >= 1:
        hint = f"at most --draws {fit_draws} fits in {limit:g} s; or raise --max-seconds"
    else:
        lo, hi = 0.0, args.duration  # the longest record that fits, by bisection (the cost rises with it)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if est(mid, draws) <= limit else (lo, mid)
        hint = (f"a --duration of at most {lo:.3g} s fits in {limit:g} s; or raise --max-seconds"
                if lo > 0.001 else "raise --max-seconds")
    check_seconds(f"design --cascade ({draws + (0 if args.estimate_delay else TABLE_FITS)} simulated fits of "
                  f"{args.duration:g} s records)", seconds, limit, hint)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(seconds: float, total: int):
    """A tqdm bar on stderr for a design estimated over a minute, when stderr is a terminal."""
    import sys

    if seconds < _PROGRESS_AFTER_S or not sys.stderr.isatty():
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="fit", desc="simulated fits", file=sys.stderr)


def run_cascade_design(args, K: np.ndarray, noise) -> int:
    """``design --cascade``: the reflex pathway's precision on a stochastic protocol, and the bandwidth needed."""
    from ident.timedomain.cascade_design import TABLE_FITS, bandwidth_table, design_seconds, predict_cascade

    built = [n for n in ("protocol", "directions", "amplitude", "repetitions", "hold", "optimal", "plot")
             if getattr(args, n, None) not in (None, False)]
    if built:
        raise SpringlikeError(f"--cascade designs a stochastic protocol; --{built[0]} applies to ramp-and-hold designs")
    curl = float(np.sqrt(2.0) * args.curl_ratio * np.linalg.norm((K + K.T) / 2))
    reflex = None
    if args.reflex_stiffness is not None:
        if not args.estimate_delay:
            raise SpringlikeError("--reflex-stiffness is the nominal reflex of --estimate-delay; with the delay given "
                                  "the reflex's values do not change the prediction")
        reflex = load_stiffness(args.reflex_stiffness, only_k=True)
        if reflex.shape != (2, 2):
            raise SpringlikeError(f"{args.reflex_stiffness}: the reflex K of --cascade must be 2x2 (N/m), but it is "
                                  f"{reflex.shape[0]}x{reflex.shape[0]}")
        curl = Stiffness(reflex).curl
        if curl == 0:
            raise SpringlikeError(f"{args.reflex_stiffness}: the reflex K has no curl (Kyx = Kxy), so there is no power to predict")
    elif args.estimate_delay:
        reflex = np.array([[0.0, -curl / 2], [curl / 2, 0.0]])  # a pure curl: the weakest reflex with this curl
    draws = args.draws if args.draws is not None else 200 if args.estimate_delay else 4
    _check_time(args, draws)
    bar = _progress(design_seconds(args.duration, draws, estimate_delay=args.estimate_delay,
                                   table=not args.estimate_delay), draws + (0 if args.estimate_delay else TABLE_FITS))
    des = predict_cascade(K, noise, K_reflex=reflex, rms=args.rms, bandwidth=args.bandwidth, duration=args.duration,
                          delay=args.reflex_delay, kind=args.kind, seed=0, estimate_delay=args.estimate_delay,
                          draws=draws, on_draw=bar.update)
    print(f"Predicted precision of the cascade (intrinsic and reflex pathways); {args.kind} perturbation, "
          f"{1e3 * args.rms:g} mm RMS, {args.bandwidth:g} Hz, {args.duration:g} s; reflex delay {1e3 * args.reflex_delay:g} ms "
          f"({f'estimated by the fit, {len(des.draws)} simulated fits' if args.estimate_delay else 'given'}); "
          f"force noise {args.force_noise:g} N ({'white' if args.force_bandwidth is None else f'{args.force_bandwidth:g} Hz'}), "
          f"encoder {1e6 * args.position_noise:g} um")
    what = (f"the nominal reflex's curl {curl:.1f} N/m" if args.reflex_stiffness is not None else
            f"curl ratio {args.curl_ratio:g} (curl {curl:.1f} N/m)")
    if des.separable:
        print(f"reflex K SE (N/m): {np.round(des.K_reflex_se, 2).tolist()}; intrinsic K SE: "
              f"{np.round(des.K_intrinsic_se, 2).tolist()}")
        print(f"reflex curl SE {des.curl_se:.2f} N/m{' (RMS over the fits)' if args.estimate_delay else ''}; "
              f"power {des.power(curl, args.alpha):.3f}"
              + (f" +/- {des.power_se(curl, args.alpha):.3f} (binomial SE)" if args.estimate_delay else "")
              + f" at {what}, alpha {args.alpha:g}")
    else:
        print("this perturbation is too slow to separate the pathways at this delay")
    rows, need = None, None
    if args.estimate_delay:
        bar.close()
        print("(the bandwidth table assumes the delay given; run without --estimate-delay for it)")
    else:
        rows = bandwidth_table(K, noise, curl=curl, alpha=args.alpha, rms=args.rms, duration=args.duration, kind=args.kind,
                               on_draw=bar.update)
        bar.close()
        need = next((r["bandwidth_hz"] for r in rows if r["min_power"] >= args.power), None)
        print()
        print(f"{'bandwidth Hz':>12}  " + "  ".join(f"{d + ' ms':>15}" for d in rows[0]["delays_ms"]) + "   (reflex curl SE / power)")
        for r in rows:
            cells = [f"{c['reflex_curl_se']:7.2f} / {c['power']:5.3f}" if c["separable"] else f"{'not separable':>15}"
                     for c in r["delays_ms"].values()]
            print(f"{r['bandwidth_hz']:>12g}  " + "  ".join(cells))
        print()
        print(f"bandwidth needed for power {args.power:g} at every delay of 25-40 ms: "
              + (f"{need:g} Hz" if need is not None else f"more than {rows[-1]['bandwidth_hz']:g} Hz (or a longer record)"))
    result = {"K": K.tolist(), "noise": noise.__dict__, "curl_ratio": args.curl_ratio, "curl": curl, "power": args.power,
              "alpha": args.alpha, "cascade": des.to_dict(), "predicted_power": des.power(curl, args.alpha),
              "predicted_power_se": des.power_se(curl, args.alpha) if des.separable else None,
              "K_reflex_nominal": None if reflex is None else reflex.tolist(),
              "bandwidths": rows, "bandwidth_needed_hz": need}
    if args.json_out:
        write_text(args.json_out, json.dumps(to_jsonable(result), indent=2) + "\n", force=args.force)
    return 0


def _ramp_name(d: int, directions, amplitude: float, reps: int) -> str:
    if d == 1:
        return f"{'+/- steps' if directions == 2 else '+ steps'} x {reps} reps, {amplitude:g} rad"
    what = {"axes": "6 axes", "diagonals": "8 diagonals"}.get(directions, f"{directions} directions")
    return f"{what} x {reps} reps, {1e3 * amplitude:g} mm"


def _noise_text(args, u: dict) -> str:
    colour = "white" if args.force_bandwidth is None else f"{args.force_bandwidth:g} Hz"
    if u["position"] == "rad":
        return (f"torque noise {args.force_noise:g} {u['force']} ({colour}), encoder {args.position_noise:g} rad, "
                f"stiffness CV {args.stiffness_cv:g}")
    return (f"force noise {args.force_noise:g} N ({colour}), encoder {1e6 * args.position_noise:g} um, "
            f"stiffness CV {args.stiffness_cv:g}")


def run_design(args) -> int:
    check_outputs([args.json_out, args.plot], inputs=[p for p in (args.stiffness, args.protocol, args.reflex_stiffness) if p],
                  force=args.force)
    if not args.alpha < args.power:
        raise SpringlikeError(f"--power {args.power:g} must be above --alpha {args.alpha:g}: a test detects no "
                              "effect with probability alpha, so a smaller power asks for nothing")
    K, coords = _read_stiffness(args.stiffness)
    d = K.shape[0]
    u = units_of(coords)
    if not np.linalg.norm((K + K.T) / 2) > 0:
        raise SpringlikeError(f"{args.stiffness or 'the stiffness'}: K's symmetric part is zero; the curl ratio to "
                              "detect is relative to ||Ks||, so give a K with a non-zero spring-like part")
    noise = NoiseModel(force_rms=args.force_noise, force_bandwidth=args.force_bandwidth,
                       position_rms=args.position_noise, stiffness_cv=args.stiffness_cv)
    if args.cascade:
        if d != 2:
            raise SpringlikeError(f"--cascade designs the plane's intrinsic and reflex pathways: give a 2x2 K "
                                  f"({args.stiffness} holds a {d}x{d} one)")
        return run_cascade_design(args, K, noise)
    if args.max_seconds is not None:
        raise SpringlikeError("--max-seconds bounds the simulated fits of --cascade; the other designs are computed, "
                              "not simulated")
    if args.optimal and d != 2:
        raise SpringlikeError(f"--optimal designs directions in the plane (a 2x2 K); {args.stiffness} holds a {d}x{d} K")
    if args.plot and d == 1:
        raise SpringlikeError("--plot draws power against the curl ratio, but a 1x1 K (one coordinate) has no curl "
                              "to test")
    built = any(v is not None for v in (args.directions, args.amplitude, args.repetitions, args.hold))
    if args.protocol and built:
        raise SpringlikeError("give either --protocol or the protocol options (--directions, ...), not both")
    if args.protocol:
        sched = read_schedule(args.protocol)
        if sched.dof != d:
            raise SpringlikeError(f"{args.protocol}: the protocol moves {sched.dof} coordinate(s), but K "
                                  f"({args.stiffness or 'the demo arm'}) is {d}x{d}")
        schedules = {Path(args.protocol).name: sched}
        makers = {}
    elif built:
        given = lambda value, default: default if value is None else value  # noqa: E731  (0 is refused by the parser)
        opts = dict(directions=given(args.directions, {1: 2, 2: 8, 3: "axes"}[d]),
                    amplitude=given(args.amplitude, 0.03 if d == 1 else 0.008), hold=given(args.hold, 0.5))
        reps = given(args.repetitions, 5)
        name = _ramp_name(d, opts["directions"], opts["amplitude"], reps)
        schedules = {name: ramp_and_hold(opts["directions"], opts["amplitude"], repetitions=reps, hold=opts["hold"],
                                         seed=0, dof=d)}
        makers = {name: lambda r, o=opts: ramp_and_hold(o["directions"], o["amplitude"], repetitions=r, hold=o["hold"],
                                                        seed=0, dof=d)}
    else:
        schedules = default_candidates(dof=d)
        makers = {}
        for name, sched in schedules.items():
            o = sched.options
            if o.get("protocol") == "ramp-hold":
                key = "directions" if d == 3 else "directions_deg"
                makers[name] = lambda r, o=o, key=key: ramp_and_hold(o[key], o["amplitude_m"], repetitions=r,
                                                                     hold=o["hold_s"], seed=0, dof=d)
    if d == 1:
        makers = {}  # no curl: no power to reach
    rows = compare_protocols(schedules, K, noise, ratio=args.curl_ratio, alpha=args.alpha, target=args.power)
    for row in rows:
        maker = makers.get(row["protocol"])
        row["repetitions_needed"] = (repetitions_needed(maker, K, noise, ratio=args.curl_ratio, alpha=args.alpha,
                                                        target=args.power) if maker else None)
    what = {1: "a joint" if coords == "joint" else "one coordinate", 2: "the plane", 3: "space"}[d]
    print(f"Predicted precision of the static estimate; K = {np.round(K, 1).tolist()} {u['K']}"
          + (f" ({what})" if d != 2 else "") + f"; {_noise_text(args, u)}")
    if d == 1:
        print(f"{ONE_COORDINATE}: the table gives K's predicted standard error, and no power or detectable ratio")
    elif d == 2:
        print(f"power at curl ratio {args.curl_ratio:g} (alpha {args.alpha:g}); minimum detectable ratio at power {args.power:g}")
    else:
        print(f"power of the joint F(3, df) test of Ka = 0 at curl ratio {args.curl_ratio:g} (alpha {args.alpha:g}), in "
              f"the least favourable curl direction; minimum detectable ratio at power {args.power:g}; 'curl se' is the "
              "largest component's")
    print()
    head = f"{'protocol':<44} {'epochs':>6} {'time s':>7} {'K se':>8} {'curl se':>8} {'power':>6} {'min ratio':>9} {'reps':>5}"
    print(head)
    for r in rows:
        reps = str(r["repetitions_needed"]) if r["repetitions_needed"] else (">200" if r["protocol"] in makers else "-")
        cse = r["curl_se"]
        cse = "-" if cse is None else f"{float(np.max(cse)):.3f}"
        pw = "-" if r["power"] is None else f"{r['power']:.3f}"
        mdr = "-" if r["min_detectable_ratio"] is None else f"{r['min_detectable_ratio']:.4f}"
        print(f"{r['protocol']:<44} {r['n_epochs']:>6} {r['duration_s']:>7.1f} {r['K_se_mean']:>8.3f} "
              f"{cse:>8} {pw:>6} {mdr:>9} {reps:>5}")
    result = {"K": K.tolist(), "dof": d, "coordinates": coords, "noise": noise.__dict__, "curl_ratio": args.curl_ratio,
              "power": args.power, "alpha": args.alpha, "protocols": rows}
    if d == 1:
        result["note"] = ONE_COORDINATE
    elif d == 3:
        result["curl_test"] = "joint F(3, df) test of Ka = 0; power in the least favourable curl direction"
    if args.optimal:
        ramp = [sc for sc in schedules.values() if sc.options.get("protocol") == "ramp-hold"]
        sigma = predict_static(ramp[0], K, noise).sigma if ramp else np.eye(2)
        d_opt = optimal_directions(args.optimal, criterion="D")
        c_opt = optimal_directions(args.optimal, criterion="curl", sigma=sigma)
        result["optimal_directions"] = {"D": d_opt.tolist(), "curl": c_opt.tolist()}
        print()
        print(f"D-optimal directions for {args.optimal} epochs (deg): {', '.join(f'{a:.1f}' for a in d_opt)}")
        print(f"curl-optimal directions (deg):            {', '.join(f'{a:.1f}' for a in c_opt)}")
    if args.json_out:
        write_text(args.json_out, json.dumps(to_jsonable(result), indent=2) + "\n", force=args.force)
    if args.plot:
        from matplotlib.figure import Figure

        from .plots import colour

        fig = Figure(figsize=(6.0, 4.0), layout="constrained")
        ax = fig.add_subplot()
        ratios = np.linspace(0.0, max(3 * args.curl_ratio, 0.01), 60)
        by_name = {r["protocol"]: r for r in rows}
        for k, (name, sched) in enumerate(schedules.items()):
            row = by_name[name]
            if row.get("estimate") == "dynamic" and d == 2:
                curl = lambda x: np.sqrt(2.0) * x * np.linalg.norm((K + K.T) / 2)  # noqa: E731
                curve = [power(curl(x), row["curl_se"], row["curl_df"], args.alpha) for x in ratios]
            elif row.get("estimate") == "dynamic":  # space: the F(3, df) test, least favourable direction
                pred = predict_dynamic(sched, K, np.zeros_like(K), np.zeros_like(K), noise)
                curve = [dynamic_power(pred, K, x, args.alpha) for x in ratios]
            else:  # the static row's own (exact) power, as in the table
                des = predict_static(sched, K, noise)
                curve = [des.power(x, args.alpha) for x in ratios]
            ax.plot(ratios, curve, color=colour(k), label=name)
        ax.axhline(args.power, color="0.5", ls="--", lw=0.8)
        ax.axvline(args.curl_ratio, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel("antisym_ratio ||Ka|| / ||Ks||")
        ax.set_ylabel(f"power (alpha = {args.alpha:g})" + (", least favourable direction" if d == 3 else ""))
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize=7)
        with atomic_path(args.plot, force=args.force) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    return 0
