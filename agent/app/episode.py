"""The result of one episode (a start/POI pair on simulated or emulated hardware), typed in one place.

Built by the dry-run (`agent.app.dry_run.run_episode`), read by the CLI, the benchmark and the tests, and written as
JSON once (`as_dict`): `report.json`, `result.json` and `--json` output all carry these keys.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

Pose = dict[str, float]  # {"x": m, "y": m, "yaw_deg": degrees}


def pose_dict(pose: tuple[float, float, float]) -> Pose:
    return {"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": math.degrees(float(pose[2]))}


@dataclass
class EpisodeResult:
    outcome: str  # done | failed | error (the benchmark's record of a crashed episode)
    reason: str
    poi: str | None
    seed: int
    depth: str
    method: str
    states: list[str] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)  # PathCommand.as_dict() of each plan driven
    start_pose: Pose | None = None
    final_pose: Pose | None = None  # the base's true pose at the end
    final_camera_pose: Pose | None = None
    odometry_pose: list[float] | None = None
    optimal_viewpoint: Pose | None = None  # the camera pose the POI is best seen from (world truth)
    position_error_m: float | None = None  # final camera to the optimal viewpoint
    heading_error_deg: float | None = None
    # the agent's own estimate of the same, from its final look (what a robot without ground truth knows)
    estimated_error_m: float | None = None
    estimated_heading_error_deg: float | None = None
    poi_matched: bool = False
    final_score: float | None = None
    relocalised_pose: Pose | None = None
    relocalisation_error_m: float | None = None
    executions: list[dict[str, Any]] = field(default_factory=list)  # ExecutionReport.as_dict() of each command
    wall_time_s: float | None = None
    base: str | None = None
    executor_loop: dict[str, Any] | None = None
    perception_ms: list[float] = field(default_factory=list)
    collision: dict[str, Any] | None = None  # where the true path first ran into an obstacle
    measuring_legs: int = 0  # drives toward the sign to measure a ground-only scale (PLAN's measuring leg)
    fault: dict[str, Any] | None = None  # the injected fault's report (`--fault`)
    run_dir: str | None = None
    recording: dict[str, Any] | None = None  # run.mcap: bytes, messages dropped, size cap reached

    @classmethod
    def crashed(cls, exc: Exception, *, poi: str, seed: int, depth: str, method: str,
                start: tuple[float, float, float]) -> "EpisodeResult":
        """A benchmark pair whose episode raised: its result, so one crash does not end the benchmark."""
        return cls("error", f"{type(exc).__name__}: {exc}", poi, seed, depth, method, start_pose=pose_dict(start))

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data; the fault, run folder and recording only where there is one."""
        out = dataclasses.asdict(self)
        for key in ("fault", "run_dir", "recording"):
            if out[key] is None:
                del out[key]
        return out
