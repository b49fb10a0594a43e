"""``springlike info FILE...``: what each file holds, on one screen, ending with the fit command that reads it."""

from __future__ import annotations

import json
import sys

__all__ = ["run_info", "render"]


def _fmt_channel(ch: dict) -> str:
    extra = []
    for key in ("type", "unit", "dtype", "class", "shape", "messages", "channels", "domainIncr_s", "fields", "value"):
        if key in ch and ch[key] not in ("", None, []):
            v = ch[key]
            if key == "messages":
                extra.append(f"{v:,} messages")
            elif key == "fields":
                extra.append("fields " + ", ".join(map(str, v[:8])) + (" ..." if len(v) > 8 else ""))
            elif key == "channels":
                extra.append("channels " + ", ".join(map(str, v)))
            elif key == "shape":
                extra.append("x".join(map(str, v)))
            elif key == "domainIncr_s":
                extra.append(f"domainIncr {v:g} s")
            else:
                extra.append(str(v))
    return f"  {ch['kind']:<8} {ch['name']}" + (f"   ({'; '.join(extra)})" if extra else "")


def render(info) -> str:
    """The text a person reads."""
    d = info.to_dict()
    lines = [f"{d['path']}", f"  format    {d['format']} (read with {d['library']})"]
    if d["duration_s"] is not None:
        lines.append(f"  duration  {d['duration_s']:.3f} s")
    if d["rates_hz"]:
        lines.append("  rates     " + ", ".join(f"{k} {v:g} Hz" for k, v in d["rates_hz"].items()))
    if d["units"]:
        lines.append("  units     " + ", ".join(f"{k} {v}" for k, v in d["units"].items()))
    p = d["perturbation"]
    if p.get("kind") in ("ramp-hold", "one epoch"):
        text = f"{p['epochs']} epoch(s), {p.get('epochs_from') or ''}"
        if p.get("directions_deg"):
            text += f"; directions {', '.join(f'{v:g}' for v in p['directions_deg'][:16])} deg"
        if p.get("amplitudes_mm"):
            text += f"; amplitudes {', '.join(f'{v:g}' for v in p['amplitudes_mm'][:8])} mm"
        lines.append(f"  epochs    {text}")
    elif p:
        lines.append(f"  epochs    {p.get('note', p.get('kind'))}")
    lines.append(f"  channels  {len(d['channels'])}:")
    shown = d["channels"][:40]
    lines += [_fmt_channel(ch) for ch in shown]
    if len(d["channels"]) > len(shown):
        lines.append(f"  ... and {len(d['channels']) - len(shown)} more (--format json lists them all)")
    for note in d["notes"]:
        lines.append(f"  note      {note}")
    if d["fit_command"] is not None:
        lines.append(f"  fit with  {d['fit_command']}")
    return "\n".join(lines)


def run_info(args, reader: dict) -> int:
    from protocols import SpringlikeError
    from protocols.errors import one_line
    from protocols.formats.describe import describe

    from protocols.formats.units import parse_units

    parse_units(reader.get("units"))  # a bad --units is the command's error, as in fit, not a file's
    found, failed = [], 0
    for path in args.files:
        try:
            found.append(describe(path, **reader))
        except (SpringlikeError, OSError) as exc:
            failed += 1
            print(one_line(f"springlike: error: {exc}"), file=sys.stderr)
    if args.format == "json":
        objs = [i.to_dict() for i in found]
        print(json.dumps(objs[0] if len(objs) == 1 and not failed else objs, indent=2, default=str))
    else:
        print("\n\n".join(render(i) for i in found))
    return 2 if failed else 0
