"""Low-level MCAP access that does no Python work per message.

An MCAP file is a sequence of records (opcode u8, length u64, body). Messages
live in chunks (compressed with zstd, lz4 or not at all), each followed by one
MessageIndex record per channel listing (log_time, offset) of its messages in
the uncompressed chunk. `iter_chunks` yields each chunk's uncompressed bytes
with, per channel, a numpy array of message offsets:

- **indexed files** (summary present): the chunk indexes of the summary
  (read with mcap's own reader) select the chunks overlapping a log-time
  range; each chunk and its message indexes are read with two seeks;
- **unindexed, unchunked or truncated files**: a linear scan of the records,
  memory bounded by one chunk. Messages outside chunks are gathered into
  pseudo-chunks. A file cut inside a chunk yields the messages of that chunk
  that precede the cut (streaming decompression), and the scan reports that
  the file was truncated.

Record bodies (schemas, channels, metadata, chunk headers) are parsed with
``mcap.records``.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema

from ..errors import RecordingError

__all__ = ["MAGIC", "MAX_CHUNK_BYTES", "McapIndex", "ChunkData", "open_index", "iter_chunks", "message_fields"]

MAGIC = b"\x89MCAP0\r\n"
_PSEUDO_CHUNK_BYTES = 4 << 20
MAX_CHUNK_BYTES = 1 << 30  # a larger (uncompressed) chunk is a damaged header; recorders write 1-100 MiB


@dataclass
class ChunkData:
    """The uncompressed records of one chunk and the offsets of each channel's messages in it."""

    buf: np.ndarray  # uint8
    offsets: dict[int, np.ndarray]  # channel id -> int64 offsets of Message records


@dataclass
class McapIndex:
    """What is known about a file before its messages are read."""

    path: str
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    chunk_indexes: list = field(default_factory=list)
    indexed: bool = False
    start_log_ns: int | None = None
    message_count: int | None = None
    channel_counts: dict[int, int] | None = None  # messages per channel (Statistics), bounded by the chunks' sizes
    truncated: str | None = None  # a description when the file ended early
    damaged_summary: str | None = None  # a description when the summary was unusable and the file was scanned
    validate_crcs: bool = True  # check each whole chunk's uncompressed CRC-32 (when the writer stored one)


def _check_size(idx: McapIndex, size: int, pos: int) -> None:
    """Refuse, before any allocation, a chunk whose header claims more than `MAX_CHUNK_BYTES` uncompressed."""
    if size > MAX_CHUNK_BYTES:
        raise RecordingError(f"{idx.path}: corrupt chunk at byte {pos} (it declares {size:,} bytes uncompressed, "
                             f"more than the {MAX_CHUNK_BYTES:,} a recorder writes)")


def _decompress(compression: str, data: bytes, size: int, *, partial: bool = False) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        if partial:
            d = lz4.frame.LZ4FrameDecompressor()
            return d.decompress(data)
        return lz4.frame.decompress(data)
    raise RecordingError(f"unsupported MCAP chunk compression {compression!r}; expected zstd, lz4 or none")


def _check_chunk(idx: McapIndex, body: bytes, buf: bytes, size: int, pos: int) -> None:
    """A whole chunk's uncompressed size and CRC-32 (0: none stored), as mcap's validate_crcs does."""
    if len(buf) != size:
        raise RecordingError(f"{idx.path}: corrupt chunk at byte {pos} (uncompressed {len(buf)} bytes, "
                             f"its header says {size})")
    (crc,) = struct.unpack_from("<I", body, 24)
    if idx.validate_crcs and crc and zlib.crc32(buf) != crc:
        raise RecordingError(f"{idx.path}: corrupt chunk at byte {pos} (CRC mismatch; "
                             "--no-crc-check reads it anyway)")


def _chunk_header(body: bytes) -> tuple[str, int, int, int]:
    """(compression, uncompressed size, records offset in body, records length) of a Chunk record body."""
    (size,) = struct.unpack_from("<Q", body, 16)
    (clen,) = struct.unpack_from("<I", body, 28)
    compression = body[32 : 32 + clen].decode()
    (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
    return compression, size, 40 + clen, rlen


def _walk_records(buf: bytes) -> dict[int, np.ndarray]:
    """Offsets of Message records per channel, by walking the records (the no-index fallback)."""
    out: dict[int, list[int]] = {}
    pos, n = 0, len(buf)
    unpack = struct.unpack_from
    while pos + 9 <= n:
        op, length = unpack("<BQ", buf, pos)
        if pos + 9 + length > n:
            break  # a partial record at a cut
        if op == Opcode.MESSAGE and length >= 22:
            (cid,) = unpack("<H", buf, pos + 9)
            out.setdefault(cid, []).append(pos)
        pos += 9 + length
    return {cid: np.asarray(v, dtype=np.int64) for cid, v in out.items()}


def _message_index(body: bytes) -> tuple[int, np.ndarray]:
    """(channel id, offsets) from a MessageIndex record body, with numpy."""
    (cid, nbytes) = struct.unpack_from("<HI", body, 0)
    pairs = np.frombuffer(body, dtype="<u8", count=nbytes // 8, offset=6).reshape(-1, 2)
    return cid, pairs[:, 1].astype(np.int64)


def _parse(cls, body: bytes):
    return cls.read(ReadDataStream(io.BytesIO(body)))


def open_index(path: str | os.PathLike) -> McapIndex:
    """Read the file's magic and summary. Without a usable summary, ``indexed`` is False."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            magic = f.read(8)
            if magic != MAGIC:
                raise RecordingError(f"{path}: not an MCAP file (bad magic {magic[:8]!r})")
            f.seek(0, os.SEEK_END)
            size = f.tell()
            idx = McapIndex(path=path)
            if size < 8 + 9 + 20 + 8:
                return idx
            f.seek(size - 8)
            if f.read(8) != MAGIC:
                return idx  # no trailing magic: truncated or still being written
            f.seek(0)
            try:
                reader = make_reader(f)
                summary = reader.get_summary()
            except (McapError, struct.error, ValueError, EOFError, UnicodeDecodeError):
                return idx
            if summary is None or not summary.chunk_indexes:
                return idx  # unindexed or unchunked: scan
            bad = next((c for c in summary.chunk_indexes
                        if c.chunk_start_offset + c.chunk_length + c.message_index_length > size
                        or c.uncompressed_size > MAX_CHUNK_BYTES), None)
            if bad is not None:  # a damaged summary: the records themselves may be sound, so scan them
                idx.damaged_summary = (f"its summary's index of the chunk at byte {bad.chunk_start_offset} claims "
                                       f"{bad.chunk_length:,} bytes ({bad.uncompressed_size:,} uncompressed) in a "
                                       f"file of {size:,}")
                return idx
            idx.schemas, idx.channels = dict(summary.schemas), dict(summary.channels)
            idx.chunk_indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
            idx.indexed = True
            if summary.statistics is not None:
                idx.start_log_ns = int(summary.statistics.message_start_time)
                idx.message_count = int(summary.statistics.message_count)
                most = sum(int(c.uncompressed_size) for c in idx.chunk_indexes) // 31  # a Message record is >= 31 B
                idx.channel_counts = {int(k): min(int(v), most)
                                      for k, v in summary.statistics.channel_message_counts.items()}
            else:
                idx.start_log_ns = min(int(c.message_start_time) for c in idx.chunk_indexes)
            try:
                f.seek(0)
                idx.metadata = list(make_reader(f).iter_metadata())
            except (McapError, struct.error, ValueError, EOFError, UnicodeDecodeError):
                idx.metadata = []
            return idx
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, expected an MCAP file") from None


def _iter_indexed(idx: McapIndex, log_range: tuple[int, int] | None) -> Iterator[ChunkData]:
    with open(idx.path, "rb") as f:
        for ci in idx.chunk_indexes:
            if log_range is not None and (ci.message_end_time < log_range[0] or ci.message_start_time > log_range[1]):
                continue
            f.seek(ci.chunk_start_offset)
            raw = f.read(ci.chunk_length + ci.message_index_length)
            if len(raw) < ci.chunk_length:
                raise RecordingError(f"{idx.path}: chunk at byte {ci.chunk_start_offset} is cut short")
            op, length = struct.unpack_from("<BQ", raw, 0)
            if op != Opcode.CHUNK:
                raise RecordingError(f"{idx.path}: the summary points at byte {ci.chunk_start_offset}, which is not a chunk")
            body = raw[9 : 9 + length]
            compression, usize, roff, rlen = _chunk_header(body)
            try:
                _check_size(idx, usize, ci.chunk_start_offset)
                buf = _decompress(compression, body[roff : roff + rlen], usize)
            except RecordingError:
                raise
            except Exception as exc:  # zstd/lz4 raise their own error types
                raise RecordingError(f"{idx.path}: corrupt chunk at byte {ci.chunk_start_offset} ({exc})") from None
            _check_chunk(idx, body, buf, usize, ci.chunk_start_offset)
            offsets: dict[int, np.ndarray] = {}
            usable = bool(ci.message_index_offsets)
            for off in ci.message_index_offsets.values():
                p = off - ci.chunk_start_offset
                if p < ci.chunk_length or p + 9 > len(raw):
                    usable = False
                    break
                _, mlen = struct.unpack_from("<BQ", raw, p)
                cid, arr = _message_index(raw[p + 9 : p + 9 + mlen])
                offsets[cid] = arr
            if not usable:
                offsets = _walk_records(buf)  # no (or broken) message indexes: walk the chunk
            yield ChunkData(np.frombuffer(buf, dtype=np.uint8), offsets)


def _iter_scan(idx: McapIndex, log_range: tuple[int, int] | None) -> Iterator[ChunkData]:
    """Linear scan; fills idx.schemas/channels/metadata as they appear and sets idx.truncated at a cut."""
    pending = bytearray()
    pending_offsets: dict[int, list[int]] = {}

    def flush() -> Iterator[ChunkData]:
        nonlocal pending, pending_offsets
        if pending:
            yield ChunkData(np.frombuffer(bytes(pending), dtype=np.uint8),
                            {c: np.asarray(v, dtype=np.int64) for c, v in pending_offsets.items()})
        pending, pending_offsets = bytearray(), {}

    with open(idx.path, "rb") as f:
        file_size = os.fstat(f.fileno()).st_size
        f.seek(8)
        while True:
            pos = f.tell()
            head = f.read(9)
            if len(head) == 0:
                idx.truncated = idx.truncated or f"no footer after byte {pos}"
                break
            if len(head) < 9:
                idx.truncated = f"cut inside a record header at byte {pos}"
                break
            op, length = struct.unpack("<BQ", head)
            if length > 1 << 34:
                raise RecordingError(f"{idx.path}: corrupt record at byte {pos} (length {length})")
            body = f.read(min(length, file_size - pos - 9))  # a damaged length cannot make a huge allocation
            cut = len(body) < length
            if op == Opcode.FOOTER and not cut:
                break
            if op == Opcode.CHUNK:
                yield from flush()
                if cut and len(body) < 40:
                    idx.truncated = f"cut inside a chunk header at byte {pos}"
                    break
                compression, usize, roff, rlen = _chunk_header(body)
                data = body[roff : roff + rlen]
                _check_size(idx, usize, pos)
                try:
                    buf = _decompress(compression, data, usize, partial=cut)
                except RecordingError:
                    raise
                except Exception as exc:
                    if not cut:
                        raise RecordingError(f"{idx.path}: corrupt chunk at byte {pos} ({exc})") from None
                    buf = b""
                if cut:
                    idx.truncated = f"cut inside the chunk at byte {pos}"
                else:
                    _check_chunk(idx, body, buf, usize, pos)
                # Schemas and channels may be inside chunks too.
                _collect_definitions(buf, idx)
                offsets = _walk_records(buf)
                if offsets:
                    yield ChunkData(np.frombuffer(buf, dtype=np.uint8), offsets)
                if cut:
                    break
                continue
            if cut:
                idx.truncated = f"cut inside a record at byte {pos}"
                break
            if op == Opcode.SCHEMA:
                s = _parse(Schema, body)
                idx.schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = _parse(Channel, body)
                idx.channels[c.id] = c
            elif op == Opcode.METADATA:
                idx.metadata.append(_parse(Metadata, body))
            elif op == Opcode.MESSAGE and length >= 22:
                (cid,) = struct.unpack_from("<H", body, 0)
                pending_offsets.setdefault(cid, []).append(len(pending))
                pending += head + body
                if len(pending) >= _PSEUDO_CHUNK_BYTES:
                    yield from flush()
            elif op == Opcode.DATA_END:
                yield from flush()
        yield from flush()


def _collect_definitions(buf: bytes, idx: McapIndex) -> None:
    pos, n = 0, len(buf)
    while pos + 9 <= n:
        op, length = struct.unpack_from("<BQ", buf, pos)
        if pos + 9 + length > n:
            return
        if op == Opcode.SCHEMA:
            s = _parse(Schema, buf[pos + 9 : pos + 9 + length])
            idx.schemas[s.id] = s
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, buf[pos + 9 : pos + 9 + length])
            idx.channels[c.id] = c
        elif op == Opcode.MESSAGE:
            return  # definitions come before the messages that use them
        pos += 9 + length


def iter_chunks(idx: McapIndex, log_range: tuple[int, int] | None = None) -> Iterator[ChunkData]:
    """Chunks of messages, from the index when there is one, else by a linear scan."""
    return _iter_indexed(idx, log_range) if idx.indexed else _iter_scan(idx, log_range)


def message_fields(buf: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log_time ns, data start, data length) of the Message records at `offsets`, vectorised.

    Raises RecordingError if an offset does not point at a whole Message record.
    """
    n = buf.shape[0]
    if offsets.size and (offsets.min() < 0 or offsets.max() + 31 > n):
        raise RecordingError("message index points outside its chunk (corrupt file)")
    length = gather(buf, offsets + 1, "<u8").astype(np.int64)
    if offsets.size and (np.any(buf[offsets] != Opcode.MESSAGE) or np.any(length < 22)
                         or np.any(offsets + 9 + length > n)):
        raise RecordingError("message index points at something that is not a message (corrupt file)")
    log_time = gather(buf, offsets + 15, "<u8").astype(np.int64)
    return log_time, offsets + 31, length - 22


def gather(buf: np.ndarray, pos: np.ndarray, dtype: str, count: int = 1) -> np.ndarray:
    """Values of `dtype` (count of them, contiguous) at byte positions `pos` of `buf`: shape (n,) or (n, count)."""
    dt = np.dtype(dtype)
    idx = pos[:, None] + np.arange(dt.itemsize * count)
    out = buf[idx].view(dt)
    return out[:, 0] if count == 1 else out
