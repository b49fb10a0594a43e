import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType

import protocols.formats.mcap_read as mcap_read
import protocols.formats.mcap_scan as scan
from protocols import (DataWarning, RecordingError, SpringlikeWarning, TruncatedFileWarning, ramp_and_hold, read_mcap, read_recording,
                       write_mcap)
from synthetic import LinearSubject
from tests.protocols.mcap_helpers import BASE_NS, pose, wrench, write_ros2

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("mcap")


@pytest.fixture(scope="module")
def recording():
    return LinearSubject(K=[[300, 10], [10, 200]]).simulate(ramp_and_hold(directions=8, repetitions=2, seed=1), seed=3)


def test_opens_in_mcaps_own_reader(tmp_path, recording):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = write_mcap(recording, tmp_path / "r.mcap")
    fx, stamps = [], []
    with open(path, "rb") as f:
        for schema, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/handle/force"]):
            assert schema.name == "geometry_msgs/msg/WrenchStamped"
            fx.append(msg.wrench.force.x)
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    np.testing.assert_array_equal(fx, recording.force[:, 0])
    np.testing.assert_allclose((np.array(stamps) - stamps[0]) / 1e9, recording.t, atol=1e-9)


def test_opens_in_rosbags_anyreader(tmp_path, recording):
    from rosbags.highlevel import AnyReader

    path = write_mcap(recording, tmp_path / "r.mcap")
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/handle/pose"] == "geometry_msgs/msg/PoseStamped"
        conns = [c for c in reader.connections if c.topic == "/handle/pose"]
        ys = [reader.deserialize(raw, c.msgtype).pose.position.y for c, _, raw in reader.messages(connections=conns)]
    np.testing.assert_array_equal(ys, recording.position[:, 1])


def test_reads_a_rosbag2_written_by_rosbags(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header, V = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T["geometry_msgs/msg/Vector3"]
    bag = tmp_path / "bag"
    n = 1500
    fx = np.sin(np.arange(n) / 40.0)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cf = w.add_connection("/ft", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        cp = w.add_connection("/pt", "geometry_msgs/msg/PointStamped", typestore=ts)
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        for i in range(n):
            t = BASE_NS + i * 1_000_000
            h = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="ft_sensor_link")
            msg = T["geometry_msgs/msg/WrenchStamped"](header=h, wrench=T["geometry_msgs/msg/Wrench"](
                force=V(x=fx[i], y=2.0, z=0.0), torque=V(x=0.0, y=0.0, z=0.0)))
            w.write(cf, t, ts.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))
            if i % 2 == 0:  # position at 500 Hz, 0.3 ms after the force
                tp = t + 300_000
                hp = Header(stamp=Time(sec=tp // 10**9, nanosec=tp % 10**9), frame_id="w")
                pt = T["geometry_msgs/msg/PointStamped"](header=hp, point=T["geometry_msgs/msg/Point"](x=i * 1e-6, y=0.4, z=0.0))
                w.write(cp, tp, ts.serialize_cdr(pt, "geometry_msgs/msg/PointStamped"))
                js = T["sensor_msgs/msg/JointState"](header=hp, name=["shoulder", "elbow"], position=np.array([0.5, i * 1e-3]),
                                                     velocity=np.array([]), effort=np.array([]))
                w.write(cj, tp, ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
    rec = read_recording(bag)  # a rosbag2 folder: the dispatcher sends it to read_bag
    # force samples outside the position stream's span are dropped; the rest interpolate it exactly (linear data)
    np.testing.assert_allclose(rec.force[:, 0], fx[1 : n - 1])
    np.testing.assert_allclose(rec.t, np.arange(1, n - 1) * 1e-3, atol=1e-12)
    np.testing.assert_allclose(rec.position[:, 0], (np.arange(1, n - 1) - 0.3) * 1e-6, atol=1e-12)
    np.testing.assert_allclose(rec.joint_angles[:, 1], (np.arange(1, n - 1) - 0.3) * 1e-3, atol=1e-12)


def test_log_time_source(tmp_path):
    sf, vf = wrench(500)
    sp, vp = pose(500)
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, sf + 5_000_000),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, sp + 5_000_000)])
    header = read_mcap(path)
    log = read_mcap(path, time_source="log")
    np.testing.assert_allclose(log.t - header.t, 0.005, atol=1e-12)
    assert log.metadata["time_source"] == "log"


def test_time_range_reads_only_overlapping_chunks(tmp_path, recording, monkeypatch):
    path = write_mcap(recording, tmp_path / "r.mcap", chunk_size=1 << 16)
    calls = []
    real = scan._decompress
    monkeypatch.setattr(scan, "_decompress", lambda *a, **k: calls.append(1) or real(*a, **k))
    full = read_mcap(path)
    n_full = len(calls)
    calls.clear()
    part = read_mcap(path, start=5.0, end=6.0)
    idx = scan.open_index(path)
    t0 = 1_700_000_000 * 10**9
    lo, hi = t0 + 5 * 10**9 - mcap_read._RANGE_MARGIN_NS, t0 + 6 * 10**9 + mcap_read._RANGE_MARGIN_NS
    overlapping = [c for c in idx.chunk_indexes if c.message_end_time >= lo and c.message_start_time <= hi]
    assert len(calls) == len(overlapping) < n_full / 3
    keep = (full.t >= 5.0) & (full.t <= 6.0)
    np.testing.assert_array_equal(part.force, full.force[keep])


def _cut(path: Path, fraction: float) -> Path:
    data = path.read_bytes()
    out = path.with_name("cut-" + path.name)
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


def test_truncated_uncompressed_file_recovers_every_message_before_the_cut(tmp_path, recording):
    path = write_mcap(recording, tmp_path / "r.mcap", compression="none", chunk_size=1 << 17)
    data = path.read_bytes()
    cut = _cut(path, 0.62)
    size = len(cut.read_bytes())
    with pytest.warns(TruncatedFileWarning, match="truncated"):
        back = read_mcap(cut)
    # every force message whose bytes lie wholly before the cut must be back
    from protocols.formats.ros2_cdr import encode_stamped

    stamps = 1_700_000_000 * 10**9 + np.round(recording.t * 1e9).astype(np.int64)
    blob, n = encode_stamped(stamps, np.column_stack([recording.force, np.zeros((len(stamps), 4))]), "handle")
    pos, whole = 0, 0
    for i in range(len(stamps)):
        pos = data.find(blob[i * n : (i + 1) * n], pos)
        if pos < 0 or pos + n > size:
            break
        whole += 1
    # the last force sample may lack a position sample after it to interpolate from
    assert whole - 1 <= back.n_samples <= whole
    np.testing.assert_array_equal(back.force, recording.force[: back.n_samples])
    np.testing.assert_allclose(back.t, recording.t[: back.n_samples], atol=1e-9)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_truncated_compressed_file_recovers_a_prefix(tmp_path, recording, compression):
    path = write_mcap(recording, tmp_path / "r.mcap", compression=compression, chunk_size=1 << 17)
    cut = _cut(path, 0.55)
    with warnings.catch_warnings(record=True) as caught:  # (and a DataWarning when the cut falls in a ramp or hold)
        warnings.simplefilter("always")
        back = read_mcap(cut)
    assert any(issubclass(w.category, TruncatedFileWarning) and "recovered" in str(w.message) for w in caught)
    assert all(issubclass(w.category, (TruncatedFileWarning, DataWarning)) for w in caught)
    assert 0.3 * recording.n_samples < back.n_samples < recording.n_samples
    np.testing.assert_array_equal(back.force, recording.force[: back.n_samples])
    assert back.metadata["truth"] == recording.metadata["truth"]


@pytest.mark.parametrize("chunked", [True, False])
def test_unindexed_files_are_scanned(tmp_path, recording, chunked):
    path = write_mcap(recording, tmp_path / "r.mcap", chunked=chunked, indexed=False)
    assert not scan.open_index(path).indexed
    back = read_mcap(path)
    np.testing.assert_array_equal(back.force, recording.force)
    np.testing.assert_array_equal(back.phase, recording.phase)


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"PK\x03\x04 this is a zip file")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_mcap(bad)
    with pytest.raises(RecordingError, match="no such file"):
        read_mcap(tmp_path / "missing.mcap")


def test_fuzzed_files_fail_cleanly(tmp_path, recording, rng):
    data = bytearray(write_mcap(recording, tmp_path / "r.mcap", chunk_size=1 << 16).read_bytes())
    for k in range(25):
        fuzzed = bytearray(data)
        for pos in rng.integers(8, len(data), 5):
            fuzzed[pos] ^= int(rng.integers(1, 256))
        path = tmp_path / f"f{k}.mcap"
        path.write_bytes(bytes(fuzzed))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SpringlikeWarning)
            try:
                read_mcap(path)
            except RecordingError:
                pass


def test_missing_topic_lists_the_topics(tmp_path):
    sf, vf = wrench(100)
    path = write_ros2(tmp_path / "a.mcap", [("/ft", "geometry_msgs/msg/WrenchStamped", sf, vf, None)])
    with pytest.raises(RecordingError, match=r"no geometry_msgs/msg/PoseStamped or .*PointStamped topic.*/ft \(geometry_msgs/msg/WrenchStamped\)"):
        read_mcap(path)


def test_ambiguous_topics_need_a_name(tmp_path):
    sf, vf = wrench(200)
    sp, vp = pose(200)
    path = write_ros2(tmp_path / "a.mcap", [("/ft_left", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/ft_right", "geometry_msgs/msg/WrenchStamped", sf, 2 * vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)])
    with pytest.raises(RecordingError, match="several force topics.*--force-topic"):
        read_mcap(path)
    right = read_mcap(path, force_topic="/ft_right")
    np.testing.assert_allclose(right.force, 2 * vf[:, :2])
    with pytest.raises(RecordingError, match="topic '/p' has type geometry_msgs/msg/PoseStamped"):
        read_mcap(path, force_topic="/p")


def test_duplicated_stamps_are_dropped_with_a_warning(tmp_path):
    sf, vf = wrench(1000)
    sp, vp = pose(1000)
    sp = np.insert(sp, [100, 500], sp[[100, 500]])
    vp = np.insert(vp, [100, 500], vp[[100, 500]], axis=0)
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)])
    with pytest.warns(DataWarning, match="dropped 2 duplicated"):
        rec = read_mcap(path)
    assert rec.n_samples == 1000


def test_many_duplicated_stamps_are_an_error(tmp_path):
    sf, vf = wrench(1000)
    sf[::10] = sf[1::10]
    sp, vp = pose(1000)
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)])
    with pytest.raises(RecordingError, match="duplicated; the time base is broken"):
        read_mcap(path)


def test_nan_sample_is_named(tmp_path):
    sf, vf = wrench(300)
    vf[123, 1] = np.nan
    sp, vp = pose(300)
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)])
    with pytest.raises(RecordingError, match="'force' has a non-finite value at sample 123"):
        read_mcap(path)


def test_a_handle_that_moves_in_z_is_read_in_3d(tmp_path):
    """Issue 17: a pose that moves in z by more than 1 mm is a 3-D recording (it was refused as not planar);
    --dof 2 refuses to drop the axis that moved, naming it."""
    sf, vf = wrench(300)
    sp, vp = pose(300, z=np.linspace(0, 0.01, 300))
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)])
    rec = read_mcap(path)
    assert rec.dof == 3 and rec.metadata["dof"] == 3
    np.testing.assert_allclose(rec.position[:, 2], np.linspace(0, 0.01, 300), atol=1e-12)
    with pytest.raises(RecordingError, match=r"moves in z by 10 mm .*not a 2-D recording; read it as 3-D"):
        read_mcap(path, dof=2)


def test_phase_markers_and_bad_marker(tmp_path):
    sf, vf = wrench(1000)
    sp, vp = pose(1000)
    marks = [BASE_NS, BASE_NS + 200_000_000, BASE_NS + 300_000_000, BASE_NS + 600_000_000, BASE_NS + 700_000_000]
    labels = ["baseline", "ramp", "hold", "return", "rest"]
    streams = [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None), ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)]
    rec = read_mcap(write_ros2(tmp_path / "a.mcap", streams + [("/phase", "std_msgs/msg/String", marks, labels, None)]))
    assert len(rec.epochs) == 1
    e = rec.epochs[0]
    assert (e.onset, e.hold_start, e.hold_end) == pytest.approx((0.2, 0.3, 0.599))
    bad = write_ros2(tmp_path / "b.mcap", streams + [("/phase", "std_msgs/msg/String", marks[:2], ["baseline", "go"], None)])
    with pytest.raises(RecordingError, match="phase marker 'go'"):
        read_mcap(bad)


def test_uncompressed_and_lz4_chunks(tmp_path):
    sf, vf = wrench(3000)
    sp, vp = pose(3000, offset_ns=250_000)
    for comp in (CompressionType.NONE, CompressionType.LZ4):
        path = write_ros2(tmp_path / f"{comp.name}.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                                          ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, None)],
                          compression=comp)
        rec = read_mcap(path)
        np.testing.assert_allclose(rec.force, vf[1:, :2])


def test_out_of_order_stamps_are_sorted_with_a_warning(tmp_path):
    sf, vf = wrench(1000)
    sp, vp = pose(1000)
    log = sp.copy()
    sp[[300, 301]] = sp[[301, 300]]  # two pose messages whose stamps arrive swapped
    vp[[300, 301]] = vp[[301, 300]]
    path = write_ros2(tmp_path / "a.mcap", [("/f", "geometry_msgs/msg/WrenchStamped", sf, vf, None),
                                            ("/p", "geometry_msgs/msg/PoseStamped", sp, vp, log)])
    with pytest.warns(DataWarning, match="re-ordered 1 out-of-order"):
        rec = read_mcap(path)
    np.testing.assert_allclose(rec.position[:, 0], pose(1000)[1][:, 0])


@pytest.mark.parametrize("indexed", [True, False])
def test_a_flipped_byte_in_a_chunk_fails_its_crc(tmp_path, recording, indexed):
    """One flipped byte in an uncompressed chunk's messages: mcap's validate_crcs rejects the file, and so
    does the fast path (it used to decode 5e171 N and fit Kxy = 0.0 +/- 0.00 with exit 0)."""
    from mcap.reader import make_reader

    path = write_mcap(recording, tmp_path / "r.mcap", compression="none", chunk_size=1 << 17, indexed=indexed)
    data = bytearray(path.read_bytes())
    pos = data.find(bytes([scan.Opcode.CHUNK]), 8)
    while scan.struct.unpack_from("<BQ", data, pos)[1] < 1000:  # the first sizeable chunk
        pos = data.find(bytes([scan.Opcode.CHUNK]), pos + 1)
    data[pos + 9 + 60 + 500] ^= 0x40  # inside its records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    if indexed:  # mcap's seeking reader (its stream reader does not check chunk CRCs)
        with open(bad, "rb") as f, pytest.raises(Exception, match="(?i)crc"):
            for _ in make_reader(f, validate_crcs=True).iter_messages():
                pass
    with pytest.raises(RecordingError, match=r"bad\.mcap: corrupt chunk at byte \d+ \(CRC mismatch"):
        read_mcap(bad)
    # the same file, CRCs skipped: it is read (the damage is inside one message's payload)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            back = read_mcap(bad, validate_crcs=False)
        except RecordingError as exc:  # the flipped byte may land in a header the decoder checks
            assert "CRC" not in str(exc)
        else:
            assert back.n_samples > 0


def test_the_metadata_record_is_validated(tmp_path, recording):
    from protocols import Recording

    bad = Recording(t=recording.t, position=recording.position, force=recording.force, epoch=recording.epoch,
                    phase=recording.phase, metadata={**recording.metadata, "posture": {"q_deg": [1e308, 90.0]}})
    path = write_mcap(bad, tmp_path / "r.mcap")
    with pytest.raises(RecordingError, match=r"r.mcap \(springlike metadata record\): metadata field 'posture.q_deg'"):
        read_mcap(path)


@pytest.mark.parametrize("indexed", [True, False])
def test_reading_peaks_below_twice_the_finished_recording(tmp_path, indexed):
    """Issue 14, item 8: the whole-file read holds no second copy of any stream (tracemalloc counts
    numpy's buffers); bench_mcap_memory.py measures the same on a 20-minute file."""
    import tracemalloc

    from protocols import Recording

    n = 200_000
    rng = np.random.default_rng(0)
    cycle = np.array(["ramp"] * 100 + ["hold"] * 400 + ["return"] * 100 + ["rest"] * 400)
    rec = Recording(t=np.arange(n) / 1000.0, position=0.4 + 1e-3 * rng.standard_normal((n, 2)),
                    force=rng.standard_normal((n, 2)), phase=np.concatenate([["baseline"] * 1000, np.resize(cycle, n - 1000)]))
    path = write_mcap(rec, tmp_path / "r.mcap", chunk_size=1 << 20, indexed=indexed)
    del rec
    tracemalloc.start()
    try:
        back = read_mcap(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    finished = sum(a.nbytes for a in (back.t, back.position, back.force, back.phase, back.epoch))
    assert back.n_samples == n
    assert peak <= 2 * finished + (1 << 20), f"peak {peak / n:.0f} B/sample, finished {finished / n:.0f} B/sample"


def _chunk_index_offsets(data: bytes) -> list[int]:
    import struct

    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    pos, out = summary_start, []
    while pos < len(data) - 8 - 29:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x08:  # ChunkIndex
            out.append(pos)
        pos += 9 + length
    return out


def test_a_summary_claiming_a_huge_chunk_is_scanned_instead(tmp_path, recording):
    """Issue 14, item 2: a chunk index with chunk_length 2^62 was an out-of-memory error."""
    import struct

    path = write_mcap(recording, tmp_path / "r.mcap", chunk_size=1 << 16)
    data = bytearray(path.read_bytes())
    offsets = _chunk_index_offsets(bytes(data))
    assert offsets
    struct.pack_into("<Q", data, offsets[0] + 9 + 24, 2**62)  # chunk_length
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.warns(DataWarning, match="claims 4,611,686,018,427,387,904 bytes .* read the file by a linear scan"):
        back = read_mcap(bad)
    np.testing.assert_array_equal(back.force, recording.force)


def test_a_chunk_header_claiming_a_huge_size_is_refused_before_allocating(tmp_path, recording):
    import struct

    path = write_mcap(recording, tmp_path / "r.mcap", chunk_size=1 << 16, indexed=False)
    data = bytearray(path.read_bytes())
    pos = 8
    while data[pos] != 0x06:  # the first Chunk record
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    struct.pack_into("<Q", data, pos + 9 + 16, 2**62)  # uncompressed_size
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"corrupt chunk at byte \d+ \(it declares 4,611,686,018,427,387,904 bytes"):
        read_mcap(bad)
