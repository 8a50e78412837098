"""ROS bags as recordings: bags written with ``rosbags`` from the shipped recording replay to the same commands.

The shipped MCAP's first 0.75 s (45 frames) and robot poses are written as a rosbag2 with
MCAP storage, a rosbag2 with sqlite3 storage, a bare ROS 2 MCAP and a ROS 1 bag
(sensor_msgs/CompressedImage + geometry_msgs/PoseStamped, header stamps = the MCAP's log
times). Replaying each must give exactly the commands of replaying the shipped file.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from go2_safety.config import load_config
from go2_safety.errors import RecordingError
from go2_safety.experiment.replay import ReplayOptions, replay, replay_config
from go2_safety.recording import RecordingReader, open_recording, read_messages
from go2_safety.recording.rosbag import RosBagReader, convert, is_ros_bag, ros_image_to_bgr

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
END = 0.75
TS2 = get_typestore(Stores.ROS2_HUMBLE)
TS1 = get_typestore(Stores.ROS1_NOETIC)


def _frames_and_poses():
    frames, poses = [], []
    for m in read_messages(SHIPPED, ["/camera/image", "/robot/pose"], end=END):
        if m.topic == "/camera/image":
            frames.append((m.log_time_ns, bytes(m.message.data)))
        else:
            p, q = m.message.pose.position, m.message.pose.orientation
            poses.append((m.log_time_ns, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)))
    return frames, poses


def _msgs(ts, ros1: bool):
    T, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    CI, PS = ts.types["sensor_msgs/msg/CompressedImage"], ts.types["geometry_msgs/msg/PoseStamped"]
    Pose, Point, Quat = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Pose", "Point", "Quaternion"))

    def header(ns, frame):
        stamp = T(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return H(seq=0, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp, frame_id=frame)

    frames, poses = _frames_and_poses()
    out = []
    for ns, jpeg in frames:
        out.append((ns, "/camera/image_raw/compressed", CI.__msgtype__,
                    CI(header=header(ns, "overhead"), format="jpeg", data=np.frombuffer(jpeg, np.uint8))))
    for ns, p, q in poses:
        msg = PS(header=header(ns, "arena"), pose=Pose(position=Point(x=p[0], y=p[1], z=p[2]),
                                                       orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])))
        out.append((ns + 1, "/mocap/go2", PS.__msgtype__, msg))  # received just after its frame, as in the MCAP
    return sorted(out, key=lambda r: r[0])


def _write_bag(w, ts, ros1: bool) -> None:
    """The frames and poses of _msgs into an open rosbags writer, one connection per topic."""
    conns = {}
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    for ns, topic, typ, msg in _msgs(ts, ros1=ros1):
        if topic not in conns:
            conns[topic] = w.add_connection(topic, typ, typestore=ts)
        w.write(conns[topic], ns, serialize(msg, typ))


def write_rosbag2(path: Path, storage: str) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        _write_bag(w, TS2, ros1=False)
    return path


def write_rosbag1(path: Path) -> Path:
    from rosbags.rosbag1 import Writer

    with Writer(path) as w:
        _write_bag(w, TS1, ros1=True)
    return path


def _commands(path: Path) -> list[tuple[float, float, float]]:
    return [(m.stamp, m.message["vx"], m.message["vy"]) for m in read_messages(path, "/planner/command")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    cfg = replay_config(load_config(ROOT / "configs" / "sim.yaml"), RecordingReader(SHIPPED), "/camera/image")
    out = tmp_path_factory.mktemp("ref") / "ref.mcap"
    summary = replay(SHIPPED, cfg, out, ReplayOptions(end=END))
    return cfg, summary, _commands(out)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    b2m = write_rosbag2(d / "bag_mcap", "mcap")
    b2s = write_rosbag2(d / "bag_sqlite", "sqlite3")
    bare = d / "bare.mcap"
    shutil.copy(next(b2m.glob("*.mcap")), bare)
    b1 = write_rosbag1(d / "bag1.bag")
    return {"rosbag2-mcap": b2m, "rosbag2-sqlite3": b2s, "bare-ros2-mcap": bare, "ros1": b1}


@pytest.mark.parametrize("kind", ["rosbag2-mcap", "rosbag2-sqlite3", "bare-ros2-mcap", "ros1"])
def test_bag_replays_to_the_same_commands(kind, bags, reference, tmp_path):
    cfg, ref_summary, ref_cmds = reference
    path = bags[kind]
    assert is_ros_bag(path)
    reader = open_recording(path)
    assert isinstance(reader, RosBagReader)
    assert reader.ros_types() == {"/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
                                  "/mocap/go2": "geometry_msgs/msg/PoseStamped"}
    out = tmp_path / "out.mcap"
    summary = replay(path, cfg, out)  # topics picked automatically: one image, one pose topic
    assert summary["frames"] == ref_summary["frames"] == 45
    cmds = _commands(out)
    assert len(cmds) == len(ref_cmds)
    np.testing.assert_allclose(np.array(cmds), np.array(ref_cmds), rtol=0, atol=1e-12)
    assert summary["statuses"] == ref_summary["statuses"]


def test_replay_cli_on_a_bag_and_topic_choice(bags, reference, tmp_path, capsys):
    from go2_safety.cli import main

    cfg, _, _ = reference
    cfg_path = tmp_path / "cfg.yaml"
    import yaml

    cfg_path.write_text(yaml.safe_dump(json.loads(cfg.model_dump_json())), encoding="utf-8")
    assert main(["-q", "replay", str(bags["ros1"]), "--config", str(cfg_path), "--out", str(tmp_path / "o.mcap"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["frames"] == 45
    # two image topics: the error lists them and names the flag
    from rosbags.rosbag2 import Writer

    two = tmp_path / "two"
    CI, H, T = (TS2.types[n] for n in ("sensor_msgs/msg/CompressedImage", "std_msgs/msg/Header",
                                       "builtin_interfaces/msg/Time"))
    with Writer(two, version=9) as w:
        for topic in ("/cam_a/compressed", "/cam_b/compressed"):
            c = w.add_connection(topic, CI.__msgtype__, typestore=TS2)
            msg = CI(header=H(stamp=T(sec=1, nanosec=0), frame_id="c"), format="jpeg", data=np.zeros(4, np.uint8))
            w.write(c, 1_000_000_000, TS2.serialize_cdr(msg, CI.__msgtype__))
    with pytest.raises(RecordingError, match="--camera-topic") as e:
        replay(two, cfg, None)
    assert "/cam_a/compressed" in str(e.value) and "/cam_b/compressed" in str(e.value)
    assert main(["-q", "replay", str(two), "--config", str(cfg_path), "--out", str(tmp_path / "p.mcap")]) == 2


def test_image_encodings_and_pose_types():
    rng = np.random.default_rng(0)
    bgr = (rng.random((8, 10, 3)) * 255).astype(np.uint8)
    Img = TS2.types["sensor_msgs/msg/Image"]
    H, T = TS2.types["std_msgs/msg/Header"], TS2.types["builtin_interfaces/msg/Time"]
    hdr = H(stamp=T(sec=3, nanosec=500_000_000), frame_id="cam")

    def image(enc, arr, step, width=None):
        return Img(header=hdr, height=arr.shape[0], width=width or arr.shape[1], encoding=enc, is_bigendian=0, step=step,
                   data=np.ascontiguousarray(arr).reshape(-1).view(np.uint8))

    np.testing.assert_array_equal(ros_image_to_bgr("t", image("bgr8", bgr, 30)), bgr)
    np.testing.assert_array_equal(ros_image_to_bgr("t", image("rgb8", bgr[..., ::-1], 30)), bgr)
    np.testing.assert_array_equal(ros_image_to_bgr("t", image("mono8", bgr[..., 0], 10)), bgr[..., 0])
    # padded rows (step > width * channels)
    padded = np.zeros((8, 32), np.uint8)
    padded[:, :30] = bgr.reshape(8, 30)
    np.testing.assert_array_equal(ros_image_to_bgr("t", image("bgr8", padded, 32, width=10)), bgr)
    # each Bayer pattern of a flat colour (B, G, R) = (40, 120, 200) demosaics back to it
    value = {"r": 200, "g": 120, "b": 40}
    for pattern in ("rggb", "bggr", "gbrg", "grbg"):
        mosaic = np.empty((8, 10), np.uint8)
        mosaic[0::2, 0::2], mosaic[0::2, 1::2] = value[pattern[0]], value[pattern[1]]
        mosaic[1::2, 0::2], mosaic[1::2, 1::2] = value[pattern[2]], value[pattern[3]]
        out = ros_image_to_bgr("t", image(f"bayer_{pattern}8", mosaic, 10))
        np.testing.assert_allclose(out[2:-2, 2:-2].reshape(-1, 3).mean(axis=0), (40, 120, 200), atol=2, err_msg=pattern)
    m = convert("/cam", "sensor_msgs/msg/Image", image("rgb8", bgr[..., ::-1], 30), 0)
    assert m.schema_name == "foxglove.RawImage" and m.log_time_ns == 3_500_000_000 and m.message.encoding == "bgr8"
    # poses: TFMessage picks the child frame, Odometry its pose, header stamps are kept
    TF, TS_, Tr = (TS2.types[n] for n in ("tf2_msgs/msg/TFMessage", "geometry_msgs/msg/TransformStamped",
                                          "geometry_msgs/msg/Transform"))
    V3, Q = TS2.types["geometry_msgs/msg/Vector3"], TS2.types["geometry_msgs/msg/Quaternion"]

    def tf(child, x):
        return TS_(header=hdr, child_frame_id=child, transform=Tr(translation=V3(x=x, y=2.0, z=0.3),
                                                                   rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0)))
    msg = TF(transforms=[tf("camera", 9.0), tf("go2/base", 1.5)])
    m = convert("/tf", "tf2_msgs/msg/TFMessage", msg, 0, tf_child="go2/base")
    assert m.message.pose.position.x == 1.5 and m.stamp == pytest.approx(3.5)
    assert convert("/tf", "tf2_msgs/msg/TFMessage", msg, 0, tf_child="nobody") is None
    Odom = TS2.types["nav_msgs/msg/Odometry"]
    PwC, Pose, Pt = (TS2.types[n] for n in ("geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Pose",
                                            "geometry_msgs/msg/Point"))
    TwC, Tw = TS2.types["geometry_msgs/msg/TwistWithCovariance"], TS2.types["geometry_msgs/msg/Twist"]
    s = np.sin(0.25)
    od = Odom(header=hdr, child_frame_id="base",
              pose=PwC(pose=Pose(position=Pt(x=0.5, y=0.25, z=0.0), orientation=Q(x=0.0, y=0.0, z=s, w=np.cos(0.25))),
                       covariance=np.zeros(36)),
              twist=TwC(twist=Tw(linear=V3(x=0.0, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)))
    from go2_safety.recording import pose_to_xyyaw

    m = convert("/odom", "nav_msgs/msg/Odometry", od, 0)
    assert pose_to_xyyaw(m.message) == pytest.approx((0.5, 0.25, 0.5))


def test_export_ros2_roundtrip(reference, tmp_path):
    # an annotated replay output (camera, pose, occupancy, h, commands) -> rosbag2 -> read back
    from rosbags.highlevel import AnyReader

    from go2_safety.recording import grid_to_array
    from go2_safety.recording.ros2_export import export_ros2

    cfg, _, ref_cmds = reference
    annotated = tmp_path / "ann.mcap"
    replay(SHIPPED, cfg, annotated, ReplayOptions(end=0.25))
    out = tmp_path / "bag"
    counts = export_ros2(annotated, out)
    assert (out / "metadata.yaml").is_file() and len(list(out.glob("*.mcap"))) == 1
    assert counts["/camera/image/compressed"] == counts["/planner/command"] == 15
    h_src = [grid_to_array(m.message) for m in read_messages(annotated, "/safety/h")]
    occ_src = [grid_to_array(m.message) for m in read_messages(annotated, "/perception/occupancy")]
    jpeg_src = [bytes(m.message.data) for m in read_messages(annotated, "/camera/image")]
    got: dict[str, list] = {}
    with AnyReader([out], default_typestore=TS2) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types == {"/camera/image/compressed": "sensor_msgs/msg/CompressedImage", "/robot/pose": "geometry_msgs/msg/PoseStamped",
                         "/safety/h": "sensor_msgs/msg/Image", "/safety/h_grid": "nav_msgs/msg/OccupancyGrid",
                         "/perception/occupancy": "nav_msgs/msg/OccupancyGrid", "/planner/command": "geometry_msgs/msg/TwistStamped"}
        for c, ns, raw in r.messages():
            got.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    assert [bytes(m.data) for m in got["/camera/image/compressed"]] == jpeg_src
    cmds = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.twist.linear.x, m.twist.linear.y)
            for m in got["/planner/command"]]
    np.testing.assert_allclose(np.array(cmds), np.array(ref_cmds[:15]), atol=1e-9)
    # h: float32 image, row 0 = largest y, exactly the grid's values
    img = got["/safety/h"][0]
    assert img.encoding == "32FC1"
    h_back = np.frombuffer(bytes(img.data), np.float32).reshape(img.height, img.width)
    np.testing.assert_array_equal(h_back, h_src[0][0].astype(np.float32))
    # occupancy: nav_msgs rows start at the origin (smallest y), 100 = occupied
    og = got["/perception/occupancy"][0]
    occ = np.asarray(og.data, np.int8).reshape(og.info.height, og.info.width)
    np.testing.assert_array_equal(occ[::-1] == 100, occ_src[0][0] > 0)
    assert (og.info.origin.position.x, og.info.origin.position.y) == pytest.approx(occ_src[0][1])
    assert og.info.resolution == pytest.approx(occ_src[0][2])
    # the bag's .mcap carries ROS 2 message definitions that an independent ROS 2 MCAP decoder reads
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(next(out.glob("*.mcap")), "rb") as f:
        poses = [d for _, ch, _, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/robot/pose"])]
    assert len(poses) == counts["/robot/pose"] and poses[0].header.frame_id == "arena"
