"""The C3D parameter section, read and rewritten byte by byte, for files ezc3d refuses on a parameter's type.

ezc3d reads the parameters it needs with typed accessors and refuses a file whose parameter has another
type ("OFFSET parameter is not an INT"): Dexterit-E writes ANALOG:OFFSET as floats, which the C3D
specification allows any reader to convert. `retype` rebuilds the parameter section with that one
parameter converted (float to int16 by rounding, or the other way), every other record byte for byte,
so the file can be opened; `open_lenient` in `c3d` does that in memory (a temporary copy), never to the
user's file.

Layout (c3d.org, "The C3D file format"): byte 0 of the 512-byte header is the first parameter block
(1-based); the section starts with 4 bytes (reserved, reserved, number of blocks, processor type: 84
Intel, 85 DEC, 86 MIPS), then records until a name length of 0: a signed name length (negative: locked),
a signed id (negative: a group, positive: a parameter of group -id), the name, a 16-bit offset from that
offset field to the next record (0: the last), and for a parameter its type (-1 char, 1 byte, 2 int16,
4 float), its number of dimensions, the dimensions (bytes), the data, then a description (length byte
and text).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RecordingError

__all__ = ["Record", "parameter_records", "retype"]

_TYPES = {-1: "S1", 1: "i1", 2: "i2", 4: "f4"}
#: Processor types whose words are little-endian and floats IEEE (Intel); DEC floats and MIPS words are not
#: rewritten here.
_INTEL = 84


def _s8(b: int) -> int:
    return b - 256 if b > 127 else b


@dataclass(frozen=True)
class Record:
    """One record of the parameter section: where it starts and ends (bytes of the file), its group (for a
    parameter, its group's name), name, type and dimensions (parameters only)."""

    start: int
    end: int
    group: str
    name: str
    is_group: bool
    dtype: int = 0
    dims: tuple[int, ...] = ()
    data_start: int = 0


def parameter_records(data: bytes, source: str) -> tuple[int, int, list[Record]]:
    """(section start, number of blocks, records) of the file's parameter section."""
    if len(data) < 512 or data[1] != 0x50:
        raise RecordingError(f"{source}: not a C3D file (no parameter section key in its header)")
    first = (data[0] - 1) * 512
    if first < 512 or first + 4 > len(data):
        raise RecordingError(f"{source}: not a C3D file (its parameter section is outside the file)")
    n_blocks, processor = data[first + 2], data[first + 3]
    if processor != _INTEL:
        raise RecordingError(f"{source}: a C3D file of processor type {processor} (not Intel) with a parameter "
                             "of an unexpected type cannot be repaired")
    groups: dict[int, str] = {}
    raw: list[tuple] = []
    i, end = first + 4, min(first + 512 * n_blocks, len(data))
    while i + 4 <= end:
        length, ident = _s8(data[i]), _s8(data[i + 1])
        if length == 0:
            break
        name = data[i + 2 : i + 2 + abs(length)].decode("latin-1")
        j = i + 2 + abs(length)
        offset = int.from_bytes(data[j : j + 2], "little", signed=True)
        nxt = j + offset if offset > 0 else end
        if ident < 0:
            groups[-ident] = name
            raw.append((i, nxt, -ident, name, True, 0, (), 0))
        else:
            k = j + 2
            dtype, nd = _s8(data[k]), data[k + 1]
            dims = tuple(data[k + 2 : k + 2 + nd])
            raw.append((i, nxt, ident, name, False, dtype, dims, k + 2 + nd))
        if offset <= 0:
            break
        i = nxt
    records = [Record(s, e, groups.get(g, str(g)), n, isg, dt, dm, ds) for s, e, g, n, isg, dt, dm, ds in raw]
    return first, n_blocks, records


def retype(data: bytes, group: str, name: str, dtype: int, source: str) -> bytes:
    """`data` (a whole C3D file) with parameter GROUP:NAME stored as `dtype` (2 int16 or 4 float)."""
    if dtype not in (2, 4):
        raise ValueError(f"can only convert to int16 (2) or float (4), not {dtype}")
    first, n_blocks, records = parameter_records(data, source)
    hit = [r for r in records if not r.is_group and r.group.upper() == group.upper() and r.name.upper() == name.upper()]
    if not hit:
        raise RecordingError(f"{source}: no parameter {group}:{name} to repair")
    rec = hit[0]
    if rec.dtype == dtype:
        return data
    if rec.dtype not in (1, 2, 4):
        raise RecordingError(f"{source}: parameter {group}:{name} holds text; it cannot be read as numbers")
    count = int(np.prod(rec.dims)) if rec.dims else 1
    old = np.frombuffer(data, "<" + _TYPES[rec.dtype], count, rec.data_start).astype(float)
    if dtype == 2:
        if np.any(np.abs(old) > 32767) or not np.all(np.isfinite(old)):
            raise RecordingError(f"{source}: parameter {group}:{name} holds values that are not 16-bit integers")
        new = np.round(old).astype("<i2").tobytes()
    else:
        new = old.astype("<f4").tobytes()
    tail = data[rec.data_start + count * abs(rec.dtype) : rec.end]  # the description
    head = bytearray(data[rec.start : rec.data_start])
    name_len = abs(_s8(head[0]))
    head[4 + name_len] = dtype & 0xFF
    body = bytes(head) + new + tail
    last = rec.end >= first + 512 * n_blocks or not any(r.start == rec.end for r in records)
    if not last:
        offset = len(body) - (2 + name_len)
        body = body[: 2 + name_len] + offset.to_bytes(2, "little", signed=True) + body[4 + name_len :]
    section_end = first + 512 * n_blocks
    rest = data[rec.end : section_end].rstrip(b"\x00")
    section = bytearray(data[first : rec.start] + body + rest + bytes(4))  # a zero name length ends the records
    blocks = max(n_blocks, -(-len(section) // 512))
    section += bytes(512 * blocks - len(section))
    if blocks == n_blocks:
        return data[:first] + bytes(section) + data[section_end:]
    # the section grew by whole blocks: the data move down, so their start block (header word 9 and
    # POINT:DATA_START) moves with them
    if blocks > 255:
        raise RecordingError(f"{source}: parameter {group}:{name} cannot be repaired (the section is full)")
    section[2] = blocks
    out = bytearray(data[:first] + bytes(section) + data[section_end:])
    moved = blocks - n_blocks
    start_block = int.from_bytes(out[16:18], "little") + moved
    out[16:18] = start_block.to_bytes(2, "little")
    for r in parameter_records(bytes(out), source)[2]:
        if not r.is_group and r.group.upper() == "POINT" and r.name.upper() == "DATA_START" and r.dtype == 2:
            value = int.from_bytes(out[r.data_start : r.data_start + 2], "little", signed=True) + moved
            out[r.data_start : r.data_start + 2] = value.to_bytes(2, "little", signed=True)
    return bytes(out)
