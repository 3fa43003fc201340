"""`gope replay RUN_DIR`: perception and planning again on a recorded run's frames, beside what the run measured.

The frames (colour, and depth and normals where the run had them) come from the run's `run.mcap`; each recorded
observation event says what the run's perception made of the frame read just before it. With the run's own config
the replay measures the same numbers (the simulated depth network is seeded per call, as in the run); with another
config (`--config`) it shows what the change would have done, frame by frame, without driving the robot again.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from agent.app.record_run import RECORDING_NAME
from agent.app.recording import read_recording
from agent.kernel.config_error import MISSING, ConfigError
from agent.geometry import CameraMount, PoiObservation
from agent.kernel.interfaces import Frame, Intrinsics
from agent.perception.geometric import LEG_CUES
from agent.state_machine import observation_dict, plan_command, with_measured_scale

# Measurements this close count as the same (the log rounds nothing, JSON keeps 17 digits).
SAME_TOLERANCE = 1e-6
COMPARED = ("found", "score", "bearing_deg", "z_depth_m", "normal_yaw_deg", "height_ratio")
REPLAYED_TOPICS = ("/camera/image/compressed", "/camera/camera_info", "/camera/depth", "/camera/normals",
                   "/gope/events", "/sim/true_pose")
PLANNED = ("turn1_deg", "distance_m", "turn2_deg")  # the centring turn is CENTRALIZE's, not the plan's


@dataclass
class FrameReplay:
    index: int
    stamp_s: float
    recorded: dict[str, Any]
    replayed: dict[str, Any]
    changed: list[str] = field(default_factory=list)


@dataclass
class PlanReplay:
    index: int
    stamp_s: float
    observation: int  # the observation the plan was made from (its index in the run's observations)
    line_of_sight: bool  # the run found the normal doubtful and planned along the line of sight first
    recorded: dict[str, Any]
    replayed: dict[str, Any] | None  # None: the replayed observation found or measured nothing to plan from
    error: str | None = None
    changed: list[str] = field(default_factory=list)
    true_pose: tuple[float, float, float] | None = None  # the base's, when the plan was made (simulator runs)

    def as_dict(self) -> dict[str, Any]:
        return {"index": self.index, "stamp_s": self.stamp_s, "observation": self.observation,
                "line_of_sight": self.line_of_sight, "recorded": self.recorded, "replayed": self.replayed,
                "error": self.error, "changed": self.changed,
                "true_pose": list(self.true_pose) if self.true_pose else None}


def _simulated(cfg, world_path: Path, start: dict[str, Any]):
    """A dry-run's perception: the simulated street's sign templates, its depth sources seeded as in the run."""
    from agent.app.assembly import make_depth_estimator, make_normal_estimator
    from agent.app.dry_run import SimSetup
    from mocks.world import load_world

    world = load_world(world_path)
    if world.name != start["world"]:
        raise ConfigError(str(world_path), "name", world.name, f"the run was recorded in the world "
                                                               f"{start['world']!r}: give its file with --world")
    sim = SimSetup.build(cfg, world, board_heights=start.get("board_heights", True))
    sim.perception.depth = make_depth_estimator(cfg, simulated=True, seed=start["seed"])
    sim.perception.normals = make_normal_estimator(cfg, simulated=True, seed=start["seed"])
    return sim.perception, sim.pois


def _on_robot(cfg):
    """A robot run's perception: the config's POIs and depth source, on the recorded frames."""
    from agent.app.assembly import make_perception
    from agent.app.real_run import poi_specs_from_config

    return make_perception(cfg, simulated=False), poi_specs_from_config(cfg)[0]


def _summary(found: bool, score: float | None, observation: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {"found": found, "score": score}
    obs = observation or {}
    out["bearing_deg"] = obs.get("bearing_deg")
    out["z_depth_m"] = obs.get("z_depth_m")
    normal = obs.get("normal")
    out["normal_yaw_deg"] = math.degrees(math.atan2(normal[1], normal[0])) if normal else None
    out["height_ratio"] = obs.get("height_ratio")
    return out


def _differs(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(a - b) > SAME_TOLERANCE
    return a != b


def _command(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: entry[k] for k in PLANNED}


def _replan(events: list[dict[str, Any]], observations: list[tuple[PoiObservation | None, str | None]],
            cfg) -> list[PlanReplay]:
    """Every recorded PLAN again, from the replayed observation it was made from, with the replay's planner. The
    run's choices are kept: where it found the normal doubtful, the replay plans along the line of sight too, and
    where a measuring leg scaled the sign, the replay scales ground-only looks by the size it measured (those
    choices depend on the looks before, which a frame-by-frame replay does not re-decide)."""
    mount = CameraMount.from_config(cfg.camera.mount)
    rows: list[PlanReplay] = []
    seen, line_of_sight, sign_size = -1, False, None
    for e in events:
        if e["event"] == "observation":
            seen, line_of_sight = seen + 1, False
        elif e["event"] == "doubtful_normal":
            line_of_sight = True
        elif e["event"] == "scale_measured":
            sign_size = e["sign_size"]
        elif e["event"] == "plan":
            row = PlanReplay(len(rows), e["t_s"], seen, line_of_sight, _command(e["command"]), None)
            obs, cue = observations[seen] if 0 <= seen < len(observations) else (None, None)
            if obs is not None and sign_size is not None and cue in LEG_CUES:
                obs = with_measured_scale(obs, sign_size)
            if obs is None:
                row.error = "nothing to plan from: the replayed look measured no POI"
            else:
                try:
                    row.replayed = _command(plan_command(obs, cfg.planner, mount,
                                                         along_line_of_sight=line_of_sight).as_dict())
                except ValueError as exc:
                    row.error = f"cannot plan from this view: {exc}"
            row.changed = [k for k in PLANNED if row.replayed is None or _differs(row.recorded[k], row.replayed[k])]
            rows.append(row)
    return rows


@dataclass
class Recorded:
    frames: list[Frame]
    events: list[dict[str, Any]]
    true_poses: list[tuple[float, float, float, float]]  # (stamp s, x, y, yaw): the simulator's, empty on a robot

    def true_pose_at(self, stamp_s: float) -> tuple[float, float, float] | None:
        """The last true base pose recorded at or before `stamp_s`."""
        before = [p[1:] for p in self.true_poses if p[0] <= stamp_s]
        return before[-1] if before else None


def _recorded(path: Path) -> Recorded:
    """The recorded frames in the order they were read, the recorded events and the true poses. A frame's parts
    (image, camera info, depth, normals) are written one after another, so each part belongs to the image before
    it; stamps alone would merge two frames read at the same simulated instant."""
    parts: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    truth: list[tuple[float, float, float, float]] = []
    for topic, ns, msg in read_recording(path, topics=REPLAYED_TOPICS):
        if topic == "/camera/image/compressed":
            parts.append({"stamp_s": ns / 1e9,
                          "color": cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)})
        elif topic == "/camera/camera_info" and parts:
            k = list(msg.k)
            parts[-1]["intrinsics"] = Intrinsics(msg.width, msg.height, k[0], k[4], k[2], k[5])
        elif topic in ("/camera/depth", "/camera/normals") and parts:
            channels = 3 if msg.encoding == "32FC3" else 1
            values = np.frombuffer(bytes(msg.data), "<f4").reshape(msg.height, msg.width, channels)
            parts[-1].update({"normals": values} if channels == 3 else {"depth_m": values[..., 0]})
        elif topic == "/gope/events":
            events.append(json.loads(msg.data)["fields"])  # the run-log record as written
        elif topic == "/sim/true_pose":
            q = msg.pose.orientation
            truth.append((ns / 1e9, msg.pose.position.x, msg.pose.position.y, 2.0 * math.atan2(q.z, q.w)))
    return Recorded([Frame(**p) for p in parts if "intrinsics" in p], events, truth)


def replay(run_dir: Path, *, config_path: Path | None, world_path: Path,
           progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Replay one recorded run (a dry-run, or a robot's `gope run`); the result says, per frame, what was recorded,
    what the replay measured and what changed."""
    from agent.app.robot_config import load_robot_config

    path = Path(run_dir) / RECORDING_NAME
    if not path.is_file():
        raise ConfigError(str(run_dir), "", MISSING, f"no {RECORDING_NAME} here (was the run made with --no-record?)")
    recording = _recorded(path)
    frames, events = recording.frames, recording.events
    start = next((e for e in events if e["event"] == "start"), None)
    if start is None or "config" not in start:
        raise ConfigError(str(path), "/gope/events", MISSING, "no start event with the run's config: not a run "
                                                             "recorded by `gope dry-run` or `gope run`")
    observations = [e for e in events if e["event"] == "observation"]
    cfg = load_robot_config(config_path or start["config"]).with_overrides(depth_source=start["depth"],
                                                                           method=start["method"])
    perception, pois = (_simulated(cfg, world_path, start) if "world" in start else _on_robot(cfg))
    rows: list[FrameReplay] = []
    measured: list[tuple[PoiObservation | None, str | None]] = []
    for i, (frame, recorded) in enumerate(zip(frames, observations)):
        sighting = perception.observe(frame, pois[recorded["poi"]], thorough=recorded.get("thorough", False))
        measured.append((sighting.observation, sighting.scale_cue))
        mine = _summary(sighting.found, sighting.match.score if sighting.match else None,
                        observation_dict(sighting.observation))
        theirs = _summary(recorded["found"], recorded.get("score"), recorded.get("observation"))
        row = FrameReplay(i, frame.stamp_s, theirs, mine, [k for k in COMPARED if _differs(theirs[k], mine[k])])
        rows.append(row)
        if progress is not None:
            progress(_line(row))
    changed = [r for r in rows if r.changed]
    plans = _replan(events, measured, cfg)
    for plan in plans:
        plan.true_pose = recording.true_pose_at(plan.stamp_s)
    if progress is not None:
        for plan in plans:
            progress(_plan_line(plan))
    return {"run_dir": str(run_dir), "config": cfg.source, "recorded_config": start["config"], "frames": len(frames), "observations": len(observations),
            "replayed": len(rows), "identical": len(rows) - len(changed),
            "changed": {k: sum(k in r.changed for r in rows) for k in COMPARED},
            "per_frame": [{"index": r.index, "stamp_s": r.stamp_s, "recorded": r.recorded, "replayed": r.replayed,
                           "changed": r.changed} for r in rows],
            "plans": len(plans), "plans_identical": sum(not p.changed for p in plans),
            "per_plan": [p.as_dict() for p in plans]}


def _fmt(s: dict[str, Any]) -> str:
    if not s["found"]:
        return "not found" + (f" (best {s['score']:.2f})" if s["score"] is not None else "")
    parts = [f"score {s['score']:.2f}"]
    if s["z_depth_m"] is not None:
        parts += [f"bearing {s['bearing_deg']:+.1f}°", f"z {s['z_depth_m']:.2f} m",
                  f"normal {s['normal_yaw_deg']:+.1f}°", f"ratio {s['height_ratio']:.3f}"]
    return ", ".join(parts)


def _line(row: FrameReplay) -> str:
    same = "same" if not row.changed else "changed: " + ", ".join(row.changed)
    return (f"frame {row.index:3d} t {row.stamp_s:7.2f} s  recorded {_fmt(row.recorded)}  |  "
            f"replay {_fmt(row.replayed)}  [{same}]")


def _fmt_command(c: dict[str, Any]) -> str:
    return f"turn {c['turn1_deg']:+.1f}°, drive {c['distance_m']:.2f} m, turn {c['turn2_deg']:+.1f}°"


def _plan_line(plan: PlanReplay) -> str:
    mine = _fmt_command(plan.replayed) if plan.replayed is not None else plan.error
    same = "same" if not plan.changed else "changed: " + ", ".join(plan.changed)
    leg = " (line of sight)" if plan.line_of_sight else ""
    return (f"plan {plan.index:2d} t {plan.stamp_s:7.2f} s{leg}  recorded {_fmt_command(plan.recorded)}  |  "
            f"replay {mine}  [{same}]")
