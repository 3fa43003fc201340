"""A dry-run's run.mcap, read back with the mcap reader and the ROS 2 decoder, and replayed by `gope replay`."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from agent.app.dry_run import dry_run
from agent.app.recording import read_recording
from agent.app.replay import replay
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD

START = (47.6, 2.5, 95.0)  # a short episode facing Lotte Tour


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    result = dry_run(config_path=DEFAULT_ROBOT_CONFIG, world_path=DEFAULT_WORLD, poi="Lotte Tour", start=START,
                     depth=None, method=None, seed=3, out_dir=out, echo=None)
    run_dir = Path(result.run_dir)
    by_topic = defaultdict(list)
    for topic, ns, msg in read_recording(run_dir / "run.mcap"):
        by_topic[topic].append((ns, msg))
    return result, run_dir, by_topic


def test_every_topic_is_recorded_with_sensible_counts(run):
    result, run_dir, by_topic = run
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    observations = sum(e["event"] == "observation" for e in events)
    plans = sum(e["event"] == "plan" for e in events)
    assert result.outcome == "done", result.reason
    for topic in ("/camera/image/compressed", "/camera/camera_info", "/camera/depth"):
        assert len(by_topic[topic]) == observations, topic  # one frame per perception step
    assert "/camera/normals" not in by_topic  # the run's normals are fitted to depth: the simulator's are not read
    assert len(by_topic["/camera/annotations"]) == observations == len(by_topic["/gope/detections"])
    assert len(by_topic["/gope/events"]) == len(events) and len(by_topic["/rosout"]) >= len(events)
    assert len(by_topic["/gope/plan"]) == plans == len(by_topic["/gope/viewpoint"]) >= 1
    cycles = sum(e["cycles"] for e in result.executions)
    # odometry decimated to 25 Hz from the executor's 50 Hz, plus a message at each start and stop
    assert cycles / 2 <= len(by_topic["/odom"]) < cycles and len(by_topic["/tf"]) == len(by_topic["/odom"])
    assert len(by_topic["/sim/true_pose"]) == len(by_topic["/odom"])  # the simulator's truth beside odometry
    assert len(by_topic["/cmd_vel"]) >= cycles and len(by_topic["/tf_static"]) == 1


def test_timestamps_are_the_runs_clock_and_monotonic_per_topic(run):
    result, run_dir, by_topic = run
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    for topic, entries in by_topic.items():
        times = [ns for ns, _ in entries]
        assert times == sorted(times), topic
    recorded = [json.loads(m.data)["fields"]["t_s"] for _, m in by_topic["/gope/events"]]
    assert recorded == [e["t_s"] for e in events]
    odom_ns, odom = by_topic["/odom"][-1]
    assert odom.header.stamp.sec + odom.header.stamp.nanosec * 1e-9 == pytest.approx(odom_ns * 1e-9, abs=1e-9)
    final = odom.pose.pose.position
    assert (final.x, final.y) == pytest.approx(tuple(result.odometry_pose[:2]), abs=0.02)


def test_frames_decode_as_images_of_the_cameras_size(run):
    _, _, by_topic = run
    cfg = yaml.safe_load(DEFAULT_ROBOT_CONFIG.read_text())["camera"]
    for (_, image), (_, info), (_, depth) in zip(by_topic["/camera/image/compressed"],
                                                 by_topic["/camera/camera_info"], by_topic["/camera/depth"]):
        decoded = cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == (cfg["height"], cfg["width"], 3)
        assert (info.width, info.height) == (cfg["width"], cfg["height"])
        assert (depth.encoding, depth.width, depth.height) == ("32FC1", cfg["width"], cfg["height"])


def test_replay_with_the_runs_config_reproduces_every_observation(run):
    _, run_dir, _ = run
    result = replay(run_dir, config_path=None, world_path=DEFAULT_WORLD)
    assert result["replayed"] == result["observations"] == result["frames"] > 0
    assert result["identical"] == result["replayed"], [r for r in result["per_frame"] if r["changed"]]
    assert any(r["recorded"]["found"] for r in result["per_frame"])
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    assert result["plans"] == sum(e["event"] == "plan" for e in events) >= 1
    assert result["plans_identical"] == result["plans"], [p for p in result["per_plan"] if p["changed"]]


def test_replay_with_another_planner_re_plans_from_the_same_observations(run, tmp_path):
    _, run_dir, _ = run
    data = yaml.safe_load(DEFAULT_ROBOT_CONFIG.read_text())
    data.setdefault("planner", {})["optimal_ratio"] = 0.14  # a larger sign in the final view: a nearer viewpoint
    changed = tmp_path / "nearer.yaml"
    changed.write_text(yaml.safe_dump(data))
    result = replay(run_dir, config_path=changed, world_path=DEFAULT_WORLD)
    assert result["identical"] == result["replayed"]  # perception is untouched by the planner
    assert result["plans"] >= 1 and result["plans_identical"] == 0
    for plan in result["per_plan"]:
        assert plan["replayed"]["distance_m"] != pytest.approx(plan["recorded"]["distance_m"], abs=0.05)


def test_replay_with_another_config_says_what_changed(run, tmp_path):
    _, run_dir, _ = run
    data = yaml.safe_load(DEFAULT_ROBOT_CONFIG.read_text())
    data["camera"]["mount"]["z_m"] = 1.0
    data["perception"] = {"min_text_height_px": 40}  # far signs are no longer read at all
    changed = tmp_path / "changed.yaml"
    changed.write_text(yaml.safe_dump(data))
    done = subprocess.run([sys.executable, "-m", "agent.app.cli", "replay", str(run_dir), "--config", str(changed),
                           "--json"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["identical"] < result["replayed"] and result["changed"]["found"] > 0


def test_replay_of_a_folder_without_a_recording_is_one_clear_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "agent.app.cli", "replay", str(tmp_path)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == f"gope: error: {tmp_path}: no run.mcap here (was the run made with --no-record?)"
