"""Write a Recording as ROS bags with rosbags' own writers (rosbag2 sqlite3/MCAP, split, ROS 1), for the reader tests.

Every message is built from rosbags' type store and serialized by rosbags, so
the readers are checked against an independent writer, not against their own
encoding.
"""

import shutil

import numpy as np
from scipy.spatial.transform import Rotation

BASE_NS = 1_700_000_000 * 1_000_000_000


def _types(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ser = (lambda m, t: ts.serialize_ros1(m, t)) if ros1 else (lambda m, t: ts.serialize_cdr(m, t))
    return ts, ser


def messages(rec, ros1=False, tf=None):
    """(topic, msgtype, log_ns, payload) of a recording: wrench, pose, String phase markers, optionally /tf.

    tf: None, or a dict with "angle" (n,) the tool's yaw in base_link, and "sensor" a scipy Rotation of
    the force sensor in the tool frame; the wrench is then written in the sensor frame and the pose only as TF.
    """
    ts, ser = _types(ros1)
    T = ts.types
    stamps = BASE_NS + np.round(rec.t * 1e9).astype(np.int64)
    Time, V = T["builtin_interfaces/msg/Time"], T["geometry_msgs/msg/Vector3"]

    def header(ns, frame):
        kw = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)), frame_id=frame, **kw)

    force = np.column_stack([rec.force, np.zeros(len(rec.t))])
    frame = "base_link"
    if tf is not None:
        r_bs = Rotation.from_euler("z", np.asarray(tf["angle"])[:, None]) * tf["sensor"]
        force = r_bs.inv().apply(force)  # the force as the sensor reports it
        frame = "ft_sensor"
    out = []
    for i, ns in enumerate(stamps):
        w = T["geometry_msgs/msg/WrenchStamped"](header=header(ns, frame), wrench=T["geometry_msgs/msg/Wrench"](
            force=V(x=force[i, 0], y=force[i, 1], z=force[i, 2]), torque=V(x=0.0, y=0.0, z=0.0)))
        out.append(("/ft", "geometry_msgs/msg/WrenchStamped", int(ns), ser(w, "geometry_msgs/msg/WrenchStamped")))
        if tf is None:
            p = T["geometry_msgs/msg/PoseStamped"](header=header(ns, "base_link"), pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=rec.position[i, 0], y=rec.position[i, 1], z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
            out.append(("/handle", "geometry_msgs/msg/PoseStamped", int(ns), ser(p, "geometry_msgs/msg/PoseStamped")))
        else:
            q = Rotation.from_euler("z", tf["angle"][i]).as_quat()
            tr = _transform(T, header(ns, "base_link"), "tool0", (rec.position[i, 0], rec.position[i, 1], 0.0), q)
            out.append(("/tf", "tf2_msgs/msg/TFMessage", int(ns),
                        ser(T["tf2_msgs/msg/TFMessage"](transforms=[tr]), "tf2_msgs/msg/TFMessage")))
    if tf is not None:
        tr = _transform(T, header(stamps[0], "tool0"), "ft_sensor", (0.0, 0.0, 0.05), tf["sensor"].as_quat())
        out.insert(0, ("/tf_static", "tf2_msgs/msg/TFMessage", int(stamps[0]),
                       ser(T["tf2_msgs/msg/TFMessage"](transforms=[tr]), "tf2_msgs/msg/TFMessage")))
    change = np.flatnonzero(np.r_[True, rec.phase[1:] != rec.phase[:-1]])
    for i in change:
        s = T["std_msgs/msg/String"](data=str(rec.phase[i]))
        out.append(("/phase", "std_msgs/msg/String", int(stamps[i]), ser(s, "std_msgs/msg/String")))
    out.sort(key=lambda m: m[2])
    return out


def _transform(T, header, child, xyz, q):
    return T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id=child, transform=T[
        "geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                       rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))


def _write_all(writer, msgs, ts):
    """Every message through an open rosbags writer, one connection per topic."""
    conns = {}
    for topic, msgtype, ns, payload in msgs:
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        writer.write(conns[topic], ns, payload)


def write_rosbag2(msgs, folder, storage="sqlite3"):
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(folder, version=9, storage_plugin=plugin) as w:
        _write_all(w, msgs, _types(False)[0])
    return folder


def write_rosbag1(msgs, path):
    from rosbags.rosbag1 import Writer

    with Writer(path) as w:
        _write_all(w, msgs, _types(True)[0])
    return path


def write_split(msgs, folder, parts=3, storage="sqlite3"):
    """A split rosbag2: the messages cut in time into `parts` bags by rosbags, then one folder and one
    metadata.yaml listing the files in order (what ``ros2 bag record --max-bag-size`` leaves)."""
    from ruamel.yaml import YAML

    folder.mkdir()
    cuts = np.array_split(np.arange(len(msgs)), parts)
    infos = []
    yaml = YAML(typ="safe")
    for k, idx in enumerate(cuts):
        part = folder.parent / f"{folder.name}_part{k}"
        write_rosbag2([msgs[i] for i in idx], part, storage)
        info = yaml.load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        for name in info["relative_file_paths"]:
            shutil.move(str(part / name), str(folder / f"{folder.name}_{k}{(part / name).suffix}"))
        info["relative_file_paths"] = [f"{folder.name}_{k}{(part / n).suffix}" for n in info["relative_file_paths"]]
        for f, n in zip(info["files"], info["relative_file_paths"]):
            f["path"] = n
        infos.append(info)
        shutil.rmtree(part)
    merged = dict(infos[0])
    merged["relative_file_paths"] = [p for i in infos for p in i["relative_file_paths"]]
    merged["files"] = [f for i in infos for f in i["files"]]
    merged["message_count"] = sum(i["message_count"] for i in infos)
    topics = {}
    for i in infos:
        for t in i["topics_with_message_count"]:
            name = t["topic_metadata"]["name"]
            topics.setdefault(name, {"message_count": 0, "topic_metadata": t["topic_metadata"]})
            topics[name]["message_count"] += t["message_count"]
    merged["topics_with_message_count"] = list(topics.values())
    end = max(i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"] for i in infos)
    merged["duration"] = {"nanoseconds": end - infos[0]["starting_time"]["nanoseconds_since_epoch"]}
    with open(folder / "metadata.yaml", "w") as f:
        YAML(typ="safe").dump({"rosbag2_bagfile_information": merged}, f)
    return folder
