"""rosbag2 (sqlite3, MCAP, split), ROS 1 and TF: each written by rosbags' own writer, each recovers the CSV's K."""

import sqlite3

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ident import fit_static
from protocols import DataWarning, RecordingError, ramp_and_hold, read_recording, write_csv
from synthetic import LinearSubject
from tests.protocols.bag_helpers import messages, write_rosbag1, write_rosbag2, write_split

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("bags")


@pytest.fixture(scope="module")
def recording():
    return LinearSubject(K=[[320, 15], [-25, 210]], name="S02").simulate(
        ramp_and_hold(directions=4, repetitions=2, seed=3), seed=11)


@pytest.fixture(scope="module")
def csv_K(recording, tmp_path_factory):
    path = write_csv(recording, tmp_path_factory.mktemp("csv") / "r.csv")
    return fit_static(read_recording(path)).K


@pytest.fixture(scope="module")
def msgs(recording):
    return messages(recording)


def _check(rec, recording, csv_K):
    np.testing.assert_allclose(rec.t, recording.t, atol=1e-9)
    np.testing.assert_allclose(rec.position, recording.position, atol=1e-12)
    np.testing.assert_allclose(rec.force, recording.force, atol=1e-9)
    np.testing.assert_array_equal(rec.phase, recording.phase)
    np.testing.assert_allclose(fit_static(rec).K, csv_K, rtol=1e-9)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_folder(tmp_path, msgs, recording, csv_K, storage):
    bag = write_rosbag2(msgs, tmp_path / "bag", storage)
    _check(read_recording(bag), recording, csv_K)


def test_single_db3_file(tmp_path, msgs, recording, csv_K):
    bag = write_rosbag2(msgs, tmp_path / "bag", "sqlite3")
    _check(read_recording(bag / "bag.db3"), recording, csv_K)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_split_bag_reads_as_the_unsplit_one(tmp_path, msgs, recording, csv_K, storage):
    whole = read_recording(write_rosbag2(msgs, tmp_path / "whole", storage))
    split = write_split(msgs, tmp_path / "split", parts=3, storage=storage)
    assert len(list(split.glob("*.db3" if storage == "sqlite3" else "*.mcap"))) == 3
    rec = read_recording(split)
    np.testing.assert_array_equal(rec.t, whole.t)
    np.testing.assert_array_equal(rec.force, whole.force)
    np.testing.assert_array_equal(rec.position, whole.position)
    _check(rec, recording, csv_K)


def test_split_bag_with_a_file_missing(tmp_path, msgs):
    split = write_split(msgs, tmp_path / "split", parts=2, storage="mcap")
    (split / "split_1.mcap").unlink()
    with pytest.raises(RecordingError, match="metadata.yaml lists split_1.mcap, which the folder does not hold"):
        read_recording(split)


def test_ros1_bag(tmp_path, recording, csv_K):
    bag = write_rosbag1(messages(recording, ros1=True), tmp_path / "r.bag")
    _check(read_recording(bag), recording, csv_K)


def test_bag_topic_selection_and_time_range(tmp_path, msgs, recording):
    bag = write_rosbag2(msgs, tmp_path / "bag", "sqlite3")
    with pytest.raises(RecordingError, match=r"no topic '/nope'; topics are: /ft \(geometry_msgs/msg/WrenchStamped\)"):
        read_recording(bag, force_topic="/nope")
    with pytest.raises(RecordingError, match="topic '/handle' has type geometry_msgs/msg/PoseStamped"):
        read_recording(bag, force_topic="/handle")
    with pytest.warns(DataWarning, match="ends during the hold"):
        part = read_recording(bag, start=1.0, end=2.0)
    keep = (recording.t >= 1.0 - 1e-9) & (recording.t <= 2.0 + 1e-9)
    np.testing.assert_allclose(part.force, recording.force[keep], atol=1e-9)


def test_corrupt_sqlite3_is_one_line(tmp_path, msgs):
    bag = write_rosbag2(msgs, tmp_path / "bag", "sqlite3")
    db = bag / "bag.db3"
    raw = bytearray(db.read_bytes())
    raw[:16] = b"not a database!!"
    db.write_bytes(bytes(raw))
    with pytest.raises(RecordingError, match=r"corrupt sqlite3 database|not a readable rosbag2") as err:
        read_recording(bag)
    assert "\n" not in str(err.value)
    with pytest.raises(sqlite3.DatabaseError):  # the damage is real: sqlite itself refuses the file
        sqlite3.connect(db).execute("select * from messages").fetchall()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_tf_pose_and_rotated_sensor_frame(tmp_path, recording, csv_K, storage):
    angle = 0.4 + 0.2 * np.sin(recording.t)  # the tool turns about z while the hand is displaced
    sensor = Rotation.from_euler("xz", [np.pi, 0.7])  # the sensor is mounted upside down and turned
    bag = write_rosbag2(messages(recording, tf={"angle": angle, "sensor": sensor}), tmp_path / "bag", storage)
    with pytest.raises(RecordingError, match="no PoseStamped|no geometry_msgs/msg/PoseStamped"):
        read_recording(bag)  # the pose is only on /tf
    rec = read_recording(bag, pose_frame="base_link:tool0")
    assert rec.metadata["force_frame"] == "ft_sensor"
    _check(rec, recording, csv_K)
    with pytest.raises(RecordingError, match=r"no transform from 'base_link' to 'gripper' .*the file has: "
                                             r"base_link -> tool0, tool0 -> ft_sensor \(static\)"):
        read_recording(bag, pose_frame="base_link:gripper")


def test_lfs_pointer(tmp_path):
    p = tmp_path / "trial.mcap"
    p.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:4d7a\nsize 12345\n")
    with pytest.raises(RecordingError, match=r"a Git LFS pointer, not the recording itself; run `git lfs pull`"):
        read_recording(p)


def test_transform_chain_against_homogeneous_matrices():
    """A chain walked forwards and backwards (world -> a, b -> a, b -> c) equals the product of 4x4 matrices."""
    from protocols.formats.tf import TransformBuffer

    rng = np.random.default_rng(4)
    t = np.array([0, 10, 20], np.int64) * 1_000_000
    buf, mats = TransformBuffer("test"), {}
    for parent, child in [("world", "a"), ("b", "a"), ("b", "c")]:
        rot = Rotation.random(3, random_state=rng)
        xyz = rng.normal(size=(3, 3))
        buf.add(parent, child, t, xyz, rot.as_quat())
        m = np.tile(np.eye(4), (3, 1, 1))
        m[:, :3, :3], m[:, :3, 3] = rot.as_matrix(), xyz
        mats[(parent, child)] = m
    want = mats[("world", "a")] @ np.linalg.inv(mats[("b", "a")]) @ mats[("b", "c")]
    np.testing.assert_allclose(buf.origin("world", "c", t), want[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(buf.rotation("world", "c", t), want[:, :3, :3], atol=1e-12)
    mid = buf.origin("world", "a", np.array([5_000_000]))  # halfway: linear in translation
    np.testing.assert_allclose(mid[0], 0.5 * (mats[("world", "a")][0, :3, 3] + mats[("world", "a")][1, :3, 3]))


def test_cli_reads_bags_with_tf_and_refuses_bad_reader_options(tmp_path, recording, csv_K, capsys):
    import json

    from reports import main
    from tests.reports.test_cli import _one_line_error

    angle = np.full(recording.t.shape, 0.3)
    bag = write_rosbag2(messages(recording, tf={"angle": angle, "sensor": Rotation.from_euler("y", np.pi)}),
                        tmp_path / "bag", "sqlite3")
    out = tmp_path / "fit.json"
    assert main(["fit", str(bag), "--pose-frame", "base_link:tool0", "--json", str(out)]) == 0
    fit = json.loads(out.read_text())
    np.testing.assert_allclose(fit["K"], csv_K, rtol=1e-9)
    assert fit["options"]["pose_frame"] == "base_link:tool0"
    capsys.readouterr()
    for argv, match in [(["--pose-frame", "tool0"], "--pose-frame: expected PARENT:CHILD"),
                        (["--units", "position=furlong"], "unknown position unit 'furlong'"),
                        (["--units", "speed=fast"], "unknown quantity 'speed'"),
                        (["--arm", "left"], "option(s) arm do not apply to folders")]:
        assert main(["fit", str(bag)] + argv) == 2
        _one_line_error(capsys, match)
    with pytest.warns(DataWarning, match="declares position in m, but --units says mm"):
        rec = read_recording(bag, pose_frame="base_link:tool0", units="position=mm")
    np.testing.assert_allclose(rec.position, 1e-3 * read_recording(bag, pose_frame="base_link:tool0").position)


def _through_rosbags(path, **options):
    """The recording as the reader before issue 28 built it: rosbags' AnyReader, message by message."""
    from protocols.formats.rosbag import _any_streams
    from protocols.formats.streams import assemble

    topics = {k: options.pop(k, None) for k in ("force_topic", "pose_topic", "joint_topic", "phase_topic")}
    streams = _any_streams(path, options.get("time_source", "header"), options.get("start"), options.get("end"),
                           None, **topics)
    return assemble(streams, start=options.get("start"), end=options.get("end"),
                    ranged_read=options.get("start") is not None or options.get("end") is not None)


@pytest.mark.parametrize("options", [{}, {"time_source": "log"}, {"start": 1.0, "end": 3.5}])
def test_sqlite3_reader_equals_the_rosbags_reader_to_the_bit(tmp_path, msgs, options):
    """Issue 28, item 3: .db3 files are read with the standard library's sqlite3 and the MCAP path's numpy
    gathers; the recording is the one rosbags' message-by-message reader gave, to the last bit."""
    import warnings

    db = write_rosbag2(msgs, tmp_path / "bag", "sqlite3") / "bag.db3"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)  # a range that cuts an epoch warns in both
        new, old = read_recording(db, **options), _through_rosbags(db, **dict(options))
    for name in ("t", "position", "force", "phase", "epoch"):
        np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=name)


def test_split_sqlite3_bag_without_type_definitions(tmp_path, msgs, recording, csv_K):
    """Issue 25, item 5: rosbag2's own split test bag carries no type definitions, and rosbags refused it
    ('Bag contains no type definitions. Instantiate AnyReader with a default_typestore argument'). The
    fixed-layout messages need none; the bag is read as the one with definitions."""
    with_defs = read_recording(write_split(msgs, tmp_path / "defs", parts=3))
    split = write_split(msgs, tmp_path / "split", parts=3)
    for db in split.glob("*.db3"):
        with sqlite3.connect(db) as conn:
            conn.execute("DROP TABLE IF EXISTS message_definitions")
            conn.execute("UPDATE topics SET type_description_hash = ''")
    text = (split / "metadata.yaml").read_text()
    (split / "metadata.yaml").write_text(text.replace("type_description_hash", "unused_hash"))
    rec = read_recording(split)
    np.testing.assert_array_equal(rec.force, with_defs.force)
    np.testing.assert_array_equal(rec.position, with_defs.position)
    _check(rec, recording, csv_K)


def test_a_bag_without_a_force_topic_says_so_in_its_own_words(tmp_path, msgs):
    """No third-party advice reaches the user: the error names what the bag holds and what is missing."""
    bag = write_rosbag2([m for m in msgs if m[0] != "/ft"], tmp_path / "bag", "sqlite3")
    with pytest.raises(RecordingError, match=r"no geometry_msgs/msg/WrenchStamped topic for the force; topics are:") as err:
        read_recording(bag)
    assert "AnyReader" not in str(err.value) and "typestore" not in str(err.value)


def _rewrite_messages(db, order_by: str) -> None:
    """Rewrite the messages table in another row order (new ids), as a bag whose ids do not follow time."""
    with sqlite3.connect(db) as conn:
        rows = conn.execute(f"SELECT topic_id, timestamp, data FROM messages ORDER BY {order_by}").fetchall()
        conn.execute("DELETE FROM messages")
        conn.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", rows)


@pytest.mark.parametrize("order_by", ["timestamp DESC", "topic_id DESC, (timestamp * 7919) % 1000003"])
def test_rows_out_of_time_order_and_many_blocks_read_as_rosbags_reads_them(tmp_path, msgs, order_by, monkeypatch):
    """The .db3 reader aggregates a range of ids per query (SQLite concatenates the payloads); rows whose ids
    do not rise with their stamps are put in (timestamp, id) order, and a block of 97 ids (many blocks, one
    message's worth of stamps spread over several) gives the recording rosbags' reader gives, to the bit."""
    import protocols.formats.sqlite_bag as sqlite_bag

    db = write_rosbag2(msgs, tmp_path / "bag", "sqlite3") / "bag.db3"
    _rewrite_messages(db, order_by)
    old = _through_rosbags(db)
    for block in (1 << 20, 97):
        monkeypatch.setattr(sqlite_bag, "_ID_BLOCK", block)
        new = read_recording(db)
        for name in ("t", "position", "force", "phase", "epoch"):
            np.testing.assert_array_equal(getattr(new, name), getattr(old, name), err_msg=f"{name}, block {block}")


@pytest.mark.parametrize("damage", ["timestamp = NULL", "timestamp = 1.5e18", "timestamp = 'soon'", "data = NULL"])
def test_a_damaged_message_row_is_one_line(tmp_path, msgs, damage):
    """A row that holds what rosbag2 never writes (a NULL, a real or a text stamp, no payload) is one
    RecordingError naming the file, not a traceback and not a silently shifted stream."""
    db = write_rosbag2(msgs, tmp_path / "bag", "sqlite3") / "bag.db3"
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA ignore_check_constraints = 1")
        conn.execute("CREATE TABLE m2 (id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp, data)")
        conn.execute("INSERT INTO m2 SELECT id, topic_id, timestamp, data FROM messages")
        conn.execute("DROP TABLE messages")
        conn.execute("ALTER TABLE m2 RENAME TO messages")
        conn.execute(f"UPDATE messages SET {damage} WHERE id = (SELECT min(id) + 5 FROM messages)")
    with pytest.raises(RecordingError, match=r"bag\.db3: a message row is damaged") as err:
        read_recording(db)
    assert "\n" not in str(err.value)


def test_a_utf16_database_is_read_row_by_row_as_rosbags_reads_it(tmp_path, msgs):
    """SQLite's group_concat reads a UTF-16 database's blobs as text; such a file (rosbag2 writes UTF-8) is
    read one row at a time instead, and gives the recording rosbags' reader gives, to the bit."""
    db = write_rosbag2(msgs, tmp_path / "bag", "sqlite3") / "bag.db3"
    utf16 = tmp_path / "utf16" / "bag.db3"
    utf16.parent.mkdir()
    with sqlite3.connect(db) as old_db, sqlite3.connect(utf16) as new:  # ATTACH needs one encoding: copy rows
        new.execute("PRAGMA encoding = 'UTF-16le'")
        for name, sql in old_db.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table'").fetchall():
            new.execute(sql)
            rows = old_db.execute(f"SELECT * FROM {name}").fetchall()
            if rows:
                new.executemany(f"INSERT INTO {name} VALUES ({', '.join('?' * len(rows[0]))})", rows)
        for sql, in old_db.execute("SELECT sql FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL"):
            new.execute(sql)
    with sqlite3.connect(utf16) as conn:
        assert conn.execute("PRAGMA encoding").fetchone()[0].upper().startswith("UTF-16")
    new_rec, old = read_recording(utf16), _through_rosbags(db)
    for name in ("t", "position", "force", "phase", "epoch"):
        np.testing.assert_array_equal(getattr(new_rec, name), getattr(old, name), err_msg=name)
