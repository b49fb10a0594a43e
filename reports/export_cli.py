"""``springlike export REC... --nwb DIR``: each recording as DIR/<stem>.nwb, with its fit when --method asks.

pynwb loads only when the first file is written (`protocols.formats.nwb`, through `write_recording`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from protocols import check_outputs, to_jsonable, write_recording
from protocols.errors import shown
from protocols.formats.dispatch import checked_format

from .argtypes import UsageError
from .fitting import add_fit_options, check_fit_options, fit_request, run_request

__all__ = ["run_export", "check_nwb_suffix", "export_paths"]


def check_nwb_suffix(path) -> None:
    """An NWB output must end in .nwb (the suffix its readers, springlike's too, choose the format by)."""
    if Path(path).suffix.lower() != ".nwb":
        raise UsageError(f"--nwb {shown(path)}: expected a file name ending in .nwb")


def export_paths(recordings, folder) -> list[Path]:
    """DIR/<stem>.nwb for each recording (a rosbag2 folder's name is its stem)."""
    return [Path(folder) / f"{Path(r).stem if Path(r).suffix else Path(r).name}.nwb" for r in recordings]


def _fit_options_given(args) -> list[str]:
    """The fit options given without --method (they would be ignored): their flags."""
    probe = argparse.ArgumentParser(add_help=False)
    add_fit_options(probe)
    defaults = vars(probe.parse_args([]))
    return sorted("--" + k.replace("_", "-") for k, v in defaults.items()
                  if k != "method" and getattr(args, k, v) != v)


def run_export(args, *, read, fit_object, reader_record: dict, inputs) -> int:
    """Export `args.recordings` into `args.nwb`. `read(path)` reads a recording as `fit` does (epochs from its
    labels, --schedule or detection), `fit_object(args, request, fit)` is the object `fit --json` writes,
    `reader_record` the reader options given and `inputs(*paths)` the files the command reads (with sidecars)."""
    from tqdm import tqdm

    if Path(args.nwb).suffix.lower() == ".nwb":
        raise UsageError(f"--nwb {shown(args.nwb)}: export writes one file per recording into a folder; give a "
                         "folder (fit REC --nwb OUT.nwb writes one file)")
    if args.method is None:
        given = _fit_options_given(args)
        if given:
            raise UsageError(f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} to a fit: give --method "
                             "to store the fit as well")
        request = None
    else:
        check_fit_options(args)
        request = fit_request(args, reader_record)
    for recording in args.recordings:  # every input readable, every output writable, before any work
        checked_format(Path(recording))
    outputs = check_outputs(export_paths(args.recordings, args.nwb),
                            inputs=inputs(*args.recordings, args.calibration, args.schedule), force=args.force)
    with tqdm(total=len(outputs), unit="file", disable=not sys.stderr.isatty(), file=sys.stderr) as bar:
        for source, out in zip(args.recordings, outputs):
            recording = read(source)
            fit = None
            if request is not None:
                fitted = run_request(request, recording, read)
                fit = json.loads(json.dumps(to_jsonable(fit_object(args, request, fitted))))  # as --json writes it
            write_recording(recording, out, force=args.force, fit=fit)
            bar.update(1)
            what = f", its {fit['method']} fit" if fit is not None else ""
            epochs = "no epochs" if recording.phase is None else f"{len(recording.epochs)} epochs"
            print(f"{out}: {recording.n_samples} samples, {epochs}{what}")
    return 0
