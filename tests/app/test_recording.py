"""The run recorder: a synthetic run read back with the mcap reader and the ROS 2 decoder, the camera mount's
rotation, a full queue, the size cap, a failing message, and files cut short by a killed process or by hand."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
import threading
import time
import types
from collections import Counter, defaultdict

import cv2
import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from agent.app import recording
from agent.app.recording import RecordingError, RunRecorder, read_recording

H, W = 48, 64
FX, FY, CX, CY = 55.0, 56.0, 31.5, 23.5
FRAMES = 20
ODOM_SAMPLES = 100
ODOM_PERIOD_S = 0.02
FRAME_PERIOD_S = 0.1
T0 = 1000.0  # a run clock well away from zero, so seconds and nanoseconds both matter


def _frame(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _blocks(rng: np.random.Generator) -> np.ndarray:
    """Flat 16x16 blocks, the tiles JPEG subsamples colour over, so the decoded frame stays close to the input."""
    return np.repeat(np.repeat(rng.integers(0, 256, (H // 16, W // 16, 3), dtype=np.uint8), 16, axis=0), 16, axis=1)


def _depth(rng: np.random.Generator) -> np.ndarray:
    depth = rng.uniform(0.3, 8.0, (H, W)).astype(np.float32)
    depth[0, 0], depth[0, 1], depth[0, 2], depth[0, 3] = np.nan, np.inf, -np.inf, 0.0  # REP 118 special values
    return depth


def _ns(stamp_s: float) -> int:
    return round(stamp_s * 1e9)


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _rotate(q, v) -> np.ndarray:
    """v rotated by the unit quaternion q (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    matrix = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return matrix @ np.asarray(v, dtype=float)


def _record_run(path) -> dict:
    """A synthetic run; returns what went in, for the checks."""
    rng = np.random.default_rng(7)
    sent = {"frames": [], "depths": [], "odometry": []}
    with RunRecorder(path, queue_size=4096) as rec:
        rec.static_camera_mount(T0, 0.12, -0.01, 0.25, 0.0)
        for i in range(FRAMES):
            t = T0 + i * FRAME_PERIOD_S
            frame, depth = _blocks(rng), _depth(rng)
            rec.camera(t, frame, FX, FY, CX, CY)
            rec.depth(t, depth)
            boxes = [[(5, 5), (20, 5), (20, 12), (5, 12)], [(30, 20), (50, 20), (50, 30), (30, 30)]]
            rec.detections(t, boxes, ["EXIT", "B12"], 1 if i % 2 else None)
            sent["frames"].append((t, frame))
            sent["depths"].append((t, depth))
        for i in range(ODOM_SAMPLES):
            t = T0 + i * ODOM_PERIOD_S
            x, y, yaw, v, w = 0.01 * i, 0.002 * i, -3.0 + 0.06 * i, 0.2, 0.3
            rec.odometry(t, x, y, yaw, v, w)
            rec.cmd_vel(t, v, w)
            rec.true_pose(t, x + 1.0, y - 1.0, yaw)
            sent["odometry"].append((t, x, y, yaw, v, w))
        rec.path(T0 + 0.5, [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2), (1.0, 2.0, math.pi / 2)])
        rec.viewpoint(T0 + 0.5, 1.0, 2.0, math.pi / 2)
        for i, kind in enumerate(["start", "sign_read", "done"]):
            rec.event(T0 + i, kind, f"{kind} happened", {"step": i, "score": np.float32(0.5), "where": np.zeros(2)})
    sent["dropped"], sent["bytes_written"] = rec.dropped, rec.bytes_written
    return sent


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("recording") / "run.mcap"
    sent = _record_run(path)
    with open(path, "rb") as stream:  # the seeking reader: it needs the summary and footer close() writes
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        messages = [(channel.topic, message.log_time, schema.name, decoded)
                    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False)]
    by_topic = defaultdict(list)
    for topic, log_time, _schema, decoded in messages:
        by_topic[topic].append((log_time, decoded))
    return types.SimpleNamespace(path=path, sent=sent, summary=summary, messages=messages, by_topic=by_topic)


EXPECTED = {
    "/camera/image/compressed": ("sensor_msgs/msg/CompressedImage", FRAMES),
    "/camera/camera_info": ("sensor_msgs/msg/CameraInfo", FRAMES),
    "/camera/depth": ("sensor_msgs/msg/Image", FRAMES),
    "/camera/annotations": ("visualization_msgs/msg/ImageMarker", FRAMES),
    "/gope/detections": ("std_msgs/msg/String", FRAMES),
    "/odom": ("nav_msgs/msg/Odometry", ODOM_SAMPLES),
    "/tf": ("tf2_msgs/msg/TFMessage", ODOM_SAMPLES),
    "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    "/cmd_vel": ("geometry_msgs/msg/Twist", ODOM_SAMPLES),
    "/sim/true_pose": ("geometry_msgs/msg/PoseStamped", ODOM_SAMPLES),
    "/gope/plan": ("nav_msgs/msg/Path", 1),
    "/gope/viewpoint": ("geometry_msgs/msg/PoseStamped", 1),
    "/gope/events": ("std_msgs/msg/String", 3),
    "/rosout": ("rcl_interfaces/msg/Log", 3),
}


def test_every_topic_is_there_with_its_type_and_count(run):
    assert run.sent["dropped"] == 0
    assert run.sent["bytes_written"] == os.path.getsize(run.path)
    counts = Counter(topic for topic, *_ in run.messages)
    assert counts == {topic: count for topic, (_type, count) in EXPECTED.items()}
    types_by_topic = {topic: schema for topic, _t, schema, _m in run.messages}
    assert types_by_topic == {topic: type_name for topic, (type_name, _c) in EXPECTED.items()}
    # The summary agrees: Foxglove and rosbag2 take topics and counts from it.
    channel_topics = {channel.id: channel.topic for channel in run.summary.channels.values()}
    summary_counts = {channel_topics[cid]: n for cid, n in run.summary.statistics.channel_message_counts.items()}
    assert summary_counts == counts
    assert all(channel.message_encoding == "cdr" for channel in run.summary.channels.values())
    assert all(schema.encoding == "ros2msg" for schema in run.summary.schemas.values())


def test_log_times_are_the_given_stamps_and_rise_per_topic(run):
    frame_ns = [_ns(t) for t, _ in run.sent["frames"]]
    odom_ns = [_ns(t) for t, *_ in run.sent["odometry"]]
    for topic in ("/camera/image/compressed", "/camera/camera_info", "/camera/depth", "/camera/annotations"):
        assert [log_time for log_time, _ in run.by_topic[topic]] == frame_ns
        assert [_stamp_ns(m.header) for _, m in run.by_topic[topic]] == frame_ns
    for topic in ("/odom", "/cmd_vel", "/sim/true_pose", "/tf"):
        assert [log_time for log_time, _ in run.by_topic[topic]] == odom_ns
    assert [_stamp_ns(m.header) for _, m in run.by_topic["/odom"]] == odom_ns
    for entries in run.by_topic.values():
        times = [log_time for log_time, _ in entries]
        assert times == sorted(times)


def test_images_decode_to_the_frame_size_with_their_intrinsics(run):
    for (_, image), (_, info), (_, sent) in zip(run.by_topic["/camera/image/compressed"],
                                                run.by_topic["/camera/camera_info"], run.sent["frames"]):
        assert image.format == "png" and image.header.frame_id == "camera_optical"
        decoded = cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == (H, W, 3)
        assert np.array_equal(decoded, sent)  # lossless: a replay sees the run's own pixels
        assert (info.height, info.width, info.distortion_model) == (H, W, "plumb_bob")
        assert info.header.frame_id == "camera_optical"
        assert list(info.d) == [0.0] * 5
        assert list(info.k) == [FX, 0, CX, 0, FY, CY, 0, 0, 1]
        assert list(info.r) == [1, 0, 0, 0, 1, 0, 0, 0, 1]
        assert list(info.p) == [FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1, 0]


def test_depth_round_trips_bit_for_bit(run):
    for (_, image), (_, sent) in zip(run.by_topic["/camera/depth"], run.sent["depths"]):
        assert (image.encoding, image.height, image.width, image.step, image.is_bigendian) == ("32FC1", H, W, W * 4, 0)
        back = np.frombuffer(bytes(image.data), dtype="<f4").reshape(H, W)
        assert np.array_equal(back.view(np.uint32), sent.view(np.uint32))  # NaN and infinities included


def test_odometry_and_tf_carry_the_pose_and_yaw(run):
    for (_, odom), (_, tf), (_, x, y, yaw, v, w) in zip(run.by_topic["/odom"], run.by_topic["/tf"],
                                                         run.sent["odometry"]):
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
        position, q = odom.pose.pose.position, odom.pose.pose.orientation
        assert (position.x, position.y, position.z) == pytest.approx((x, y, 0.0))
        assert math.hypot(q.x, q.y, q.z, q.w) == pytest.approx(1.0)
        assert math.remainder(2 * math.atan2(q.z, q.w) - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert _rotate(q, (1, 0, 0)) == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0))
        assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == pytest.approx((v, w))
        [transform] = tf.transforms
        assert (transform.header.frame_id, transform.child_frame_id) == ("odom", "base_link")
        assert transform.transform.translation.x == pytest.approx(x)
        assert transform.transform.rotation.z == pytest.approx(q.z)
    for (_, twist), (_, *_pose, v, w) in zip(run.by_topic["/cmd_vel"], run.sent["odometry"]):
        assert (twist.linear.x, twist.angular.z) == pytest.approx((v, w))
    _, truth = run.by_topic["/sim/true_pose"][0]
    assert truth.header.frame_id == "map" and truth.pose.position.x == pytest.approx(1.0)


def test_plan_viewpoint_events_and_detections(run):
    [(_, plan)] = run.by_topic["/gope/plan"]
    assert plan.header.frame_id == "odom"
    assert [(p.pose.position.x, p.pose.position.y) for p in plan.poses] == [(0, 0), (1, 0), (1, 2)]
    turn = plan.poses[1].pose.orientation
    assert 2 * math.atan2(turn.z, turn.w) == pytest.approx(math.pi / 2)
    [(_, viewpoint)] = run.by_topic["/gope/viewpoint"]
    assert (viewpoint.header.frame_id, viewpoint.pose.position.y) == ("odom", 2.0)

    events = [json.loads(m.data) for _, m in run.by_topic["/gope/events"]]
    assert [e["kind"] for e in events] == ["start", "sign_read", "done"]
    assert events[1] == {"stamp": T0 + 1, "kind": "sign_read", "message": "sign_read happened",
                         "fields": {"step": 1, "score": 0.5, "where": [0.0, 0.0]}}
    logs = [m for _, m in run.by_topic["/rosout"]]
    assert [(log.level, log.name, log.msg) for log in logs] == [
        (20, "gope", "start happened"), (20, "gope", "sign_read happened"), (20, "gope", "done happened")]

    green = (0.0, 1.0, 0.0, 1.0)
    for index, ((_, marker), (_, summary)) in enumerate(zip(run.by_topic["/camera/annotations"],
                                                            run.by_topic["/gope/detections"])):
        assert (marker.type, marker.header.frame_id, len(marker.points), len(marker.outline_colors)) == (
            2, "camera_optical", 16, 8)  # 2 boxes, 4 segments each, one colour per segment
        colors = [(c.r, c.g, c.b, c.a) for c in marker.outline_colors]
        matched = 1 if index % 2 else None
        assert [color == green for color in colors] == [False] * 4 + [matched == 1] * 4
        assert [(p.x, p.y) for p in marker.points[:2]] == [(5, 5), (20, 5)]
        assert json.loads(summary.data) == {"boxes": [[[5, 5], [20, 5], [20, 12], [5, 12]],
                                                      [[30, 20], [50, 20], [50, 30], [30, 30]]],
                                            "labels": ["EXIT", "B12"], "matched": matched}


@pytest.mark.parametrize("mount_yaw", [0.0, 0.4, -1.2])
def test_the_camera_mount_looks_along_the_base_x_axis_turned_by_its_yaw(tmp_path, mount_yaw):
    path = tmp_path / "mount.mcap"
    with RunRecorder(path) as rec:
        rec.static_camera_mount(0.0, 0.1, 0.0, 0.3, mount_yaw)
    [(topic, _, tf)] = list(read_recording(path))
    [transform] = tf.transforms
    assert (topic, transform.header.frame_id, transform.child_frame_id) == ("/tf_static", "base_link", "camera_optical")
    q = transform.transform.rotation
    c, s = math.cos(mount_yaw), math.sin(mount_yaw)
    assert _rotate(q, (0, 0, 1)) == pytest.approx((c, s, 0.0), abs=1e-12)  # optical z: forward
    assert _rotate(q, (1, 0, 0)) == pytest.approx((s, -c, 0.0), abs=1e-12)  # optical x: right
    assert _rotate(q, (0, 1, 0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)  # optical y: down


def test_a_full_queue_drops_and_never_blocks(tmp_path, monkeypatch):
    entered, release = threading.Event(), threading.Event()

    def stuck_imencode(ext, image):  # the writer stalls in its first image, as on a slow disk
        entered.set()
        release.wait(10.0)
        return cv2.imencode(ext, image)

    monkeypatch.setattr(recording, "cv2", types.SimpleNamespace(imencode=stuck_imencode))
    path = tmp_path / "full.mcap"
    rec = RunRecorder(path, queue_size=4)
    try:
        rec.camera(0.0, np.zeros((H, W, 3), np.uint8), FX, FY, CX, CY)
        assert entered.wait(10.0)
        start = time.perf_counter()
        for i in range(50):
            rec.cmd_vel(0.02 * (i + 1), 0.1, 0.0)
        elapsed = time.perf_counter() - start
    finally:
        release.set()
        rec.close()
    assert elapsed < 0.5  # 50 calls against a stalled writer; a blocking put would not return at all
    assert rec.dropped == 46
    counts = Counter(topic for topic, _, _ in read_recording(path))
    assert counts == {"/cmd_vel": 4, "/camera/image/compressed": 1, "/camera/camera_info": 1}
    rec.close()  # a second close is fine ...
    rec.cmd_vel(9.0, 0.0, 0.0)  # ... and a call after it is counted, not written
    assert rec.dropped == 47


def test_the_size_cap_stops_camera_frames_and_keeps_the_small_topics(tmp_path):
    rng = np.random.default_rng(3)
    path, cap, steps = tmp_path / "capped.mcap", 60_000, 40
    with RunRecorder(path, max_bytes=cap, chunk_size=8192, queue_size=1000) as rec:
        for i in range(steps):
            t = 0.05 * i
            rec.camera(t, _frame(rng), FX, FY, CX, CY)
            rec.depth(t, _depth(rng))
            rec.odometry(t, 0.01 * i, 0.0, 0.0, 0.2, 0.0)
            rec.cmd_vel(t, 0.2, 0.0)
    assert rec.capped and rec.dropped == 0
    messages = list(read_recording(path))
    counts = Counter(topic for topic, _, _ in messages)
    assert counts["/odom"] == counts["/tf"] == counts["/cmd_vel"] == steps
    assert 0 < counts["/camera/depth"] <= counts["/camera/image/compressed"] < steps
    [(warned_at, warning)] = [(ns, m) for topic, ns, m in messages if topic == "/rosout"]
    assert warning.level == 30 and warning.name == "gope" and str(cap) in warning.msg
    assert max(ns for topic, ns, _ in messages if topic.startswith("/camera/")) <= warned_at
    assert rec.bytes_written == os.path.getsize(path) < cap + 16_000  # past the cap: small topics and the summary


def test_a_message_that_fails_is_reported_at_close_and_the_rest_is_recorded(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "cv2", types.SimpleNamespace(imencode=lambda ext, image: (False, None)))
    path = tmp_path / "failed.mcap"
    rec = RunRecorder(path)
    rec.cmd_vel(0.0, 0.1, 0.0)
    rec.camera(0.1, np.zeros((H, W, 3), np.uint8), FX, FY, CX, CY)  # the encoder refuses it in the writer thread
    rec.cmd_vel(0.2, 0.2, 0.0)
    with pytest.raises(RecordingError, match="1 message"):
        rec.close()
    assert [(topic, ns) for topic, ns, _ in read_recording(path)] == [("/cmd_vel", 0), ("/cmd_vel", 200_000_000)]


CHILD = textwrap.dedent("""
    import os, signal, sys, time
    import numpy as np
    from agent.app.recording import RunRecorder

    path, chunk = sys.argv[1], int(sys.argv[2])
    rng = np.random.default_rng(5)
    rec = RunRecorder(path, chunk_size=chunk, queue_size=10_000)
    for i in range(2000):
        rec.cmd_vel(i * 0.02, 0.1, 0.0)
        rec.camera(i * 0.02, rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), 50.0, 50.0, 32.0, 24.0)
        if rec.bytes_written > 4 * chunk:
            time.sleep(0.5)  # let the writer finish what it holds, so the kill lands between records
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(0.002)
    os._exit(3)  # never got four chunks onto the disk
""")


class _Pipe:
    """A file seen as a stream: `make_reader` then picks the reader that needs no summary or footer."""

    def __init__(self, stream):
        self.read = stream.read

    def seekable(self) -> bool:
        return False


def test_a_killed_recorder_leaves_its_completed_chunks_readable(tmp_path):
    path, chunk = tmp_path / "killed.mcap", 16_384
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), str(chunk)], timeout=120, capture_output=True)
    assert done.returncode == -9, done.stderr.decode()
    assert os.path.getsize(path) > 4 * chunk

    # The mcap API alone: a non-seekable stream gets the streaming reader, which reads chunk after chunk and ends
    # in EndOfFile where the killed writer stopped. (On the plain file, make_reader picks the seeking reader, which
    # reads the footer first and fails.)
    streamed = []
    with open(path, "rb") as stream:
        reader = make_reader(_Pipe(stream), decoder_factories=[DecoderFactory()])
        with pytest.raises(EndOfFile):
            for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                streamed.append((channel.topic, message.log_time, decoded))

    assert [(topic, ns) for topic, ns, _ in read_recording(path)] == [(topic, ns) for topic, ns, _ in streamed]
    commands = [ns for topic, ns, _ in streamed if topic == "/cmd_vel"]
    assert len(commands) >= 8  # four 16 kB chunks of ~4 kB frames
    assert commands == [_ns(i * 0.02) for i in range(len(commands))]  # the run from its start, nothing missing
    for topic, _, image in streamed:
        if topic == "/camera/image/compressed":
            assert cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8), cv2.IMREAD_COLOR).shape == (48, 64, 3)


def test_a_file_cut_anywhere_reads_as_a_prefix_of_the_run(tmp_path):
    rng = np.random.default_rng(11)
    path = tmp_path / "whole.mcap"
    with RunRecorder(path, chunk_size=8192) as rec:
        for i in range(30):
            rec.camera(0.1 * i, _frame(rng), FX, FY, CX, CY)
            rec.cmd_vel(0.1 * i, 0.1, 0.0)
    whole = [(topic, ns) for topic, ns, _ in read_recording(path)]
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    lengths = []
    for size in (0, 5, 8, 100, len(data) // 3, len(data) // 2 + 7, 2 * len(data) // 3, len(data) - 3, len(data)):
        cut.write_bytes(data[:size])
        got = [(topic, ns) for topic, ns, _ in read_recording(cut)]
        assert got == whole[:len(got)]
        lengths.append(len(got))
    assert lengths == sorted(lengths) and lengths[0] == 0 and lengths[-1] == len(whole) == 90
    assert 0 < lengths[4] < lengths[6] < len(whole)


def test_jpeg_is_there_for_small_files_and_normals_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    normals = rng.standard_normal((H, W, 3)).astype(np.float32)
    path = tmp_path / "jpeg.mcap"
    with RunRecorder(path, image_format="jpeg") as rec:
        rec.camera(1.0, rng.integers(0, 255, (H, W, 3), dtype=np.uint8), FX, FY, CX, CY)
        rec.normals(1.0, normals)
    messages = {topic: msg for topic, _, msg in read_recording(path)}
    assert messages["/camera/image/compressed"].format == "jpeg"
    img = messages["/camera/normals"]
    assert (img.encoding, img.height, img.width, img.step) == ("32FC3", H, W, W * 12)
    assert np.array_equal(np.frombuffer(bytes(img.data), "<f4").reshape(H, W, 3), normals)
    with pytest.raises(ValueError, match="image_format"):
        RunRecorder(tmp_path / "x.mcap", image_format="bmp")
