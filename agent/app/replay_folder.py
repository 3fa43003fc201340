"""`gope replay FOLDER`: every recorded run in a folder replayed, summed up per POI as the benchmark sums it up.

Each run folder holds `run.mcap` and `result.json`. The recorded figures are the runs' own results; the replayed
ones say what the replay's perception and planner would have made of the same frames:
- template accuracy from the replayed final look (the benchmark's "template" metric is the final look's score);
- the distance accuracies from where the run's last plan, re-planned, would have ended: the replayed command
  driven from the true pose the plan was made at, with the run's own execution error (the recorded end pose
  against the recorded command's ideal end) carried over. That is a prediction, exact for the run's own config,
  and good for a change that does not alter what the robot saw before its last plan; only runs with the
  simulator's truth (dry-runs) have distance figures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable

from agent.app.eval import bench_report
from agent.app.record_run import RECORDING_NAME
from agent.app.replay import replay
from agent.geometry import PathCommand, apply_path
from agent.kernel.config_error import MISSING, ConfigError
from agent.kernel.poses import compose, relative, wrap_angle
from mocks.mock_camera import camera_world_pose


def run_folders(folder: Path) -> list[Path]:
    """The run folders directly inside `folder` (those holding a recording), in name order."""
    return sorted(d for d in Path(folder).iterdir() if (d / RECORDING_NAME).is_file())


def _ideal_end(pose: tuple[float, float, float], command: dict[str, float]) -> tuple[float, float, float]:
    cmd = PathCommand(center_turn=0.0, turn1=math.radians(command["turn1_deg"]), distance=command["distance_m"],
                      turn2=math.radians(command["turn2_deg"]), method="replayed")
    return apply_path(pose, cmd)


def _pose(d: dict[str, float]) -> tuple[float, float, float]:
    return d["x"], d["y"], math.radians(d["yaw_deg"])


def replayed_result(result: dict[str, Any], replayed: dict[str, Any], mount) -> dict[str, Any]:
    """The run's result as the replay would have had it (see the module's docstring)."""
    out = dict(result)
    last_frame = replayed["per_frame"][-1]["replayed"] if replayed["per_frame"] else None
    out["final_score"] = last_frame["score"] if last_frame else None
    plans = replayed["per_plan"]
    if result.get("optimal_viewpoint") is None or not plans:
        return out  # no truth to measure against, or no plan to change: the run's own end pose
    last = plans[-1]
    out["position_error_m"] = out["heading_error_deg"] = None
    if last["replayed"] is None or last["true_pose"] is None:
        return out  # nothing to drive: not at the viewpoint
    at_plan = tuple(last["true_pose"])
    carried = relative(_ideal_end(at_plan, last["recorded"]), _pose(result["final_pose"]))
    bx, by, byaw = compose(_ideal_end(at_plan, last["replayed"]), carried)
    cam_x, cam_y, _, cam_yaw = camera_world_pose(bx, by, byaw, mount)
    ox, oy, oyaw = _pose(result["optimal_viewpoint"])
    out["position_error_m"] = math.hypot(cam_x - ox, cam_y - oy)
    out["heading_error_deg"] = abs(math.degrees(wrap_angle(cam_yaw - oyaw)))
    return out


def replay_folder(folder: Path, *, config_path: Path | None, world_path: Path,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Replay every run in `folder`; per-POI figures recorded and replayed, and how many looks and plans agree."""
    from agent.app.robot_config import load_robot_config

    runs = run_folders(folder)
    if not runs:
        raise ConfigError(str(folder), "", MISSING, f"no {RECORDING_NAME} here nor in any folder inside")
    recorded, replayed, skipped = [], [], []
    looks = looks_same = plans = plans_same = 0
    for i, run_dir in enumerate(runs):
        result_path = run_dir / "result.json"
        if not result_path.is_file():
            skipped.append({"run_dir": str(run_dir), "why": "no result.json (the run was killed?)"})
            continue
        result = json.loads(result_path.read_text())
        one = replay(run_dir, config_path=config_path, world_path=world_path)
        mount = load_robot_config(one["recorded_config"]).camera.mount  # where the camera really was
        recorded.append(result)
        replayed.append(replayed_result(result, one, mount))
        looks, looks_same = looks + one["replayed"], looks_same + one["identical"]
        plans, plans_same = plans + one["plans"], plans_same + one["plans_identical"]
        if progress is not None:
            progress(f"[{i + 1}/{len(runs)}] {run_dir.name}: {result['poi']}, {one['identical']} of "
                     f"{one['replayed']} looks and {one['plans_identical']} of {one['plans']} plans the same")
    pois = sorted({r["poi"] for r in recorded})
    with_truth = [i for i, r in enumerate(recorded) if r.get("optimal_viewpoint") is not None]

    def figures(results: list[dict[str, Any]]) -> dict[str, Any]:
        summary = bench_report.summarise([results[i] for i in with_truth], pois)
        summary["template_accuracy_all_runs"] = bench_report.percent(
            [bench_report.template_matched(r) for r in results])
        return summary

    return {"folder": str(folder), "runs": len(recorded), "runs_with_truth": len(with_truth), "skipped": skipped,
            "pois": pois, "looks": looks, "looks_identical": looks_same, "plans": plans,
            "plans_identical": plans_same, "recorded": figures(recorded), "replayed": figures(replayed)}
