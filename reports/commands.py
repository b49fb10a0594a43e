"""The commands of ``springlike`` (`reports.cli` parses the arguments and calls one of `COMMANDS`)."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np

from protocols import (
    check_outputs,
    multisine,
    output_files,
    parse_columns,
    parse_units,
    pulses,
    ramp_and_hold,
    read_recording,
    read_schedule,
    schedule_files,
    sidecar_path,
    stochastic,
    to_jsonable,
    with_command,
    with_epochs,
    write_recording,
    write_schedule,
    write_text,
)
from protocols.budget import (BYTES_PER_SAMPLE, MAX_POPULATION_SAMPLES, check_budget, check_free_space,
                              check_simulation, largest_batch)
from protocols.errors import one_line, shown

from .argtypes import UsageError
from .fitting import check_fit_options, fit_request, run_request

__all__ = ["COMMANDS"]


def _inputs(*paths) -> list[Path]:
    """The files a command reads, each with its sidecar JSON: no output may be one of them."""
    return [q for p in paths if p for q in (Path(p), sidecar_path(p))]


def _reader_kwargs(args) -> dict:
    """The reader options given on the command line (None for those not given), as `read_recording` takes them."""
    return dict(columns=parse_columns(args.columns) if args.columns else None, force_sign=args.force_sign,
                start=args.start, end=args.end, force_topic=args.force_topic, pose_topic=args.pose_topic,
                joint_topic=args.joint_topic, phase_topic=args.phase_topic, time_source=args.time_source,
                validate_crcs=args.validate_crcs, units=args.units, pose_frame=args.pose_frame,
                arm=args.arm, onset_event=args.onset_event, rate=args.rate, start_time=args.start_time,
                dof=getattr(args, "reader_dof", None))


def _read(args, path=None):
    """The recording named on the command line (or `path`), with epochs from its labels, --schedule or detection."""
    options = _reader_kwargs(args)
    recording = read_recording(args.recording if path is None else path, **options)
    schedule = read_schedule(args.schedule) if args.schedule else None
    if schedule is not None and recording.commanded is None:
        recording = with_command(recording, schedule)
    return with_epochs(recording, schedule if recording.phase is None else None)


def _cmd_demo(args) -> int:
    from .demo import run_demo  # matplotlib and the synthetic arm: loaded by the command that needs them

    result = run_demo(args.out, seed=args.seed, force=args.force, dof=args.dof)
    print(result.summary)
    print()
    print(f"Wrote {len(result.files)} files to {Path(args.out).resolve()}:")
    for f in result.files:
        print(f"  {f.name}")
    return 0


def _cmd_protocol(args) -> int:
    check_outputs(schedule_files(args.output), force=args.force)
    if args.protocol == "ramp-hold":
        directions = args.directions if args.directions is not None else {1: 2, 2: 8, 3: "axes"}[args.dof]
        if isinstance(directions, str) and args.dof != 3:
            raise UsageError(f"--directions {directions} is a set of directions in space: give it with --dof 3")
        amplitude = args.amplitude if args.amplitude is not None else (0.03 if args.dof == 1 else 0.008)
        if args.dof != 1 and amplitude > 0.1:
            raise UsageError(f"argument --amplitude: expected at most 0.1 m for a hand's steps (0.5 rad is the bound "
                             f"for a joint's, --dof 1), got {amplitude:g}")
        schedule = ramp_and_hold(
            directions, amplitude, ramp=args.ramp, hold=args.hold, return_time=args.return_time,
            rest=args.rest, repetitions=args.repetitions, baseline=args.baseline, rate=args.rate,
            start_deg=args.start_deg, randomize=not args.no_randomize, seed=args.seed, dof=args.dof,
        )
    elif args.protocol == "pulses":
        schedule = pulses(args.amplitude, width=args.width, ramp=args.ramp, interval=args.interval, jitter=args.jitter,
                          count=args.count, baseline=args.baseline, rate=args.rate, seed=args.seed)
    elif args.protocol == "stochastic":
        schedule = stochastic(args.rms, args.bandwidth, args.duration, kind=args.kind, taper=args.taper,
                              baseline=args.baseline, rest=args.rest, rate=args.rate, seed=args.seed, dof=args.dof)
    else:
        schedule = multisine(args.rms, args.f_min, args.f_max, args.period, args.periods, taper=args.taper,
                             baseline=args.baseline, rest=args.rest, rate=args.rate, seed=args.seed, dof=args.dof)
    path = write_schedule(schedule, args.output, force=args.force)
    print(f"{path}: {schedule.n_epochs} epochs, {schedule.duration:.1f} s at {schedule.rate:g} Hz (seed {args.seed})")
    return 0


def _cmd_population(args) -> int:
    import json as _json

    from tqdm import tqdm

    from synthetic import draw_population, simulate

    if args.n < 1 or args.batch < 1:
        raise UsageError("--n and --batch must be positive integers")
    spread = {}
    if args.spread:
        try:
            spread = _json.loads(Path(args.spread).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UsageError(f"{args.spread}: no such file") from None
        except (OSError, UnicodeDecodeError, _json.JSONDecodeError) as exc:
            raise UsageError(f"{args.spread}: not a valid spread JSON file ({exc})") from None
    schedule = read_schedule(args.protocol) if args.protocol else ramp_and_hold(seed=args.seed)
    n_samples = len(schedule.t)
    check_simulation(n_samples, 1, "use a shorter --protocol")
    check_simulation(n_samples, min(args.batch, args.n),
                     f"lower --batch (at most {largest_batch(n_samples):,} for this protocol)")
    check_budget("samples written (--n x the protocol's samples)", n_samples * args.n, MAX_POPULATION_SAMPLES,
                 "lower --n or use a shorter --protocol")
    check_free_space(args.output, n_samples * args.n * BYTES_PER_SAMPLE[args.fmt], "lower --n or write elsewhere")
    subjects = draw_population(spread, args.n, seed=args.seed)
    out = Path(args.output)
    paths = [out / f"{s.name}.{args.fmt}" for s in subjects]
    check_outputs([f for p in paths for f in output_files(p)] + [out / "population.json"],
                  inputs=_inputs(args.spread, args.protocol), force=args.force)
    seeds = [args.seed * 100_003 + i for i in range(args.n)]
    done = []
    with tqdm(total=args.n, unit="subject", disable=not sys.stderr.isatty(), file=sys.stderr) as bar:
        for lo in range(0, args.n, args.batch):
            batch = slice(lo, lo + args.batch)
            for rec, path in zip(simulate(subjects[batch], schedule, seeds=seeds[batch]), paths[batch]):
                write_recording(rec, path, force=args.force)
                done.append(path)
                bar.update(1)
    summary = {"n": args.n, "seed": args.seed, "spread": spread, "protocol": schedule.options,
               "recordings": [{"file": p.name, "seed": sd, "subject": s.to_dict()} for p, sd, s in zip(paths, seeds, subjects)]}
    write_text(out / "population.json", _json.dumps(to_jsonable(summary), indent=2) + "\n", force=args.force)
    print(f"{out}: {len(done)} recordings and population.json (seed {args.seed})")
    return 0


def _cmd_synth(args) -> int:
    population_only = [name for name, given in (("--n", args.n is not None), ("--spread", args.spread is not None),
                                                 ("--batch", args.batch is not None), ("--format", args.fmt is not None))
                       if given]
    if args.what == "population":
        if args.subject:
            raise UsageError("synth population draws its subjects from --spread; --subject does not apply to it")
        args.n, args.batch, args.fmt = args.n or 10, args.batch or 50, args.fmt or "csv"
        return _cmd_population(args)
    if population_only:
        raise UsageError(f"{', '.join(population_only)} appl{'ies' if len(population_only) == 1 else 'y'} to "
                         "'synth population' only")
    check_outputs(output_files(args.output), inputs=_inputs(args.subject, args.protocol), force=args.force)
    from synthetic import LinearSubject, load_subject

    subject = load_subject(args.subject) if args.subject else LinearSubject.from_arm(np.radians([45.0, 90.0]))
    schedule = read_schedule(args.protocol) if args.protocol else ramp_and_hold(seed=args.seed)
    recording = subject.simulate(schedule, seed=args.seed)
    write_recording(recording, args.output, force=args.force, profile=args.profile)
    print(f"{args.output}: {recording.n_samples} samples, {len(recording.epochs)} epochs, "
          f"subject {subject.name} (seed {args.seed})")
    return 0


def _reader_record(args) -> dict:
    """The reader options given, for a fit's JSON and a batch row's options (provenance)."""
    names = ("columns", "force_sign", "start", "end", "schedule", "time_source", "validate_crcs", "units", "pose_frame",
             "arm", "onset_event", "rate", "start_time")
    out = {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}
    if getattr(args, "reader_dof", None) is not None:
        out["dof"] = args.reader_dof
    return out


def fit_object(args, request, fit) -> dict:
    """The object `fit --json` writes (and `--nwb` and `export --method` store): the fit, its options, and the
    handle mass and calibration it removed."""
    obj = fit.to_dict(alpha=args.alpha, min_ratio=args.min_ratio)
    obj["options"] = request.options
    if args.handle_mass is not None:
        obj["handle_mass_kg"] = args.handle_mass
    if args.calibration:
        obj["calibration"] = str(args.calibration)
    return obj


def _cmd_fit(args) -> int:
    check_fit_options(args)
    if args.nwb:
        from .export_cli import check_nwb_suffix

        check_nwb_suffix(args.nwb)
    # every output is checked before any work, so a refused command leaves nothing behind
    check_outputs([args.json_out, args.nwb, Path(args.report) / "report.html" if args.report else None],
                  inputs=_inputs(args.recording, args.calibration, args.schedule), force=args.force)
    request = fit_request(args, _reader_record(args))
    recording = _read(args)
    fit = run_request(request, recording, lambda other: _read(args, other))
    obj = fit_object(args, request, fit)
    joint = None
    if args.joint_space:
        from ident import joint_stiffness, posture_from_metadata  # the muscle split: cvxpy

        found = posture_from_metadata(recording.metadata)
        if found is None:
            raise UsageError(f"{recording.source}: --joint-space needs link_lengths_m and posture.q_deg in the metadata")
        joint = joint_stiffness(fit.K, found[1], found[0])
        obj["joint_space"] = joint.to_dict()
    text = json.dumps(to_jsonable(obj), indent=2)
    if args.json_out:
        write_text(args.json_out, text + "\n", force=args.force)
    if args.nwb:
        write_recording(recording, args.nwb, force=args.force, fit=json.loads(text))
    if args.report:
        from .pages import write_fit_report

        write_fit_report(fit, args.report, alpha=args.alpha, min_ratio=args.min_ratio, force=args.force)
    if args.format == "json":
        print(text)
    else:
        print(fit.summary(alpha=args.alpha, min_ratio=args.min_ratio))
        if joint is not None:
            print()
            print(joint.summary())
    return 0


def _looks_like_address(text: str) -> bool:
    """host:port, with an optional scheme (tcp://, tls://, ws://, inproc://...)."""
    import re

    return bool(re.fullmatch(r"([a-z]+://)?[\w.\-\[\]:]+:\d{1,5}/?", text)) or text.startswith("inproc://")


def _cmd_report(args) -> int:
    from .batch import run_batch

    check_fit_options(args)
    if args.resume and args.force:
        raise UsageError("give --resume (continue the batch in --out) or --force (start it over), not both")
    if not args.group_by.strip():
        raise UsageError("--group-by: expected a metadata key such as condition, got an empty one")
    if args.scheduler is not None and not _looks_like_address(args.scheduler):
        raise UsageError(f"--scheduler: expected a Dask scheduler address such as tcp://host:8786, got {args.scheduler!r}")
    missing = [p for p in args.recordings if not Path(p).exists()]
    if missing:  # refused before anything is made: a report of recordings that are not there says nothing
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise UsageError(f"{shown(missing[0])}: no such file or folder{more}")
    reader = {k: v for k, v in _reader_kwargs(args).items() if v is not None}
    parse_units(args.units)  # checked once here, not once per recording
    from protocols.formats.tf import parse_pose_frame  # scipy.spatial: only a batch checks it up front

    parse_pose_frame(args.pose_frame)
    if args.schedule:
        reader["schedule"] = args.schedule
    request = fit_request(args, _reader_record(args))
    result = run_batch(args.recordings, args.out, request=request, workers=args.workers,
                       scheduler=args.scheduler, resume=args.resume, force=args.force, use_holm=args.holm,
                       alpha=args.alpha, min_ratio=args.min_ratio, reader=reader, strict=args.strict,
                       group_by=args.group_by)
    n = len(result.rows)
    print(f"{args.out}: {n - result.n_failed} of {n} recordings fitted, {result.n_flagged} flagged, "
          f"{result.n_failed} failed; results.csv, results.parquet, groups.csv, report.html")
    for r in result.rows:
        if r.get("error"):  # the table's error names the class; the line says what happened
            message = re.sub(r"^\w*Error: ", "", r["error"])  # any class's (an internal error keeps its words)
            print(one_line(f"springlike: error: {shown(r['file'])}: {message}"), file=sys.stderr)
    if result.n_warned:
        print(f"springlike: warning: {result.n_warned} of {n} recordings had warnings; see the warnings column",
              file=sys.stderr)
    return 2 if result.n_failed else 0


def _cmd_info(args) -> int:
    from .info_cli import run_info

    reader = {k: v for k, v in _reader_kwargs(args).items() if v is not None}
    return run_info(args, reader)


def _cmd_export(args) -> int:
    from .export_cli import run_export

    return run_export(args, read=lambda path: _read(args, path), fit_object=fit_object,
                      reader_record=_reader_record(args), inputs=_inputs)


def _cmd_design(args) -> int:
    from .design_cli import run_design

    return run_design(args)


COMMANDS = {"demo": _cmd_demo, "protocol": _cmd_protocol, "synth": _cmd_synth, "fit": _cmd_fit,
             "report": _cmd_report, "info": _cmd_info, "design": _cmd_design, "export": _cmd_export}
